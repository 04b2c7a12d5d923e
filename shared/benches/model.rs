//! ABIP at the paper's sizes on the CPU (flex): one inference and one training step at batch
//! 4, plus a matmul to measure the machine's attainable peak.
//!
//! `cargo bench -p saner-shared --bench model`. The clouds are the synthetic kitchen's,
//! subsampled to about 6,000 current + 800 context points (the paper's size) and 1,500 (a
//! quick size).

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
    let mut group = c.benchmark_group("abip_flex_batch4");
    group.sample_size(10).measurement_time(Duration::from_secs(20));
    for (label, current, context) in [("6000+800 points", 6000, 800), ("1500 points", 1300, 200)] {
        let device = Device::flex();
        device.seed(1);
        let (input, _) = step_input(current, context, &device);
        let model = AbipConfig::new().init(AbipVariant::Full, &device);
        group.bench_function(BenchmarkId::new("inference", label), |b| {
            b.iter(|| model.forward(&input).action().into_data())
        });

        let device = Device::flex().autodiff();
        device.seed(1);
        let (input, target) = step_input(current, context, &device);
        let mut model = Some(AbipConfig::new().init(AbipVariant::Full, &device));
        let mut optimiser = AdamConfig::new().init();
        group.bench_function(BenchmarkId::new("train step", label), |b| {
            b.iter(|| {
                let m = model.take().expect("model");
                let loss = m.forward(&input).loss(&target, AbipLossWeights::SINGLE_TASK);
                let grads = GradientsParams::from_grads(loss.total.backward(), &m);
                model = Some(optimiser.step(3e-4, m, grads));
            })
        });
    }
    group.finish();
}

/// A matmul of the shape the set-abstraction MLPs run ([messages, 64] x [64, 128], batched),
/// for the fraction of attainable peak the network reaches.
fn matmul_peak(c: &mut Criterion) {
    let device = Device::flex();
    let a = Tensor::<2>::random([65_536, 64], burn::tensor::Distribution::Default, &device);
    let b = Tensor::<2>::random([64, 128], burn::tensor::Distribution::Default, &device);
    let mut group = c.benchmark_group("matmul_flex");
    group.sample_size(20);
    group.bench_function("65536x64 by 64x128 (1.07 GFLOP)", |bench| {
        bench.iter(|| a.clone().matmul(b.clone()).into_data())
    });
    group.finish();
}

criterion_group!(benches, abip, matmul_peak);
criterion_main!(benches);
