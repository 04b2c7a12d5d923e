//! The cloud pipeline at the paper's sizes.
//!
//! `cargo bench -p saner-shared --bench cloud`. Besides timing, it writes the FPS benchmark's
//! clouds and picks to `$CARGO_TARGET_DIR/saner-bench/` so `scripts/bench-fps-peer` can time
//! the Python package `fpsample` on exactly the same points and check it picks the same ones.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use saner_shared::camera::ImageOrientation;
use saner_shared::demo::Observation;
use saner_shared::pipeline::{Augmentation, CloudPipeline, FrameRole, FrameVoxelCache};
use saner_shared::rng::Rng;
use saner_shared::sampling::{
    FpsStart, furthest_point_sampling, furthest_point_sampling_reference, radius_query, sample_count,
};
use saner_shared::synthetic::{Moment, SyntheticKitchen};
use std::hint::black_box;
use std::path::PathBuf;

fn kitchen_frame() -> Observation {
    SyntheticKitchen::new(7).render(Moment::Now, ImageOrientation::RotatedClockwise)
}

/// `n` points drawn without replacement from the kitchen's current cloud, kept in the cloud's
/// order (the pipeline's pixel order, as A-PointNet's first layer receives it): real scene
/// geometry at the sizes A-PointNet sees (6,000 into SA1, 3,000 into SA2).
fn kitchen_points(n: usize) -> Vec<[f32; 3]> {
    let f = kitchen_frame();
    let image = f.image().expect("valid frame");
    let (cloud, _) = CloudPipeline::default()
        .frame_cloud(
            &image,
            &f.intrinsics,
            &f.base_from_camera,
            FrameRole::Current,
            &mut Rng::seed_from_u64(1),
        )
        .expect("the kitchen is in view");
    let all = cloud.positions();
    assert!(all.len() >= n, "the kitchen cloud has only {} points", all.len());
    let mut order: Vec<usize> = (0..all.len()).collect();
    let mut rng = Rng::seed_from_u64(2);
    for i in 0..n {
        let j = i + rng.below((all.len() - i) as u64) as usize;
        order.swap(i, j);
    }
    let mut chosen = order[..n].to_vec();
    chosen.sort_unstable();
    chosen.iter().map(|&i| all[i]).collect()
}

fn frame_to_cloud(c: &mut Criterion) {
    let f = kitchen_frame();
    let image = f.image().expect("valid frame");
    let plain = CloudPipeline::default();
    let augmented = CloudPipeline {
        augmentation: Augmentation::training(),
        ..plain
    };
    let mut group = c.benchmark_group("frame_to_cloud");
    for (label, pipeline) in [
        ("640x480 portrait, 1 m crop, 1 cm pooling", plain),
        ("640x480 portrait, with training augmentation", augmented),
    ] {
        group.bench_function(label, |b| {
            let mut rng = Rng::seed_from_u64(3);
            b.iter(|| {
                pipeline
                    .frame_cloud(
                        &image,
                        &f.intrinsics,
                        &f.base_from_camera,
                        FrameRole::Current,
                        &mut rng,
                    )
                    .expect("cloud")
            })
        });
    }
    // A stored training frame: the one pass over every pixel against a draw from the frame's
    // voxel index, both with the training augmentation, at the paper's 1 cm and the main
    // job's 3 cm (the index is built once, outside the timing, as a store keeps it).
    for voxel in [0.01, 0.03] {
        let pipeline = CloudPipeline {
            current_voxel: voxel,
            ..augmented
        };
        let cm = voxel * 100.0;
        group.bench_function(format!("stored frame, augmented, {cm} cm: one pass"), |b| {
            let mut rng = Rng::seed_from_u64(3);
            b.iter(|| {
                pipeline
                    .stored_frame_cloud(&f, None, FrameRole::Current, &mut rng)
                    .expect("cloud")
            })
        });
        let cache = FrameVoxelCache::default();
        cache.index(&pipeline, &f, FrameRole::Current).expect("an index");
        group.bench_function(format!("stored frame, augmented, {cm} cm: voxel index"), |b| {
            let mut rng = Rng::seed_from_u64(3);
            b.iter(|| {
                pipeline
                    .stored_frame_cloud(&f, Some(&cache), FrameRole::Current, &mut rng)
                    .expect("cloud")
            })
        });
    }
    group.finish();
}

fn bench_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| PathBuf::from("target"), PathBuf::from);
    target.join("saner-bench")
}

/// Raw little-endian f32 xyz, and u32 picks, for the peer script.
fn dump(name: &str, points: &[[f32; 3]], picks: &[u32]) {
    let dir = bench_dir();
    let written = std::fs::create_dir_all(&dir).and_then(|_| {
        let xyz: Vec<u8> = points.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(dir.join(format!("{name}.xyz.f32")), xyz)?;
        let idx: Vec<u8> = picks.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(dir.join(format!("{name}.picks.u32")), idx)
    });
    if let Err(e) = written {
        eprintln!(
            "could not write the peer comparison files to {}: {e}",
            dir.display()
        );
    }
}

fn fps(c: &mut Criterion) {
    let mut group = c.benchmark_group("fps");
    for (n, ratio) in [(6000, 0.5f32), (3000, 0.25)] {
        let points = kitchen_points(n);
        let count = sample_count(n, ratio).expect("ratio");
        let fast = furthest_point_sampling(&points, count, FpsStart::Fixed(0)).expect("fps");
        let reference = furthest_point_sampling_reference(&points, count, FpsStart::Fixed(0)).expect("fps");
        assert_eq!(
            fast, reference,
            "the kd-tree FPS must pick exactly what the reference picks"
        );
        dump(&format!("fps_{n}_{count}"), &points, &fast);
        let label = format!("{count} of {n}");
        group.bench_with_input(BenchmarkId::new("kd-tree", &label), &points, |b, p| {
            b.iter(|| furthest_point_sampling(black_box(p), count, FpsStart::Fixed(0)).expect("fps"))
        });
        group.bench_with_input(BenchmarkId::new("reference O(N*S)", &label), &points, |b, p| {
            b.iter(|| {
                furthest_point_sampling_reference(black_box(p), count, FpsStart::Fixed(0)).expect("fps")
            })
        });
    }
    group.finish();
}

/// The definition by brute force, as the peer the voxel hash must beat.
fn naive_radius_query(points: &[[f32; 3]], centres: &[[f32; 3]], radius: f32, k: usize) -> Vec<u32> {
    let r2 = radius * radius;
    let mut out = Vec::with_capacity(centres.len() * k);
    for c in centres {
        let start = out.len();
        for (i, p) in points.iter().enumerate() {
            let (x, y, z) = (p[0] - c[0], p[1] - c[1], p[2] - c[2]);
            if x * x + y * y + z * z <= r2 {
                out.push(i as u32);
                if out.len() - start == k {
                    break;
                }
            }
        }
        let first = out[start];
        out.resize(start + k, first);
    }
    out
}

fn radius(c: &mut Criterion) {
    let points = kitchen_points(6000);
    let picks = furthest_point_sampling(&points, 3000, FpsStart::Fixed(0)).expect("fps");
    let centres: Vec<[f32; 3]> = picks.iter().map(|&i| points[i as usize]).collect();
    let fast = radius_query(&points, &centres, 0.05, 32).expect("query");
    let naive = naive_radius_query(&points, &centres, 0.05, 32);
    for c in 0..centres.len() {
        let mut a = fast.row(c).to_vec();
        let mut b = naive[c * 32..(c + 1) * 32].to_vec();
        a.sort_unstable();
        b.sort_unstable();
        assert_eq!(
            a, b,
            "centre {c}: the voxel hash must find the naive scan's neighbours"
        );
    }
    let mut group = c.benchmark_group("radius_query");
    group.bench_function("voxel hash: 3000 centres, 6000 points, r 0.05, k 32", |b| {
        b.iter(|| radius_query(black_box(&points), black_box(&centres), 0.05, 32).expect("query"))
    });
    group.bench_function("naive scan: 3000 centres, 6000 points, r 0.05, k 32", |b| {
        b.iter(|| naive_radius_query(black_box(&points), black_box(&centres), 0.05, 32))
    });
    group.finish();
}

criterion_group!(benches, frame_to_cloud, fps, radius);
criterion_main!(benches);
