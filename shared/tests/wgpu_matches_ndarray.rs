//! The GPU code path, on this machine: ABIP on wgpu (here Mesa's software Vulkan, lavapipe,
//! which the set-up script installs) computes what it computes on ndarray, forward and
//! through one training step.
//!
//! This is the same model code the agent runs on a real GPU; only the kernels' executor
//! differs. If no Vulkan adapter exists the test fails with wgpu's error: a GPU path that
//! silently stops being tested is worse than a red build.

// Test helpers fail the test on any error; the lint is for library code.
#![allow(clippy::unwrap_used)]

use burn::module::Module;
use burn::optim::{GradientsParams, SgdConfig};
use burn::prelude::*;
use saner_shared::cloud::{EndEffectorPrism, PointCloud, PointKind};
use saner_shared::geometry::Pose;
use saner_shared::model::batch::{CloudBatch, SamplingPlan};
use saner_shared::model::{
    Abip, AbipConfig, AbipInput, AbipLossWeights, AbipOutput, AbipTarget, AbipVariant,
};
use saner_shared::rng::Rng;
use std::f32::consts::FRAC_1_SQRT_2;

#[allow(deprecated)]
fn ndarray() -> Device {
    Device::ndarray()
}

fn cloud(seed: u64) -> PointCloud {
    let mut rng = Rng::seed_from_u64(seed);
    let mut cloud = PointCloud::new();
    for i in 0..220 {
        let p = [
            rng.uniform_f32(-0.2, 0.2),
            rng.uniform_f32(-0.2, 0.2),
            rng.uniform_f32(0.0, 0.1),
        ];
        let color = if i % 5 == 0 {
            [200, 40, 40]
        } else {
            [100, 100, 100]
        };
        cloud.push(p, color, PointKind::Current).unwrap();
    }
    cloud
}

fn input(device: &Device) -> (AbipInput, AbipTarget) {
    let prism = EndEffectorPrism::default();
    let ee = Pose::translation(0.0, 0.0, 0.3);
    let mrp = [cloud(1), cloud(2)];
    let action: Vec<PointCloud> = mrp.iter().map(|c| prism.replace(c, &ee, 0.1).unwrap()).collect();
    let plan = SamplingPlan::default();
    let rows = |v: Vec<f32>, w: usize| Tensor::<2>::from_data(TensorData::new(v, [2, w]), device);
    (
        AbipInput {
            mrp: CloudBatch::new(&[&mrp[0], &mrp[1]], &plan, 3, device).unwrap(),
            action: CloudBatch::new(&[&action[0], &action[1]], &plan, 4, device).unwrap(),
            gripper: rows(vec![0.1, -0.05], 1),
        },
        AbipTarget {
            position: rows(vec![0.05, 0.0, 0.1, -0.05, 0.02, 0.12], 3),
            quaternion: rows(
                vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, FRAC_1_SQRT_2, FRAC_1_SQRT_2],
                4,
            ),
            gripper: rows(vec![0.15, -0.1], 1),
            completion: rows(vec![0.5, 1.0], 1),
        },
    )
}

fn values(t: Tensor<2>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

/// Named outputs of one forward pass.
type Outputs = Vec<(&'static str, Vec<f32>)>;

fn outputs(out: &AbipOutput) -> Outputs {
    vec![
        ("action", values(out.action())),
        ("mrp", values(out.mrp.clone())),
        ("action attention", values(out.action_stream.attention.clone())),
        (
            "mrp attention",
            values(out.mrp_stream.as_ref().map(|m| m.attention.clone()).unwrap()),
        ),
    ]
}

/// Outputs agree to 1e-4 absolute plus 1e-3 relative: f32 kernels that sum in another
/// order (a GPU reduction tree against a CPU loop) differ by a few ulps per operation, and
/// three set-abstraction layers and a softmax compound that to about 1e-5 here.
fn assert_close(what: &str, cpu: &[(&str, Vec<f32>)], gpu: &[(&str, Vec<f32>)]) {
    for ((name, a), (_, b)) in cpu.iter().zip(gpu) {
        assert_eq!(a.len(), b.len(), "{what} {name}");
        let worst = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs() / (1e-4 + 1e-3 * x.abs()))
            .fold(0.0f32, f32::max);
        assert!(
            worst <= 1.0,
            "{what} {name}: worst error {worst:.2} of the tolerance"
        );
    }
}

/// The paper's loss terms with its single-task ratios but without the 1e5 actor cost, so that
/// plain SGD at a readable learning rate takes a step of a sensible size.
const WEIGHTS: AbipLossWeights = AbipLossWeights {
    actor: 1.0,
    mrp_locality: 1e-3,
    action_locality: 1e-4,
    offset: 1e-3,
};

/// One SGD step from the same weights on `device`, returning the outputs before and after.
///
/// SGD, not Adam: Adam's first step moves every parameter by the learning rate times the sign
/// of its gradient, so a parameter whose true gradient is zero moves by a full step in
/// whichever direction round-off points, and two correct backends disagree at full size. An
/// SGD step is linear in the gradients, so the comparison checks the backward pass itself.
fn forward_and_step(model: Abip, device: &Device) -> (Outputs, f32, Outputs) {
    let (input, target) = input(device);
    let out = model.forward(&input);
    let before = outputs(&out);
    let loss = out.loss(&target, WEIGHTS).total;
    let loss_value = loss.clone().into_scalar::<f32>();
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    let model = SgdConfig::new().init().step(0.05, model, grads);
    let after = outputs(&model.forward(&input));
    (before, loss_value, after)
}

#[test]
fn abip_on_wgpu_matches_ndarray_forward_and_after_a_training_step() {
    let (wgpu, setup) = Device::wgpu_options()
        .init_with_setup()
        .unwrap_or_else(|e| panic!("wgpu found no adapter (is mesa-vulkan-drivers installed?): {e}"));
    let info = setup.adapter.get_info();
    eprintln!(
        "wgpu adapter: {} ({:?}, {:?})",
        info.name, info.device_type, info.backend
    );

    let cpu = ndarray().autodiff();
    cpu.seed(11);
    let model = AbipConfig::new().init(AbipVariant::Full, &cpu);
    // The same weights on the GPU, as leaves of its own graph (`to_device` would keep them
    // leaves of the CPU graph, and the GPU step would get no gradients).
    let gpu = wgpu.autodiff();
    let on_gpu = model.clone().fork(&gpu);
    let (cpu_before, cpu_loss, cpu_after) = forward_and_step(model, &cpu);
    let (gpu_before, gpu_loss, gpu_after) = forward_and_step(on_gpu, &gpu);
    assert_close("forward", &cpu_before, &gpu_before);
    assert!(
        (cpu_loss - gpu_loss).abs() <= 1e-3 * cpu_loss.abs(),
        "loss {cpu_loss} on ndarray, {gpu_loss} on wgpu"
    );
    assert_close("after one SGD step", &cpu_after, &gpu_after);
    // The step moved the action by far more than the tolerance, or agreeing after it would
    // prove nothing.
    let moved = cpu_before[0]
        .1
        .iter()
        .zip(&cpu_after[0].1)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(moved > 1e-2, "the step moved the action by only {moved}");
}
