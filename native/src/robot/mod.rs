//! The robot as the agent sees it, whichever robot it is: observe, and act on an end-effector
//! target. The simulator implements it here; the ROS 2 bridge implements the same trait.
//!
//! Every command takes one path: an [`Action`] (the policy's end-effector target) goes
//! through the IK to joint goals, the joint goals through [`safety::SafetyLimits::command`],
//! and only a [`safety::SafeCommand`] reaches [`JointDriver::drive`]. A robot cannot be moved
//! any other way: [`Act`] is implemented once for every [`Robot`], from the robot's [`Arm`],
//! and only the arm makes safe commands.

pub mod episode;
pub mod kinematics;
pub mod safety;
pub mod urdf;

use kinematics::{IkError, IkOptions, StretchJoints, StretchKinematics};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use safety::{SafeCommand, SafetyBounds, SafetyError, SafetyLimits};
use saner_shared::demo::{DemoAction, Observation};

/// What a policy asks the robot to do: the next end-effector pose (`base_link <-
/// link_grasp_center`), the gripper and the predicted task completion.
pub type Action = DemoAction;

/// Why a command was not carried out, or an observation not made.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("the target pose is not reachable: {0}")]
    Unreachable(#[from] IkError),
    #[error("the command was refused by the safety limits: {0}")]
    Unsafe(#[from] SafetyError),
    #[error("the action contains a NaN or infinite value")]
    NotFinite,
    #[error("the robot did not report a usable observation: {0}")]
    Observation(String),
    /// The robot's state is too old to act on (a camera or the joint states stopped
    /// arriving); nothing was commanded, or the motion was cancelled.
    #[error("the observation is stale: {0}")]
    Stale(String),
    /// A stop (the page's, Ctrl-C) cancelled the command.
    #[error("stopped: {0}")]
    Stopped(String),
    #[error("{0}")]
    Driver(String),
}

/// How a motion ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Every joint ended within its execution tolerance of the goal.
    pub reached: bool,
    /// The motion was stopped by the time limit rather than by arriving or stalling.
    pub timed_out: bool,
    /// Time the motion took (simulated or wall-clock), s.
    pub seconds: f64,
    /// The safety layer moved the goal into the joint limits or shortened the step.
    pub limited: bool,
}

/// The low-level half of a robot: read the joints, and execute a command the safety layer
/// produced.
pub trait JointDriver {
    fn joints(&self) -> StretchJoints;
    /// Move to `command` as the original live environment did: interpolate in joint space,
    /// then wait until every joint is within tolerance, has stopped, or time runs out.
    fn drive(&mut self, command: &SafeCommand) -> Result<Motion, RobotError>;
}

/// What every command passes through, owned in one place: the robot's kinematics (from its
/// URDF), the IK's tolerances, and the safety limits built from the same kinematics. A robot
/// holds one and hands it out through [`Robot::arm`]; it cannot hold looser limits, because
/// the limits are only ever made from the kinematics, and no [`SafeCommand`] is made but by
/// the limits inside this module.
#[derive(Debug, Clone)]
pub struct Arm {
    kinematics: StretchKinematics,
    safety: SafetyLimits,
    ik: IkOptions,
}

impl Arm {
    /// The arm of `kinematics`, with the URDF's joint limits, the default workspace and steps.
    pub fn new(kinematics: StretchKinematics, ik: IkOptions) -> Self {
        let safety = SafetyLimits::default_for(&kinematics);
        Self {
            kinematics,
            safety,
            ik,
        }
    }

    pub fn kinematics(&self) -> &StretchKinematics {
        &self.kinematics
    }

    pub fn safety(&self) -> &SafetyLimits {
        &self.safety
    }

    pub fn ik(&self) -> &IkOptions {
        &self.ik
    }

    /// The same arm with other IK tolerances (the limits stay).
    pub fn with_ik(self, ik: IkOptions) -> Self {
        Self { ik, ..self }
    }

    /// The same arm with a deployment's narrower workspace and steps; bounds that would widen
    /// a limit are refused.
    pub fn with_safety(self, bounds: &SafetyBounds) -> Result<Self, SafetyError> {
        let safety = SafetyLimits::narrowed(&self.kinematics, bounds)?;
        Ok(Self { safety, ..self })
    }

    /// The joint goal for `action` from `current`: IK for the arm (an unreachable target is an
    /// error), the gripper as commanded, the head where it is.
    fn goal_for(&self, action: &Action, current: &StretchJoints) -> Result<StretchJoints, RobotError> {
        let target = action_pose(action)?;
        let solution = self.kinematics.solve(&target, &current.arm, &self.ik)?;
        Ok(StretchJoints {
            arm: solution.joints,
            gripper: f64::from(action.gripper),
            ..*current
        })
    }

    fn command(&self, current: &StretchJoints, goal: &StretchJoints) -> Result<SafeCommand, RobotError> {
        Ok(self.safety.command(&self.kinematics, current, goal)?)
    }
}

/// A robot the agent can run on: it observes, and it says which [`Arm`] its commands pass.
pub trait Robot: JointDriver {
    fn observe(&mut self) -> Result<Observation, RobotError>;
    fn arm(&self) -> &Arm;
}

/// How any robot is commanded. The blanket implementation below is the only one there can be,
/// so no robot can override it: every motion goes through its arm's IK and safety limits.
pub trait Act {
    /// Move the joints to `goal`, through the safety limits.
    fn move_joints(&mut self, goal: &StretchJoints) -> Result<Motion, RobotError>;

    /// Go to an end-effector target: IK from the current joints (an unreachable target is an
    /// error and nothing moves), the gripper as commanded, the head where it is.
    fn act(&mut self, action: &Action) -> Result<Motion, RobotError>;
}

impl<R: Robot + ?Sized> Act for R {
    fn move_joints(&mut self, goal: &StretchJoints) -> Result<Motion, RobotError> {
        let command = self.arm().command(&self.joints(), goal)?;
        let mut motion = self.drive(&command)?;
        motion.limited |= command.clamped() || command.step_limited();
        Ok(motion)
    }

    fn act(&mut self, action: &Action) -> Result<Motion, RobotError> {
        let goal = self.arm().goal_for(action, &self.joints())?;
        self.move_joints(&goal)
    }
}

/// The action's end-effector pose as an isometry; the quaternion is normalised (a policy's
/// output is not unit length).
pub fn action_pose(action: &Action) -> Result<Isometry3<f64>, RobotError> {
    let values = action
        .position
        .iter()
        .chain(&action.quaternion)
        .chain([&action.gripper, &action.completion]);
    if values.clone().any(|v| !v.is_finite()) {
        return Err(RobotError::NotFinite);
    }
    let [x, y, z, w] = action.quaternion.map(f64::from);
    let q = Quaternion::new(w, x, y, z);
    if q.norm() < 1e-6 {
        return Err(RobotError::NotFinite);
    }
    let [px, py, pz] = action.position.map(f64::from);
    Ok(Isometry3::from_parts(
        Translation3::from(Vector3::new(px, py, pz)),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// An action that asks for `pose` and `gripper`.
pub fn action_at(pose: &Isometry3<f64>, gripper: f64, completion: f64) -> Action {
    let t = pose.translation.vector;
    let q = pose.rotation;
    DemoAction {
        position: [t.x as f32, t.y as f32, t.z as f32],
        quaternion: [q.i as f32, q.j as f32, q.k as f32, q.w as f32],
        gripper: gripper as f32,
        completion: completion as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::kinematics::ArmJoints;

    /// A robot without physics: it goes exactly where each command says, and remembers every
    /// command it was given, so the test sees what a real driver would receive.
    struct Recorder {
        arm: Arm,
        joints: StretchJoints,
        commands: Vec<StretchJoints>,
    }

    impl JointDriver for Recorder {
        fn joints(&self) -> StretchJoints {
            self.joints
        }
        fn drive(&mut self, command: &SafeCommand) -> Result<Motion, RobotError> {
            self.joints = *command.goal();
            self.commands.push(*command.goal());
            Ok(Motion {
                reached: true,
                timed_out: false,
                seconds: 0.0,
                limited: false,
            })
        }
    }

    impl Robot for Recorder {
        fn observe(&mut self) -> Result<Observation, RobotError> {
            Err(RobotError::Observation("no camera".into()))
        }
        fn arm(&self) -> &Arm {
            &self.arm
        }
    }

    fn next(state: &mut u64) -> f64 {
        // splitmix64: a dependency-free, reproducible stream for the test.
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn ten_thousand_random_actions_never_command_outside_the_limits_or_the_box() {
        let path = urdf::urdf_path(None);
        let urdf = urdf::Urdf::from_file(&path).unwrap();
        let kinematics = StretchKinematics::from_urdf(&urdf).unwrap();
        let start = StretchJoints {
            arm: ArmJoints {
                lift: 0.9,
                arm: 0.2,
                wrist_yaw: 0.0,
                wrist_pitch: 0.0,
                wrist_roll: 0.0,
            },
            gripper: 0.0,
            head_pan: -1.57,
            head_tilt: -0.55,
        };
        let mut robot = Recorder {
            arm: Arm::new(kinematics, IkOptions::default()),
            joints: start,
            commands: Vec::new(),
        };
        let mut rng = 7u64;
        let (mut moved, mut refused) = (0, 0);
        for _ in 0..10_000 {
            // Half the targets anywhere in a box much larger than the reach, with any
            // orientation (a policy's raw quaternion need not be unit length); half near the
            // arm's reach, from joints up to a third of their range beyond the limits.
            let mut r = |lo: f64, hi: f64| lo + (hi - lo) * next(&mut rng);
            let action = if r(0.0, 1.0) < 0.5 {
                Action {
                    position: [r(-1.5, 1.5) as f32, r(-2.0, 1.0) as f32, r(-0.5, 2.0) as f32],
                    quaternion: [
                        r(-1.0, 1.0) as f32,
                        r(-1.0, 1.0) as f32,
                        r(-1.0, 1.0) as f32,
                        r(-1.0, 1.0) as f32,
                    ],
                    gripper: r(-3.0, 3.0) as f32,
                    completion: 0.0,
                }
            } else {
                let (lo, hi) = (
                    robot.arm.kinematics().limits().lower.arm.to_array(),
                    robot.arm.kinematics().limits().upper.arm.to_array(),
                );
                let joints: [f64; 5] = std::array::from_fn(|k| {
                    let span = hi[k] - lo[k];
                    r(lo[k] - span / 3.0, hi[k] + span / 3.0)
                });
                let pose = robot.arm.kinematics().grasp_pose(&ArmJoints::from_array(joints));
                action_at(&pose, r(-1.0, 1.0), 0.0)
            };
            match robot.act(&action) {
                Ok(_) => moved += 1,
                Err(RobotError::Unreachable(_) | RobotError::Unsafe(_) | RobotError::NotFinite) => {
                    refused += 1
                }
                Err(other) => panic!("{other}"),
            }
        }
        assert!(
            moved > 100 && refused > 100,
            "both outcomes occur: {moved} moved, {refused} refused"
        );
        let limits = robot.arm.kinematics().limits();
        let workspace = robot.arm.safety().workspace();
        for goal in &robot.commands {
            assert!(limits.contains(goal, 1e-12), "{goal:?}");
            let p = robot.arm.kinematics().grasp_pose(&goal.arm).translation.vector;
            assert!(workspace.contains(&[p.x, p.y, p.z]), "{p}");
        }
    }
}
