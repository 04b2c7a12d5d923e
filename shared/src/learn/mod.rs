//! Continual learners: one ABIP (CLEAR, EWC) or an ensemble of ABIP modules with critics
//! (SANER), all fed the same stream of demonstrated transitions with no task label.
//!
//! A learner sees frames by reference into a [`DemoStore`] that only grows, trains one batch
//! at a time, and acts on an observation, saying which of its modules acted and why. Only EWC
//! is told where one task ends ([`ContinualLearner::end_task`]): it cannot work without, and
//! the paper's runner gave it the boundaries alone.

mod clear;
mod ewc;
mod reservoir;
mod saner;
mod stream;
mod training;

pub use clear::{Clear, ClearConfig};
pub use ewc::{Ewc, EwcConfig, EwcTask, ParamVector, parameter_vectors};
pub use reservoir::Reservoir;
pub use saner::{
    CreationReset, FrozenDrift, INACTIVE_CRITIC_REPLAY_RATIO, InactiveCritics, KeptState, Saner, SanerConfig,
    SanerModule, SanerState, UncertaintyFactors, paper_drift_checks,
};
pub use stream::{DemoStore, FrameRef, StreamError};
pub use training::{BATCH, LearnerConfig, TaskProgress, task_rng, train_task};

use crate::demo::Observation;
use crate::model::batch::SamplingPlan;
use crate::model::{
    Abip, AbipConfig, AbipVariant, BatchError, Critic, CriticConfig, CriticStepLosses, Decision, StepLosses,
    reseed_weights,
};
use crate::pipeline::CloudPipeline;
use crate::rng::Rng;

/// Which learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    Clear,
    Ewc,
    Saner,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Self::Clear => "CLEAR",
            Self::Ewc => "EWC",
            Self::Saner => "SANER",
        }
    }
}

/// How frames become network inputs: the cloud pipeline (with the training augmentation, which
/// acting turns off) and A-PointNet's sampling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnerSettings {
    pub pipeline: CloudPipeline,
    pub plan: SamplingPlan,
}

/// The networks a learner builds, and the seed their weights are drawn from.
///
/// The weights come from [`reseed_weights`], not burn's generator: that one is one per device
/// and process-wide, so whatever else draws from it (a test running beside, a second learner)
/// would change them.
#[derive(Debug, Clone)]
pub struct Networks {
    pub policy: AbipConfig,
    pub variant: AbipVariant,
    pub critic: CriticConfig,
    pub seed: u64,
}

impl Networks {
    /// The paper's sizes.
    pub fn paper(variant: AbipVariant, seed: u64) -> Self {
        Self {
            policy: AbipConfig::new(),
            variant,
            critic: CriticConfig::new(),
            seed,
        }
    }

    /// About a tenth of the paper's widths (16 to 32 channels): for tests, and for trying the
    /// whole path on a laptop in seconds a step. It learns the synthetic tasks, not the
    /// simulator's.
    pub fn small(variant: AbipVariant, seed: u64) -> Self {
        let encoder = || {
            crate::model::APointNetConfig::new()
                .with_sa1(vec![16, 16, 16])
                .with_sa2(vec![16, 16, 32])
                .with_point_mlp(vec![32, 32, 32])
                .with_attention_hidden(16)
        };
        Self {
            policy: AbipConfig::new().with_encoder(encoder()).with_head_hidden(16),
            variant,
            critic: CriticConfig::new().with_encoder(encoder()).with_hidden(16),
            seed,
        }
    }

    pub fn policy(&self, device: &burn::prelude::Device) -> Abip {
        reseed_weights(self.policy.init(self.variant, device), self.seed)
    }

    pub fn critic(&self, device: &burn::prelude::Device) -> Critic {
        reseed_weights(self.critic.init(device), self.seed.wrapping_add(1))
    }
}

/// Why a learner could not train or act.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LearnError {
    #[error(transparent)]
    Batch(#[from] BatchError),
    #[error(transparent)]
    Stream(#[from] StreamError),
    #[error("a training step was given no frames")]
    NoFrames,
    #[error("the {what} loss became {value} at timestep {timestep}")]
    NotFinite {
        what: &'static str,
        value: f32,
        timestep: u64,
    },
    #[error("the learner has no module yet: it must train before it can act")]
    Untrained,
    #[error("inconsistent learner state: {0}")]
    BadState(String),
}

/// One module's critic on one observation, averaged over the passes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ModuleScore {
    pub module: usize,
    /// The critic's predicted activation score v (at most about 3.39).
    pub score: f32,
    /// Its predicted uncertainty |u|.
    pub uncertainty: f32,
    /// `v + k_act (1 + f_act) |u|`: what training's activation maximises.
    pub activation: f32,
    /// The module's uncertainty factors then (f_act, f_ub), with the decay owed so far.
    #[serde(default)]
    pub factors: UncertaintyFactors,
}

/// Something a learner did besides a gradient step, for the log and the plots.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum LearnEvent {
    /// SANER picked `module` for the next activation period.
    Activated {
        timestep: u64,
        module: usize,
        scores: Vec<ModuleScore>,
    },
    /// The drift check that ends an activation period: the active module's critic and its
    /// anchor's, each averaged over `frames` observations of the current task (every one in
    /// the critic's 5 passes), and the band the anchor's score is held against: above
    /// `upper` is drift (a module is created), below `lower` the anchor moves up.
    DriftChecked {
        timestep: u64,
        module: usize,
        frames: usize,
        score: f32,
        uncertainty: f32,
        anchor_score: f32,
        lower: f32,
        upper: f32,
        /// f_ub, which widens the upper bound.
        upper_bound_factor: f32,
        /// Consecutive checks of this module, this one included, that found drift (0: none
        /// now). A module is created when it reaches `SanerConfig::drift_checks_to_create`.
        #[serde(default)]
        drift_streak: usize,
    },
    /// The active module did better than its anchor expected: the anchor moved to it.
    AnchorUpdated {
        timestep: u64,
        module: usize,
        score: f32,
        anchor_score: f32,
    },
    /// Drift: `source` did worse than its anchor allowed. `module` is the new copy that goes on
    /// learning; `source` went back to an earlier state of itself (its anchor under the
    /// paper's rule, `SanerConfig::creation_reset`) and its policy is frozen.
    Created {
        timestep: u64,
        source: usize,
        module: usize,
        score: f32,
        anchor_score: f32,
        /// The timestep of the state `source` went back to. Absent in events written before
        /// it was recorded, when it was always the anchor's last update.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        frozen_state: Option<u64>,
    },
    /// Drift was detected on `module` and no module was created, for `reason`.
    CreationRefused {
        timestep: u64,
        module: usize,
        /// Absent in events written before a frozen module's drift could be refused, when the
        /// ensemble's size was the only reason.
        #[serde(default)]
        reason: CreationRefusal,
    },
    /// The active module swapped `samples` replay frames with each other module.
    Exchanged {
        timestep: u64,
        module: usize,
        samples: usize,
    },
    /// EWC closed a task: θ* and the Fisher diagonal are stored.
    TaskConsolidated { timestep: u64, task: usize },
}

/// Why a drift check's creation did not happen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CreationRefusal {
    /// The ensemble is at `SanerConfig::max_modules`.
    #[default]
    EnsembleFull,
    /// The module is frozen and `SanerConfig::frozen_drift` is `Reselect`.
    FrozenModule,
}

/// What one training step did.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// Timesteps (frames of the stream) seen so far, this step's included.
    pub timesteps: u64,
    /// The module trained.
    pub module: usize,
    /// The policy's losses; `None` when the module's policy is frozen.
    pub policy: Option<StepLosses>,
    pub critic: Option<CriticStepLosses>,
    pub events: Vec<LearnEvent>,
}

/// An action, with which module took it and what the critics said.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerDecision {
    pub decision: Decision,
    pub module: usize,
    /// Scores behind the choice, when this call made one; empty otherwise (SANER chooses in
    /// `begin_episode`, which returns them).
    pub scores: Vec<ModuleScore>,
}

/// A learner's concrete state, for the skill library's save.
#[derive(Debug, Clone, Copy)]
pub enum LearnerRef<'a> {
    Clear(&'a Clear),
    Ewc(&'a Ewc),
    Saner(&'a Saner),
}

/// One of a learner's policies as a caller sees it, whichever learner holds it (CLEAR and
/// EWC hold one, which is never frozen).
#[derive(Debug, Clone, PartialEq)]
pub struct ModuleView {
    pub frozen: bool,
    /// The module it was created from, on drift; `None` for the first.
    pub source: Option<usize>,
    /// The timestep it was created at.
    pub created_at: u64,
    /// The frames its replay holds (none for EWC, which keeps no replay).
    pub replay: Vec<FrameRef>,
}

/// A learner fed one stream of demonstrated transitions, with no task label.
pub trait ContinualLearner {
    fn method(&self) -> Method;

    /// The learner's whole state, for the one place that stores it (the skill library's
    /// generations); everything else reads [`ContinualLearner::modules`].
    fn state(&self) -> LearnerRef<'_>;

    /// Its policies, in order.
    fn modules(&self) -> Vec<ModuleView>;

    /// The module that acts now, where the learner chooses one (SANER).
    fn active_module(&self) -> Option<usize> {
        None
    }

    /// Frames of the stream trained on so far.
    fn timesteps(&self) -> u64;

    /// How many policies it holds (SANER's modules; 1 otherwise).
    fn module_count(&self) -> usize;

    /// One training step on `new`, a batch of frames just drawn from the stream.
    fn train(&mut self, store: &DemoStore, new: &[FrameRef], rng: &mut Rng)
    -> Result<StepReport, LearnError>;

    /// An episode begins with `context`: choose the module that will act in it (SANER runs
    /// every critic once per episode). Returns the choice and the scores behind it; a learner
    /// with one network has nothing to choose.
    fn begin_episode(
        &mut self,
        _context: &Observation,
        _rng: &mut Rng,
    ) -> Result<(usize, Vec<ModuleScore>), LearnError> {
        Ok((0, Vec::new()))
    }

    /// Act on `current` in the episode that began at `context`, with the module
    /// [`Self::begin_episode`] chose (without augmentation).
    fn act(
        &self,
        context: &Observation,
        current: &Observation,
        rng: &mut Rng,
    ) -> Result<LearnerDecision, LearnError>;

    /// The task whose frames the stream has been giving is over. Only the experiment runner's
    /// EWC is told; the others ignore it, having no use for a task label.
    fn end_task(&mut self, _store: &DemoStore, _rng: &mut Rng) -> Result<Vec<LearnEvent>, LearnError> {
        Ok(Vec::new())
    }
}

/// The original offline environment's draw: a uniformly random demonstration of the current
/// task, then a uniformly random start in it.
#[derive(Debug, Clone)]
pub struct TaskStream {
    demos: Vec<u32>,
    rng: Rng,
}

impl TaskStream {
    pub fn new(demos: Vec<u32>, seed: u64) -> Self {
        Self {
            demos,
            rng: Rng::seed_from_u64(seed),
        }
    }

    /// The stream's demonstrations and its generator's state, for a saved run.
    pub fn state(&self) -> (&[u32], [u64; 4]) {
        (&self.demos, self.rng.state())
    }

    /// A stream continuing from [`TaskStream::state`]; `None` for an impossible generator state.
    pub fn from_state(demos: Vec<u32>, rng: [u64; 4]) -> Option<Self> {
        Some(Self {
            demos,
            rng: Rng::from_state(rng)?,
        })
    }

    pub fn next_batch(&mut self, store: &DemoStore, size: usize) -> Result<Vec<FrameRef>, LearnError> {
        if self.demos.is_empty() {
            return Err(LearnError::NoFrames);
        }
        let mut frames = Vec::with_capacity(size);
        for _ in 0..size {
            let demo = self.demos[self.rng.below(self.demos.len() as u64) as usize];
            let keyframes = store
                .demonstrations()
                .get(demo as usize)
                .map(|d| d.keyframes.len())
                .ok_or(StreamError::UnknownFrame {
                    demo,
                    step: 0,
                    demos: store.len(),
                })?;
            let step = self.rng.below(keyframes.saturating_sub(1).max(1) as u64) as u32;
            frames.push(FrameRef { demo, step });
        }
        Ok(frames)
    }
}

/// Check a loss read back from the device.
fn finite(what: &'static str, value: f32, timestep: u64) -> Result<(), LearnError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(LearnError::NotFinite {
            what,
            value,
            timestep,
        })
    }
}

/// The frames' transitions through the learner's cloud pipeline, sampled into one batch.
fn training_batch(
    store: &DemoStore,
    frames: &[FrameRef],
    settings: &LearnerSettings,
    rng: &mut Rng,
    device: &burn::prelude::Device,
) -> Result<crate::model::TrainingBatch, LearnError> {
    let transitions = store.transitions(frames)?;
    Ok(crate::model::TrainingBatch::new(
        &transitions,
        &settings.pipeline,
        &settings.plan,
        rng,
        device,
    )?)
}

/// The decision of a learner with one network: its policy, no choice of module.
fn single_network_decision(
    policy: &Abip,
    settings: &LearnerSettings,
    context: &Observation,
    current: &Observation,
    rng: &mut Rng,
    device: &burn::prelude::Device,
) -> Result<LearnerDecision, LearnError> {
    let device = device.clone().inner();
    Ok(LearnerDecision {
        decision: act_with(
            &burn::module::Module::valid(policy),
            settings,
            context,
            current,
            rng,
            &device,
        )?,
        module: 0,
        scores: Vec::new(),
    })
}

/// Act with `policy` on one observation without augmentation.
fn act_with(
    policy: &crate::model::Abip,
    settings: &LearnerSettings,
    context: &Observation,
    current: &Observation,
    rng: &mut Rng,
    device: &burn::prelude::Device,
) -> Result<Decision, LearnError> {
    let plain = CloudPipeline {
        augmentation: crate::pipeline::Augmentation::default(),
        ..settings.pipeline
    };
    Ok(crate::model::act(
        policy,
        &plain,
        &settings.plan,
        context,
        current,
        rng,
        device,
    )?)
}

#[cfg(test)]
mod tests;
