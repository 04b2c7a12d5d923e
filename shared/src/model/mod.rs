//! The networks, in burn: one model code for every backend (flex on a CPU, wgpu on a GPU).
//!
//! Index work (furthest point sampling, radius queries) runs on the host in
//! [`crate::sampling`]; [`batch::CloudBatch`] turns its results into index tensors, and the
//! layers gather with them, so gradients flow through the gathers but not the sampling.

mod a_pointnet;
mod abip;
mod act;
pub mod batch;
mod critic;
mod locality_ramp;
mod masked_instance_norm;
pub mod message_sum;
mod set_abstraction;
mod shared_mlp;
mod training;
mod weight_average;

pub use a_pointnet::{APointNet, APointNetConfig, APointNetIndices, APointNetOutput};
pub use abip::{
    Abip, AbipConfig, AbipInput, AbipLoss, AbipLossWeights, AbipOutput, AbipTarget, AbipVariant,
    locality_loss,
};
pub use act::{Decision, act};
pub use critic::{
    Critic, CriticConfig, CriticLoss, CriticLossWeights, CriticOutput, SCORE_A, SCORE_B, SCORE_BETA,
    error_score, target_score,
};
pub use locality_ramp::LocalityRamp;
pub use masked_instance_norm::masked_instance_norm;
pub use set_abstraction::{SetAbstraction, SetAbstractionConfig, SetAbstractionIndices};
pub use shared_mlp::{SharedMlp, SharedMlpConfig};
pub use training::{
    ADAM_EPSILON, BatchError, CriticStepLosses, CriticTrainer, PolicyTrainer, PreparedFrames, StepLosses,
    TrainingBatch, adam,
};
pub use weight_average::WeightAverage;

/// `model` with every float parameter redrawn from a generator seeded with `seed`: uniform in
/// ±1/√fan-in (fan-in = the first dimension, the input width of burn's `[in, out]` weights),
/// which is Kaiming's uniform init with burn's default gain. The same seed gives the same
/// weights on every backend and whatever else the process draws.
pub fn reseed_weights<M: burn::module::Module>(model: M, seed: u64) -> M {
    struct Reseed(crate::rng::Rng);
    impl burn::module::ModuleMapper for Reseed {
        fn map_float<const D: usize>(
            &mut self,
            param: burn::module::Param<burn::prelude::Tensor<D>>,
        ) -> burn::module::Param<burn::prelude::Tensor<D>> {
            use burn::prelude::*;
            let rng = &mut self.0;
            param.map(|t| {
                let dims = t.dims();
                let bound = 1.0 / (dims[0].max(1) as f32).sqrt();
                let n: usize = dims.iter().product();
                let values: Vec<f32> = (0..n).map(|_| rng.uniform_f32(-bound, bound)).collect();
                Tensor::<D>::from_data(TensorData::new(values, dims), &t.device()).require_grad()
            })
        }
    }
    model.map(&mut Reseed(crate::rng::Rng::seed_from_u64(seed)))
}

/// The device the unit tests run on: ndarray, the backend the project's CI names (burn 0.22
/// deprecates it in favour of flex, so the one allowance lives here).
#[cfg(test)]
#[allow(deprecated)]
pub(crate) fn test_device() -> burn::prelude::Device {
    burn::prelude::Device::ndarray()
}
