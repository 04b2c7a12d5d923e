//! A single-task ABIP training folder (what `saner train-policy` writes): checkpoints that
//! survive a crash, and the settings a resumed run or `--policy` reads back.
//!
//! The output folder holds one complete generation at any moment:
//!
//! ```text
//! OUT/
//!   training.json               what was trained, how far, and which files hold it
//!   policy-00000500.bpk         the policy's weights at step 500 (burnpack)
//!   optimiser-00000500.bpk      Adam's state at step 500
//!   average-00000500.bpk        the running average of the weights, which acts (with
//!                               --weight-average only)
//!   losses.csv                  every step's losses, appended
//! ```
//!
//! A checkpoint writes the new generation's weight files first and then replaces
//! `training.json` atomically; only then are the previous generation's files removed. A crash
//! at any point leaves `training.json` naming files that are complete.

use crate::store::checkpoint::{save_module, save_optimiser};
use crate::store::write_atomically;
use anyhow::{Context, bail};
use saner_shared::model::{AbipLossWeights, AbipVariant, LocalityRamp, PolicyTrainer};
use saner_shared::pipeline::{Augmentation, CloudPipeline, ColourJitter, PrismPose, TargetShift};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The ABIP variants of the paper's Table 2, as flags and stored files name them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    Full,
    NoMrpLocality,
    NoOffsetLocality,
    SingleStream,
    NoMrp,
}

impl Variant {
    /// The model's own name for it.
    pub fn abip(self) -> AbipVariant {
        match self {
            Self::Full => AbipVariant::Full,
            Self::NoMrpLocality => AbipVariant::NoMrpLocality,
            Self::NoOffsetLocality => AbipVariant::NoOffsetLocality,
            Self::SingleStream => AbipVariant::SingleStream,
            Self::NoMrp => AbipVariant::NoMrp,
        }
    }
}

/// `training.json`: a run's settings and its newest complete checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainingState {
    pub format: String,
    pub version: u32,
    pub variant: Variant,
    pub step: u64,
    pub learning_rate: f64,
    pub batch: u32,
    pub seed: u64,
    pub current_voxel: f32,
    pub context_voxel: f32,
    pub augment: bool,
    /// Where the demonstrations came from, in words.
    pub demos: String,
    /// File names inside the output folder.
    pub policy: String,
    pub optimiser: String,
    /// The running average's decay (see `--weight-average`); absent when the run acts with
    /// its trained weights, as every run written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_average: Option<f32>,
    /// The averaged weights' file, which acts in place of `policy`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub average: Option<String>,
    /// Mean position error of a single prediction over every demonstrated transition, in
    /// metres, when last evaluated.
    pub position_error: Option<f32>,
    /// The same over the --holdout demonstrations, which the run never trained on.
    #[serde(default)]
    pub holdout_error: Option<f32>,
    /// The scene shift's half-range in x and y (see `--scene-shift`); absent in runs written
    /// before it existed, which had none.
    #[serde(default)]
    pub scene_shift: Option<f32>,
    /// The target shift (see `--target-shift`); absent when the run has none, as every run
    /// written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_shift: Option<TargetShift>,
    /// The colour jitter (see `--colour-jitter`); absent when the run has none, as every run
    /// written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour_jitter: Option<ColourJitter>,
    /// The gripper shift's half-ranges (see `--gripper-shift`); absent when the run has
    /// none, as every run written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper_shift: Option<[f32; 3]>,
    /// Adam's ε; absent in runs from before it was recorded, which used burn's 1e-5.
    #[serde(default)]
    pub adam_epsilon: Option<f32>,
    /// The loss weights the run trains with (before the variant drops its unused terms);
    /// absent in runs written before they were configurable, which used the single-task ones.
    #[serde(default)]
    pub loss_weights: Option<AbipLossWeights>,
    /// Where the end-effector box is cut from the context frame (see `--prism-pose`); absent
    /// in runs written before it was a choice, which cut it at the current pose.
    #[serde(default)]
    pub prism_pose: PrismPose,
    /// The MRP locality's warm-up (see `--mrp-locality-ramp`); absent when the run has none,
    /// as every run written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mrp_locality_ramp: Option<LocalityRamp>,
}

pub const STATE_FILE: &str = "training.json";
/// burn's default Adam ε, which runs written before ε was recorded trained with.
pub const BURN_ADAM_EPSILON: f32 = 1e-5;
pub const STATE_FORMAT: &str = "saner-abip-training";
pub const STATE_VERSION: u32 = 1;

impl TrainingState {
    /// Read `training.json` from a training output folder.
    pub fn read(out: &Path) -> anyhow::Result<Self> {
        let path = out.join(STATE_FILE);
        let text = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        let state: Self = serde_json::from_slice(&text)
            .with_context(|| format!("{} is not a valid training state", path.display()))?;
        if state.format != STATE_FORMAT || state.version > STATE_VERSION {
            bail!(
                "{}: format {:?} version {}; this build reads {STATE_FORMAT:?} up to version {STATE_VERSION}",
                path.display(),
                state.format,
                state.version
            );
        }
        Ok(state)
    }

    /// The cloud pipeline this run trains with.
    pub fn pipeline(&self) -> CloudPipeline {
        CloudPipeline {
            current_voxel: self.current_voxel,
            context_voxel: self.context_voxel,
            augmentation: if self.augment {
                Augmentation {
                    scene_shift: self.scene_shift.filter(|&r| r > 0.0).map(|r| [r, r, r / 2.0]),
                    target_shift: self.target_shift,
                    colour_jitter: self.colour_jitter,
                    gripper_shift: self.gripper_shift,
                    ..Augmentation::training()
                }
            } else {
                Augmentation::default()
            },
            prism_pose: self.prism_pose,
            ..CloudPipeline::default()
        }
    }
}

/// Where a policy's weights are and how it was trained, from what a user passes as
/// `--policy`: a training folder (its newest checkpoint, its variant and clouds) or a
/// burnpack file (the variant the user names, the default clouds).
#[derive(Debug, Clone)]
pub struct PolicySource {
    pub file: PathBuf,
    pub variant: Variant,
    pub pipeline: CloudPipeline,
}

impl PolicySource {
    pub fn resolve(path: &Path, file_variant: Variant) -> anyhow::Result<Self> {
        if path.is_dir() {
            let state = TrainingState::read(path)?;
            Ok(Self {
                // The weights that act: the running average where the run keeps one.
                file: path.join(state.average.as_ref().unwrap_or(&state.policy)),
                variant: state.variant,
                pipeline: state.pipeline(),
            })
        } else {
            Ok(Self {
                file: path.to_owned(),
                variant: file_variant,
                pipeline: CloudPipeline::default(),
            })
        }
    }
}

/// Write the trainer's weights and optimiser as generation `step`, point `training.json` at
/// them, then drop the previous generation.
pub fn checkpoint(out: &Path, trainer: &PolicyTrainer, state: &mut TrainingState) -> anyhow::Result<()> {
    let previous = [
        state.policy.clone(),
        state.optimiser.clone(),
        state.average.clone().unwrap_or_default(),
    ];
    let policy = format!("policy-{:08}.bpk", trainer.steps);
    let optimiser = format!("optimiser-{:08}.bpk", trainer.steps);
    save_module(trainer.model.clone(), &out.join(&policy))?;
    save_optimiser(&trainer.optimiser, &out.join(&optimiser))?;
    let average = match &trainer.average {
        Some(a) => {
            let file = format!("average-{:08}.bpk", trainer.steps);
            save_module(a.model.clone(), &out.join(&file))?;
            Some(file)
        }
        None => None,
    };
    state.step = trainer.steps;
    state.policy = policy;
    state.optimiser = optimiser;
    state.weight_average = trainer.average.as_ref().map(|a| a.decay);
    state.average = average;
    let json = serde_json::to_vec_pretty(state)?;
    let path = out.join(STATE_FILE);
    write_atomically(&path, &json).with_context(|| format!("writing {}", path.display()))?;
    let current = [
        state.policy.as_str(),
        state.optimiser.as_str(),
        state.average.as_deref().unwrap_or(""),
    ];
    for old in previous {
        if !old.is_empty() && !current.contains(&old.as_str()) {
            // A leftover old generation wastes space but harms nothing.
            let _ = std::fs::remove_file(out.join(old));
        }
    }
    Ok(())
}
