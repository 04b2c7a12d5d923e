//! Choosing a learner and teaching it a task: the same for the experiments, `saner train` and
//! the live agent, so that none of them spells the choice or the loop its own way.

use super::{
    Clear, ClearConfig, ContinualLearner, DemoStore, Ewc, EwcConfig, LearnError, LearnerSettings, Method,
    Networks, Saner, SanerConfig, StepReport, TaskStream,
};
use crate::rng::Rng;
use std::ops::ControlFlow;

/// The transitions of one update, as in the paper.
pub const BATCH: usize = 4;

/// A learner and its configuration, from which a caller builds it without naming its type.
#[derive(Debug, Clone)]
pub enum LearnerConfig {
    Saner(SanerConfig),
    Clear(ClearConfig),
    Ewc(EwcConfig),
}

impl LearnerConfig {
    pub fn method(&self) -> Method {
        match self {
            Self::Saner(_) => Method::Saner,
            Self::Clear(_) => Method::Clear,
            Self::Ewc(_) => Method::Ewc,
        }
    }

    /// The learner, with fresh networks of `networks`' shape and seed.
    pub fn build(
        self,
        settings: LearnerSettings,
        networks: Networks,
        device: &burn::prelude::Device,
    ) -> Box<dyn ContinualLearner> {
        match self {
            Self::Saner(c) => Box::new(Saner::new(c, settings, networks, device)),
            Self::Clear(c) => Box::new(Clear::new(c, settings, networks, device)),
            Self::Ewc(c) => Box::new(Ewc::new(c, settings, networks, device)),
        }
    }
}

impl TaskStream {
    /// The stream of task `index` in a run seeded `seed`: every caller draws the same
    /// transitions for the same run, so a resumed run draws what one straight through drew.
    pub fn for_task(demos: Vec<u32>, seed: u64, index: usize) -> Self {
        Self::new(demos, seed ^ ((index as u64) << 20))
    }
}

/// The generator behind augmentation, sampling and SANER's coin flips in task `index` of a run
/// seeded `seed`.
pub fn task_rng(seed: u64, index: usize) -> Rng {
    Rng::seed_from_u64(seed).fork(index as u64 + 1)
}

/// Where a task's training stands after an update.
pub struct TaskProgress<'a> {
    /// The learner as the update left it (to save it, or count its modules).
    pub learner: &'a dyn ContinualLearner,
    pub report: &'a StepReport,
    /// Transitions drawn in the task so far.
    pub drawn: u64,
    pub stream: &'a TaskStream,
    pub rng: &'a Rng,
}

impl std::fmt::Debug for TaskProgress<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TaskProgress")
            .field("method", &self.learner.method())
            .field("report", &self.report)
            .field("drawn", &self.drawn)
            .finish_non_exhaustive()
    }
}

/// Teach `learner` from `stream`, one update per [`BATCH`] of transitions, from `drawn`
/// transitions until `steps`. After every update `after` sees where the task stands (to log,
/// publish or save it) and may end the task early with [`ControlFlow::Break`]. Returns the
/// transitions drawn.
pub fn train_task<E: From<LearnError>>(
    learner: &mut dyn ContinualLearner,
    store: &DemoStore,
    stream: &mut TaskStream,
    rng: &mut Rng,
    mut drawn: u64,
    steps: u64,
    mut after: impl FnMut(TaskProgress<'_>) -> Result<ControlFlow<()>, E>,
) -> Result<u64, E> {
    while drawn < steps {
        let frames = stream.next_batch(store, BATCH)?;
        let report = learner.train(store, &frames, rng)?;
        drawn += frames.len() as u64;
        let progress = TaskProgress {
            learner: &*learner,
            report: &report,
            drawn,
            stream,
            rng,
        };
        if after(progress)?.is_break() {
            break;
        }
    }
    Ok(drawn)
}
