//! The optimised networks compute what the plain ones compute: one ABIP training step's loss
//! and every parameter's gradient, and one SANER critic step's, from the optimised set
//! abstractions in f32 (the fused kernel, on flex) against the straightforward
//! reference implementation (`into_reference`: every message built, the whole MLP run on it)
//! in f64, on the same weights and inputs, within 1e-4 relative.
//!
//! The reference runs in f64 because in f32 it is itself the less accurate of the two: its
//! instance norms' backward subtracts means over 100,000 messages in f32, which leaves errors
//! near 1e-3 relative in the first two layers' weight gradients, where the fused kernel keeps
//! its statistics in f64. This is its own test binary because it sets the ndarray device's
//! float type for the whole process.

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use burn::tensor::{DeviceConfig, FloatDType, Gradients};
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{
    AbipConfig, AbipLossWeights, AbipVariant, CriticConfig, CriticLossWeights, reseed_weights, target_score,
};
use saner_shared::workload::{kitchen_streams, prepared_frames, training_batch};

/// Every float parameter's gradient, in the module's visiting order (`None` where the
/// parameter took no part in the loss).
struct Collect<'a> {
    grads: &'a Gradients,
    out: Vec<Option<Vec<f64>>>,
}

impl ModuleVisitor for Collect<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.out.push(param.val().grad(self.grads).map(|g| {
            g.into_data()
                .convert::<f64>()
                .try_to_vec::<f64>()
                .expect("f64 values")
        }));
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// `||a - b|| / ||b||`.
fn relative(a: &[f64], b: &[f64]) -> f64 {
    let diff: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    norm(&diff) / norm(b).max(1e-300)
}

/// Compare gradient lists. A parameter whose true gradient is negligible (the biases the
/// instance norms cancel, whose reference gradient is rounding noise, and which the optimised
/// layer leaves out) must be negligible in the optimised one too.
fn assert_gradients_match(what: &str, fast: &[Option<Vec<f64>>], truth: &[Option<Vec<f64>>]) {
    assert_eq!(fast.len(), truth.len());
    let scale = truth.iter().flatten().map(|g| norm(g)).fold(0.0, f64::max);
    let mut compared = 0;
    for (i, (f, t)) in fast.iter().zip(truth).enumerate() {
        let t = t.as_deref().unwrap_or(&[]);
        let f = f.as_deref();
        if norm(t) <= 1e-7 * scale {
            let f_norm = f.map_or(0.0, norm);
            assert!(
                f_norm <= 1e-5 * scale,
                "{what}: parameter {i} should have no gradient, has {f_norm}"
            );
            continue;
        }
        let f = f.unwrap_or_else(|| panic!("{what}: parameter {i} got no gradient"));
        let r = relative(f, t);
        assert!(
            r < 1e-4,
            "{what}: parameter {i}'s gradient is {r} relative from the reference's"
        );
        compared += 1;
    }
    assert!(compared > 10, "{what}: only {compared} gradients compared");
}

fn f64_device() -> Device {
    #[allow(deprecated)]
    let mut device = Device::ndarray();
    device
        .configure(DeviceConfig::default().float_dtype(FloatDType::F64))
        .expect("no ndarray tensor exists yet in this process");
    device
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_data()
        .convert::<f64>()
        .try_to_vec::<f64>()
        .expect("a value")[0]
}

/// The ABIP's step: the loss terms and the gradients.
fn abip_step(base: &Device, reference: bool) -> (Vec<f64>, Vec<Option<Vec<f64>>>) {
    let device = base.clone().autodiff();
    let model = reseed_weights(AbipConfig::new().init(AbipVariant::Full, &device), 21);
    let model = if reference { model.into_reference() } else { model };
    // Two kitchens of different sizes: the batch pads points, centres and neighbourhoods.
    let frames = prepared_frames(kitchen_streams(1200, 160, 2, 3).expect("the kitchen"));
    let batch = training_batch(&frames, &SamplingPlan::default(), 5, &device).expect("a batch");
    let loss = model
        .forward(&batch.input)
        .loss(&batch.target, AbipLossWeights::SINGLE_TASK);
    let grads = loss.total.backward();
    let terms = [
        &loss.total,
        &loss.position,
        &loss.rotation,
        &loss.gripper,
        &loss.mrp_locality,
        &loss.action_locality,
        &loss.offset,
    ]
    .map(|t| scalar(t.clone()))
    .to_vec();
    let mut collect = Collect {
        grads: &grads,
        out: Vec::new(),
    };
    model.visit(&mut collect);
    (terms, collect.out)
}

/// A SANER critic's step towards the target score of a policy's prediction.
fn critic_step(base: &Device, reference: bool) -> (f64, Vec<Option<Vec<f64>>>) {
    let device = base.clone().autodiff();
    let critic = reseed_weights(CriticConfig::new().init(&device), 22);
    let critic = if reference {
        critic.into_reference()
    } else {
        critic
    };
    let policy = reseed_weights(AbipConfig::new().init(AbipVariant::Full, &device), 23);
    let policy = if reference {
        policy.into_reference()
    } else {
        policy
    };
    let frames = prepared_frames(kitchen_streams(1000, 140, 2, 9).expect("the kitchen"));
    let batch = training_batch(&frames, &SamplingPlan::default(), 6, &device).expect("a batch");
    let target = target_score(&policy.forward(&batch.input), &batch.target);
    let loss = critic
        .forward(&batch.input.action, batch.input.gripper.clone())
        .loss(target, CriticLossWeights::SANER);
    let grads = loss.total.backward();
    let mut collect = Collect {
        grads: &grads,
        out: Vec::new(),
    };
    critic.visit(&mut collect);
    (scalar(loss.total), collect.out)
}

#[test]
fn the_optimised_steps_match_the_reference_in_f64() {
    let truth_device = f64_device();
    let (terms, truth) = abip_step(&truth_device, true);
    let (critic_loss, critic_truth) = critic_step(&truth_device, true);
    // flex only: ndarray is f64 in this process now. Its fused path runs the same host kernel
    // (the unit tests run it on ndarray in f32).
    for base in [Device::flex()] {
        let what = format!("{base:?}");
        let (fast_terms, fast) = abip_step(&base, false);
        for (i, (f, t)) in fast_terms.iter().zip(&terms).enumerate() {
            assert!(
                (f - t).abs() <= 1e-4 * t.abs().max(1e-6),
                "{what}: loss term {i}: {f} against {t}"
            );
        }
        assert_gradients_match(&format!("ABIP on {what}"), &fast, &truth);

        let (fast_loss, fast) = critic_step(&base, false);
        assert!(
            (fast_loss - critic_loss).abs() <= 1e-4 * critic_loss.abs(),
            "{what}: critic loss"
        );
        assert_gradients_match(&format!("critic on {what}"), &fast, &critic_truth);
    }
}
