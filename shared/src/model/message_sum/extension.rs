//! The fused message stage as a burn operation with its own backward pass, on burn's two CPU
//! backends (flex, ndarray). The tensors' values are read on the host, where
//! [`super::kernel`] computes; GPU devices never reach this (see [`super::message_sum`]).

// ndarray is deprecated in burn 0.22 but is the backend CI tests on; the extension macro's
// generated dispatch names it outside any item an attribute could reach.
#![allow(deprecated)]

use super::kernel::{self, Inputs, Saved};
use crate::sampling::NeighbourhoodPlan;
use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, Flex, NdArray, TensorMetadata, backend_extension};
use burn::tensor::TensorData;
use std::sync::Arc;

/// The plan, shared between the forward pass and the backward pass that follows it.
#[derive(Debug, Clone)]
pub struct SharedPlan(pub Arc<NeighbourhoodPlan>);

#[backend_extension(Flex, NdArray, Autodiff)]
pub trait MessageSumBackend: Backend {
    /// See [`super::message_sum`]: `point_terms` `[input rows, hidden]`, `centre_terms`
    /// `[centre rows, hidden]`, `weight` `[hidden, output]`, result `[centre rows, output]`.
    fn message_sum(
        point_terms: FloatTensor<Self>,
        centre_terms: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        plan: SharedPlan,
    ) -> FloatTensor<Self>;
}

/// Wait for a CPU backend's read-back, which is ready at once.
fn block_on<F: std::future::Future>(future: F) -> F::Output {
    let mut future = std::pin::pin!(future);
    let mut context = std::task::Context::from_waker(std::task::Waker::noop());
    loop {
        if let std::task::Poll::Ready(value) = future.as_mut().poll(&mut context) {
            return value;
        }
        std::thread::yield_now();
    }
}

/// A tensor's values as f32 on the host.
fn host<B: Backend>(tensor: FloatTensor<B>) -> Vec<f32> {
    let data = block_on(B::float_into_data(tensor))
        .unwrap_or_else(|e| panic!("a CPU tensor could not be read: {e:?}"));
    match data.convert::<f32>().try_into_vec::<f32>() {
        Ok(values) => values,
        Err(e) => panic!("a CPU tensor's values could not be read as f32: {e:?}"),
    }
}

fn width<T: TensorMetadata>(tensor: &T) -> usize {
    let shape = tensor.shape();
    shape[shape.num_dims() - 1]
}

fn concrete<B: Backend>(
    point_terms: FloatTensor<B>,
    centre_terms: FloatTensor<B>,
    weight: FloatTensor<B>,
    plan: &NeighbourhoodPlan,
) -> FloatTensor<B> {
    let device = point_terms.device();
    let (hidden, output) = (width(&point_terms), width(&weight));
    let (a, bc, w2) = (host::<B>(point_terms), host::<B>(centre_terms), host::<B>(weight));
    let inputs = Inputs {
        a: &a,
        bc: &bc,
        w2: &w2,
        hidden,
        output,
        plan,
    };
    let (y, _) = kernel::forward(inputs, false);
    B::float_from_data(TensorData::new(y, [plan.centre_rows(), output]), &device)
}

impl MessageSumBackend for Flex {
    fn message_sum(
        point_terms: FloatTensor<Self>,
        centre_terms: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        plan: SharedPlan,
    ) -> FloatTensor<Self> {
        concrete::<Self>(point_terms, centre_terms, weight, &plan.0)
    }
}

impl MessageSumBackend for NdArray {
    fn message_sum(
        point_terms: FloatTensor<Self>,
        centre_terms: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        plan: SharedPlan,
    ) -> FloatTensor<Self> {
        concrete::<Self>(point_terms, centre_terms, weight, &plan.0)
    }
}

/// What the backward pass needs: the inputs' values and the forward pass's store.
#[derive(Debug, Clone)]
struct ForwardState {
    a: Vec<f32>,
    bc: Vec<f32>,
    w2: Vec<f32>,
    hidden: usize,
    output: usize,
    plan: Arc<NeighbourhoodPlan>,
    saved: Saved,
}

#[derive(Debug)]
struct MessageSumBackward;

impl<B: Backend> Backward<B, 3> for MessageSumBackward {
    // Shared, so that the graph's bookkeeping clones a pointer, not the store.
    type State = Arc<ForwardState>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [point_node, centre_node, weight_node] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let device = grad.device();
        let dy = host::<B>(grad);
        let state = Arc::try_unwrap(ops.state).unwrap_or_else(|shared| (*shared).clone());
        let (hidden, output) = (state.hidden, state.output);
        let plan = state.plan;
        let inputs = Inputs {
            a: &state.a,
            bc: &state.bc,
            w2: &state.w2,
            hidden,
            output,
            plan: &plan,
        };
        let (da, dbc, dw2) = kernel::backward(inputs, state.saved, &dy);
        let tensor = |values: Vec<f32>, rows: usize, width: usize| {
            B::float_from_data(TensorData::new(values, [rows, width]), &device)
        };
        if let Some(node) = point_node {
            grads.register::<B>(node.id, tensor(da, plan.input_rows(), hidden));
        }
        if let Some(node) = centre_node {
            grads.register::<B>(node.id, tensor(dbc, plan.centre_rows(), hidden));
        }
        if let Some(node) = weight_node {
            grads.register::<B>(node.id, tensor(dw2, hidden, output));
        }
    }
}

impl<B: Backend + MessageSumBackend, C: CheckpointStrategy> MessageSumBackend for Autodiff<B, C> {
    fn message_sum(
        point_terms: FloatTensor<Self>,
        centre_terms: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        plan: SharedPlan,
    ) -> FloatTensor<Self> {
        match MessageSumBackward
            .prepare::<C>([point_terms.node(), centre_terms.node(), weight.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let device = point_terms.primitive().device();
                let (hidden, output) = (width(point_terms.primitive()), width(weight.primitive()));
                let a = host::<B>(point_terms.into_primitive());
                let bc = host::<B>(centre_terms.into_primitive());
                let w2 = host::<B>(weight.into_primitive());
                let inputs = Inputs {
                    a: &a,
                    bc: &bc,
                    w2: &w2,
                    hidden,
                    output,
                    plan: &plan.0,
                };
                let (y, saved) = kernel::forward(inputs, true);
                let out = B::float_from_data(TensorData::new(y, [plan.0.centre_rows(), output]), &device);
                let state = ForwardState {
                    a,
                    bc,
                    w2,
                    hidden,
                    output,
                    plan: plan.0,
                    saved: saved.unwrap_or_else(|| unreachable!("kept on request")),
                };
                prep.finish(Arc::new(state), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::message_sum(
                point_terms.into_primitive(),
                centre_terms.into_primitive(),
                weight.into_primitive(),
                plan,
            )),
        }
    }
}
