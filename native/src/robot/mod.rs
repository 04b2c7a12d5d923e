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
        motion.limited |= command.clamped || command.step_limited;
        Ok(motion)
    }

    /// Go to an end-effector target: IK from the current joints (an unreachable target is an
    /// error and nothing moves), the gripper as commanded, the head where it is.
    fn act(&mut self, action: &Action) -> Result<Motion, RobotError> {
        let current = self.joints();
        let target = action_pose(action)?;
        let solution = self.kinematics().solve(&target, &current.arm, self.ik_options())?;
        let goal = StretchJoints { arm: solution.joints, gripper: f64::from(action.gripper), ..current };
        self.move_joints(&goal)
    }
}

/// The action's end-effector pose as an isometry; the quaternion is normalised (a policy's
/// output is not unit length).
pub fn action_pose(action: &Action) -> Result<Isometry3<f64>, RobotError> {
    let values = action.position.iter().chain(&action.quaternion).chain([&action.gripper, &action.completion]);
    if values.clone().any(|v| !v.is_finite()) {
        return Err(RobotError::NotFinite);
    }
    let [x, y, z, w] = action.quaternion.map(f64::from);
    let q = Quaternion::new(w, x, y, z);
    if q.norm() < 1e-6 {
        return Err(RobotError::NotFinite);
    }
    let [px, py, pz] = action.position.map(f64::from);
    Ok(Isometry3::from_parts(Translation3::from(Vector3::new(px, py, pz)), UnitQuaternion::from_quaternion(q)))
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
