//! The episode loop on any robot, simulated or over ROS 2, as the original live environment
//! ran it (home-robot's `StretchLiveEnv`): take the context observation, then repeatedly
//! observe, ask the policy, and carry out its action, until the predicted completion exceeds
//! `(N - 0.9) / N`, more than `2N` steps have passed, or the IK cannot reach the target. `N`
//! is the keyframe count of the task's demonstrations.

use super::{Act, Action, Robot, RobotError};
use saner_shared::demo::Observation;

/// Something that acts in an episode: the ABIP policy, the expert, or a test's stand-in.
pub trait Policy {
    /// The episode begins with `context`, its first observation: where a policy makes the
    /// choices it keeps for the whole episode (SANER's active module), before any step.
    fn begin(&mut self, _context: &Observation) -> anyhow::Result<()> {
        Ok(())
    }

    /// The next action, seeing the episode's first observation and the current one.
    fn act(&mut self, context: &Observation, current: &Observation) -> anyhow::Result<Action>;
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EpisodeEnd {
    /// The policy predicted the task done.
    Completed,
    /// More than 2N steps.
    StepLimit,
    /// The IK (or the safety limits) refused a target.
    Unreachable,
}

/// What ends an episode before it can be scored.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error("the policy failed: {0}")]
    Policy(anyhow::Error),
}

/// The episode loop on any robot, simulated or over ROS 2: the steps taken and why it ended.
pub fn run_steps(
    robot: &mut dyn Robot,
    keyframes: usize,
    policy: &mut dyn Policy,
) -> Result<(usize, EpisodeEnd), StepError> {
    let n = keyframes.max(2);
    let done_above = (n as f32 - 0.9) / n as f32;
    let context = robot.observe()?;
    policy.begin(&context).map_err(StepError::Policy)?;
    let mut current = context.clone();
    let mut steps = 0;
    let end = loop {
        let action = policy.act(&context, &current).map_err(StepError::Policy)?;
        steps += 1;
        // Where the arm was and what the policy asked for, step by step: the first thing to
        // read when an episode fails (`--log saner_native::robot::episode=debug`).
        tracing::debug!(
            step = steps,
            end_effector = ?current.base_from_ee.translation,
            gripper = current.gripper,
            target = ?action.position,
            target_gripper = action.gripper,
            completion = action.completion,
            "policy step"
        );
        match robot.act(&action) {
            Ok(_) => {}
            Err(RobotError::Unreachable(_) | RobotError::Unsafe(_) | RobotError::NotFinite) => {
                break EpisodeEnd::Unreachable;
            }
            Err(other) => return Err(other.into()),
        }
        if action.completion > done_above {
            break EpisodeEnd::Completed;
        }
        if steps > 2 * n {
            break EpisodeEnd::StepLimit;
        }
        current = robot.observe()?;
    };
    Ok((steps, end))
}

/// The action that keeps the arm and the gripper where `current` has them, with the given
/// completion estimate.
pub fn hold_still(current: &Observation, completion: f32) -> Action {
    let (position, quaternion) =
        saner_shared::geometry::pose_to_translation_quaternion(&current.base_from_ee);
    Action {
        position,
        quaternion,
        gripper: current.gripper,
        completion,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::kinematics::{IkOptions, StretchJoints, StretchKinematics};
    use crate::robot::safety::SafeCommand;
    use crate::robot::urdf::{Urdf, urdf_path};
    use crate::robot::{Arm, JointDriver, Motion};
    use saner_shared::camera::ImageOrientation;
    use saner_shared::synthetic::{Moment, SyntheticKitchen};

    /// A robot that always sees the same frame and goes wherever it is told.
    struct StillLife {
        arm: Arm,
        joints: StretchJoints,
        frame: Observation,
    }

    impl JointDriver for StillLife {
        fn joints(&self) -> StretchJoints {
            self.joints
        }
        fn drive(&mut self, command: &SafeCommand) -> Result<Motion, RobotError> {
            self.joints = *command.goal();
            Ok(Motion {
                reached: true,
                timed_out: false,
                seconds: 0.0,
                limited: false,
            })
        }
    }

    impl Robot for StillLife {
        fn observe(&mut self) -> Result<Observation, RobotError> {
            Ok(self.frame.clone())
        }
        fn arm(&self) -> &Arm {
            &self.arm
        }
    }

    /// A policy that notes what it was asked, in order, and says the task is done.
    #[derive(Default)]
    struct Diary {
        calls: Vec<&'static str>,
        context: Option<Observation>,
    }

    impl Policy for Diary {
        fn begin(&mut self, context: &Observation) -> anyhow::Result<()> {
            self.calls.push("begin");
            self.context = Some(context.clone());
            Ok(())
        }
        fn act(&mut self, context: &Observation, current: &Observation) -> anyhow::Result<Action> {
            self.calls.push("act");
            anyhow::ensure!(self.context.as_ref() == Some(context), "another context");
            Ok(hold_still(current, 1.0))
        }
    }

    #[test]
    fn a_policy_begins_once_on_the_context_before_its_first_step() {
        let urdf = Urdf::from_file(&urdf_path(None)).unwrap();
        let kinematics = StretchKinematics::from_urdf(&urdf).unwrap();
        let joints = kinematics.limits().clamp(&StretchJoints::from_array([0.0; 8]));
        let mut robot = StillLife {
            arm: Arm::new(kinematics, IkOptions::default()),
            joints,
            frame: SyntheticKitchen::new(3).render(Moment::Start, ImageOrientation::RotatedClockwise),
        };
        let mut diary = Diary::default();
        let (steps, _) = run_steps(&mut robot, 4, &mut diary).unwrap();
        assert_eq!(steps, 1, "a completion of 1 ends the episode after one step");
        assert_eq!(diary.calls, ["begin", "act"]);
    }
}
