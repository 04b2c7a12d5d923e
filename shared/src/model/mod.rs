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
mod masked_instance_norm;
mod set_abstraction;
mod shared_mlp;
mod training;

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
pub use masked_instance_norm::masked_instance_norm;
pub use set_abstraction::{SetAbstraction, SetAbstractionConfig, SetAbstractionIndices};
pub use shared_mlp::{SharedMlp, SharedMlpConfig};
pub use training::{BatchError, PolicyTrainer, StepLosses, TrainingBatch};

/// The device the unit tests run on: ndarray, the backend the project's CI names (burn 0.22
/// deprecates it in favour of flex, so the one allowance lives here).
#[cfg(test)]
#[allow(deprecated)]
pub(crate) fn test_device() -> burn::prelude::Device {
    burn::prelude::Device::ndarray()
}
