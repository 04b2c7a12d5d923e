use super::a_pointnet::{APointNet, APointNetConfig, APointNetOutput};
use super::abip::{AbipOutput, AbipTarget};
use super::batch::CloudBatch;
use super::shared_mlp::{SharedMlp, SharedMlpConfig};
use burn::prelude::*;

/// The activation score's constants (paper, appendix "SANER Activation Score Function"):
/// `softplus_β(a·d + b)` with β = 10, solved so that an error of 1 cm scores 1 and 5 cm
/// scores 0.5.
pub const SCORE_BETA: f32 = 10.0;
pub const SCORE_A: f32 = -12.5;
pub const SCORE_B: f32 = 1.13;

/// The score of one error `d` (metres, or the scaled rotation and gripper distances):
/// `softplus_β(a·d + b)`. Near 1.13 for no error, falling steeply over the first centimetres
/// and flattening towards 0 for large errors.
pub fn error_score(d: f32) -> f32 {
    let x = SCORE_A * d + SCORE_B;
    (SCORE_BETA * x).exp().ln_1p() / SCORE_BETA
}

fn error_score_tensor(d: Tensor<2>) -> Tensor<2> {
    // softplus(y) = max(y, 0) + ln(1 + exp(-|y|)): exact, and finite for any y.
    let y = (d * SCORE_A).add_scalar(SCORE_B) * SCORE_BETA;
    let stable = y.clone().clamp_min(0.0) + y.abs().neg().exp().add_scalar(1.0).log();
    stable / SCORE_BETA
}

/// The critic's training target for a policy's prediction against the demonstrated action:
/// the sum of [`error_score`] over the position error (m), the rotation distance / 10, and
/// the gripper error. The paper's "quaternion absolute distance" is taken as
/// `min(||q - q*||, ||q + q*||)` (Huynh 2009's Φ2, which treats q and -q as one rotation). The
/// result is detached: the critic learns to predict it, the policy is not trained through it.
///
/// # Shapes
/// - output: `[batch, 1]`, at most about 3.39
pub fn target_score(policy: &AbipOutput, target: &AbipTarget) -> Tensor<2> {
    let norm = |t: Tensor<2>| (t.clone() * t).sum_dim(1).sqrt();
    let position = norm(policy.position.clone().detach() - target.position.clone());
    let q = policy.quaternion.clone().detach();
    let rotation = norm(q.clone() - target.quaternion.clone()).min_pair(norm(q + target.quaternion.clone()));
    let gripper = (policy.gripper.clone().detach() - target.gripper.clone()).abs();
    error_score_tensor(position) + error_score_tensor(rotation / 10.0) + error_score_tensor(gripper)
}

/// Configuration of a SANER [`Critic`].
#[derive(Config, Debug)]
pub struct CriticConfig {
    #[config(default = "APointNetConfig::new()")]
    pub encoder: APointNetConfig,
    /// Hidden width of the 3-layer MLP (the paper: 64).
    #[config(default = 64)]
    pub hidden: usize,
}

impl CriticConfig {
    pub fn init(&self, device: &Device) -> Critic {
        let input = 3 + self.encoder.embedding() + 1;
        Critic {
            encoder: self.encoder.init(device),
            head: SharedMlpConfig::new(vec![input, self.hidden, self.hidden, 2])
                .with_normalise(false)
                .init(device),
        }
    }
}

/// A SANER module's critic: how well its policy will do on this observation (score) and how
/// sure it is (uncertainty). Its own A-PointNet, sharing no weights with the policy and with no
/// locality loss, then a 3-layer MLP.
///
/// It reads the action stream's cloud (end-effector box inserted) and the gripper state: how
/// well a policy does depends on where the gripper is, which the MRP stream's cloud removes.
#[derive(Module, Debug)]
pub struct Critic {
    encoder: APointNet,
    head: SharedMlp,
}

/// # Shapes
/// - `score`, `uncertainty`: `[batch, 1]`
#[derive(Debug, Clone)]
pub struct CriticOutput {
    pub score: Tensor<2>,
    pub uncertainty: Tensor<2>,
    pub encoder: APointNetOutput,
}

/// The critic's loss weights: the paper's "activation score cost" and "uncertainty cost".
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CriticLossWeights {
    pub score: f32,
    pub uncertainty: f32,
}

impl CriticLossWeights {
    pub const SANER: Self = Self {
        score: 1000.0,
        uncertainty: 100.0,
    };
}

/// The critic's loss terms, batch-averaged.
#[derive(Debug, Clone)]
pub struct CriticLoss {
    pub total: Tensor<1>,
    pub score: Tensor<1>,
    pub uncertainty: Tensor<1>,
}

impl Critic {
    /// This critic with its set abstractions computing the plain way, for tests.
    pub fn into_reference(self) -> Self {
        Self {
            encoder: self.encoder.into_reference(),
            ..self
        }
    }

    /// # Shapes
    /// - `gripper`: `[batch, 1]`
    pub fn forward(&self, cloud: &CloudBatch, gripper: Tensor<2>) -> CriticOutput {
        let encoder = self
            .encoder
            .forward(cloud.positions.clone(), cloud.features.clone(), &cloud.indices);
        let h = Tensor::cat(
            vec![
                encoder.mean_position.clone(),
                encoder.mean_embedding.clone(),
                gripper,
            ],
            1,
        );
        let out = self.head.forward_rows(h);
        CriticOutput {
            score: out.clone().narrow(1, 0, 1),
            uncertainty: out.narrow(1, 1, 1),
            encoder,
        }
    }
}

impl CriticOutput {
    /// L1 on the score (the paper). The uncertainty learns the score's own absolute error,
    /// detached, with a squared loss, as SANE trains it (`|v - R|`); the paper does not say
    /// otherwise.
    pub fn loss(&self, target: Tensor<2>, weights: CriticLossWeights) -> CriticLoss {
        let error = self.score.clone() - target;
        let score = error.clone().abs().mean();
        let miss = self.uncertainty.clone() - error.abs().detach();
        let uncertainty = (miss.clone() * miss).mean();
        CriticLoss {
            total: score.clone() * weights.score + uncertainty.clone() * weights.uncertainty,
            score,
            uncertainty,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::{PointCloud, PointKind};
    use crate::model::batch::SamplingPlan;
    use crate::model::test_device;
    use crate::rng::Rng;
    use burn::optim::{AdamConfig, GradientsParams};

    #[test]
    fn score_matches_the_papers_calibration() {
        assert!((error_score(0.01) - 1.0).abs() < 0.01, "{}", error_score(0.01));
        assert!((error_score(0.05) - 0.5).abs() < 0.01, "{}", error_score(0.05));
        assert!((error_score(0.0) - 1.13).abs() < 0.001);
        assert!(error_score(0.2) < 0.01 && error_score(0.2) > 0.0);
        // Sensitive near the hardware's tolerance, not between clear failures.
        assert!(error_score(0.01) - error_score(0.02) > 10.0 * (error_score(0.18) - error_score(0.2)));
        // The tensor form agrees with the scalar one.
        let device = test_device();
        let d = Tensor::<2>::from_data(
            TensorData::new(vec![0.0f32, 0.01, 0.05, 0.3, 10.0], [5, 1]),
            &device,
        );
        let s: Vec<f32> = error_score_tensor(d).into_data().try_to_vec().unwrap();
        for (v, d) in s.iter().zip([0.0f32, 0.01, 0.05, 0.3, 10.0]) {
            assert!(
                (v - error_score(d)).abs() < 1e-5,
                "{d}: {v} vs {}",
                error_score(d)
            );
        }
    }

    fn prediction(position: [f32; 3], quaternion: [f32; 4], gripper: f32, device: &Device) -> AbipOutput {
        let t2 = |v: Vec<f32>, n: usize| Tensor::<2>::from_data(TensorData::new(v, [1, n]), device);
        AbipOutput {
            position: t2(position.to_vec(), 3),
            quaternion: t2(quaternion.to_vec(), 4),
            gripper: t2(vec![gripper], 1),
            completion: t2(vec![0.5], 1),
            mrp: t2(position.to_vec(), 3),
            offset: t2(vec![0.0; 3], 3),
            mrp_stream: None,
            action_stream: APointNetOutput {
                mean_position: t2(vec![0.0; 3], 3),
                mean_embedding: t2(vec![0.0; 4], 4),
                attention: t2(vec![1.0], 1),
                positions: Tensor::zeros([1, 1, 3], device),
            },
        }
    }

    #[test]
    fn target_score_sums_position_rotation_and_gripper() {
        let device = test_device();
        let target = prediction([0.3, -0.5, 0.9], [0.0, 0.0, 0.0, 1.0], 0.1, &device);
        let target = AbipTarget {
            position: target.position,
            quaternion: target.quaternion,
            gripper: target.gripper,
            completion: target.completion,
        };
        let score = |p: AbipOutput| target_score(&p, &target).into_scalar::<f32>();
        let perfect = score(prediction([0.3, -0.5, 0.9], [0.0, 0.0, 0.0, 1.0], 0.1, &device));
        assert!((perfect - 3.0 * error_score(0.0)).abs() < 1e-4, "{perfect}");
        // q and -q are the same rotation.
        let flipped = score(prediction([0.3, -0.5, 0.9], [0.0, 0.0, 0.0, -1.0], 0.1, &device));
        assert!((flipped - perfect).abs() < 1e-4);
        // 1 cm off in position costs what the calibration says, and nothing else changes.
        let off = score(prediction([0.31, -0.5, 0.9], [0.0, 0.0, 0.0, 1.0], 0.1, &device));
        assert!(
            (off - (2.0 * error_score(0.0) + error_score(0.01))).abs() < 1e-3,
            "{off}"
        );
        let far = score(prediction([0.6, -0.5, 0.9], [0.0, 1.0, 0.0, 0.0], -0.1, &device));
        assert!(far < 1.2, "{far}");
    }

    fn cloud(seed: u64) -> PointCloud {
        let mut rng = Rng::seed_from_u64(seed);
        let mut c = PointCloud::new();
        for _ in 0..200 {
            let p = [
                rng.uniform_f32(-0.2, 0.2),
                rng.uniform_f32(-0.2, 0.2),
                rng.uniform_f32(0.0, 0.1),
            ];
            c.push(p, [rng.below(256) as u8, 90, 90], PointKind::Current)
                .unwrap();
        }
        c
    }

    #[test]
    fn critic_learns_to_predict_a_score_and_its_uncertainty() {
        let device = test_device().autodiff();
        device.seed(5);
        let mut critic = CriticConfig::new().init(&device);
        let mut optimiser = AdamConfig::new().init();
        let clouds = [cloud(1), cloud(2)];
        let batch = CloudBatch::new(&[&clouds[0], &clouds[1]], &SamplingPlan::default(), 3, &device).unwrap();
        let gripper = Tensor::<2>::zeros([2, 1], &device);
        let target = Tensor::<2>::from_data(TensorData::new(vec![2.5f32, 0.4], [2, 1]), &device);
        let mut first = None;
        let mut last = 0.0;
        for _ in 0..150 {
            let out = critic.forward(&batch, gripper.clone());
            let loss = out.loss(target.clone(), CriticLossWeights::SANER);
            last = loss.score.clone().into_scalar::<f32>();
            first.get_or_insert(last);
            let grads = GradientsParams::from_grads(loss.total.backward(), &critic);
            critic = optimiser.step(1e-3, critic, grads);
        }
        let first = first.unwrap_or(f32::NAN);
        assert!(last < 0.1 * first && last < 0.1, "score L1 {first} -> {last}");
        let out = critic
            .valid()
            .forward(&batch, Tensor::zeros([2, 1], &test_device()));
        let unc: Vec<f32> = out.uncertainty.into_data().try_to_vec().unwrap();
        assert!(
            unc.iter().all(|u| u.abs() < 0.2),
            "a well-fit critic is sure of itself: {unc:?}"
        );
    }
}
