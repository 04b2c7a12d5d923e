//! `saner demos`: demonstration folders on disk.

use crate::store::keyframe_folder::{read_demonstrations, write_demonstration};
use anyhow::Context;
use clap::{Args, Subcommand};
use saner_shared::camera::ImageOrientation;
use saner_shared::synthetic::SyntheticKitchen;
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum DemosCommand {
    /// Write synthetic bottle-reach demonstrations (three keyframes each, the bottle
    /// elsewhere on the counter in each) as keyframe folders under DIR.
    Synth(SynthArgs),
    /// List the demonstrations under DIR: task, keyframes, image size.
    List {
        #[arg(value_name = "DIR")]
        dir: PathBuf,
    },
}

#[derive(Debug, Args)]
pub struct SynthArgs {
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,

    #[arg(long, default_value_t = 4)]
    pub count: usize,

    /// Seed for the bottle's places and the sensor noise.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
}

pub fn run(command: &DemosCommand) -> anyhow::Result<()> {
    match command {
        DemosCommand::Synth(args) => {
            let demos = SyntheticKitchen::reach_demonstrations(
                args.seed,
                args.count,
                ImageOrientation::RotatedClockwise,
            );
            for (i, demo) in demos.iter().enumerate() {
                let folder = args.dir.join(format!("{}-{i:03}", demo.task));
                write_demonstration(&folder, demo)
                    .with_context(|| format!("writing {}", folder.display()))?;
                println!("{}: {} keyframes", folder.display(), demo.keyframes.len());
            }
            Ok(())
        }
        DemosCommand::List { dir } => {
            let demos = read_demonstrations(dir)?;
            for (folder, demo) in &demos {
                let size = demo
                    .keyframes
                    .first()
                    .map(|k| format!("{}x{}", k.observation.width, k.observation.height))
                    .unwrap_or_default();
                println!(
                    "{}: task {}, {} keyframes, {size}",
                    folder.display(),
                    demo.task,
                    demo.keyframes.len()
                );
            }
            println!("{} demonstrations", demos.len());
            Ok(())
        }
    }
}
