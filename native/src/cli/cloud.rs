//! `saner cloud`: one step of the cloud pipeline on a scene, stage by stage.

use super::Scene;
use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use saner_shared::camera::{DepthRange, ImageOrientation};
use saner_shared::cloud::PointCloud;
use saner_shared::demo::Observation;
use saner_shared::model::batch::SamplingPlan;
use saner_shared::pipeline::{Augmentation, CloudPipeline, FrameReport, FrameRole, StreamClouds};
use saner_shared::rng::Rng;
use saner_shared::sampling::{FpsStart, Neighbourhoods, furthest_point_sampling, radius_query, sample_count};
use saner_shared::synthetic::{Moment, SyntheticKitchen};
use std::fmt::Write as _;
use std::time::Instant;

/// How the stored images are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Orientation {
    /// As the sensor delivers them (640 x 480 landscape).
    Sensor,
    /// Rotated 90 degrees clockwise to upright (480 x 640), as the original system stores
    /// them; the intrinsics stay those of the sensor.
    Portrait,
}

#[derive(Debug, Args)]
pub struct CloudArgs {
    #[arg(long, value_enum, default_value_t = Scene::SyntheticKitchen)]
    pub scene: Scene,

    /// Seed for depth dropout, grid pooling, sampling and augmentation.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,

    #[arg(long, value_enum, default_value_t = Orientation::Portrait)]
    pub orientation: Orientation,

    /// Keep points up to this depth along the optical axis, in metres (the paper: 1).
    #[arg(long, default_value_t = 1.0)]
    pub max_depth: f32,

    /// Grid pooling voxel of the current frame, in metres (the paper: 0.01).
    #[arg(long, default_value_t = 0.01)]
    pub current_voxel: f32,

    /// Grid pooling voxel of the context frame, in metres (the paper: 0.025).
    #[arg(long, default_value_t = 0.025)]
    pub context_voxel: f32,

    /// Apply the training augmentation: smooth additive noise and point dropout.
    #[arg(long)]
    pub augment: bool,

    /// Point dropout probability used with --augment.
    #[arg(long, default_value_t = 0.1, requires = "augment")]
    pub dropout: f32,
}

pub fn run(args: &CloudArgs) -> anyhow::Result<()> {
    let pipeline = pipeline_from(args)?;
    let orientation = match args.orientation {
        Orientation::Sensor => ImageOrientation::Sensor,
        Orientation::Portrait => ImageOrientation::RotatedClockwise,
    };
    let (context_frame, current_frame) = match args.scene {
        Scene::SyntheticKitchen => {
            let kitchen = SyntheticKitchen::new(args.seed);
            (
                kitchen.render(Moment::Start, orientation),
                kitchen.render(Moment::Now, orientation),
            )
        }
    };
    tracing::info!(
        seed = args.seed,
        "rendered the synthetic kitchen's context and current frames"
    );

    let mut rng = Rng::seed_from_u64(args.seed);
    let mut out = String::new();
    let k = current_frame.intrinsics;
    writeln!(
        out,
        "Saner cloud pipeline: synthetic kitchen, seed {}\ncamera: stored {}x{} ({}), K fx {:.2} fy {:.2} cx {:.2} cy {:.2} (sensor frame)",
        args.seed,
        current_frame.width,
        current_frame.height,
        match orientation {
            ImageOrientation::Sensor => "as the sensor delivers it",
            ImageOrientation::RotatedClockwise => "portrait, rotated clockwise from the sensor",
        },
        k.fx,
        k.fy,
        k.cx,
        k.cy
    )?;
    writeln!(
        out,
        "{:<8} {:>8} {:>11} {:>14} {:>18} {:>8} {:>9}",
        "frame",
        "pixels",
        "with depth",
        format!("<= {:.2} m", pipeline.depth_range.max_m),
        "pooled (voxel)",
        "kept",
        "time"
    )?;
    let (context, context_report, context_ms) =
        frame(&pipeline, &context_frame, FrameRole::Context, &mut rng).context("context frame")?;
    write_frame_row(
        &mut out,
        "context",
        &context_report,
        pipeline.context_voxel,
        context_ms,
    )?;
    let (current, current_report, current_ms) =
        frame(&pipeline, &current_frame, FrameRole::Current, &mut rng).context("current frame")?;
    write_frame_row(
        &mut out,
        "current",
        &current_report,
        pipeline.current_voxel,
        current_ms,
    )?;

    let started = Instant::now();
    let streams = pipeline
        .stream_clouds(
            &context,
            &context_frame.base_from_ee,
            &current,
            &current_frame.base_from_ee,
            current_frame.gripper,
        )
        .context("building the stream clouds")?;
    let streams_ms = ms(started);
    write_streams(&mut out, &context, &current, &streams, streams_ms)?;

    writeln!(
        out,
        "A-PointNet sampling (FPS from a seeded start; neighbours in list order):"
    )?;
    for (name, cloud) in [("MRP", &streams.mrp), ("action", &streams.action)] {
        write_sampling(&mut out, name, cloud, args.seed)?;
    }
    print!("{out}");
    Ok(())
}

fn pipeline_from(args: &CloudArgs) -> anyhow::Result<CloudPipeline> {
    if !(args.max_depth.is_finite() && args.max_depth > 0.0) {
        bail!(
            "--max-depth must be a positive number of metres, not {}",
            args.max_depth
        );
    }
    for (flag, v) in [
        ("--current-voxel", args.current_voxel),
        ("--context-voxel", args.context_voxel),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{flag} must be a positive number of metres, not {v}");
        }
    }
    if !(0.0..1.0).contains(&args.dropout) {
        bail!("--dropout must be in [0, 1), not {}", args.dropout);
    }
    let mut augmentation = Augmentation::default();
    if args.augment {
        augmentation = Augmentation::training();
        augmentation.point_dropout = Some(args.dropout);
    }
    Ok(CloudPipeline {
        depth_range: DepthRange {
            min_m: 0.0,
            max_m: args.max_depth,
        },
        current_voxel: args.current_voxel,
        context_voxel: args.context_voxel,
        augmentation,
        ..CloudPipeline::default()
    })
}

fn frame(
    pipeline: &CloudPipeline,
    f: &Observation,
    role: FrameRole,
    rng: &mut Rng,
) -> anyhow::Result<(PointCloud, FrameReport, f64)> {
    let image = f.image()?;
    let started = Instant::now();
    let (cloud, report) = pipeline.frame_cloud(&image, &f.intrinsics, &f.base_from_camera, role, rng)?;
    Ok((cloud, report, ms(started)))
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

fn write_frame_row(
    out: &mut String,
    name: &str,
    r: &FrameReport,
    voxel: f32,
    time_ms: f64,
) -> std::fmt::Result {
    writeln!(
        out,
        "{:<8} {:>8} {:>11} {:>14} {:>18} {:>8} {:>6.1} ms",
        name,
        r.pixels,
        r.with_depth,
        r.in_range,
        format!("{} ({:.1} cm)", r.pooled, voxel * 100.0),
        r.after_dropout,
        time_ms
    )
}

fn write_streams(
    out: &mut String,
    context: &PointCloud,
    current: &PointCloud,
    s: &StreamClouds,
    time_ms: f64,
) -> std::fmt::Result {
    let lattice = s.action.len() - s.mrp.len();
    writeln!(
        out,
        "streams ({time_ms:.1} ms): context {} + current {} = {} points\n  MRP stream: {} removed inside the end-effector prism, {} points\n  action stream: {} end-effector points put first, {} points",
        context.len(),
        current.len(),
        context.len() + current.len(),
        s.removed,
        s.mrp.len(),
        lattice,
        s.action.len()
    )?;
    if let Some((lo, hi)) = s.mrp.bounds() {
        writeln!(
            out,
            "  MRP stream extent (base frame, m): x {:.2}..{:.2}, y {:.2}..{:.2}, z {:.2}..{:.2}",
            lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
        )?;
    }
    Ok(())
}

fn write_sampling(out: &mut String, stream: &str, cloud: &PointCloud, seed: u64) -> anyhow::Result<()> {
    let mut positions: Vec<[f32; 3]> = cloud.positions().to_vec();
    // A-PointNet's own sampling plan (the paper's appendix), so the report shows what the
    // network will get.
    for (layer, sampling) in SamplingPlan::default().layers.iter().enumerate() {
        let (ratio, radius, k) = (&sampling.ratio, &sampling.radius, &sampling.neighbours);
        let started = Instant::now();
        let count = sample_count(positions.len(), *ratio)?;
        let picks = furthest_point_sampling(&positions, count, FpsStart::Seeded(seed ^ layer as u64))?;
        let centres: Vec<[f32; 3]> = picks.iter().map(|&i| positions[i as usize]).collect();
        let fps_ms = ms(started);
        let started = Instant::now();
        let neighbours = radius_query(&positions, &centres, *radius, *k)?;
        let query_ms = ms(started);
        let (mean, full) = hit_stats(&neighbours);
        writeln!(
            out,
            "  {stream:<6} SA{}: {} points -> {} centres (FPS {:.0} %, {fps_ms:.1} ms); {k} within {radius} m: mean {mean:.1} hits, {:.0} % of centres full ({query_ms:.1} ms)",
            layer + 1,
            positions.len(),
            count,
            ratio * 100.0,
            full * 100.0
        )?;
        positions = centres;
    }
    Ok(())
}

fn hit_stats(n: &Neighbourhoods) -> (f64, f64) {
    let total: u64 = n.hits.iter().map(|&h| u64::from(h)).sum();
    let full = n.hits.iter().filter(|&&h| h as usize == n.k).count();
    let len = n.len().max(1) as f64;
    (total as f64 / len, full as f64 / len)
}
