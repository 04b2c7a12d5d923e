//! Episodes in the simulated kitchen: the loop of [`crate::robot::episode`], then the
//! rubric's score; the expert as a policy, and demonstrations recorded from it.

use super::expert::{self, ExpertError, ExpertPlan};
use super::task::{Setting, Task};
use super::world::{SimError, SimKitchen, SimOptions};
use crate::robot::episode::StepError;
pub use crate::robot::episode::{
    EpisodeEnd, EpisodeObserver, Policy, PolicyStep, Unwatched, hold_still, run_steps, run_watched_steps,
};
use crate::robot::urdf::Urdf;
use crate::robot::{Act, Robot, RobotError};
use saner_shared::demo::{Demonstration, Keyframe, Observation};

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
    #[error("the episode's observer stopped it: {0}")]
    Observer(anyhow::Error),
}

impl From<StepError> for EpisodeError {
    fn from(e: StepError) -> Self {
        match e {
            StepError::Robot(e) => Self::Robot(e),
            StepError::Policy(e) => Self::Policy(e),
            StepError::Observer(e) => Self::Observer(e),
        }
    }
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
    expert::plan(task, sim.kitchen(), &sim.truth(), sim.arm().kinematics())
}

/// Run one episode of `policy` in `sim` and score it.
pub fn run_episode(
    sim: &mut SimKitchen,
    setting: &Setting,
    keyframes: usize,
    policy: &mut dyn Policy,
) -> Result<EpisodeReport, EpisodeError> {
    run_watched_episode(sim, setting, keyframes, policy, &mut Unwatched)
}

/// Run one episode of `policy` in `sim`, watched by `observer`, and score it.
pub fn run_watched_episode(
    sim: &mut SimKitchen,
    setting: &Setting,
    keyframes: usize,
    policy: &mut dyn Policy,
    observer: &mut dyn EpisodeObserver,
) -> Result<EpisodeReport, EpisodeError> {
    let started = sim.time();
    let (steps, end) = run_watched_steps(sim, keyframes, policy, observer)?;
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
    fn act(&mut self, _context: &Observation, current: &Observation) -> anyhow::Result<PolicyStep> {
        let action = match self.plan.action(self.next) {
            Some(action) => action,
            // Past the plan: hold still and say the task is done.
            None => hold_still(current, 1.0),
        };
        self.next += 1;
        Ok(PolicyStep::Planned(action))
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
