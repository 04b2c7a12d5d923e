//! One ABIP training step from demonstrations: transitions to tensors, loss, Adam.
//!
//! Kept whole: batch preparation (with its augmentations), the two trainers and the gradient
//! clipping they share are one update's path, and the tests drive them together.

use super::abip::{Abip, AbipInput, AbipLossWeights, AbipTarget};
use super::batch::{CloudBatch, SamplingPlan};
use super::critic::{Critic, CriticLossWeights};
use super::locality_ramp::LocalityRamp;
use super::weight_average::WeightAverage;
use crate::demo::{DemoAction, Transition};
use crate::pipeline::{CloudPipeline, PipelineError, StreamClouds};
use crate::rng::Rng;
use crate::sampling::SamplingError;
use burn::module::{ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use rayon::prelude::*;
use std::ops::Range;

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
        let frames = PreparedFrames::new(transitions, pipeline, rng)?;
        frames.batch(0..frames.len(), plan, rng.next_u64(), device)
    }

    /// The same batch without autodiff, for an inference copy of a model (`model.valid()`).
    pub fn inner(&self) -> Self {
        Self {
            input: self.input.inner(),
            target: AbipTarget {
                position: self.target.position.clone().inner(),
                quaternion: self.target.quaternion.clone().inner(),
                gripper: self.target.gripper.clone().inner(),
                completion: self.target.completion.clone().inner(),
            },
        }
    }
}

/// Transitions turned into both streams' clouds and their targets, before sampling: a learner
/// that trains the policy on some of a batch and the critic on all of it pipelines each frame
/// once.
#[derive(Debug, Clone)]
pub struct PreparedFrames {
    clouds: Vec<StreamClouds>,
    gripper: Vec<f32>,
    targets: Vec<DemoAction>,
}

impl PreparedFrames {
    pub fn new(
        transitions: &[Transition<'_>],
        pipeline: &CloudPipeline,
        rng: &mut Rng,
    ) -> Result<Self, BatchError> {
        if transitions.is_empty() {
            return Err(BatchError::Empty);
        }
        // One seed per frame, drawn in order, so the frames can be pipelined in parallel and
        // still come out the same on every run.
        let seeds: Vec<u64> = transitions.iter().map(|_| rng.next_u64()).collect();
        let prepared = transitions
            .par_iter()
            .zip(seeds)
            .map(|(t, seed)| {
                let mut rng = Rng::seed_from_u64(seed);
                let mut gripper = t.current.base_from_ee;
                if let Some(offset) = pipeline.augmentation.draw_gripper_shift(&mut rng) {
                    gripper.translation.vector += nalgebra::Vector3::from(offset);
                }
                let mut clouds = pipeline.transition_clouds(t, &gripper, &mut rng)?;
                let mut target = t.target;
                if let Some(offset) = pipeline.augmentation.draw_scene_shift(&mut rng) {
                    clouds.translate(offset);
                    target.position = moved(target.position, offset);
                }
                if let Some((shift, offset)) = pipeline.augmentation.draw_target_shift(&mut rng) {
                    let [x, y, _] = target.position;
                    clouds.translate_column([x, y], &shift, offset);
                    target.position = moved(target.position, offset);
                }
                if let Some(map) = pipeline.augmentation.draw_colour_map(&mut rng) {
                    clouds.recolour(&map);
                }
                Ok((clouds, target))
            })
            .collect::<Result<Vec<_>, PipelineError>>()?;
        let (clouds, targets) = prepared.into_iter().unzip();
        Ok(Self {
            clouds,
            gripper: transitions.iter().map(|t| t.current.gripper).collect(),
            targets,
        })
    }

    /// Frames already pipelined, with the gripper state and the demonstrated action of each.
    ///
    /// # Panics
    /// If the three lists differ in length.
    pub fn from_parts(clouds: Vec<StreamClouds>, gripper: Vec<f32>, targets: Vec<DemoAction>) -> Self {
        assert!(
            clouds.len() == gripper.len() && clouds.len() == targets.len(),
            "one gripper state and one action per frame"
        );
        Self {
            clouds,
            gripper,
            targets,
        }
    }

    pub fn len(&self) -> usize {
        self.clouds.len()
    }

    pub fn is_empty(&self) -> bool {
        self.clouds.is_empty()
    }

    /// Sample the frames in `range` into a batch on `device`; the same seed gives the same
    /// sampling.
    pub fn batch(
        &self,
        range: Range<usize>,
        plan: &SamplingPlan,
        seed: u64,
        device: &Device,
    ) -> Result<TrainingBatch, BatchError> {
        let clouds = self.clouds.get(range.clone()).ok_or(BatchError::Empty)?;
        if clouds.is_empty() {
            return Err(BatchError::Empty);
        }
        let targets = &self.targets[range.clone()];
        let n = clouds.len();
        let column = |values: Vec<f32>, width: usize| {
            Tensor::<2>::from_data(TensorData::new(values, [n, width]), device)
        };
        let mrp: Vec<_> = clouds.iter().map(|c| &c.mrp).collect();
        let action: Vec<_> = clouds.iter().map(|c| &c.action).collect();
        Ok(TrainingBatch {
            input: AbipInput {
                mrp: CloudBatch::new(&mrp, plan, seed, device)?,
                action: CloudBatch::new(&action, plan, seed ^ 1, device)?,
                gripper: column(self.gripper[range].to_vec(), 1),
            },
            target: AbipTarget {
                position: column(targets.iter().flat_map(|t| t.position).collect(), 3),
                quaternion: column(targets.iter().flat_map(|t| t.quaternion).collect(), 4),
                gripper: column(targets.iter().map(|t| t.gripper).collect(), 1),
                completion: column(targets.iter().map(|t| t.completion).collect(), 1),
            },
        })
    }
}

/// `position` moved by `offset`.
fn moved(position: [f32; 3], offset: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|a| position[a] + offset[a])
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
    /// An extra term a learner added (EWC's penalty), 0 without one.
    pub penalty: f32,
}

/// Adam on one ABIP with one set of loss weights: the single-task trainer, and the policy
/// half of every continual learner.
pub struct PolicyTrainer {
    pub model: Abip,
    pub optimiser: ModuleOptimizer,
    pub learning_rate: f64,
    pub weights: AbipLossWeights,
    /// A warm-up of `weights.mrp_locality` over the first updates (see [`LocalityRamp`]);
    /// `None` trains with the weights as they are from the first update.
    pub mrp_locality_ramp: Option<LocalityRamp>,
    pub steps: u64,
    /// A running average of the weights that acts in place of `model` ([`WeightAverage`]);
    /// `None` acts with the trained weights.
    pub average: Option<WeightAverage<Abip>>,
}

impl std::fmt::Debug for PolicyTrainer {
    // burn's optimiser has no Debug; its state is in the burnpack checkpoint, not the log.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyTrainer")
            .field("model", &self.model)
            .field("learning_rate", &self.learning_rate)
            .field("weights", &self.weights)
            .field("mrp_locality_ramp", &self.mrp_locality_ramp)
            .field("steps", &self.steps)
            .field("average", &self.average.as_ref().map(|a| (a.decay, a.updates)))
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
            optimiser: adam().init(),
            learning_rate: 3e-4,
            weights,
            mrp_locality_ramp: None,
            steps: 0,
            average: None,
        }
    }

    /// This trainer acting with a running average of its weights from now on, `decay` its
    /// long-run weight ([`WeightAverage`]).
    pub fn with_weight_average(self, decay: f32) -> Self {
        let average = Some(WeightAverage::new(&self.model, decay));
        Self { average, ..self }
    }

    /// The weights that act: the running average where there is one, else the trained ones.
    pub fn acting(&self) -> &Abip {
        self.average.as_ref().map_or(&self.model, |a| &a.model)
    }

    /// The loss weights of the next update: `weights` with the MRP locality where its ramp
    /// has reached.
    pub fn current_weights(&self) -> AbipLossWeights {
        let mut weights = self.weights;
        if let Some(ramp) = self.mrp_locality_ramp {
            weights.mrp_locality = ramp.weight(weights.mrp_locality, self.steps);
        }
        weights
    }

    /// One gradient step on `batch` (tensors on the model's autodiff device).
    pub fn step(&mut self, batch: &TrainingBatch) -> StepLosses {
        self.step_with_penalty(batch, |_| None)
    }

    /// One gradient step with an extra term added to the loss (EWC's quadratic penalty),
    /// computed from the model being trained so that its gradient reaches the weights.
    pub fn step_with_penalty(
        &mut self,
        batch: &TrainingBatch,
        penalty: impl FnOnce(&Abip) -> Option<Tensor<1>>,
    ) -> StepLosses {
        let mut loss = self
            .model
            .forward(&batch.input)
            .loss(&batch.target, self.current_weights());
        let extra = penalty(&self.model);
        if let Some(p) = &extra {
            loss.total = loss.total + p.clone();
        }
        let penalty = extra.unwrap_or_else(|| Tensor::zeros([1], &loss.total.device()));
        let terms = [
            &loss.total,
            &loss.position,
            &loss.rotation,
            &loss.gripper,
            &loss.completion,
            &loss.mrp_locality,
            &loss.action_locality,
            &loss.offset,
            &penalty,
        ];
        // The backward pass is queued before the values are read, and they are read in one
        // transfer: on a GPU the step waits for the device once, not nine times.
        let grads = loss.total.backward();
        let v = read_together(&terms);
        let report = StepLosses {
            total: v[0],
            position: v[1],
            rotation: v[2],
            gripper: v[3],
            completion: v[4],
            mrp_locality: v[5],
            action_locality: v[6],
            offset: v[7],
            penalty: v[8],
        };
        // A non-finite loss would write NaN into every weight: leave them as they were and
        // let the caller report it.
        if !report.total.is_finite() {
            return report;
        }
        let grads = clip_global_norm(
            GradientsParams::from_grads(grads, &self.model),
            &self.model,
            GRADIENT_NORM_LIMIT,
        );
        self.model = self.optimiser.step(self.learning_rate, self.model.clone(), grads);
        if let Some(average) = &mut self.average {
            average.update(&self.model);
        }
        self.steps += 1;
        report
    }
}

/// Adam as the original prototype ran it: PyTorch's defaults, β 0.9 / 0.999 and ε 1e-8.
/// burn's default ε is 1e-5, and that difference is not a detail here: gradients are clipped
/// to a global norm of 40 while the actor cost of 1e5 makes the raw norm thousands of times
/// larger, so after clipping the attention networks' gradients are around 1e-6 to 1e-5 and
/// an ε of 1e-5 shrank their steps several-fold: the MRP stream's attention never narrowed
/// (its locality stayed at an untrained network's 0.33 m over 1,500 steps).
pub fn adam() -> AdamConfig {
    AdamConfig::new().with_epsilon(ADAM_EPSILON)
}

/// PyTorch's default Adam ε (see [`adam`]).
pub const ADAM_EPSILON: f32 = 1e-8;

/// The original prototype's gradient clipping: IMPALA's `grad_norm_clipping = 40`, a global
/// norm over all of a network's gradients (torch's `clip_grad_norm_`).
pub const GRADIENT_NORM_LIMIT: f32 = 40.0;

/// `grads` scaled so that their global norm is at most `limit`, the scale computed on the
/// device (no read-back).
pub fn clip_global_norm<M: burn::module::Module>(
    grads: GradientsParams,
    model: &M,
    limit: f32,
) -> GradientsParams {
    struct SquaredNorm<'a> {
        grads: &'a GradientsParams,
        total: Option<Tensor<1>>,
    }
    impl ModuleVisitor for SquaredNorm<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.get::<D>(param.id) {
                let squared = (g.clone() * g).sum();
                self.total = Some(match self.total.take() {
                    Some(total) => total + squared,
                    None => squared,
                });
            }
        }
    }
    struct Scale {
        grads: GradientsParams,
        scale: Tensor<1>,
    }
    impl ModuleVisitor for Scale {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.remove::<D>(param.id) {
                let scale = self.scale.clone().reshape([1; D]);
                self.grads.register(param.id, g * scale);
            }
        }
    }
    let mut norm = SquaredNorm {
        grads: &grads,
        total: None,
    };
    model.visit(&mut norm);
    let Some(total) = norm.total else {
        return grads;
    };
    // limit / max(norm, limit): 1 within the limit, the shrink beyond it.
    let scale = total.sqrt().clamp_min(limit).div_scalar(limit).recip();
    let mut scaled = Scale { grads, scale };
    model.visit(&mut scaled);
    scaled.grads
}

/// One-element loss terms read back in one transfer (NaN where the read fails, which the
/// caller's finiteness check reports).
fn read_together(terms: &[&Tensor<1>]) -> Vec<f32> {
    let values: Vec<Tensor<1>> = terms.iter().map(|t| (*t).clone().inner()).collect();
    Tensor::cat(values, 0)
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .unwrap_or_else(|_| vec![f32::NAN; terms.len()])
}

/// The critic's losses of one step, read back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CriticStepLosses {
    pub total: f32,
    pub score: f32,
    pub uncertainty: f32,
}

/// Adam on one SANER critic.
pub struct CriticTrainer {
    pub model: Critic,
    pub optimiser: ModuleOptimizer,
    pub learning_rate: f64,
    pub weights: CriticLossWeights,
    pub steps: u64,
}

impl std::fmt::Debug for CriticTrainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CriticTrainer")
            .field("learning_rate", &self.learning_rate)
            .field("weights", &self.weights)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl CriticTrainer {
    /// The paper's SANER critic: Adam at 1e-4, score cost 1000, uncertainty cost 100.
    pub fn saner(model: Critic) -> Self {
        Self {
            model,
            optimiser: adam().init(),
            learning_rate: 1e-4,
            weights: CriticLossWeights::SANER,
            steps: 0,
        }
    }

    /// One step towards `target` (`[batch, 1]`) on the action stream's clouds.
    pub fn step(&mut self, cloud: &CloudBatch, gripper: Tensor<2>, target: Tensor<2>) -> CriticStepLosses {
        let loss = self.model.forward(cloud, gripper).loss(target, self.weights);
        let terms = [&loss.total, &loss.score, &loss.uncertainty];
        let grads = loss.total.backward();
        let v = read_together(&terms);
        let report = CriticStepLosses {
            total: v[0],
            score: v[1],
            uncertainty: v[2],
        };
        if !report.total.is_finite() {
            return report;
        }
        let grads = clip_global_norm(
            GradientsParams::from_grads(grads, &self.model),
            &self.model,
            GRADIENT_NORM_LIMIT,
        );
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

    /// The global norm of all gradients together is cut to the limit, every gradient by the
    /// same factor, and gradients within it are left as they are.
    #[test]
    fn gradients_are_clipped_to_a_global_norm() {
        let device = test_device().autodiff();
        let model = crate::model::reseed_weights(burn::nn::LinearConfig::new(3, 2).init(&device), 4);
        let grads_for = |scale: f32| {
            let x = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, -2.0, 0.5], [1, 3]), &device);
            let loss = model.forward(x).sum() * scale;
            GradientsParams::from_grads(loss.backward(), &model)
        };
        let norm_and_values = |grads: &GradientsParams| {
            let w: Vec<f32> = grads
                .get::<2>(model.weight.id)
                .unwrap()
                .into_data()
                .try_to_vec()
                .unwrap();
            let b: Vec<f32> = grads
                .get::<1>(model.bias.as_ref().unwrap().id)
                .unwrap()
                .into_data()
                .try_to_vec()
                .unwrap();
            let all: Vec<f32> = w.into_iter().chain(b).collect();
            (all.iter().map(|v| v * v).sum::<f32>().sqrt(), all)
        };
        let (big_norm, big) = norm_and_values(&grads_for(1000.0));
        assert!(big_norm > GRADIENT_NORM_LIMIT);
        let (clipped_norm, clipped) =
            norm_and_values(&clip_global_norm(grads_for(1000.0), &model, GRADIENT_NORM_LIMIT));
        assert!(
            (clipped_norm - GRADIENT_NORM_LIMIT).abs() < 1e-3,
            "{clipped_norm}"
        );
        let factor = clipped_norm / big_norm;
        assert!(
            big.iter()
                .zip(&clipped)
                .all(|(b, c)| (b * factor - c).abs() < 1e-4)
        );
        let (small_norm, small) = norm_and_values(&grads_for(1.0));
        assert!(small_norm < GRADIENT_NORM_LIMIT);
        let (_, kept) = norm_and_values(&clip_global_norm(grads_for(1.0), &model, GRADIENT_NORM_LIMIT));
        assert_eq!(small, kept);
    }

    /// `reach()`'s frames prepared with coarse clouds and no augmentation, and again from the
    /// same seed with `augmentation` alone: the same points and draws but for what it moves.
    fn prepared_without_and_with(
        augmentation: crate::pipeline::Augmentation,
    ) -> (PreparedFrames, PreparedFrames) {
        let demos = [reach()];
        let transitions: Vec<Transition<'_>> = crate::demo::all_transitions(&demos).collect();
        let plain = CloudPipeline {
            current_voxel: 0.04,
            context_voxel: 0.06,
            ..CloudPipeline::default()
        };
        let augmented = CloudPipeline {
            augmentation,
            ..plain
        };
        let a = PreparedFrames::new(&transitions, &plain, &mut Rng::seed_from_u64(3)).unwrap();
        let b = PreparedFrames::new(&transitions, &augmented, &mut Rng::seed_from_u64(3)).unwrap();
        (a, b)
    }

    /// How far sample `i`'s demonstrated position moved from `a` to `b`, checked to be within
    /// `half` on each axis and not nothing.
    fn target_offset(a: &PreparedFrames, b: &PreparedFrames, i: usize, half: [f32; 3]) -> [f32; 3] {
        let offset: [f32; 3] = std::array::from_fn(|k| b.targets[i].position[k] - a.targets[i].position[k]);
        assert_drawn_within(offset, half, 1e-6);
        offset
    }

    /// `offset` lies within `half` on each axis (up to `slack`) and is not nothing.
    fn assert_drawn_within(offset: [f32; 3], half: [f32; 3], slack: f32) {
        assert!(
            offset.iter().zip(half).all(|(d, h)| d.abs() <= h + slack)
                && offset.iter().any(|d| d.abs() > 1e-4),
            "{offset:?}"
        );
    }

    /// A scene shift moves a sample's two clouds and its demonstrated position by one
    /// offset, within the half-ranges, a different offset per sample; everything else stays.
    #[test]
    fn a_scene_shift_moves_both_clouds_and_the_target_together() {
        let half = [0.05, 0.04, 0.02];
        let (a, b) = prepared_without_and_with(crate::pipeline::Augmentation {
            scene_shift: Some(half),
            ..Default::default()
        });
        assert_eq!(a.len(), 2);
        let mut offsets = Vec::new();
        for i in 0..a.len() {
            let offset = target_offset(&a, &b, i, half);
            for (moved, still) in [
                (&b.clouds[i].mrp, &a.clouds[i].mrp),
                (&b.clouds[i].action, &a.clouds[i].action),
            ] {
                assert_eq!(moved.len(), still.len());
                assert_eq!(moved.colors(), still.colors());
                for (p, q) in moved.positions().iter().zip(still.positions()) {
                    assert!(
                        (0..3).all(|k| (p[k] - q[k] - offset[k]).abs() < 1e-5),
                        "{p:?} {q:?} {offset:?}"
                    );
                }
            }
            assert_eq!(b.targets[i].quaternion, a.targets[i].quaternion);
            assert_eq!(b.targets[i].gripper, a.targets[i].gripper);
            offsets.push(offset);
        }
        assert_ne!(offsets[0], offsets[1], "each sample draws its own offset");
    }

    /// A target shift moves the points of both clouds that stand within its radius of the
    /// demonstrated position (in x and y) by the offset the position moved, and nothing else:
    /// not the scene beyond the radius, and not the gripper's lattice however near.
    #[test]
    fn a_target_shift_moves_the_scene_near_the_target_and_nothing_else() {
        let counts = check_target_shift(crate::pipeline::TargetShift {
            radius: 0.15,
            half_range: [0.05, 0.04, 0.02],
            taper: 0.0,
        });
        assert_eq!(
            counts.partly_moved, 0,
            "a hard edge moves a point wholly or not at all"
        );
    }

    /// With a taper the points beyond the radius move by a share of the offset that falls
    /// from all of it at the radius to none at the taper's end, along a half cosine; the
    /// column inside moves whole and the lattice stays, as without one.
    #[test]
    fn a_tapered_target_shift_fades_out_beyond_its_radius() {
        let counts = check_target_shift(crate::pipeline::TargetShift {
            radius: 0.1,
            half_range: [0.05, 0.04, 0.02],
            taper: 0.15,
        });
        assert!(counts.partly_moved > 0, "no point in the band: {counts:?}");
    }

    #[derive(Debug)]
    struct ShiftCounts {
        moved: usize,
        partly_moved: usize,
        kept: usize,
    }

    /// Checks every point of both streams against the share of the offset its distance to
    /// the target gives under `shift`, computed here from the definition.
    fn check_target_shift(shift: crate::pipeline::TargetShift) -> ShiftCounts {
        use crate::cloud::PointKind;
        let (a, b) = prepared_without_and_with(crate::pipeline::Augmentation {
            target_shift: Some(shift),
            ..Default::default()
        });
        let share = |distance: f32| -> f32 {
            if distance <= shift.radius {
                1.0
            } else if distance >= shift.radius + shift.taper {
                0.0
            } else {
                let t = (distance - shift.radius) / shift.taper;
                (1.0 + (std::f32::consts::PI * t).cos()) / 2.0
            }
        };
        let mut counts = ShiftCounts {
            moved: 0,
            partly_moved: 0,
            kept: 0,
        };
        let mut kept_lattice_near = 0;
        for i in 0..a.len() {
            let target = a.targets[i].position;
            let offset = target_offset(&a, &b, i, shift.half_range);
            for (after, before) in [
                (&b.clouds[i].mrp, &a.clouds[i].mrp),
                (&b.clouds[i].action, &a.clouds[i].action),
            ] {
                assert_eq!(after.len(), before.len());
                assert_eq!(after.kinds(), before.kinds());
                for ((p, q), kind) in after
                    .positions()
                    .iter()
                    .zip(before.positions())
                    .zip(before.kinds())
                {
                    let distance = ((q[0] - target[0]).powi(2) + (q[1] - target[1]).powi(2)).sqrt();
                    let weight = if *kind == PointKind::EndEffector {
                        if distance <= shift.radius {
                            kept_lattice_near += 1;
                        }
                        0.0
                    } else {
                        share(distance)
                    };
                    if weight == 1.0 {
                        counts.moved += 1;
                    } else if weight == 0.0 {
                        counts.kept += 1;
                    } else {
                        counts.partly_moved += 1;
                    }
                    let expected: [f32; 3] = std::array::from_fn(|k| q[k] + offset[k] * weight);
                    assert!(
                        (0..3).all(|k| (p[k] - expected[k]).abs() < 1e-5),
                        "{p:?} from {q:?}, {distance} m from the target, offset {offset:?}"
                    );
                }
            }
            assert_eq!(b.targets[i].quaternion, a.targets[i].quaternion);
        }
        assert!(counts.moved > 0 && counts.kept > 0, "{counts:?}");
        assert!(
            kept_lattice_near > 0,
            "the gripper's lattice near the target stays put"
        );
        counts
    }

    /// A colour jitter changes the colours of a sample's scene points in both streams by one
    /// map per sample (the same colour in, the same colour out, however many times it occurs),
    /// a different map for different samples, and leaves every position, target and the
    /// gripper's lattice as they were.
    #[test]
    fn a_colour_jitter_recolours_each_samples_scene_by_one_map_and_moves_nothing() {
        use crate::cloud::PointKind;
        use std::collections::HashMap;
        let (a, b) = prepared_without_and_with(crate::pipeline::Augmentation {
            colour_jitter: Some(crate::pipeline::ColourJitter::up_to(0.8)),
            ..Default::default()
        });
        let mut maps: Vec<HashMap<[u8; 3], [u8; 3]>> = Vec::new();
        for i in 0..a.len() {
            assert_eq!(b.targets[i], a.targets[i]);
            let mut map = HashMap::new();
            let mut changed = 0;
            for (after, before) in [
                (&b.clouds[i].mrp, &a.clouds[i].mrp),
                (&b.clouds[i].action, &a.clouds[i].action),
            ] {
                assert_eq!(after.positions(), before.positions());
                assert_eq!(after.kinds(), before.kinds());
                for ((new, old), kind) in after.colors().iter().zip(before.colors()).zip(before.kinds()) {
                    if *kind == PointKind::EndEffector {
                        assert_eq!(new, old, "the lattice keeps its colour");
                        continue;
                    }
                    changed += usize::from(new != old);
                    let seen = *map.entry(*old).or_insert(*new);
                    assert_eq!(seen, *new, "one map for the whole sample: {old:?}");
                }
            }
            assert!(changed > 0, "sample {i} kept every colour");
            maps.push(map);
        }
        let differs = maps[1..].iter().any(|m| {
            m.iter()
                .any(|(old, new)| maps[0].get(old).is_some_and(|n| n != new))
        });
        assert!(differs, "every sample drew the same map");
    }

    /// A gripper shift places each sample's gripper lattice (and so its box) at the current
    /// pose moved by one offset within the half-ranges, a different one per sample, and
    /// leaves the demonstrated next pose as it was: the label of a keyframe does not depend on
    /// where the last step ended.
    #[test]
    fn a_gripper_shift_moves_the_grippers_lattice_and_keeps_the_target() {
        use crate::cloud::PointKind;
        let half = [0.02, 0.02, 0.01];
        let (a, b) = prepared_without_and_with(crate::pipeline::Augmentation {
            gripper_shift: Some(half),
            ..Default::default()
        });
        let lattice = |c: &crate::cloud::PointCloud| -> Vec<[f32; 3]> {
            c.positions()
                .iter()
                .zip(c.kinds())
                .filter(|(_, k)| **k == PointKind::EndEffector)
                .map(|(p, _)| *p)
                .collect()
        };
        let mut offsets = Vec::new();
        for i in 0..a.len() {
            assert_eq!(b.targets[i], a.targets[i]);
            let (before, after) = (lattice(&a.clouds[i].action), lattice(&b.clouds[i].action));
            assert!(!before.is_empty() && before.len() == after.len());
            let offset: [f32; 3] = std::array::from_fn(|k| after[0][k] - before[0][k]);
            assert_drawn_within(offset, half, 1e-5);
            for (p, q) in after.iter().zip(&before) {
                assert!(
                    (0..3).all(|k| (p[k] - q[k] - offset[k]).abs() < 1e-5),
                    "{p:?} from {q:?}"
                );
            }
            offsets.push(offset);
        }
        assert_ne!(offsets[0], offsets[1], "each sample draws its own offset");
    }

    #[test]
    fn a_colour_map_scales_shifts_and_clamps_each_channel_apart() {
        let map = crate::pipeline::ColourMap {
            gain: [1.0, 0.5, 2.0],
            offset: [0.0, 0.1, -0.2],
        };
        // 204 is 0.8: kept, 0.8 * 0.5 + 0.1 = 0.5, 0.8 * 2 - 0.2 = 1.4 clamped to 1.
        assert_eq!(map.apply([204, 204, 204]), [204, 128, 255]);
        assert_eq!(map.apply([0, 0, 0]), [0, 26, 0]);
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
            trainer.current_weights(),
            trainer.weights,
            "no ramp, the weights as set"
        );
        trainer.mrp_locality_ramp = Some(LocalityRamp {
            start: 10.0,
            steps: 80,
        });
        let halfway = trainer.current_weights().mrp_locality;
        assert!(
            (halfway - 1000f32.sqrt()).abs() < 1e-2,
            "halfway up a ramp from 10 to 100 by the trainer's own count of updates: {halfway}"
        );
        trainer.step(&batches[0]);
        assert!(trainer.current_weights().mrp_locality > halfway);
        trainer.steps = 80;
        assert_eq!(trainer.current_weights(), trainer.weights);
        assert_eq!(
            TrainingBatch::new(&[], &pipeline, &SamplingPlan::default(), &mut rng, &device).unwrap_err(),
            BatchError::Empty
        );

        // With a weight average the trained weights learn as before and the average, which
        // acts, is the running blend of them after each update.
        let flat = |m: &Abip| {
            struct Flat(Vec<f32>);
            impl ModuleVisitor for Flat {
                fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                    self.0.extend(param.val().into_data().iter::<f32>());
                }
            }
            let mut f = Flat(Vec::new());
            m.visit(&mut f);
            f.0
        };
        let plain = PolicyTrainer::single_task(trainer.model.clone());
        let mut averaged = PolicyTrainer::single_task(trainer.model.clone()).with_weight_average(0.5);
        let mut expected = flat(&averaged.model);
        assert_eq!(
            flat(averaged.acting()),
            expected,
            "the average starts at the weights"
        );
        let mut plain = plain;
        for step in 0..3 {
            plain.step(&batches[step % 2]);
            averaged.step(&batches[step % 2]);
            let trained = flat(&averaged.model);
            let decay = (1.0 + step as f32) / (10.0 + step as f32);
            for (e, t) in expected.iter_mut().zip(&trained) {
                *e = *e * decay + t * (1.0 - decay);
            }
        }
        assert_eq!(
            flat(&averaged.model),
            flat(&plain.model),
            "averaging leaves training alone"
        );
        let acting = flat(averaged.acting());
        assert!(
            acting
                .iter()
                .zip(&expected)
                .all(|(a, e)| (a - e).abs() <= 1e-5 * (1.0 + e.abs())),
            "the acting weights are the running average"
        );
        assert_ne!(acting, flat(&averaged.model), "and not the trained weights");
        assert_eq!(averaged.average.as_ref().map(|a| a.updates), Some(3));
    }
}
