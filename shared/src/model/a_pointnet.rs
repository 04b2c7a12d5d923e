use super::set_abstraction::{SetAbstraction, SetAbstractionConfig, SetAbstractionIndices};
use super::shared_mlp::{SharedMlp, SharedMlpConfig};
use crate::features::POINT_FEATURES;
use burn::prelude::*;
use burn::tensor::activation::softmax;

/// Configuration of an [`APointNet`], defaulting to the paper's appendix: SA1 MLP 32/32/32,
/// SA2 MLP 64/64/128, a per-point MLP 128/128/256, attention hidden 32.
#[derive(Config, Debug)]
pub struct APointNetConfig {
    #[config(default = "POINT_FEATURES")]
    pub input_features: usize,
    #[config(default = "vec![32, 32, 32]")]
    pub sa1: Vec<usize>,
    #[config(default = "vec![64, 64, 128]")]
    pub sa2: Vec<usize>,
    #[config(default = "vec![128, 128, 256]")]
    pub point_mlp: Vec<usize>,
    #[config(default = 32)]
    pub attention_hidden: usize,
}

impl APointNetConfig {
    pub fn embedding(&self) -> usize {
        self.point_mlp.last().copied().unwrap_or(0)
    }

    pub fn init(&self, device: &Device) -> APointNet {
        let sa1_out = self.sa1.last().copied().unwrap_or(0);
        let sa2_out = self.sa2.last().copied().unwrap_or(0);
        let mut point = vec![sa2_out];
        point.extend_from_slice(&self.point_mlp);
        APointNet {
            sa1: SetAbstractionConfig::new(self.input_features, self.sa1.clone()).init(device),
            sa2: SetAbstractionConfig::new(sa1_out, self.sa2.clone()).init(device),
            point_mlp: SharedMlpConfig::new(point).init(device),
            attention: SharedMlpConfig::new(vec![self.embedding() + 3, self.attention_hidden, 1])
                .with_normalise(false)
                .init(device),
        }
    }
}

/// Both set abstractions' indices for a batch.
#[derive(Debug, Clone)]
pub struct APointNetIndices {
    pub sa1: SetAbstractionIndices,
    pub sa2: SetAbstractionIndices,
}

/// What A-PointNet returns.
///
/// # Shapes
/// - `mean_position` (p̄): `[batch, 3]`
/// - `mean_embedding` (m̄): `[batch, embedding]`
/// - `attention` (a_i, zero at padding): `[batch, centres]`
/// - `positions` (p_i of the reduced cloud): `[batch, centres, 3]`
#[derive(Debug, Clone)]
pub struct APointNetOutput {
    pub mean_position: Tensor<2>,
    pub mean_embedding: Tensor<2>,
    pub attention: Tensor<2>,
    pub positions: Tensor<3>,
}

/// Attention-based PointNet (the paper's A-PointNet): two set abstractions, a per-point MLP,
/// and a softmax attention over the reduced cloud giving the attention-weighted mean position
/// p̄ and embedding m̄.
#[derive(Module, Debug)]
pub struct APointNet {
    sa1: SetAbstraction,
    sa2: SetAbstraction,
    point_mlp: SharedMlp,
    attention: SharedMlp,
}

impl APointNet {
    /// This encoder with both set abstractions computing the plain way
    /// ([`SetAbstraction::forward_reference`]), for tests and benchmarks.
    pub fn into_reference(self) -> Self {
        Self {
            sa1: self.sa1.into_reference(),
            sa2: self.sa2.into_reference(),
            ..self
        }
    }

    /// # Shapes
    /// - `positions`: `[batch, points, 3]`, `features`: `[batch, points, input_features]`
    pub fn forward(
        &self,
        positions: Tensor<3>,
        features: Tensor<3>,
        indices: &APointNetIndices,
    ) -> APointNetOutput {
        let (p1, f1) = self.sa1.forward(positions, features, &indices.sa1);
        let (p2, f2) = self.sa2.forward(p1, f1, &indices.sa2);
        let mask = indices.sa2.centre_mask.clone();
        let embedding = self.point_mlp.forward(f2, Some(&mask));
        let [batch, centres, width] = embedding.dims();
        let logits = self
            .attention
            .forward(Tensor::cat(vec![embedding.clone(), p2.clone()], 2), None)
            .reshape([batch, centres]);
        let padding = mask.clone().reshape([batch, centres]).lower_elem(0.5);
        let attention = softmax(logits.mask_fill(padding, -1e9), 1);
        let weights = attention.clone().reshape([batch, centres, 1]);
        let mean_position = (weights.clone() * p2.clone()).sum_dim(1).reshape([batch, 3]);
        let mean_embedding = (weights * embedding).sum_dim(1).reshape([batch, width]);
        APointNetOutput {
            mean_position,
            mean_embedding,
            attention,
            positions: p2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::{PointCloud, PointKind};
    use crate::model::batch::{CloudBatch, SamplingPlan};
    use crate::model::test_device;
    use crate::rng::Rng;
    use burn::optim::{AdamConfig, GradientsParams};

    /// A table of grey clutter with a red cluster on it.
    fn cluttered_table(n: usize, red_at: [f32; 3], seed: u64) -> PointCloud {
        let mut rng = Rng::seed_from_u64(seed);
        let mut cloud = PointCloud::new();
        for i in 0..n {
            let red = i % 5 == 0;
            let p: [f32; 3] = if red {
                std::array::from_fn(|a| red_at[a] + rng.uniform_f32(-0.03, 0.03))
            } else {
                [
                    rng.uniform_f32(-0.4, 0.4),
                    rng.uniform_f32(-0.4, 0.4),
                    rng.uniform_f32(0.0, 0.05),
                ]
            };
            let color = if red { [230, 20, 20] } else { [120, 120, 120] };
            cloud.push(p, color, PointKind::Current).unwrap();
        }
        cloud
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn padding_never_changes_a_samples_output() {
        let device = test_device();
        device.seed(1);
        let model = APointNetConfig::new().init(&device);
        let plan = SamplingPlan::default();
        let small = cluttered_table(300, [0.1, 0.1, 0.05], 1);
        let large = cluttered_table(900, [-0.2, 0.0, 0.05], 2);
        let run = |clouds: &[&PointCloud]| {
            let batch = CloudBatch::new(clouds, &plan, 5, &device).unwrap();
            let out = model.forward(batch.positions.clone(), batch.features.clone(), &batch.indices);
            (batch, out)
        };
        let (alone_batch, alone) = run(&[&small]);
        let (_, together) = run(&[&small, &large]);
        let close = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-4 * (1.0 + x.abs().max(y.abs())))
        };
        let (p1, p2) = (values(alone.mean_position), values(together.mean_position));
        assert!(close(&p1, &p2[..3]), "{p1:?} vs {:?}", &p2[..3]);
        let (m1, m2) = (values(alone.mean_embedding), values(together.mean_embedding));
        assert!(close(&m1, &m2[..m1.len()]));
        let s = alone_batch.centres[0];
        let (a1, a2) = (values(alone.attention), values(together.attention));
        let width = a2.len() / 2;
        assert!(
            width > s,
            "the large cloud has more centres, so the small one is padded"
        );
        assert!(close(&a1, &a2[..s]));
        assert!(
            a2[s..width].iter().all(|&a| a == 0.0),
            "padding gets no attention"
        );
    }

    #[test]
    fn attention_is_a_distribution_and_p_bar_lies_in_the_cloud() {
        let device = test_device();
        device.seed(2);
        let model = APointNetConfig::new().init(&device);
        let cloud = cluttered_table(500, [0.0, 0.2, 0.05], 3);
        let batch = CloudBatch::new(&[&cloud], &SamplingPlan::default(), 1, &device).unwrap();
        let out = model.forward(batch.positions.clone(), batch.features.clone(), &batch.indices);
        assert_eq!(out.mean_embedding.dims(), [1, 256]);
        let attention = values(out.attention);
        assert_eq!(attention.len(), batch.centres[0]);
        assert!((attention.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        assert!(attention.iter().all(|&a| a >= 0.0));
        let p = values(out.mean_position);
        let (lo, hi) = cloud.bounds().unwrap();
        assert!(
            (0..3).all(|a| p[a] >= lo[a] - 1e-4 && p[a] <= hi[a] + 1e-4),
            "{p:?}"
        );
    }

    /// Learning, not just running: supervising p̄ with the red cluster's position must teach
    /// the attention to find it; the gradient reaches every layer through the gathers.
    #[test]
    fn training_moves_the_attention_onto_the_target() {
        let device = test_device().autodiff();
        device.seed(3);
        let mut model = APointNetConfig::new().init(&device);
        let mut optimiser = AdamConfig::new().init();
        let target = [0.25f32, -0.2, 0.05];
        let cloud = cluttered_table(400, target, 4);
        let batch = CloudBatch::new(&[&cloud], &SamplingPlan::default(), 2, &device).unwrap();
        let goal = Tensor::<2>::from_data(TensorData::new(target.to_vec(), [1, 3]), &device);
        let mut losses = Vec::new();
        for _ in 0..60 {
            let out = model.forward(batch.positions.clone(), batch.features.clone(), &batch.indices);
            let error = out.mean_position - goal.clone();
            let loss = (error.clone() * error).sum();
            losses.push(loss.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optimiser.step(3e-3, model, grads);
        }
        let (first, last) = (losses[0], losses[losses.len() - 1]);
        assert!(last < 0.1 * first, "loss {first} -> {last}");
        assert!(last.sqrt() < 0.03, "p̄ ends {} m from the target", last.sqrt());
    }
}
