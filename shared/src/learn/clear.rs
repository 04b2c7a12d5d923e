use super::Networks;
use super::{
    ContinualLearner, DemoStore, FrameRef, LearnError, LearnerDecision, LearnerSettings, Method, Reservoir,
    StepReport, finite, single_network_decision, training_batch,
};
use crate::demo::Observation;
use crate::model::{AbipLossWeights, PolicyTrainer, WeightAverage};
use crate::rng::Rng;
use burn::prelude::*;

/// CLEAR's settings: the paper's continual-learning table.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClearConfig {
    pub weights: AbipLossWeights,
    pub learning_rate: f64,
    /// New frames per step (the paper: 4).
    pub batch: usize,
    /// Replay frames per new frame (the paper: 6, so 4 new + 24 replay).
    pub replay_ratio: usize,
    /// The reservoir's size (the paper: 2,500).
    pub replay_frames: usize,
    /// Act with a running average of the policy's weights, this its decay
    /// ([`crate::model::WeightAverage`]); `None` (the paper's, and every library written
    /// before it was a choice) acts with the trained weights.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_average: Option<f32>,
}

impl Default for ClearConfig {
    fn default() -> Self {
        Self {
            weights: AbipLossWeights::CLEAR,
            learning_rate: 3e-4,
            batch: 4,
            replay_ratio: 6,
            replay_frames: 2500,
            weight_average: None,
        }
    }
}

/// CLEAR adapted to imitation (the paper's section 3.5): one ABIP trained on each new batch
/// augmented with reservoir replay, the ABIP loss in place of V-trace and no cloning losses
/// (the demonstrated actions already are the targets).
#[derive(Debug)]
pub struct Clear {
    pub config: ClearConfig,
    pub settings: LearnerSettings,
    pub networks: Networks,
    pub trainer: PolicyTrainer,
    pub replay: Reservoir<FrameRef>,
    pub timesteps: u64,
    device: Device,
}

impl Clear {
    /// A fresh learner with `networks`' policy (on an autodiff device).
    pub fn new(config: ClearConfig, settings: LearnerSettings, networks: Networks, device: &Device) -> Self {
        let policy = networks.policy(device);
        let weights = policy.variant().weights(config.weights);
        let average = config
            .weight_average
            .map(|decay| WeightAverage::new(&policy, decay));
        Self {
            trainer: PolicyTrainer {
                model: policy,
                optimiser: crate::model::adam().init(),
                learning_rate: config.learning_rate,
                weights,
                mrp_locality_ramp: None,
                steps: 0,
                average,
            },
            replay: Reservoir::new(config.replay_frames),
            config,
            settings,
            networks,
            timesteps: 0,
            device: device.clone(),
        }
    }

    /// A learner restored from its parts (the skill library's load).
    pub fn from_parts(
        config: ClearConfig,
        settings: LearnerSettings,
        networks: Networks,
        trainer: PolicyTrainer,
        replay: Reservoir<FrameRef>,
        timesteps: u64,
        device: &Device,
    ) -> Self {
        Self {
            config,
            settings,
            networks,
            trainer,
            replay,
            timesteps,
            device: device.clone(),
        }
    }
}

impl ContinualLearner for Clear {
    fn method(&self) -> Method {
        Method::Clear
    }

    fn state(&self) -> super::LearnerRef<'_> {
        super::LearnerRef::Clear(self)
    }

    fn timesteps(&self) -> u64 {
        self.timesteps
    }

    fn module_count(&self) -> usize {
        1
    }

    fn modules(&self) -> Vec<super::ModuleView> {
        vec![super::ModuleView {
            frozen: false,
            source: None,
            created_at: 0,
            replay: self.replay.items().copied().collect(),
        }]
    }

    fn train(
        &mut self,
        store: &DemoStore,
        new: &[FrameRef],
        rng: &mut Rng,
    ) -> Result<StepReport, LearnError> {
        if new.is_empty() {
            return Err(LearnError::NoFrames);
        }
        let mut frames = new.to_vec();
        frames.extend(self.replay.sample(new.len() * self.config.replay_ratio, rng));
        let batch = training_batch(store, &frames, &self.settings, rng, &self.device)?;
        let losses = self.trainer.step(&batch);
        self.timesteps += new.len() as u64;
        finite("CLEAR policy", losses.total, self.timesteps)?;
        for &frame in new {
            self.replay.offer(frame, rng);
        }
        Ok(StepReport {
            timesteps: self.timesteps,
            module: 0,
            policy: Some(losses),
            critic: None,
            events: Vec::new(),
        })
    }

    fn act(
        &self,
        context: &Observation,
        current: &Observation,
        rng: &mut Rng,
    ) -> Result<LearnerDecision, LearnError> {
        single_network_decision(
            self.trainer.acting(),
            &self.settings,
            context,
            current,
            rng,
            &self.device,
        )
    }
}
