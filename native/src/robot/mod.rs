//! The robot as the agent sees it, whichever robot it is: observe, and act on an end-effector
//! target. The simulator implements it here; the ROS 2 bridge implements the same trait.
//!
//! Every command takes one path: an [`Action`] (the policy's end-effector target) goes
//! through the IK to joint goals, the joint goals through [`safety::SafetyLimits::command`],
//! and only a [`safety::SafeCommand`] reaches [`JointDriver::drive`]. A robot cannot be moved
//! any other way through this trait.

pub mod kinematics;
pub mod safety;
pub mod urdf;

use kinematics::{IkError, IkOptions, StretchJoints, StretchKinematics};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use safety::{SafeCommand, SafetyError, SafetyLimits};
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

/// A robot the agent can run on.
pub trait Robot: JointDriver {
    fn observe(&mut self) -> Result<Observation, RobotError>;
    fn kinematics(&self) -> &StretchKinematics;
    fn safety(&self) -> &SafetyLimits;
    fn ik_options(&self) -> &IkOptions;

    /// Move the joints to `goal`, through the safety limits.
    fn move_joints(&mut self, goal: &StretchJoints) -> Result<Motion, RobotError> {
        let current = self.joints();
        let command = self.safety().command(self.kinematics(), &current, goal)?;
        let mut motion = self.drive(&command)?;
        motion.limited |= command.clamped() || command.step_limited();
        Ok(motion)
    }

    /// Go to an end-effector target: IK from the current joints (an unreachable target is an
    /// error and nothing moves), the gripper as commanded, the head where it is.
    fn act(&mut self, action: &Action) -> Result<Motion, RobotError> {
        let current = self.joints();
        let target = action_pose(action)?;
        let solution = self
            .kinematics()
            .solve(&target, &current.arm, self.ik_options())?;
        let goal = StretchJoints {
            arm: solution.joints,
            gripper: f64::from(action.gripper),
            ..current
        };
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
        kinematics: StretchKinematics,
        safety: SafetyLimits,
        ik: IkOptions,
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
        fn kinematics(&self) -> &StretchKinematics {
            &self.kinematics
        }
        fn safety(&self) -> &SafetyLimits {
            &self.safety
        }
        fn ik_options(&self) -> &IkOptions {
            &self.ik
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
        let path = crate::sim::urdf_path(None);
        let urdf = urdf::Urdf::from_file(&path).unwrap();
        let kinematics = StretchKinematics::from_urdf(&urdf).unwrap();
        let safety = SafetyLimits::default_for(&kinematics);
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
            kinematics,
            safety,
            ik: IkOptions::default(),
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
                    robot.kinematics.limits().lower.arm.to_array(),
                    robot.kinematics.limits().upper.arm.to_array(),
                );
                let joints: [f64; 5] = std::array::from_fn(|k| {
                    let span = hi[k] - lo[k];
                    r(lo[k] - span / 3.0, hi[k] + span / 3.0)
                });
                let pose = robot.kinematics.grasp_pose(&ArmJoints::from_array(joints));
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
        let limits = robot.kinematics.limits();
        let workspace = &robot.safety.workspace;
        for goal in &robot.commands {
            assert!(limits.contains(goal, 1e-12), "{goal:?}");
            let p = robot.kinematics.grasp_pose(&goal.arm).translation.vector;
            assert!(workspace.contains(&[p.x, p.y, p.z]), "{p}");
        }
    }
}
