//! `saner act`: one step of an ABIP policy on a scene.

use super::Scene;
use crate::device::DeviceChoice;
use crate::device::select;
use crate::store::checkpoint::{load_module, save_module};
use crate::store::training::{PolicySource, Variant};
use anyhow::Context;
use clap::Args;
use saner_shared::camera::ImageOrientation;
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{AbipConfig, act};
use saner_shared::pipeline::CloudPipeline;
use saner_shared::rng::Rng;
use saner_shared::synthetic::{Moment, SyntheticKitchen};
use std::fmt::Write as _;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct ActArgs {
    #[arg(long, value_enum, default_value_t = Scene::SyntheticKitchen)]
    pub scene: Scene,

    /// Seed for the scene, the sampling and a fresh policy's weights.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,

    /// Load the policy from this burnpack file (as --save-policy writes it), or from a
    /// `saner train-policy` output folder (its newest checkpoint, with its variant).
    #[arg(long, value_name = "FILE|DIR")]
    pub policy: Option<std::path::PathBuf>,

    /// Write the policy's weights to this file after acting (atomically: the old file stays
    /// whole until the new one is complete).
    #[arg(long, value_name = "FILE")]
    pub save_policy: Option<std::path::PathBuf>,

    /// Which ABIP variant the policy is; it must match the one a --policy file was saved
    /// from (a training folder says which it is).
    #[arg(long, value_enum, default_value_t = Variant::Full)]
    pub variant: Variant,

    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,

    /// How many of each stream's most attended points to list.
    #[arg(long, default_value_t = 5)]
    pub top: usize,
}

pub fn run(args: &ActArgs) -> anyhow::Result<()> {
    // A training folder names its newest checkpoint and the variant it trained.
    let (policy_file, variant) = match &args.policy {
        Some(path) => {
            let source = PolicySource::resolve(path, args.variant)?;
            (Some(source.file), source.variant)
        }
        None => (None, args.variant),
    };
    let variant = Variant::abip(variant);
    let (context, current) = match args.scene {
        Scene::SyntheticKitchen => {
            let kitchen = SyntheticKitchen::new(args.seed);
            (
                kitchen.render(Moment::Start, ImageOrientation::RotatedClockwise),
                kitchen.render(Moment::Now, ImageOrientation::RotatedClockwise),
            )
        }
    };
    let selected = select(args.device)?;
    let device = selected.device;
    device.seed(args.seed);
    let mut policy = AbipConfig::new().init(variant, &device);
    let origin = match &policy_file {
        Some(path) => {
            policy = load_module(policy, path).with_context(|| format!("loading the {variant:?} policy"))?;
            format!("loaded from {}", path.display())
        }
        None => format!("untrained, initialised from seed {}", args.seed),
    };
    tracing::info!(%origin, ?variant, device = %selected.description, "acting on the synthetic kitchen");

    let started = Instant::now();
    let decision = act(
        &policy,
        &CloudPipeline::default(),
        &SamplingPlan::default(),
        &context,
        &current,
        &mut Rng::seed_from_u64(args.seed),
        &device,
    )
    .context("running the policy")?;
    let elapsed_ms = started.elapsed().as_secs_f64() * 1e3;

    let mut out = String::new();
    let a = &decision.action;
    let fmt3 = |p: [f32; 3]| format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2]);
    writeln!(out, "policy: ABIP {variant:?}, {origin}")?;
    writeln!(
        out,
        "clouds: MRP stream {} points, action stream {} points ({elapsed_ms:.0} ms from frames to action on {})",
        decision.mrp_cloud.len(),
        decision.action_cloud.len(),
        selected.description
    )?;
    writeln!(
        out,
        "action: position {} m, quaternion ({:.3}, {:.3}, {:.3}, {:.3}), gripper {:.3}, completion {:.3}",
        fmt3(a.position),
        a.quaternion[0],
        a.quaternion[1],
        a.quaternion[2],
        a.quaternion[3],
        a.gripper,
        a.completion
    )?;
    writeln!(out, "MRP: {} m", fmt3(decision.mrp))?;
    for (name, attention) in [
        ("MRP", &decision.mrp_attention),
        ("action", &decision.action_attention),
    ] {
        if attention.is_empty() {
            writeln!(out, "{name} stream: none in this variant")?;
            continue;
        }
        let mut ranked = attention.clone();
        ranked.sort_by(|x, y| y.1.total_cmp(&x.1));
        writeln!(
            out,
            "{name} stream attention over {} points, highest:",
            attention.len()
        )?;
        for (p, w) in ranked.iter().take(args.top) {
            writeln!(out, "  {} m  {w:.4}", fmt3(*p))?;
        }
    }
    print!("{out}");
    if let Some(path) = &args.save_policy {
        save_module(policy, path).context("saving the policy")?;
        println!("saved the policy to {}", path.display());
    }
    Ok(())
}
