//! The message stage of a set abstraction whose MLP has three layers: every centre's sum over
//! its real neighbours of `relu(norm2(relu(norm1(m)) · W2))`, `m` being the first layer's
//! output for the message.
//!
//! The first layer is linear in `[features_j, p_j - p_c]`, so its output for a message is
//! `a[j] - bc[c]` with `a = [features, positions] · W1` per point and `bc = p_c · W1_p` per
//! centre: the layer runs once per point instead of once per message, 16 times fewer rows at
//! the paper's SA1. Its bias, and the second layer's, are the same for every message of a
//! sample, so the instance norm after each cancels them exactly; they are left out. The last
//! layer is linear too and the aggregation additive, so the caller applies it to this sum.
//!
//! Two implementations compute the same function: on a CPU device a fused host kernel with
//! its own backward pass ([`kernel`], through a burn backend extension), and on any other
//! device (wgpu, CUDA) the same algebra in burn's tensor operations, which a GPU runs well as
//! it is.

mod extension;
mod kernel;

pub use crate::sampling::NeighbourhoodPlan;

use super::masked_instance_norm::masked_instance_norm;
use burn::backend::DispatchDevice;
use burn::prelude::*;
use burn::tensor::activation::relu;
use extension::{MessageSumBackend, SharedPlan};
use std::sync::Arc;

/// Which implementation [`message_sum`] takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageSumPath {
    /// The fused host kernel (flex and ndarray, the compiled widths).
    Fused,
    /// burn's tensor operations (GPUs, and any width the kernel is not compiled for).
    Composed,
}

impl MessageSumPath {
    /// The path for tensors on `device` with these widths.
    pub fn choose(device: &Device, hidden: usize, output: usize) -> Self {
        let cpu = matches!(
            device.clone().inner().as_dispatch(),
            DispatchDevice::Flex(_) | DispatchDevice::NdArray(_)
        );
        if cpu && kernel::supported(hidden, output) {
            Self::Fused
        } else {
            Self::Composed
        }
    }
}

/// Every centre's `Σ_j relu(norm2(relu(norm1(a[j] - bc[c])) · weight))` over its real
/// neighbours j (`plan`), each norm over all messages of the centre's sample, without affine
/// parameters; zero at padded centres.
///
/// # Shapes
/// - `point_terms` (a): `[batch * points, hidden]`
/// - `centre_terms` (bc): `[batch * centres, hidden]`
/// - `weight`: `[hidden, output]`
/// - output: `[batch * centres, output]`
pub fn message_sum(
    point_terms: Tensor<2>,
    centre_terms: Tensor<2>,
    weight: Tensor<2>,
    plan: &Arc<NeighbourhoodPlan>,
) -> Tensor<2> {
    let [hidden, output] = weight.dims();
    // The kernel computes in f32; a device set to another float type takes the composed path.
    let path = if point_terms.dtype() == burn::tensor::DType::F32 {
        MessageSumPath::choose(&point_terms.device(), hidden, output)
    } else {
        MessageSumPath::Composed
    };
    match path {
        MessageSumPath::Fused => {
            Tensor::from_dispatch(<burn::backend::Dispatch as MessageSumBackend>::message_sum(
                point_terms.into_dispatch(),
                centre_terms.into_dispatch(),
                weight.into_dispatch(),
                SharedPlan(plan.clone()),
            ))
        }
        MessageSumPath::Composed => composed(point_terms, centre_terms, weight, plan),
    }
}

/// How the composed path reads each message's row of the point terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowGather {
    /// `select` on the rows: the cheapest on a CPU.
    Select,
    /// `gather` with the index spread over the channels. A tracked select's backward walks
    /// each channel's rows one at a time on a GPU; a gather's is a scatter-add, which CUDA runs
    /// with atomics.
    Gather,
}

impl RowGather {
    pub fn for_device(device: &Device) -> Self {
        if matches!(
            device.clone().inner().as_dispatch(),
            DispatchDevice::Flex(_) | DispatchDevice::NdArray(_)
        ) {
            Self::Select
        } else {
            Self::Gather
        }
    }
}

/// [`message_sum`] in burn's tensor operations: the messages padded to the most hits any
/// centre has, the padding masked out of both norms and the sum.
pub fn composed(
    point_terms: Tensor<2>,
    centre_terms: Tensor<2>,
    weight: Tensor<2>,
    plan: &NeighbourhoodPlan,
) -> Tensor<2> {
    let rows = RowGather::for_device(&point_terms.device());
    composed_with(point_terms, centre_terms, weight, plan, rows)
}

/// [`composed`] with the row reads chosen.
pub fn composed_with(
    point_terms: Tensor<2>,
    centre_terms: Tensor<2>,
    weight: Tensor<2>,
    plan: &NeighbourhoodPlan,
    row_gather: RowGather,
) -> Tensor<2> {
    let device = point_terms.device();
    let [_, hidden] = point_terms.dims();
    let [_, output] = weight.dims();
    let rows = plan.centre_rows();
    let (batch, centres) = (plan.batch(), plan.centres_per_sample());
    let k = (0..rows)
        .map(|r| plan.centre_messages(r).len())
        .max()
        .unwrap_or(0)
        .max(1);
    let (indices, mask) = plan.padded(k);
    let mask = Tensor::<3>::from_data(TensorData::new(mask, [batch, centres * k, 1]), &device);
    let gathered = match row_gather {
        RowGather::Select => {
            let indices = Tensor::<1, Int>::from_data(TensorData::new(indices, [rows * k]), &device);
            point_terms.select(0, indices)
        }
        RowGather::Gather => {
            let indices = Tensor::<2, Int>::from_data(TensorData::new(indices, [rows * k, 1]), &device)
                .expand([rows * k, hidden]);
            point_terms.gather(0, indices)
        }
    };
    let messages = gathered.reshape([rows, k, hidden]) - centre_terms.reshape([rows, 1, hidden]);
    let first = relu(masked_instance_norm(
        messages.reshape([batch, centres * k, hidden]),
        mask.clone(),
    ));
    let second = first.reshape([rows * k, hidden]).matmul(weight);
    let second = relu(masked_instance_norm(
        second.reshape([batch, centres * k, output]),
        mask,
    ));
    second
        .reshape([rows, k, output])
        .sum_dim(1)
        .reshape([rows, output])
}

#[cfg(test)]
mod tests;
