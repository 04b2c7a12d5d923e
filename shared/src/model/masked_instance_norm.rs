use burn::prelude::*;

/// Instance normalisation without affine parameters over the valid entries of each sample,
/// channels last: PyG's `InstanceNorm(affine=False, track_running_stats=False)` as the
/// original A-PointNet used it (biased variance, epsilon 1e-5), with padding excluded from the
/// statistics and zeroed in the output, so a padded sample normalises exactly as it would
/// alone.
///
/// `burn::nn::InstanceNorm` wants channels first and has no mask; permuting around it cost a
/// third more per training step in burn 0.22 on a CPU.
///
/// # Shapes
/// - `x`: `[batch, entries, channels]`
/// - `mask`: `[batch, entries, 1]`, 1 for a real entry and 0 for padding
/// - output: `[batch, entries, channels]`
pub fn masked_instance_norm(x: Tensor<3>, mask: Tensor<3>) -> Tensor<3> {
    const EPSILON: f64 = 1e-5;
    let count = mask.clone().sum_dim(1).clamp_min(1.0);
    let mean = (x.clone() * mask.clone()).sum_dim(1) / count.clone();
    let centred = (x - mean) * mask.clone();
    let variance = (centred.clone() * centred.clone()).sum_dim(1) / count;
    centred / (variance + EPSILON).sqrt() * mask
}
