//! The simulated kitchen's costs: a head-camera observation at 640 x 480 and 320 x 240 (the
//! frame, its upright rotation, poses and joints), the frame alone by the tiled ray caster and
//! by `mj_multiRay` (the peer it replaced), one physics step, and a whole expert episode
//! (bottle to sink, 10 keyframes, frames at 640 x 480).
//!
//! `cargo bench --profile dev --workspace --bench sim`. MuJoCo runs single-threaded here, so
//! every number is one core's.

use criterion::{Criterion, criterion_group, criterion_main};
use saner_native::robot::Robot;
use saner_native::sim::episode::{self, ExpertPolicy};
use saner_native::sim::render::CameraModel;
use saner_native::sim::task::{Task, setting};
use saner_native::sim::world::SimOptions;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let urdf = saner_native::sim::load_urdf(None).expect("the Stretch URDF (run ./scripts/setup)");
    let s = setting(Task::BottleToSink, "demo-0").expect("a demo-0 setting");
    let mut group = c.benchmark_group("sim");
    for width in [640, 320] {
        let options = SimOptions {
            camera: CameraModel::stretch_head().scaled(width),
            ..SimOptions::default()
        };
        let mut sim = episode::simulate(&urdf, &s, options).expect("the kitchen builds");
        group.bench_function(format!("observation {width}x{}", width * 3 / 4), |b| {
            b.iter(|| black_box(sim.observe().expect("a frame")))
        });
    }
    let mut sim = episode::simulate(&urdf, &s, SimOptions::default()).expect("the kitchen builds");
    group.bench_function("frame 640x480, tiled ray casting", |b| {
        b.iter(|| black_box(sim.render()))
    });
    group.bench_function("frame 640x480, mj_multiRay", |b| {
        b.iter(|| black_box(sim.render_reference()))
    });
    group.bench_function("physics step", |b| b.iter(|| sim.step(1)));
    group.sample_size(10);
    group.bench_function("expert episode, bottle to sink", |b| {
        b.iter(|| {
            let mut sim = episode::simulate(&urdf, &s, SimOptions::default()).expect("the kitchen builds");
            let mut expert = ExpertPolicy::for_sim(&sim, s.task).expect("a plan");
            let report = episode::run_episode(&mut sim, &s, 10, &mut expert).expect("an episode");
            black_box(report.score)
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
