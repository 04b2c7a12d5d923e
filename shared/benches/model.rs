//! ABIP at the paper's size and a quick one on flex, the CPU backend the agent trains on: one
//! training step (forward, backward, Adam) and one inference at batch 4, each timed with the
//! host-side sampling (FPS, radius queries, padding) inside, as a training step runs, and
//! without it; the peak resident set of the paper-size step; and a matmul, for the rate the
//! machine attains.
//!
//! `cargo bench --profile dev --workspace --bench model`. A batch holds four different
//! synthetic kitchens, each cloud a little smaller than the one before (so points, centres
//! and neighbourhoods are padded): 6,000 current + 800 context points for the paper's size
//! (the action stream adds its end-effector lattice), 1,300 + 200 for the quick one.

use burn::optim::GradientsParams;
use burn::prelude::*;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{AbipConfig, AbipLossWeights, AbipVariant, PreparedFrames};
use saner_shared::workload::{kitchen_streams, prepared_frames, training_batch};
use std::time::Duration;

/// This process's resident set, now and at its high-water mark since the last reset, in MiB
/// (Linux: `/proc/self/status`).
fn resident_mib() -> Option<(f64, f64)> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
            .map(|kib| kib / 1024.0)
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

/// Run `f` once and report the process's peak resident set during it, and how far that peak
/// rose above the resident set before it. Writing 5 to `clear_refs` resets the high-water
/// mark, so earlier cases do not count.
fn report_peak(what: &str, f: impl FnOnce()) {
    let reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();
    let before = resident_mib();
    f();
    match (reset, before, resident_mib()) {
        (true, Some((rss, _)), Some((_, peak))) => {
            eprintln!(
                "peak resident set, {what}: {peak:.0} MiB ({:+.0} MiB over the {rss:.0} MiB before)",
                peak - rss
            )
        }
        _ => eprintln!("peak resident set, {what}: not measurable on this system"),
    }
}

fn frames(current: usize, context: usize) -> PreparedFrames {
    prepared_frames(kitchen_streams(current, context, 4, 7).expect("the kitchen is in view"))
}

fn abip(c: &mut Criterion) {
    let plan = SamplingPlan::default();
    let mut group = c.benchmark_group("abip_flex_batch4");
    group.sample_size(10).measurement_time(Duration::from_secs(20));
    for (label, current, context) in [("6000+800 points", 6000, 800), ("1500 points", 1300, 200)] {
        let frames = frames(current, context);
        let mut seed = 0u64;
        let mut next_seed = move || {
            seed += 1;
            seed
        };

        let device = Device::flex();
        device.seed(1);
        let model = AbipConfig::new().init(AbipVariant::Full, &device);
        let fixed = training_batch(&frames, &plan, 1, &device).expect("batch");
        group.bench_function(BenchmarkId::new("inference, sampling outside", label), |b| {
            b.iter(|| model.forward(&fixed.input).action().into_data())
        });
        group.bench_function(BenchmarkId::new("inference, sampling included", label), |b| {
            b.iter(|| {
                let batch = training_batch(&frames, &plan, next_seed(), &device).expect("batch");
                model.forward(&batch.input).action().into_data()
            })
        });

        let device = Device::flex().autodiff();
        device.seed(1);
        let mut model = Some(AbipConfig::new().init(AbipVariant::Full, &device));
        let mut optimiser = saner_shared::model::adam().init();
        let fixed = training_batch(&frames, &plan, 1, &device).expect("batch");
        let mut step = |batch: &saner_shared::model::TrainingBatch| {
            let m = model.take().expect("model");
            let loss = m
                .forward(&batch.input)
                .loss(&batch.target, AbipLossWeights::SINGLE_TASK);
            let grads = GradientsParams::from_grads(loss.total.backward(), &m);
            model = Some(optimiser.step(3e-4, m, grads));
        };
        // The first step allocates Adam's moments; the peak of a later one is the steady state.
        step(&fixed);
        report_peak(
            &format!("flex training step at {label}, sampling included"),
            || {
                let batch = training_batch(&frames, &plan, next_seed(), &device).expect("batch");
                step(&batch)
            },
        );
        group.bench_function(BenchmarkId::new("train step, sampling outside", label), |b| {
            b.iter(|| step(&fixed))
        });
        group.bench_function(BenchmarkId::new("train step, sampling included", label), |b| {
            b.iter(|| {
                let batch = training_batch(&frames, &plan, next_seed(), &device).expect("batch");
                step(&batch)
            })
        });
    }
    group.finish();
}

/// Two matmuls of 1.07 GFLOP, for the rate the machine attains: one of the shape the old
/// set-abstraction MLPs ran ([messages, 64] x [64, 128], a 32 MiB result read back, so it is
/// partly memory-bound), and a compute-bound one ([2048, 512] x [512, 512], 4 MiB out).
fn matmul_peak(c: &mut Criterion) {
    let device = Device::flex();
    let mut group = c.benchmark_group("matmul_flex");
    group.sample_size(20);
    for (label, [m, k, n]) in [
        ("65536x64 by 64x128 (1.07 GFLOP)", [65_536, 64, 128]),
        ("2048x512 by 512x512 (1.07 GFLOP)", [2048, 512, 512]),
    ] {
        let a = Tensor::<2>::random([m, k], burn::tensor::Distribution::Default, &device);
        let b = Tensor::<2>::random([k, n], burn::tensor::Distribution::Default, &device);
        group.bench_function(label, |bench| {
            bench.iter(|| a.clone().matmul(b.clone()).into_data())
        });
    }
    group.finish();
}

criterion_group!(benches, abip, matmul_peak);
criterion_main!(benches);
