//! The episode loop on any robot, simulated or over ROS 2, as the original live environment
//! ran it (home-robot's `StretchLiveEnv`): take the context observation, then repeatedly
//! observe, ask the policy, and carry out its action, until the predicted completion exceeds
//! `(N - 0.9) / N`, more than `2N` steps have passed, or the IK cannot reach the target. `N`
//! is the keyframe count of the task's demonstrations. What the page shows of an episode is
//! an [`EpisodeObserver`]: it is handed the policy's own decision at each step, so nothing
//! the policy computed (its clouds, attention, action) is computed again to be shown.

use super::{Act, Action, Robot, RobotError};
use saner_shared::demo::Observation;
use saner_shared::learn::{ContinualLearner, ModuleScore};
use saner_shared::model::Decision;
use saner_shared::rng::Rng;

/// What a policy chose as an episode began.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EpisodeStart {
    /// The module that acts for the whole episode (SANER's critics' choice; CLEAR's and EWC's
    /// one network is module 0); `None` for a policy without modules.
    pub module: Option<usize>,
    /// The critics' scores behind the choice; empty when no critic chose.
    pub scores: Vec<ModuleScore>,
}

/// What a policy decided at one step.
#[derive(Debug, Clone, PartialEq)]
pub enum PolicyStep {
    /// An action with nothing behind it to show: the expert's plan, or a stand-in.
    Planned(Action),
    /// The ABIP policy's decision: its action, MRP, and the clouds and attention behind them.
    Learned {
        decision: Box<Decision>,
        /// The learner's module that took it; `None` for a lone policy.
        module: Option<usize>,
    },
}

impl From<Action> for PolicyStep {
    fn from(action: Action) -> Self {
        Self::Planned(action)
    }
}

impl PolicyStep {
    /// The action the robot is to carry out.
    pub fn action(&self) -> &Action {
        match self {
            Self::Planned(action) => action,
            Self::Learned { decision, .. } => &decision.action,
        }
    }
}

/// Something that acts in an episode: the ABIP policy, the expert, or a test's stand-in.
pub trait Policy {
    /// The episode begins with `context`, its first observation: where a policy makes the
    /// choices it keeps for the whole episode (SANER's active module), before any step.
    fn begin(&mut self, _context: &Observation) -> anyhow::Result<EpisodeStart> {
        Ok(EpisodeStart::default())
    }

    /// The next step, seeing the episode's first observation and the current one.
    fn act(&mut self, context: &Observation, current: &Observation) -> anyhow::Result<PolicyStep>;
}

/// Watches an episode without acting in it: told how it began, then each step's observation
/// and decision before the robot carries the action out. An error ends the episode (the
/// agent's publisher returns one when the supervisor quits).
pub trait EpisodeObserver {
    fn began(&mut self, context: &Observation, start: &EpisodeStart) -> anyhow::Result<()>;

    /// Step `step` (counted from 1) decided `decided` on `current`.
    fn stepped(&mut self, step: usize, current: &Observation, decided: &PolicyStep) -> anyhow::Result<()>;
}

/// No one watches: the experiments' and the command line's episodes ([`run_steps`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct Unwatched;

impl EpisodeObserver for Unwatched {
    fn began(&mut self, _context: &Observation, _start: &EpisodeStart) -> anyhow::Result<()> {
        Ok(())
    }

    fn stepped(&mut self, _step: usize, _current: &Observation, _decided: &PolicyStep) -> anyhow::Result<()> {
        Ok(())
    }
}

/// A continual learner acting on a robot: it picks its module on the episode's first
/// observation and acts with it to the end.
pub struct LearnerPolicy<'a> {
    learner: &'a mut dyn ContinualLearner,
    rng: Rng,
    start: Option<EpisodeStart>,
}

impl<'a> LearnerPolicy<'a> {
    pub fn new(learner: &'a mut dyn ContinualLearner, rng: Rng) -> Self {
        Self {
            learner,
            rng,
            start: None,
        }
    }

    /// The learner's method.
    pub fn method(&self) -> saner_shared::learn::Method {
        self.learner.method()
    }

    /// The choice the episode began with; `None` before it began.
    pub fn start(&self) -> Option<&EpisodeStart> {
        self.start.as_ref()
    }
}

impl std::fmt::Debug for LearnerPolicy<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnerPolicy")
            .field("method", &self.learner.method())
            .field("start", &self.start)
            .finish_non_exhaustive()
    }
}

impl Policy for LearnerPolicy<'_> {
    /// The module that acts for the whole episode, chosen by the critics on its first
    /// observation.
    fn begin(&mut self, context: &Observation) -> anyhow::Result<EpisodeStart> {
        let (module, scores) = self.learner.begin_episode(context, &mut self.rng)?;
        let start = EpisodeStart {
            module: Some(module),
            scores,
        };
        self.start = Some(start.clone());
        Ok(start)
    }

    fn act(&mut self, context: &Observation, current: &Observation) -> anyhow::Result<PolicyStep> {
        anyhow::ensure!(
            self.start.is_some(),
            "the episode was not begun: no module is chosen"
        );
        let decided = self.learner.act(context, current, &mut self.rng)?;
        Ok(PolicyStep::Learned {
            decision: Box::new(decided.decision),
            module: Some(decided.module),
        })
    }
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
    #[error("the episode's observer stopped it: {0}")]
    Observer(anyhow::Error),
}

/// The episode loop on any robot, simulated or over ROS 2: the steps taken and why it ended.
pub fn run_steps(
    robot: &mut dyn Robot,
    keyframes: usize,
    policy: &mut dyn Policy,
) -> Result<(usize, EpisodeEnd), StepError> {
    run_watched_steps(robot, keyframes, policy, &mut Unwatched)
}

/// [`run_steps`], watched by `observer`.
pub fn run_watched_steps(
    robot: &mut dyn Robot,
    keyframes: usize,
    policy: &mut dyn Policy,
    observer: &mut dyn EpisodeObserver,
) -> Result<(usize, EpisodeEnd), StepError> {
    let n = keyframes.max(2);
    let done_above = (n as f32 - 0.9) / n as f32;
    let context = robot.observe()?;
    let start = policy.begin(&context).map_err(StepError::Policy)?;
    observer.began(&context, &start).map_err(StepError::Observer)?;
    let mut current = context.clone();
    let mut steps = 0;
    let end = loop {
        let decided = policy.act(&context, &current).map_err(StepError::Policy)?;
        steps += 1;
        observer
            .stepped(steps, &current, &decided)
            .map_err(StepError::Observer)?;
        let action = decided.action();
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
        match robot.act(action) {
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
        driven: usize,
    }

    impl StillLife {
        fn new() -> Self {
            let urdf = Urdf::from_file(&urdf_path(None)).unwrap();
            let kinematics = StretchKinematics::from_urdf(&urdf).unwrap();
            // Mid-lift, half out: a pose the IK holds, which the frame says the arm is in.
            let joints = kinematics.limits().clamp(&StretchJoints::from_array([
                0.8, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            ]));
            let mut frame =
                SyntheticKitchen::new(3).render(Moment::Start, ImageOrientation::RotatedClockwise);
            frame.base_from_ee = kinematics.grasp_pose(&joints.arm).cast::<f32>();
            Self {
                arm: Arm::new(kinematics, IkOptions::default()),
                joints,
                frame,
                driven: 0,
            }
        }
    }

    impl JointDriver for StillLife {
        fn joints(&self) -> StretchJoints {
            self.joints
        }
        fn drive(&mut self, command: &SafeCommand) -> Result<Motion, RobotError> {
            self.joints = *command.goal();
            self.driven += 1;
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

    /// A policy that notes what it was asked, in order, holds still, and says the task is
    /// done at step `done_at`.
    struct Diary {
        calls: Vec<&'static str>,
        context: Option<Observation>,
        done_at: usize,
    }

    impl Diary {
        fn done_at(done_at: usize) -> Self {
            Self {
                calls: Vec::new(),
                context: None,
                done_at,
            }
        }
    }

    impl Policy for Diary {
        fn begin(&mut self, context: &Observation) -> anyhow::Result<EpisodeStart> {
            self.calls.push("begin");
            self.context = Some(context.clone());
            Ok(EpisodeStart {
                module: Some(2),
                scores: Vec::new(),
            })
        }
        fn act(&mut self, context: &Observation, current: &Observation) -> anyhow::Result<PolicyStep> {
            self.calls.push("act");
            anyhow::ensure!(self.context.as_ref() == Some(context), "another context");
            let step = self.calls.len() - 1;
            let completion = if step >= self.done_at { 1.0 } else { 0.0 };
            Ok(PolicyStep::Planned(hold_still(current, completion)))
        }
    }

    /// An observer that notes what it was shown and stops the episode at step `stop_at`.
    #[derive(Default)]
    struct Watcher {
        starts: Vec<EpisodeStart>,
        steps: Vec<(usize, Action)>,
        stop_at: Option<usize>,
    }

    impl EpisodeObserver for Watcher {
        fn began(&mut self, _context: &Observation, start: &EpisodeStart) -> anyhow::Result<()> {
            self.starts.push(start.clone());
            Ok(())
        }
        fn stepped(
            &mut self,
            step: usize,
            _current: &Observation,
            decided: &PolicyStep,
        ) -> anyhow::Result<()> {
            self.steps.push((step, *decided.action()));
            anyhow::ensure!(Some(step) != self.stop_at, "stopped at step {step}");
            Ok(())
        }
    }

    #[test]
    fn a_policy_begins_once_on_the_context_before_its_first_step() {
        let mut robot = StillLife::new();
        let mut diary = Diary::done_at(1);
        let (steps, _) = run_steps(&mut robot, 4, &mut diary).unwrap();
        assert_eq!(steps, 1, "a completion of 1 ends the episode after one step");
        assert_eq!(diary.calls, ["begin", "act"]);
    }

    #[test]
    fn the_observer_sees_the_start_and_each_decision_before_the_robot_acts_on_it() {
        let mut robot = StillLife::new();
        let mut watcher = Watcher::default();
        let (steps, end) = run_watched_steps(&mut robot, 4, &mut Diary::done_at(3), &mut watcher).unwrap();
        assert_eq!((steps, end), (3, EpisodeEnd::Completed));
        assert_eq!(
            watcher.starts,
            [EpisodeStart {
                module: Some(2),
                scores: Vec::new()
            }]
        );
        let numbers: Vec<usize> = watcher.steps.iter().map(|(n, _)| *n).collect();
        assert_eq!(numbers, [1, 2, 3]);
        assert_eq!(
            watcher.steps[2].1.completion, 1.0,
            "the policy's own action, as decided"
        );
        assert_eq!(robot.driven, 3);

        // An observer's error ends the episode before that step's action reaches the robot.
        let mut robot = StillLife::new();
        let mut stopping = Watcher {
            stop_at: Some(2),
            ..Watcher::default()
        };
        let err = run_watched_steps(&mut robot, 4, &mut Diary::done_at(3), &mut stopping).unwrap_err();
        assert!(matches!(err, StepError::Observer(_)), "{err}");
        assert_eq!(robot.driven, 1, "only step 1 was carried out");
    }
}
