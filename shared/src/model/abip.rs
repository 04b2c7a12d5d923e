use super::a_pointnet::{APointNet, APointNetConfig, APointNetOutput};
use super::batch::CloudBatch;
use super::shared_mlp::{SharedMlp, SharedMlpConfig};
use burn::prelude::*;

/// The ABIP variants of the paper's Table 2 (and the full model).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AbipVariant {
    /// Both streams, both locality losses.
    #[default]
    Full,
    /// The MRP stream's locality loss off.
    NoMrpLocality,
    /// The action stream's locality loss off.
    NoOffsetLocality,
    /// No MRP stream: the action stream's own p̄ serves as the MRP.
    SingleStream,
    /// No MRP at all: the position head predicts the position itself.
    NoMrp,
}

impl AbipVariant {
    pub fn dual_stream(self) -> bool {
        !matches!(self, Self::SingleStream | Self::NoMrp)
    }

    pub fn uses_mrp(self) -> bool {
        self != Self::NoMrp
    }

    /// `weights` with the terms this variant drops set to zero (Table "ablation
    /// hyperparameters": no MRP locality without an MRP stream, no action locality for
    /// NoOffsetLocality).
    pub fn weights(self, weights: AbipLossWeights) -> AbipLossWeights {
        AbipLossWeights {
            mrp_locality: if self.dual_stream() && self != Self::NoMrpLocality {
                weights.mrp_locality
            } else {
                0.0
            },
            action_locality: if self == Self::NoOffsetLocality {
                0.0
            } else {
                weights.action_locality
            },
            ..weights
        }
    }
}

/// The loss weights. They differ per learner (the paper's hyperparameter tables), so they
/// are configuration, not constants.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AbipLossWeights {
    /// "actor cost": scales the imitation terms.
    pub actor: f32,
    pub mrp_locality: f32,
    /// "locality cost: action prediction" (the continual-learning table's "offset" locality).
    pub action_locality: f32,
    /// "offset dist cost".
    pub offset: f32,
}

impl AbipLossWeights {
    /// Single-task ABIP (ablation table), with the common actor cost of 1e5.
    pub const SINGLE_TASK: Self = Self {
        actor: 1e5,
        mrp_locality: 100.0,
        action_locality: 10.0,
        offset: 100.0,
    };
    pub const CLEAR: Self = Self {
        actor: 1e5,
        mrp_locality: 200.0,
        action_locality: 20.0,
        offset: 200.0,
    };
    pub const SANER: Self = Self {
        actor: 1e5,
        mrp_locality: 1200.0,
        action_locality: 120.0,
        offset: 1200.0,
    };
    pub const EWC: Self = Self {
        actor: 1e5,
        mrp_locality: 100.0,
        action_locality: 10.0,
        offset: 100.0,
    };
}

/// Configuration of an [`Abip`] policy.
#[derive(Config, Debug)]
pub struct AbipConfig {
    #[config(default = "APointNetConfig::new()")]
    pub encoder: APointNetConfig,
    /// Hidden width of the four 3-layer heads (the paper: 32).
    #[config(default = 32)]
    pub head_hidden: usize,
}

impl AbipConfig {
    pub fn init(&self, variant: AbipVariant, device: &Device) -> Abip {
        let input = 3 + self.encoder.embedding() + 1;
        let head = |out: usize| {
            SharedMlpConfig::new(vec![input, self.head_hidden, self.head_hidden, out])
                .with_normalise(false)
                .init(device)
        };
        Abip {
            mrp_stream: variant.dual_stream().then(|| self.encoder.init(device)),
            action_stream: self.encoder.init(device),
            offset: head(3),
            rotation: head(4),
            gripper: head(1),
            completion: head(1),
            variant,
        }
    }
}

/// One step's input: both streams' clouds (see `CloudPipeline::stream_clouds`) and the
/// gripper state.
///
/// # Shapes
/// - `gripper`: `[batch, 1]`
#[derive(Debug, Clone)]
pub struct AbipInput {
    pub mrp: CloudBatch,
    pub action: CloudBatch,
    pub gripper: Tensor<2>,
}

impl AbipInput {
    /// The same input without autodiff, for an inference copy of a model (`model.valid()`).
    pub fn inner(&self) -> Self {
        Self {
            mrp: self.mrp.inner(),
            action: self.action.inner(),
            gripper: self.gripper.clone().inner(),
        }
    }
}

/// What the policy predicts.
///
/// # Shapes
/// - `position`, `mrp`, `offset`: `[batch, 3]`; `quaternion` (unit, x y z w): `[batch, 4]`
/// - `gripper`, `completion`: `[batch, 1]`
#[derive(Debug, Clone)]
pub struct AbipOutput {
    pub position: Tensor<2>,
    pub quaternion: Tensor<2>,
    pub gripper: Tensor<2>,
    pub completion: Tensor<2>,
    pub mrp: Tensor<2>,
    pub offset: Tensor<2>,
    /// `None` for the single-stream variants.
    pub mrp_stream: Option<APointNetOutput>,
    pub action_stream: APointNetOutput,
}

impl AbipOutput {
    /// The 9-value action: position (3), quaternion x y z w (4), gripper, completion.
    pub fn action(&self) -> Tensor<2> {
        Tensor::cat(
            vec![
                self.position.clone(),
                self.quaternion.clone(),
                self.gripper.clone(),
                self.completion.clone(),
            ],
            1,
        )
    }
}

/// The Attention-Based Interaction Policy: a Most Relevant Point from one A-PointNet over the
/// cloud without the end effector, and actions relative to it from a second A-PointNet over the
/// cloud with the end-effector box, in coordinates centred on the (detached) MRP.
#[derive(Module, Debug)]
pub struct Abip {
    mrp_stream: Option<APointNet>,
    action_stream: APointNet,
    offset: SharedMlp,
    rotation: SharedMlp,
    gripper: SharedMlp,
    completion: SharedMlp,
    #[module(skip)]
    variant: AbipVariant,
}

impl Abip {
    /// This policy with every set abstraction computing the plain way, for tests and
    /// benchmarks that compare it with the optimised one.
    pub fn into_reference(self) -> Self {
        Self {
            mrp_stream: self.mrp_stream.map(APointNet::into_reference),
            action_stream: self.action_stream.into_reference(),
            ..self
        }
    }

    pub fn variant(&self) -> AbipVariant {
        self.variant
    }

    pub fn forward(&self, input: &AbipInput) -> AbipOutput {
        let [batch, _] = input.gripper.dims();
        let mrp_stream = self.mrp_stream.as_ref().map(|net| {
            net.forward(
                input.mrp.positions.clone(),
                input.mrp.features.clone(),
                &input.mrp.indices,
            )
        });
        let action_positions = match &mrp_stream {
            Some(m) => {
                let origin = m.mean_position.clone().detach().reshape([batch, 1, 3]);
                input.action.positions.clone() - origin
            }
            None => input.action.positions.clone(),
        };
        let action_stream = self.action_stream.forward(
            action_positions,
            input.action.features.clone(),
            &input.action.indices,
        );
        let h = Tensor::cat(
            vec![
                action_stream.mean_position.clone(),
                action_stream.mean_embedding.clone(),
                input.gripper.clone(),
            ],
            1,
        );
        let offset = self.offset.forward_rows(h.clone());
        let raw_rotation = self.rotation.forward_rows(h.clone());
        let norm = (raw_rotation.clone() * raw_rotation.clone())
            .sum_dim(1)
            .sqrt()
            .clamp_min(1e-6);
        let quaternion = raw_rotation / norm;
        let gripper = self.gripper.forward_rows(h.clone());
        // The completion estimate varies between demonstrations and is not needed to act, so
        // it must not shape the encoder.
        let completion = self.completion.forward_rows(h.detach());
        let mrp = match (&mrp_stream, self.variant) {
            (Some(m), _) => m.mean_position.clone(),
            (None, AbipVariant::SingleStream) => action_stream.mean_position.clone(),
            (None, _) => Tensor::zeros([batch, 3], &offset.device()),
        };
        AbipOutput {
            position: mrp.clone() + offset.clone(),
            quaternion,
            gripper,
            completion,
            mrp,
            offset,
            mrp_stream,
            action_stream,
        }
    }
}

/// The demonstrated action for each sample.
///
/// # Shapes
/// - `position`: `[batch, 3]`, `quaternion`: `[batch, 4]`, `gripper`, `completion`: `[batch, 1]`
#[derive(Debug, Clone)]
pub struct AbipTarget {
    pub position: Tensor<2>,
    pub quaternion: Tensor<2>,
    pub gripper: Tensor<2>,
    pub completion: Tensor<2>,
}

/// The loss and its terms (each a one-element tensor, batch-averaged, unweighted but for
/// `total`).
#[derive(Debug, Clone)]
pub struct AbipLoss {
    pub total: Tensor<1>,
    pub position: Tensor<1>,
    pub rotation: Tensor<1>,
    pub gripper: Tensor<1>,
    pub completion: Tensor<1>,
    pub mrp_locality: Tensor<1>,
    pub action_locality: Tensor<1>,
    pub offset: Tensor<1>,
}

/// `Σ_i a_i ||p_i - p̄||` per sample, batch-averaged, with p̄ detached so that the loss pulls
/// the attention together instead of dragging p̄ to the cloud's unweighted centre.
///
/// # Shapes
/// - `attention`: `[batch, points]`, `positions`: `[batch, points, 3]`, `mean`: `[batch, 3]`
pub fn locality_loss(attention: Tensor<2>, positions: Tensor<3>, mean: Tensor<2>) -> Tensor<1> {
    let [batch, points] = attention.dims();
    let centred = positions - mean.detach().reshape([batch, 1, 3]);
    // The small epsilon keeps the gradient of the norm finite at a point on p̄.
    let distance = ((centred.clone() * centred).sum_dim(2) + 1e-12)
        .sqrt()
        .reshape([batch, points]);
    (attention * distance).sum_dim(1).mean()
}

impl AbipOutput {
    /// The paper's loss: actor cost x (position MSE + (1 - (q . q*)^2) + gripper MSE +
    /// completion MSE) + MRP locality + action locality + offset distance. Squared errors are
    /// summed over a target's components and averaged over the batch, as the original
    /// prototype did (the paper does not say).
    pub fn loss(&self, target: &AbipTarget, weights: AbipLossWeights) -> AbipLoss {
        let squared = |a: &Tensor<2>, b: &Tensor<2>| {
            let d = a.clone() - b.clone();
            (d.clone() * d).sum_dim(1).mean()
        };
        let position = squared(&self.position, &target.position);
        let dot = (self.quaternion.clone() * target.quaternion.clone()).sum_dim(1);
        let rotation = (dot.clone() * dot).neg().add_scalar(1.0).mean();
        let gripper = squared(&self.gripper, &target.gripper);
        let completion = squared(&self.completion, &target.completion);
        let zero = || Tensor::<1>::zeros([1], &position.device());
        let mrp_locality = self.mrp_stream.as_ref().map_or_else(zero, |m| {
            locality_loss(m.attention.clone(), m.positions.clone(), m.mean_position.clone())
        });
        let a = &self.action_stream;
        let action_locality =
            locality_loss(a.attention.clone(), a.positions.clone(), a.mean_position.clone());
        let offset = ((self.offset.clone() * self.offset.clone()).sum_dim(1) + 1e-12)
            .sqrt()
            .mean();
        let total = (position.clone() + rotation.clone() + gripper.clone() + completion.clone())
            * weights.actor
            + mrp_locality.clone() * weights.mrp_locality
            + action_locality.clone() * weights.action_locality
            + offset.clone() * weights.offset;
        AbipLoss {
            total,
            position,
            rotation,
            gripper,
            completion,
            mrp_locality,
            action_locality,
            offset,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::{EndEffectorPrism, PointCloud, PointKind};
    use crate::geometry::Pose;
    use crate::model::batch::SamplingPlan;
    use crate::model::test_device;
    use crate::rng::Rng;
    use burn::optim::{AdamConfig, GradientsParams};

    /// Grey clutter on a table with a red object at `object`.
    fn scene(object: [f32; 3], seed: u64) -> PointCloud {
        let mut rng = Rng::seed_from_u64(seed);
        let mut cloud = PointCloud::new();
        for i in 0..360 {
            let (p, color) = if i % 4 == 0 {
                let p = std::array::from_fn(|a| object[a] + rng.uniform_f32(-0.02, 0.02));
                (p, [230, 30, 30])
            } else {
                let p = [
                    rng.uniform_f32(-0.3, 0.3),
                    rng.uniform_f32(-0.3, 0.3),
                    rng.uniform_f32(0.0, 0.02),
                ];
                (p, [110, 110, 110])
            };
            cloud.push(p, color, PointKind::Current).unwrap();
        }
        cloud
    }

    fn input(clouds: &[PointCloud], ee: &Pose, device: &Device) -> AbipInput {
        let prism = EndEffectorPrism::default();
        let mrp: Vec<PointCloud> = clouds
            .iter()
            .map(|c| {
                let mut c = c.clone();
                prism.remove(&mut c, ee).unwrap();
                c
            })
            .collect();
        let action: Vec<PointCloud> = mrp.iter().map(|c| prism.replace(c, ee, 0.0).unwrap()).collect();
        let plan = SamplingPlan::default();
        AbipInput {
            mrp: CloudBatch::new(&mrp.iter().collect::<Vec<_>>(), &plan, 1, device).unwrap(),
            action: CloudBatch::new(&action.iter().collect::<Vec<_>>(), &plan, 2, device).unwrap(),
            gripper: Tensor::zeros([clouds.len(), 1], device),
        }
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    fn far_end_effector() -> Pose {
        Pose::translation(0.0, 0.0, 0.6)
    }

    #[test]
    fn every_variant_gives_a_nine_value_action_with_a_unit_quaternion() {
        let device = test_device();
        device.seed(1);
        let clouds = [scene([0.1, 0.0, 0.05], 1), scene([-0.1, 0.1, 0.05], 2)];
        let input = input(&clouds, &far_end_effector(), &device);
        for variant in [
            AbipVariant::Full,
            AbipVariant::NoMrpLocality,
            AbipVariant::NoOffsetLocality,
            AbipVariant::SingleStream,
            AbipVariant::NoMrp,
        ] {
            let model = AbipConfig::new().init(variant, &device);
            let out = model.forward(&input);
            assert_eq!(out.action().dims(), [2, 9], "{variant:?}");
            assert_eq!(out.mrp_stream.is_some(), variant.dual_stream());
            let q = values(out.quaternion.clone());
            for row in q.chunks(4) {
                assert!((row.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-4);
            }
            if variant == AbipVariant::NoMrp {
                assert!(values(out.mrp.clone()).iter().all(|&v| v == 0.0));
            }
        }
        let weights = AbipVariant::SingleStream.weights(AbipLossWeights::SINGLE_TASK);
        assert_eq!((weights.mrp_locality, weights.action_locality), (0.0, 10.0));
        let weights = AbipVariant::NoOffsetLocality.weights(AbipLossWeights::SINGLE_TASK);
        assert_eq!((weights.mrp_locality, weights.action_locality), (100.0, 0.0));
    }

    /// The completion head reads a detached input: training it alone must leave both
    /// encoders, and so the MRP and the action stream's p̄ and m̄, exactly as they were.
    #[test]
    fn completion_training_does_not_move_the_encoders() {
        let device = test_device().autodiff();
        device.seed(2);
        let model = AbipConfig::new().init(AbipVariant::Full, &device);
        let input = input(&[scene([0.0, 0.1, 0.05], 3)], &far_end_effector(), &device);
        let before = model.forward(&input);
        let goal = Tensor::<2>::ones([1, 1], &device);
        let error = before.completion.clone() - goal;
        let loss = (error.clone() * error).sum();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let model = AdamConfig::new().init().step(1e-2, model, grads);
        let after = model.forward(&input);
        assert_ne!(values(before.completion), values(after.completion));
        assert_eq!(values(before.mrp), values(after.mrp));
        assert_eq!(
            values(before.action_stream.mean_embedding),
            values(after.action_stream.mean_embedding)
        );
    }

    /// The position loss reaches both encoders: the MRP stream through `position = MRP +
    /// offset`, the action stream through the offset head. The action stream is checked on a
    /// fixed input, since its input moves with the (detached) MRP.
    #[test]
    fn the_position_loss_trains_both_streams() {
        let device = test_device().autodiff();
        device.seed(4);
        let model = AbipConfig::new().init(AbipVariant::Full, &device);
        let input = input(&[scene([0.1, 0.0, 0.05], 5)], &far_end_effector(), &device);
        let a = &input.action;
        let action_stream = |m: &Abip| {
            values(
                m.action_stream
                    .forward(a.positions.clone(), a.features.clone(), &a.indices)
                    .mean_embedding,
            )
        };
        let before = model.forward(&input);
        let before_action = action_stream(&model);
        let goal = Tensor::<2>::from_data(TensorData::new(vec![0.3f32, 0.2, 0.4], [1, 3]), &device);
        let error = before.position.clone() - goal;
        let loss = (error.clone() * error).sum();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let model = AdamConfig::new().init().step(1e-2, model, grads);
        let after = model.forward(&input);
        assert_ne!(
            values(before.mrp),
            values(after.mrp),
            "the MRP stream did not learn"
        );
        assert_ne!(
            before_action,
            action_stream(&model),
            "the action stream did not learn"
        );
    }

    #[test]
    fn locality_sends_no_gradient_to_p_bar() {
        let device = test_device().autodiff();
        let attention =
            Tensor::<2>::from_data(TensorData::new(vec![0.2f32, 0.3, 0.5], [1, 3]), &device).require_grad();
        let positions = Tensor::<3>::from_data(
            TensorData::new(vec![0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.0, 0.0], [1, 3, 3]),
            &device,
        );
        let mean =
            Tensor::<2>::from_data(TensorData::new(vec![0.3f32, 1.0, 0.0], [1, 3]), &device).require_grad();
        let loss = locality_loss(attention.clone(), positions, mean.clone());
        // Distances from (0.3, 1, 0): sqrt(1.09), sqrt(1.49), sqrt(1.09).
        let expected = 0.2 * 1.09f32.sqrt() + 0.3 * 1.49f32.sqrt() + 0.5 * 1.09f32.sqrt();
        assert!((loss.clone().into_scalar::<f32>() - expected).abs() < 1e-5);
        let grads = loss.backward();
        assert!(
            attention.grad(&grads).is_some(),
            "the attention learns from locality"
        );
        let mean_grad = mean.grad(&grads).map(values);
        assert!(
            mean_grad.as_ref().is_none_or(|g| g.iter().all(|&v| v == 0.0)),
            "p̄ got a gradient: {mean_grad:?}"
        );
    }
}
