//! Episodes as the original live environment ran them, and demonstrations recorded from the
//! expert.
//!
//! The loop (home-robot's `StretchLiveEnv`): take the context observation, then repeatedly
//! observe, ask the policy, and carry out its action, until the predicted completion exceeds
//! `(N - 0.9) / N`, more than `2N` steps have passed, or the IK cannot reach the target; then
//! score. `N` is the keyframe count of the task's demonstrations.

use super::expert::{self, ExpertError, ExpertPlan};
use super::task::{Setting, Task};
use super::world::{SimError, SimKitchen, SimOptions};
use crate::robot::urdf::Urdf;
use crate::robot::{Action, Robot, RobotError};
use saner_shared::demo::{Demonstration, Keyframe, Observation};

/// Something that acts in an episode: the ABIP policy, the expert, or a test's stand-in.
pub trait Policy {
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

/// What an episode did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EpisodeReport {
    pub task: Task,
    pub setting: String,
    pub steps: usize,
    pub end: EpisodeEnd,
    pub score: f32,
    /// Simulated time the motions took, s.
    pub seconds: f64,
}

/// Errors that end an episode before it can be scored.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Expert(#[from] ExpertError),
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error("the policy failed: {0}")]
    Policy(anyhow::Error),
}

/// Build the simulation of `setting`, watching its task.
pub fn simulate(urdf: &Urdf, setting: &Setting, options: SimOptions) -> Result<SimKitchen, SimError> {
    let state = setting.state();
    SimKitchen::new(
        urdf,
        setting.kitchen(),
        &setting.start_joints(),
        Some(&state),
        options,
    )
}

/// The expert's plan for the simulation as it is now.
pub fn expert_plan(sim: &SimKitchen, task: Task) -> Result<ExpertPlan, ExpertError> {
    expert::plan(task, sim.kitchen(), &sim.truth(), sim.kinematics())
}

/// Run one episode of `policy` in `sim` and score it.
pub fn run_episode(
    sim: &mut SimKitchen,
    setting: &Setting,
    keyframes: usize,
    policy: &mut dyn Policy,
) -> Result<EpisodeReport, EpisodeError> {
    let started = sim.time();
    let (steps, end) = run_steps(sim, keyframes, policy)?;
    // A second for anything still falling or rolling to come to rest before scoring.
    sim.step(500);
    Ok(EpisodeReport {
        task: setting.task,
        setting: setting.name.to_owned(),
        steps,
        end,
        score: sim.score().unwrap_or(0.0),
        seconds: sim.time() - started,
    })
}

/// The episode loop on any robot, simulated or over ROS 2: the steps taken and why it ended.
pub fn run_steps(
    robot: &mut dyn Robot,
    keyframes: usize,
    policy: &mut dyn Policy,
) -> Result<(usize, EpisodeEnd), EpisodeError> {
    let n = keyframes.max(2);
    let done_above = (n as f32 - 0.9) / n as f32;
    let context = robot.observe()?;
    let mut current = context.clone();
    let mut steps = 0;
    let end = loop {
        let action = policy.act(&context, &current).map_err(EpisodeError::Policy)?;
        steps += 1;
        // Where the arm was and what the policy asked for, step by step: the first thing to
        // read when an episode fails (`--log saner_native::sim::episode=debug`).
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

/// The expert as a policy: it plans once from the ground truth and then plays its keyframes
/// in order, whatever it observes.
#[derive(Debug)]
pub struct ExpertPolicy {
    plan: ExpertPlan,
    next: usize,
}

impl ExpertPolicy {
    pub fn new(plan: ExpertPlan) -> Self {
        Self { plan, next: 0 }
    }

    pub fn for_sim(sim: &SimKitchen, task: Task) -> Result<Self, ExpertError> {
        Ok(Self::new(expert_plan(sim, task)?))
    }

    /// Keyframes in the expert's demonstration of this episode: the `N` of the stopping rule.
    pub fn keyframe_count(&self) -> usize {
        self.plan.keyframe_count()
    }
}

impl Policy for ExpertPolicy {
    fn act(&mut self, _context: &Observation, current: &Observation) -> anyhow::Result<Action> {
        let action = match self.plan.action(self.next) {
            Some(action) => action,
            // Past the plan: hold still and say the task is done.
            None => hold_still(current, 1.0),
        };
        self.next += 1;
        Ok(action)
    }
}

/// Record the expert's demonstration of `setting`: the start and each keyframe it reaches.
pub fn record_demonstration(
    urdf: &Urdf,
    setting: &Setting,
    options: SimOptions,
) -> Result<Demonstration, EpisodeError> {
    let mut sim = simulate(urdf, setting, options)?;
    let plan = expert_plan(&sim, setting.task)?;
    let started = sim.time();
    let stamp = |sim: &SimKitchen| ((sim.time() - started) * 1e9).round() as u64;
    let mut keyframes = vec![Keyframe {
        stamp_ns: 0,
        observation: sim.observe()?,
    }];
    for step in 0..plan.targets.len() {
        let Some(action) = plan.action(step) else { break };
        sim.act(&action)?;
        keyframes.push(Keyframe {
            stamp_ns: stamp(&sim),
            observation: sim.observe()?,
        });
    }
    Ok(Demonstration {
        task: setting.task.name().to_owned(),
        keyframes,
    })
}
