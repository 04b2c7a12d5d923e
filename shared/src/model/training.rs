//! One ABIP training step from demonstrations: transitions to tensors, loss, Adam.

use super::abip::{Abip, AbipInput, AbipLossWeights, AbipTarget};
use super::batch::{CloudBatch, SamplingPlan};
use crate::demo::Transition;
use crate::pipeline::{CloudPipeline, PipelineError};
use crate::rng::Rng;
use crate::sampling::SamplingError;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;

/// Why a batch could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BatchError {
    #[error("an empty batch")]
    Empty,
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    #[error(transparent)]
    Sampling(#[from] SamplingError),
    #[error("could not read the policy's output back from the device: {0}")]
    Readback(String),
}

/// A batch of transitions as the policy reads them and the loss compares them.
#[derive(Debug, Clone)]
pub struct TrainingBatch {
    pub input: AbipInput,
    pub target: AbipTarget,
}

impl TrainingBatch {
    /// Run each transition's context and current frames through the cloud pipeline (with
    /// whatever augmentation it has), sample both streams, and stack the demonstrated actions.
    pub fn new(
        transitions: &[Transition<'_>],
        pipeline: &CloudPipeline,
        plan: &SamplingPlan,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Self, BatchError> {
        if transitions.is_empty() {
            return Err(BatchError::Empty);
        }
        let mut mrp = Vec::with_capacity(transitions.len());
        let mut action = Vec::with_capacity(transitions.len());
        for t in transitions {
            let streams = pipeline.observation_clouds(t.context, t.current, rng)?;
            mrp.push(streams.mrp);
            action.push(streams.action);
        }
        let n = transitions.len();
        let column = |f: &dyn Fn(&Transition<'_>) -> Vec<f32>, width: usize| {
            let values: Vec<f32> = transitions.iter().flat_map(f).collect();
            Tensor::<2>::from_data(TensorData::new(values, [n, width]), device)
        };
        let seed = rng.next_u64();
        Ok(Self {
            input: AbipInput {
                mrp: CloudBatch::new(&mrp.iter().collect::<Vec<_>>(), plan, seed, device)?,
                action: CloudBatch::new(&action.iter().collect::<Vec<_>>(), plan, seed ^ 1, device)?,
                gripper: column(&|t| vec![t.current.gripper], 1),
            },
            target: AbipTarget {
                position: column(&|t| t.target.position.to_vec(), 3),
                quaternion: column(&|t| t.target.quaternion.to_vec(), 4),
                gripper: column(&|t| vec![t.target.gripper], 1),
                completion: column(&|t| vec![t.target.completion], 1),
            },
        })
    }
}

/// The losses of one step, read back for logging.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLosses {
    pub total: f32,
    pub position: f32,
    pub rotation: f32,
    pub gripper: f32,
    pub completion: f32,
    pub mrp_locality: f32,
    pub action_locality: f32,
    pub offset: f32,
}

/// Adam on one ABIP with one set of loss weights: the single-task trainer, and the policy
/// half of every continual learner.
pub struct PolicyTrainer {
    pub model: Abip,
    pub optimiser: ModuleOptimizer,
    pub learning_rate: f64,
    pub weights: AbipLossWeights,
    pub steps: u64,
}

impl std::fmt::Debug for PolicyTrainer {
    // burn's optimiser has no Debug; its state is in the burnpack checkpoint, not the log.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyTrainer")
            .field("model", &self.model)
            .field("learning_rate", &self.learning_rate)
            .field("weights", &self.weights)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl PolicyTrainer {
    /// The paper's single-task settings: Adam at 3e-4 (its optimiser is not named; the
    /// original prototype used Adam), the variant's single-task loss weights.
    pub fn single_task(model: Abip) -> Self {
        let weights = model.variant().weights(AbipLossWeights::SINGLE_TASK);
        Self {
            model,
            optimiser: AdamConfig::new().init(),
            learning_rate: 3e-4,
            weights,
            steps: 0,
        }
    }

    /// One gradient step on `batch` (tensors on the model's autodiff device).
    pub fn step(&mut self, batch: &TrainingBatch) -> StepLosses {
        let loss = self.model.forward(&batch.input).loss(&batch.target, self.weights);
        let read = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        let report = StepLosses {
            total: read(&loss.total),
            position: read(&loss.position),
            rotation: read(&loss.rotation),
            gripper: read(&loss.gripper),
            completion: read(&loss.completion),
            mrp_locality: read(&loss.mrp_locality),
            action_locality: read(&loss.action_locality),
            offset: read(&loss.offset),
        };
        let grads = GradientsParams::from_grads(loss.total.backward(), &self.model);
        self.model = self.optimiser.step(self.learning_rate, self.model.clone(), grads);
        self.steps += 1;
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::ImageOrientation;
    use crate::demo::{DemoReplay, Demonstration, Keyframe};
    use crate::geometry::pose_from_translation_quaternion;
    use crate::model::test_device;
    use crate::model::{AbipConfig, AbipVariant};
    use crate::synthetic::{Moment, SyntheticKitchen};

    /// The synthetic kitchen as a three-keyframe reach towards the bottle.
    fn reach() -> Demonstration {
        let kitchen = SyntheticKitchen::new(3);
        let start = kitchen.render(Moment::Start, ImageOrientation::RotatedClockwise);
        let now = kitchen.render(Moment::Now, ImageOrientation::RotatedClockwise);
        let q = [
            0.0,
            0.0,
            -std::f32::consts::FRAC_1_SQRT_2,
            std::f32::consts::FRAC_1_SQRT_2,
        ];
        let mut grasp = now.clone();
        grasp.base_from_ee = pose_from_translation_quaternion([0.12, -0.48, 1.0], q).unwrap();
        grasp.gripper = -0.1;
        Demonstration {
            task: "bottle_reach".to_owned(),
            keyframes: [start, now, grasp]
                .into_iter()
                .enumerate()
                .map(|(i, observation)| Keyframe {
                    stamp_ns: i as u64,
                    observation,
                })
                .collect(),
        }
    }

    #[test]
    fn single_task_training_reduces_the_loss_on_a_demonstration() {
        let device = test_device().autodiff();
        device.seed(6);
        let demos = [reach()];
        let mut replay = DemoReplay::new(&demos, 1).unwrap();
        // Coarse voxels keep this test to seconds; the paper's 1 cm is the default.
        let pipeline = CloudPipeline {
            current_voxel: 0.04,
            context_voxel: 0.06,
            ..CloudPipeline::default()
        };
        let mut rng = Rng::seed_from_u64(2);
        let batches: Vec<TrainingBatch> = (0..2)
            .map(|_| {
                let transitions: Vec<Transition<'_>> = (0..4).map(|_| replay.sample()).collect();
                TrainingBatch::new(
                    &transitions,
                    &pipeline,
                    &SamplingPlan::default(),
                    &mut rng,
                    &device,
                )
                .unwrap()
            })
            .collect();
        assert_eq!(batches[0].target.position.dims(), [4, 3]);
        let mut trainer = PolicyTrainer::single_task(AbipConfig::new().init(AbipVariant::Full, &device));
        trainer.learning_rate = 1e-3;
        let mut losses = Vec::new();
        for step in 0..40 {
            losses.push(trainer.step(&batches[step % 2]));
        }
        let first: f32 = losses[..2].iter().map(|l| l.position).sum();
        let last: f32 = losses[38..].iter().map(|l| l.position).sum();
        assert!(last < 0.2 * first, "position loss {first} -> {last}");
        assert!(losses.iter().all(|l| l.total.is_finite()));
        assert_eq!(trainer.steps, 40);
        assert_eq!(
            TrainingBatch::new(&[], &pipeline, &SamplingPlan::default(), &mut rng, &device).unwrap_err(),
            BatchError::Empty
        );
    }
}
