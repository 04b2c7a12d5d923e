//! The simulated Stretch in its kitchen: MuJoCo physics, the head camera, and the [`Robot`]
//! interface the agent drives.

use super::render::{CameraModel, RayTable};
use super::scene::{self, GROUP_KITCHEN, GROUP_ROBOT_VISIBLE, Kitchen};
use super::task::{TaskMonitor, TaskState};
use crate::robot::kinematics::{IkOptions, StretchJoints, StretchKinematics};
use crate::robot::safety::{SafeCommand, SafetyBounds};
use crate::robot::urdf::{Urdf, UrdfError};
use crate::robot::{Arm, JointDriver, Motion, Robot, RobotError};
use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use saner_shared::camera::{ImageOrientation, rotate_clockwise};
use saner_shared::demo::Observation;
use saner_shared::geometry::Pose;
use saner_shared::rng::Rng;

/// The physics state, owning its model.
pub type Data = MjData<Box<MjModel>>;

/// Why the simulation could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Urdf(#[from] UrdfError),
    #[error("the robot's kinematics: {0}")]
    Kinematics(#[from] crate::robot::kinematics::KinematicsError),
    #[error("MuJoCo refused the kitchen model: {0}")]
    Model(String),
    #[error("the model has no {kind} named {name}")]
    Missing { kind: &'static str, name: String },
    #[error(transparent)]
    Safety(#[from] crate::robot::safety::SafetyError),
}

/// Simulation settings beyond the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    pub camera: CameraModel,
    /// How stored images are laid out (the original system stores them upright).
    pub orientation: ImageOrientation,
    /// Seeds the depth dropout.
    pub seed: u64,
    /// The longest a single command may run, simulated seconds (the original: 60 s).
    pub command_timeout: f64,
    /// When a target counts as unreachable.
    pub ik: IkOptions,
    /// A deployment's narrower workspace and steps.
    pub safety: SafetyBounds,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            camera: CameraModel::stretch_head(),
            orientation: ImageOrientation::RotatedClockwise,
            seed: 0,
            command_timeout: 60.0,
            ik: IkOptions::default(),
            safety: SafetyBounds::default(),
        }
    }
}

/// Per-joint execution tolerance, the original live environment's `exec_tol` (lift 1 mm, arm
/// 1 cm, wrist yaw and roll 0.015 rad, pitch 0.05 rad, gripper 0.01, head 0.01).
const EXEC_TOLERANCE: [f64; 8] = [0.001, 0.01, 0.015, 0.05, 0.015, 0.01, 0.01, 0.01];
/// Interpolated waypoints for a long move, as the original did.
const WAYPOINTS: usize = 10;
/// Physics steps between two looks at the task's state (20 ms at the 2 ms time step).
const MONITOR_EVERY: usize = 10;

/// Indices into MuJoCo's arrays, looked up once by name.
#[derive(Debug, Clone)]
struct Ids {
    /// Actuators in [`StretchJoints::to_array`] order.
    actuators: [usize; 8],
    lift: usize,
    arm: [usize; 4],
    wrist: [usize; 3],
    /// The gripper's motor, whose angle the driver reports as the finger joint's.
    gripper_motor: usize,
    finger: usize,
    head: [usize; 2],
    camera_body: usize,
    grasp_body: usize,
    state: super::task::StateIds,
}

/// The simulated robot and kitchen.
#[derive(Debug)]
pub struct SimKitchen {
    data: Data,
    kitchen: Kitchen,
    arm: Arm,
    rays: RayTable,
    options: SimOptions,
    rng: Rng,
    ids: Ids,
    groups: [u8; 6],
    monitor: Option<TaskMonitor>,
    /// Physics steps since the task began to be watched.
    steps_taken: u64,
}

pub(crate) fn joint_qpos(model: &MjModel, name: &str) -> Result<usize, SimError> {
    let id = model
        .name_to_id(MjtObjBase::mjOBJ_JOINT, name)
        .ok_or_else(|| SimError::Missing {
            kind: "joint",
            name: name.to_owned(),
        })?;
    Ok(model.jnt_qposadr()[id] as usize)
}

pub(crate) fn id_of(
    model: &MjModel,
    kind: MjtObjBase,
    label: &'static str,
    name: &str,
) -> Result<usize, SimError> {
    model.name_to_id(kind, name).ok_or_else(|| SimError::Missing {
        kind: label,
        name: name.to_owned(),
    })
}

fn isometry(position: [f64; 3], quaternion_wxyz: [f64; 4]) -> Isometry3<f64> {
    let [w, x, y, z] = quaternion_wxyz;
    Isometry3::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
    )
}

impl SimKitchen {
    /// Build the kitchen with the robot at `start`, let the objects settle, and watch the
    /// task `state` describes (if any) from then on.
    pub fn new(
        urdf: &Urdf,
        kitchen: Kitchen,
        start: &StretchJoints,
        state: Option<&TaskState>,
        options: SimOptions,
    ) -> Result<Self, SimError> {
        let xml = scene::mjcf(urdf, &kitchen)?;
        let model = MjModel::from_xml_string(&xml).map_err(|e| SimError::Model(e.to_string()))?;
        let arm = Arm::new(StretchKinematics::from_urdf(urdf)?, options.ik).with_safety(&options.safety)?;
        let model = Box::new(model);
        let ids = {
            let m: &MjModel = &model;
            let actuator = |name: &'static str| id_of(m, MjtObjBase::mjOBJ_ACTUATOR, "actuator", name);
            Ids {
                actuators: [
                    actuator("lift")?,
                    actuator("arm")?,
                    actuator("wrist_yaw")?,
                    actuator("wrist_pitch")?,
                    actuator("wrist_roll")?,
                    actuator("gripper")?,
                    actuator("head_pan")?,
                    actuator("head_tilt")?,
                ],
                lift: joint_qpos(m, "joint_lift")?,
                arm: [
                    joint_qpos(m, "joint_arm_l0")?,
                    joint_qpos(m, "joint_arm_l1")?,
                    joint_qpos(m, "joint_arm_l2")?,
                    joint_qpos(m, "joint_arm_l3")?,
                ],
                wrist: [
                    joint_qpos(m, "joint_wrist_yaw")?,
                    joint_qpos(m, "joint_wrist_pitch")?,
                    joint_qpos(m, "joint_wrist_roll")?,
                ],
                gripper_motor: joint_qpos(m, "joint_gripper_motor")?,
                finger: joint_qpos(m, "joint_gripper_finger_left")?,
                head: [
                    joint_qpos(m, "joint_head_pan")?,
                    joint_qpos(m, "joint_head_tilt")?,
                ],
                camera_body: id_of(m, MjtObjBase::mjOBJ_BODY, "body", "camera_color_optical_frame")?,
                grasp_body: id_of(m, MjtObjBase::mjOBJ_BODY, "body", "link_grasp_center")?,
                state: super::task::StateIds::new(m)?,
            }
        };
        let mut data = MjData::new(model);
        let mut groups = [0; 6];
        groups[GROUP_KITCHEN] = 1;
        groups[GROUP_ROBOT_VISIBLE] = 1;
        let rays = RayTable::new(&options.camera);
        let rng = Rng::seed_from_u64(options.seed);
        // Start exactly at the start joints, with the servos holding them.
        {
            let qpos = data.qpos_mut();
            let v = start.to_array();
            qpos[ids.lift] = v[0];
            for &a in &ids.arm {
                qpos[a] = v[1] / 4.0;
            }
            for (k, &w) in ids.wrist.iter().enumerate() {
                qpos[w] = v[2 + k];
            }
            qpos[ids.gripper_motor] = v[5];
            qpos[ids.finger] = v[5];
            qpos[ids.state.finger_right_qpos] = v[5];
            qpos[ids.head[0]] = v[6];
            qpos[ids.head[1]] = v[7];
            qpos[ids.state.door_qpos] = kitchen.oven.door_angle;
        }
        let mut sim = Self {
            data,
            kitchen,
            arm,
            rays,
            options,
            rng,
            ids,
            groups,
            monitor: None,
            steps_taken: 0,
        };
        sim.set_controls(&start.to_array());
        sim.data.forward();
        // Half a second for the bottle and the distractors to come to rest on their supports.
        for _ in 0..250 {
            sim.data.step();
        }
        sim.monitor = state.map(|s| TaskMonitor::new(s.clone(), &sim.kitchen, &sim.data, &sim.ids.state));
        Ok(sim)
    }

    pub fn kitchen(&self) -> &Kitchen {
        &self.kitchen
    }

    /// The rubric score so far (the best behaviour seen), if a task is watched.
    pub fn score(&self) -> Option<f32> {
        self.monitor.as_ref().map(TaskMonitor::score)
    }

    /// Ground truth for the scripted expert and the tests.
    pub fn truth(&self) -> super::task::Truth {
        super::task::Truth::read(&self.data, &self.ids.state)
    }

    /// The pairs of geoms in contact now, by name (for logs and for finding what is in the way).
    pub fn contact_names(&self) -> Vec<(String, String)> {
        let model = self.data.model();
        let name = |g: i32| {
            model
                .id_to_name(MjtObjBase::mjOBJ_GEOM, g as usize)
                .unwrap_or("?")
                .to_owned()
        };
        self.data
            .contact()
            .iter()
            .filter(|c| c.dist <= 0.001)
            .map(|c| (name(c.geom[0]), name(c.geom[1])))
            .collect()
    }

    /// How many pixels of the head camera's frame each geom fills (for checking what the
    /// camera sees).
    pub fn geom_histogram(&mut self) -> Vec<(String, usize)> {
        let ((position, rotation), groups) = (self.camera_pose(), self.groups);
        let counts = self.rays.geom_counts(&mut self.data, position, rotation, &groups);
        let model = self.data.model();
        let mut named: Vec<(String, usize)> = counts
            .into_iter()
            .map(|(g, n)| {
                (
                    model
                        .id_to_name(MjtObjBase::mjOBJ_GEOM, g)
                        .unwrap_or("?")
                        .to_owned(),
                    n,
                )
            })
            .collect();
        named.sort_by_key(|entry| std::cmp::Reverse(entry.1));
        named
    }

    /// The physics time step, s.
    pub fn timestep(&self) -> f64 {
        self.data.model().opt().timestep
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    /// `base_link <- link_grasp_center` as the physics has it.
    pub fn grasp_pose(&self) -> Isometry3<f64> {
        let b = self.ids.grasp_body;
        isometry(self.data.xpos()[b], self.data.xquat()[b])
    }

    /// `base_link <- camera_color_optical_frame` as the physics has it.
    pub fn camera_pose_in_base(&self) -> Pose {
        let b = self.ids.camera_body;
        to_pose(&isometry(self.data.xpos()[b], self.data.xquat()[b]))
    }

    /// Advance the physics by `steps` time steps with the controls as they are.
    pub fn step(&mut self, steps: usize) {
        for _ in 0..steps {
            self.data.step();
            // Counted across calls, so that a motion advanced a few steps at a time is watched
            // exactly as one run at once.
            if self.steps_taken.is_multiple_of(MONITOR_EVERY as u64)
                && let Some(monitor) = &mut self.monitor
            {
                monitor.observe(&self.data, &self.ids.state);
            }
            self.steps_taken += 1;
        }
    }

    fn set_controls(&mut self, v: &[f64; 8]) {
        let actuators = self.ids.actuators;
        let ctrl = self.data.ctrl_mut();
        for (k, &a) in actuators.iter().enumerate() {
            ctrl[a] = v[k];
        }
    }

    /// How often MuJoCo has found a bad position, velocity or acceleration and reset.
    fn instability_count(&self) -> i64 {
        use mujoco_rs::wrappers::MjtWarning;
        let warnings = self.data.warning();
        [
            MjtWarning::mjWARN_BADQPOS,
            MjtWarning::mjWARN_BADQVEL,
            MjtWarning::mjWARN_BADQACC,
        ]
        .iter()
        .map(|&w| i64::from(warnings[w as usize].number))
        .sum()
    }

    fn joint_values(&self) -> [f64; 8] {
        let q = self.data.qpos();
        let arm: f64 = self.ids.arm.iter().map(|&a| q[a]).sum();
        [
            q[self.ids.lift],
            arm,
            q[self.ids.wrist[0]],
            q[self.ids.wrist[1]],
            q[self.ids.wrist[2]],
            q[self.ids.gripper_motor],
            q[self.ids.head[0]],
            q[self.ids.head[1]],
        ]
    }

    /// The head camera's position and row-major rotation in the base frame.
    fn camera_pose(&self) -> ([f64; 3], [f64; 9]) {
        let b = self.ids.camera_body;
        (self.data.xpos()[b], self.data.xmat()[b])
    }

    /// Render the head camera now.
    pub fn render(&mut self) -> super::render::Frame {
        let ((position, rotation), groups) = (self.camera_pose(), self.groups);
        self.rays
            .render(&mut self.data, position, rotation, &groups, &mut self.rng)
    }

    /// The same frame by `mj_multiRay` over every pixel (see [`RayTable::render_reference`]).
    pub fn render_reference(&mut self) -> super::render::Frame {
        let ((position, rotation), groups) = (self.camera_pose(), self.groups);
        self.rays
            .render_reference(&mut self.data, position, rotation, &groups, &mut self.rng)
    }
}

/// A motion in progress, advanced a few physics steps at a time by
/// [`SimKitchen::advance_motion`], so that a caller can run it against the wall clock and
/// publish the state on the way ([`SimKitchen::drive`] runs it to the end at once).
///
/// The motion is the original live environment's: interpolate in joint space through
/// [`WAYPOINTS`] waypoints (one for a short move), and at each look (every 0.1 s of simulated
/// time) go on once every joint is within tolerance of the waypoint or has stopped; the last
/// waypoint must settle; the command's time-out ends it.
#[derive(Debug, Clone)]
pub struct SimMotion {
    start: [f64; 8],
    goal: [f64; 8],
    waypoints: usize,
    /// The waypoint being approached, 1-based.
    waypoint: usize,
    target: [f64; 8],
    /// Joints at the previous look.
    before: [f64; 8],
    /// Physics steps left until the next look.
    until_look: usize,
    look_every: usize,
    started: f64,
    deadline: f64,
    unstable_before: i64,
}

impl SimMotion {
    /// The commanded goal, in [`StretchJoints::to_array`] order.
    pub fn goal(&self) -> StretchJoints {
        StretchJoints::from_array(self.goal)
    }
}

impl SimKitchen {
    /// Start moving to `goal`; nothing moves until [`SimKitchen::advance_motion`]. The goal
    /// is taken as given: callers hand it a [`SafeCommand`]'s goal, or one they clamped.
    pub fn begin_motion(&mut self, goal: &StretchJoints) -> SimMotion {
        let start = self.joint_values();
        let goal = goal.to_array();
        let far = (0..8).any(|k| (goal[k] - start[k]).abs() > EXEC_TOLERANCE[k]);
        let waypoints = if far { WAYPOINTS } else { 1 };
        let dt = self.timestep();
        let started = self.data.time();
        let look_every = (0.1 / dt).round().max(1.0) as usize;
        let mut motion = SimMotion {
            start,
            goal,
            waypoints,
            waypoint: 1,
            target: start,
            before: start,
            until_look: look_every,
            look_every,
            started,
            deadline: started + self.options.command_timeout,
            unstable_before: self.instability_count(),
        };
        self.aim_waypoint(&mut motion);
        motion
    }

    fn aim_waypoint(&mut self, motion: &mut SimMotion) {
        let t = motion.waypoint as f64 / motion.waypoints as f64;
        motion.target = std::array::from_fn(|k| motion.start[k] + (motion.goal[k] - motion.start[k]) * t);
        motion.before = self.joint_values();
        let target = motion.target;
        self.set_controls(&target);
    }

    /// Run `motion` for at most `max_steps` physics steps; `Some` once it has ended.
    pub fn advance_motion(
        &mut self,
        motion: &mut SimMotion,
        max_steps: usize,
    ) -> Option<Result<Motion, RobotError>> {
        let mut budget = max_steps;
        while budget > 0 {
            let steps = motion.until_look.min(budget);
            self.step(steps);
            budget -= steps;
            motion.until_look -= steps;
            if motion.until_look > 0 {
                return None;
            }
            motion.until_look = motion.look_every;
            let last = motion.waypoint == motion.waypoints;
            // Intermediate waypoints are passed through loosely; the last one must settle.
            let slack = if last { 1.0 } else { 5.0 };
            let now = self.joint_values();
            let within = (0..8).all(|k| (now[k] - motion.target[k]).abs() <= EXEC_TOLERANCE[k] * slack);
            let stopped = (0..8).all(|k| (now[k] - motion.before[k]).abs() <= EXEC_TOLERANCE[k] / 10.0);
            motion.before = now;
            if within || stopped {
                if last {
                    return Some(self.end_motion(motion, within, false));
                }
                motion.waypoint += 1;
                self.aim_waypoint(motion);
            } else if self.data.time() >= motion.deadline {
                return Some(self.end_motion(motion, false, true));
            }
        }
        None
    }

    fn end_motion(&self, motion: &SimMotion, reached: bool, timed_out: bool) -> Result<Motion, RobotError> {
        // MuJoCo resets a simulation whose state turned NaN or exploded and only counts a
        // warning; a motion through such a reset must not pass for a real one.
        if self.instability_count() > motion.unstable_before {
            return Err(RobotError::Driver(
                "the physics became unstable during the motion and MuJoCo reset the simulation".into(),
            ));
        }
        Ok(Motion {
            reached,
            timed_out,
            seconds: self.data.time() - motion.started,
            limited: false,
        })
    }

    /// Hold the joints where they are now (a cancelled or stopped motion).
    pub fn halt(&mut self) {
        let now = self.joint_values();
        self.set_controls(&now);
    }
}

impl JointDriver for SimKitchen {
    fn joints(&self) -> StretchJoints {
        StretchJoints::from_array(self.joint_values())
    }

    fn drive(&mut self, command: &SafeCommand) -> Result<Motion, RobotError> {
        let mut motion = self.begin_motion(command.goal());
        loop {
            if let Some(result) = self.advance_motion(&mut motion, usize::MAX) {
                return result;
            }
        }
    }
}

impl Robot for SimKitchen {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let frame = self.render();
        let camera = self.rays.camera().clone();
        let (width, height, rgb, depth) = match self.options.orientation {
            ImageOrientation::Sensor => (camera.width, camera.height, frame.rgb, frame.depth),
            ImageOrientation::RotatedClockwise => (
                camera.height,
                camera.width,
                rotate_clockwise(&frame.rgb, camera.width, camera.height, 3),
                rotate_clockwise(&frame.depth, camera.width, camera.height, 1),
            ),
        };
        let b = self.ids.camera_body;
        let base_from_camera = to_pose(&isometry(self.data.xpos()[b], self.data.xquat()[b]));
        let joints = self.joints();
        Ok(Observation {
            width,
            height,
            orientation: self.options.orientation,
            rgb,
            depth,
            intrinsics: camera.intrinsics,
            base_from_camera,
            joints: joints.named().into_iter().map(|(n, v)| (n, v as f32)).collect(),
            base_from_ee: to_pose(&self.grasp_pose()),
            gripper: joints.gripper as f32,
        })
    }

    fn arm(&self) -> &Arm {
        &self.arm
    }
}

/// An f64 isometry as the f32 [`Pose`] observations carry.
pub fn to_pose(p: &Isometry3<f64>) -> Pose {
    nalgebra::convert(*p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Act;
    use crate::sim::task::{Task, setting};

    #[test]
    fn a_motion_through_a_physics_reset_is_an_error_not_a_success() {
        let urdf = crate::sim::load_urdf(None).unwrap();
        let s = setting(Task::OpenOven, "demo-0").unwrap();
        let options = SimOptions {
            camera: CameraModel::stretch_head().scaled(64),
            ..SimOptions::default()
        };
        let mut sim = crate::sim::episode::simulate(&urdf, &s, options).unwrap();
        let mut goal = sim.joints();
        goal.arm.lift -= 0.05;
        assert!(sim.move_joints(&goal).is_ok(), "a plain motion works");
        // A NaN velocity is what an exploding contact leaves behind; MuJoCo resets the state.
        sim.data.qvel_mut()[0] = f64::NAN;
        goal.arm.lift += 0.05;
        match sim.move_joints(&goal) {
            Err(RobotError::Driver(message)) => assert!(message.contains("unstable"), "{message}"),
            other => panic!("expected an instability error, got {other:?}"),
        }
    }
}
