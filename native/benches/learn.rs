//! The learners' costs on the simulated kitchen's demonstrations (bottle to sink, the expert's
//! two): one training step of CLEAR (4 new + 24 replayed frames through one ABIP) and of SANER
//! (the policy on the 4 new frames, the critic on all 28), at the quick profile's old sizes
//! ("quick"), at the main job's own ("main") and at the paper profile, and one SANER activation (every module's critic, 5 passes of one observation) with 1, 4
//! and 16 modules.
//!
//! `cargo bench --profile dev --workspace --bench learn`. The networks run on flex, burn's
//! CPU backend (`--device auto` picks it on a machine without a GPU).

use burn::prelude::*;
use criterion::{Criterion, criterion_group, criterion_main};
use saner_native::experiment::{Profile, ProfileName, prepare_demos};
use saner_native::sim::task::Task;
use saner_shared::learn::{Clear, ContinualLearner, Networks, Saner, SanerConfig, TaskStream};
use saner_shared::model::AbipVariant;
use saner_shared::rng::Rng;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    // As the `saner` binary runs.
    saner_native::allocator::keep_freed_memory();
    let urdf = saner_native::sim::load_urdf(None).expect("the Stretch URDF (run ./scripts/setup)");
    let device = Device::flex().autodiff();
    let mut group = c.benchmark_group("learn");
    group.sample_size(10);
    for (label, name) in [
        ("quick", ProfileName::Quick),
        ("main", ProfileName::Quick),
        ("paper", ProfileName::Paper),
    ] {
        let mut profile = Profile::named(name);
        if label == "quick" {
            // The sizes this bench has always timed as "quick", so BENCHMARKS.md's rows stay
            // comparable whatever the main job's profile is.
            profile.current_voxel = 0.06;
            profile.context_voxel = 0.12;
        }
        let (store, ids) = prepare_demos(&urdf, &profile.sim_config(None), &[Task::BottleToSink])
            .expect("the expert's demos");
        let mut stream = TaskStream::new(ids[0].clone(), 1);
        let mut rng = Rng::seed_from_u64(2);
        let networks = Networks::paper(AbipVariant::Full, 3);

        let mut clear = Clear::new(
            profile.clear_config(),
            profile.learner_settings(),
            networks.clone(),
            &device,
        );
        // One step fills the reservoir enough that every measured step replays its 24 frames
        // (drawn with replacement); the quick profile warms up longer, as it is cheap.
        let warm_up = if name == ProfileName::Quick { 8 } else { 1 };
        for _ in 0..warm_up {
            let frames = stream.next_batch(&store, 4).expect("frames");
            clear.train(&store, &frames, &mut rng).expect("a step");
        }
        group.bench_function(format!("CLEAR step, {label}"), |b| {
            b.iter(|| {
                let frames = stream.next_batch(&store, 4).expect("frames");
                black_box(clear.train(&store, &frames, &mut rng).expect("a step"))
            })
        });

        // No activation inside the measured steps: those are timed on their own below.
        let config = SanerConfig {
            activation_every: u64::MAX / 2,
            ..profile.saner_config()
        };
        let mut saner = Saner::new(config, profile.learner_settings(), networks.clone(), &device);
        for _ in 0..warm_up {
            let frames = stream.next_batch(&store, 4).expect("frames");
            saner.train(&store, &frames, &mut rng).expect("a step");
        }
        group.bench_function(format!("SANER step, {label}"), |b| {
            b.iter(|| {
                let frames = stream.next_batch(&store, 4).expect("frames");
                black_box(saner.train(&store, &frames, &mut rng).expect("a step"))
            })
        });

        if label == "quick" {
            let frame = store
                .transition(stream.next_batch(&store, 1).expect("a frame")[0])
                .expect("a transition");
            for modules in [1, 4, 16] {
                while saner.modules.len() < modules {
                    let fresh = saner.fresh_module();
                    saner.modules.push(fresh);
                }
                group.bench_function(format!("SANER activation, {modules} modules, {label}"), |b| {
                    b.iter(|| {
                        black_box(
                            saner
                                .scores(frame.context, frame.current, &mut rng)
                                .expect("scores"),
                        )
                    })
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
