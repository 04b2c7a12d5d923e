//! ABIP at the paper's sizes on both CPU backends (flex and ndarray): one inference and one
//! training step at batch 4, the memory each one peaks at, plus a matmul per backend to measure
//! the machine's attainable rate.
//!
//! `cargo bench -p saner-shared --bench model`. The clouds are the synthetic kitchen's,
//! subsampled to about 6,000 current + 800 context points (the paper's size) and 1,500 (a
//! quick size). The peak resident set is measured once per case, before criterion's timing,
//! and printed.

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use saner_shared::camera::ImageOrientation;
use saner_shared::cloud::PointCloud;
use saner_shared::model::batch::{CloudBatch, SamplingPlan};
use saner_shared::model::{AbipConfig, AbipInput, AbipLossWeights, AbipTarget, AbipVariant};
use saner_shared::pipeline::CloudPipeline;
use saner_shared::rng::Rng;
use saner_shared::synthetic::{Moment, SyntheticKitchen};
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

#[allow(deprecated)]
fn backends() -> [(&'static str, Device); 2] {
    [("flex", Device::flex()), ("ndarray", Device::ndarray())]
}

/// Keep `n` points of `cloud`, in order, chosen at random.
fn subsample(cloud: &PointCloud, n: usize, rng: &mut Rng) -> PointCloud {
    let mut order: Vec<u32> = (0..cloud.len() as u32).collect();
    for i in 0..n.min(order.len()) {
        let j = i + rng.below((order.len() - i) as u64) as usize;
        order.swap(i, j);
    }
    let mut kept = order[..n.min(order.len())].to_vec();
    kept.sort_unstable();
    cloud.select(&kept)
}

fn step_input(current_points: usize, context_points: usize, device: &Device) -> (AbipInput, AbipTarget) {
    let kitchen = SyntheticKitchen::new(7);
    let context = kitchen.render(Moment::Start, ImageOrientation::RotatedClockwise);
    let current = kitchen.render(Moment::Now, ImageOrientation::RotatedClockwise);
    let pipeline = CloudPipeline::default();
    let mut rng = Rng::seed_from_u64(1);
    let streams = pipeline
        .observation_clouds(&context, &current, &mut rng)
        .expect("the kitchen is in view");
    let sized = |c: &PointCloud, rng: &mut Rng| {
        let [ctx, cur, ee] = c.count_by_kind();
        assert!(
            cur >= current_points && ctx >= context_points,
            "kitchen too small: {ctx} + {cur} + {ee}"
        );
        // Context points come first, then current; the end-effector lattice (action stream)
        // is kept whole at the front.
        let ee_part = c.select(&(0..ee as u32).collect::<Vec<_>>());
        let ctx_part = c.select(&(ee as u32..(ee + ctx) as u32).collect::<Vec<_>>());
        let cur_part = c.select(&((ee + ctx) as u32..c.len() as u32).collect::<Vec<_>>());
        let mut out = ee_part;
        out.extend_from(&subsample(&ctx_part, context_points, rng));
        out.extend_from(&subsample(&cur_part, current_points, rng));
        out
    };
    let mrp = sized(&streams.mrp, &mut rng);
    let action = sized(&streams.action, &mut rng);
    let plan = SamplingPlan::default();
    let batch = |c: &PointCloud, seed| CloudBatch::new(&[c, c, c, c], &plan, seed, device).expect("batch");
    let input = AbipInput {
        mrp: batch(&mrp, 1),
        action: batch(&action, 2),
        gripper: Tensor::zeros([4, 1], device),
    };
    let target = AbipTarget {
        position: Tensor::from_data(TensorData::new([0.1f32, -0.5, 1.0].repeat(4), [4, 3]), device),
        quaternion: Tensor::from_data(TensorData::new([0.0f32, 0.0, 0.0, 1.0].repeat(4), [4, 4]), device),
        gripper: Tensor::zeros([4, 1], device),
        completion: Tensor::zeros([4, 1], device),
    };
    (input, target)
}

fn abip(c: &mut Criterion) {
    for (backend, base) in backends() {
        let mut group = c.benchmark_group(format!("abip_{backend}_batch4"));
        group.sample_size(10).measurement_time(Duration::from_secs(20));
        for (label, current, context) in [("6000+800 points", 6000, 800), ("1500 points", 1300, 200)] {
            let device = base.clone();
            device.seed(1);
            let (input, _) = step_input(current, context, &device);
            let model = AbipConfig::new().init(AbipVariant::Full, &device);
            report_peak(&format!("{backend} inference at {label}"), || {
                model.forward(&input).action().into_data();
            });
            group.bench_function(BenchmarkId::new("inference", label), |b| {
                b.iter(|| model.forward(&input).action().into_data())
            });

            let device = base.clone().autodiff();
            device.seed(1);
            let (input, target) = step_input(current, context, &device);
            let mut model = Some(AbipConfig::new().init(AbipVariant::Full, &device));
            let mut optimiser = AdamConfig::new().init();
            let mut step = || {
                let m = model.take().expect("model");
                let loss = m.forward(&input).loss(&target, AbipLossWeights::SINGLE_TASK);
                let grads = GradientsParams::from_grads(loss.total.backward(), &m);
                model = Some(optimiser.step(3e-4, m, grads));
            };
            // The first step allocates Adam's moments; the peak of a later one is the
            // steady state.
            step();
            report_peak(&format!("{backend} training step at {label}"), &mut step);
            group.bench_function(BenchmarkId::new("train step", label), |b| b.iter(&mut step));
        }
        group.finish();
    }
}

/// A matmul of the shape the set-abstraction MLPs run ([messages, 64] x [64, 128], batched),
/// for the fraction of attainable peak the network reaches.
fn matmul_peak(c: &mut Criterion) {
    for (backend, device) in backends() {
        let a = Tensor::<2>::random([65_536, 64], burn::tensor::Distribution::Default, &device);
        let b = Tensor::<2>::random([64, 128], burn::tensor::Distribution::Default, &device);
        let mut group = c.benchmark_group(format!("matmul_{backend}"));
        group.sample_size(20);
        group.bench_function("65536x64 by 64x128 (1.07 GFLOP)", |bench| {
            bench.iter(|| a.clone().matmul(b.clone()).into_data())
        });
        group.finish();
    }
}

criterion_group!(benches, abip, matmul_peak);
criterion_main!(benches);
