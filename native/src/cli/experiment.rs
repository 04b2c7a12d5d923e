//! `saner experiment …`: the flags of the paper's experiments, turned into their settings.

use super::flags::{ColourJitterFlags, GripperShiftFlags, TargetShiftFlags};
use crate::device::DeviceChoice;
use crate::experiment::{
    self, EwcSettings, ExperimentSettings, MethodChoice, Profile, ProfileName, SequentialSettings,
    SingleSettings,
};
use crate::sim::task::Task;
use anyhow::bail;
use clap::{Args, Subcommand};
use saner_shared::learn::{CreationReset, FrozenDrift, InactiveCritics};
use saner_shared::pipeline::PrismPose;
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum ExperimentCommand {
    /// Table 3: the four tasks in sequence, no task id, with the paper's evaluation schedule
    /// and the five metrics (R_final, ΔR, ZSFT, -F, -I).
    Sequential(SequentialArgs),
    /// Table 1: ABIP trained with CLEAR on each task alone, scored on the demonstrations'
    /// settings (demo-0, demo-1) and the out-of-distribution ones.
    Single(SingleArgs),
    /// Table 2: the ABIP variants on bottle to sink, out of distribution.
    Ablations(CommonArgs),
    /// The appendix figure: EWC's error on the demonstrations over training, for each λ.
    Ewc(EwcArgs),
}

#[derive(Debug, Clone, Args)]
pub struct CommonArgs {
    /// Sizes: `quick` finishes on two CPU cores (see `--help` of the fields it sets), `paper`
    /// is the paper's (10,000 timesteps per task, 1 cm voxels, 3 trials).
    #[arg(long, value_enum, default_value_t = ProfileName::Quick)]
    pub profile: ProfileName,

    /// Training timesteps (demonstrated transitions drawn) per task; overrides the profile.
    #[arg(long)]
    pub steps_per_task: Option<u64>,

    /// Evaluation episodes per setting; overrides the profile.
    #[arg(long)]
    pub trials: Option<usize>,

    /// Grid pooling voxel of the current frame, m; overrides the profile.
    #[arg(long)]
    pub current_voxel: Option<f32>,

    /// Grid pooling voxel of the context frame, m; overrides the profile.
    #[arg(long)]
    pub context_voxel: Option<f32>,

    /// Camera image width in the simulator; overrides the profile.
    #[arg(long)]
    pub width: Option<usize>,

    /// The MRP stream's locality cost for every learner, in place of each learner's value
    /// from the paper's tables (100 single task and EWC, 200 CLEAR, 1,200 SANER). RESULTS.md
    /// measures 1e4 against them.
    #[arg(long)]
    pub mrp_locality_cost: Option<f32>,

    /// SANER's critic learning rate, in place of the profile's (quick 1e-3, paper 1e-4).
    #[arg(long, value_name = "RATE")]
    pub critic_learning_rate: Option<f64>,

    /// SANER's consecutive drift checks that must find drift before a module is created, in
    /// place of the profile's (quick 1, paper 2); RESULTS.md, "The drift check", measures both.
    #[arg(long, value_name = "N")]
    pub drift_checks: Option<usize>,

    /// What SANER does when the drift check finds drift on a frozen module: `create` (the
    /// paper's rule as it reads: a copy of it learns on) or `reselect` (no module; the
    /// activation picks again). Overrides the profile's (both profiles: reselect);
    /// RESULTS.md, "A frozen module's drift", measures both.
    #[arg(long, value_name = "RULE")]
    pub frozen_drift: Option<FrozenDrift>,

    /// Whether the critics of SANER's inactive modules learn: `idle` (the paper's rule: only
    /// the active module's critic trains) or `learn` (each step, every other module's critic
    /// also trains on the new frames and as many of its own replay frames, towards its own
    /// policy's score). Overrides the profile's; RESULTS.md, "Critics that learn while
    /// inactive", measures both.
    #[arg(long, value_name = "RULE")]
    pub inactive_critics: Option<InactiveCritics>,

    /// Which state SANER's creation puts the drifted module back to before freezing it:
    /// `anchor` (the paper's rule: its state at its anchor's last update) or
    /// `last-passed-check` (its state at its last drift check that found no drift).
    /// Overrides the profile's (both profiles: anchor); RESULTS.md, "The state a creation
    /// freezes", measures both.
    #[arg(long, value_name = "RULE")]
    pub creation_reset: Option<CreationReset>,

    /// Where the end-effector box is cut from the context frame, for every learner:
    /// `current` (the current pose, from both frames) or `each-frame` (each frame's own
    /// gripper pose, so the context keeps the object being grasped); overrides the profile
    /// (current). RESULTS.md measures both.
    #[arg(long)]
    pub prism_pose: Option<PrismPose>,

    /// For every learner; the quick profile sets none.
    #[command(flatten)]
    pub target_shift: TargetShiftFlags,

    /// For every learner; the quick profile sets none.
    #[command(flatten)]
    pub colour_jitter: ColourJitterFlags,

    /// For every learner; the quick profile sets none.
    #[command(flatten)]
    pub gripper_shift: GripperShiftFlags,

    /// CLEAR's policy acts with a running average of its weights (Polyak averaging), this its
    /// long-run weight against each update (0.99 averages about the last hundred), so an
    /// evaluation does not catch the weights wherever the last noisy updates left them. It
    /// applies to CLEAR (Table 1 and 2's learner too), not to SANER or EWC, and a run without
    /// CLEAR refuses it. 0 turns it off.
    /// Default: off, or what the profile sets (RESULTS.md measures it).
    #[arg(long, value_name = "DECAY")]
    pub weight_average: Option<f32>,

    /// The robot's URDF. Default: $SANER_STRETCH_URDF.
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,

    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,

    /// Seed for the weights, the stream of transitions, augmentation and sampling.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,

    /// The results folder. Default: saner-results/<experiment>-<time>. It must not exist yet.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Record every evaluation episode as a ROS 2 bag under DIR, one folder each
    /// (<method>-<task>-<setting>-trial<k>-<ms>): the frames, the agent's /saner/cloud,
    /// /saner/markers, /saner/status and each /saner/action, and labels.json with the score.
    /// Hundreds of episodes: an expert's 9-step episode at 320 px takes about 150 kB.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
}

#[derive(Debug, Clone, Args)]
pub struct SequentialArgs {
    #[command(flatten)]
    pub common: CommonArgs,

    /// The learners to compare, in this order (repeat the option).
    #[arg(long = "method", value_enum, default_values_t = [MethodChoice::Saner, MethodChoice::Clear])]
    pub methods: Vec<MethodChoice>,

    /// EWC's λ when EWC is among the methods.
    #[arg(long, default_value_t = 1e4)]
    pub lambda: f32,

    /// The single-task scores R_i for the -I column: a `saner experiment single` results.json.
    /// Without it, -I is left out.
    #[arg(long, value_name = "FILE")]
    pub single: Option<PathBuf>,

    /// Save each learner's final state (its skill library) under the results folder.
    #[arg(long)]
    pub save_library: bool,

    /// Run this many seeds (--seed, --seed + 1, ...), each in a folder `seed-<s>` of the
    /// results folder, and report every average metric as mean ± spread over them.
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
}

#[derive(Debug, Clone, Args)]
pub struct SingleArgs {
    #[command(flatten)]
    pub common: CommonArgs,

    /// The tasks (repeat the option); all four by default.
    #[arg(long = "task", value_enum)]
    pub tasks: Vec<Task>,

    /// Run this many seeds (--seed, --seed + 1, ...), each in a folder `seed-<s>` of the
    /// results folder, and report each task's scores as mean ± spread over them
    /// (summary.md).
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
}

#[derive(Debug, Clone, Args)]
pub struct EwcArgs {
    #[command(flatten)]
    pub common: CommonArgs,

    /// The λ values to run (repeat the option); the paper's three by default.
    #[arg(long = "lambda", default_values_t = [1e3, 1e4, 1e5])]
    pub lambdas: Vec<f32>,

    /// Measure the error on every task's demonstrations every this many timesteps.
    #[arg(long, default_value_t = 200)]
    pub eval_every: u64,
}

impl CommonArgs {
    fn profile(&self) -> anyhow::Result<Profile> {
        let mut p = Profile::named(self.profile);
        if let Some(v) = self.steps_per_task {
            p.steps_per_task = v;
        }
        if let Some(v) = self.trials {
            p.trials = v;
        }
        if let Some(v) = self.current_voxel {
            p.current_voxel = v;
        }
        if let Some(v) = self.context_voxel {
            p.context_voxel = v;
        }
        if let Some(v) = self.width {
            p.width = v;
        }
        if let Some(v) = self.mrp_locality_cost {
            if !(v.is_finite() && v >= 0.0) {
                bail!("--mrp-locality-cost must be a finite, non-negative weight, not {v}");
            }
            p.mrp_locality = Some(v);
        }
        if let Some(v) = self.critic_learning_rate {
            if !(v.is_finite() && v > 0.0) {
                bail!("--critic-learning-rate must be a finite, positive rate, not {v}");
            }
            p.critic_learning_rate = v;
        }
        if let Some(v) = self.drift_checks {
            if v == 0 {
                bail!("--drift-checks must be at least 1");
            }
            p.drift_checks = v;
        }
        if let Some(v) = self.frozen_drift {
            p.frozen_drift = v;
        }
        if let Some(v) = self.inactive_critics {
            p.inactive_critics = v;
        }
        if let Some(v) = self.creation_reset {
            p.creation_reset = v;
        }
        if let Some(v) = self.prism_pose {
            p.prism_pose = v;
        }
        p.target_shift = self.target_shift.resolve(p.target_shift)?;
        p.colour_jitter = self.colour_jitter.resolve(p.colour_jitter)?;
        p.gripper_shift = self.gripper_shift.resolve(p.gripper_shift)?;
        if let Some(v) = self.weight_average {
            if !(v.is_finite() && (0.0..1.0).contains(&v)) {
                bail!("--weight-average must be at least 0 and below 1, not {v}");
            }
            p.weight_average = (v > 0.0).then_some(v);
        }
        if p.steps_per_task < 4 {
            bail!("--steps-per-task must be at least one batch (4)");
        }
        if p.trials == 0 {
            bail!("--trials must be at least 1");
        }
        for (name, v) in [
            ("--current-voxel", p.current_voxel),
            ("--context-voxel", p.context_voxel),
        ] {
            if !(v.is_finite() && (0.002..=0.5).contains(&v)) {
                bail!("{name} must be between 0.002 and 0.5 m, not {v}");
            }
        }
        Ok(p)
    }

    fn settings(&self) -> anyhow::Result<ExperimentSettings> {
        Ok(ExperimentSettings {
            profile: self.profile()?,
            urdf: self.urdf.clone(),
            device: self.device,
            seed: self.seed,
            out: self.out.clone(),
            record: self.record.clone(),
        })
    }
}

pub fn run(command: &ExperimentCommand) -> anyhow::Result<()> {
    match command {
        ExperimentCommand::Sequential(args) => {
            if args.common.weight_average.is_some_and(|d| d > 0.0)
                && !args.methods.contains(&MethodChoice::Clear)
            {
                bail!(
                    "--weight-average is CLEAR's; SANER and EWC act with their trained weights, so it would change nothing here"
                );
            }
            experiment::sequential::run(&SequentialSettings {
                common: args.common.settings()?,
                methods: args.methods.clone(),
                lambda: args.lambda,
                single: args.single.clone(),
                save_library: args.save_library,
                seeds: args.seeds,
            })
        }
        ExperimentCommand::Single(args) => experiment::single::run(&SingleSettings {
            common: args.common.settings()?,
            tasks: args.tasks.clone(),
            seeds: args.seeds,
        }),
        ExperimentCommand::Ablations(args) => experiment::ablations::run(&args.settings()?),
        ExperimentCommand::Ewc(args) => {
            if args.common.weight_average.is_some_and(|d| d > 0.0) {
                anyhow::bail!("--weight-average is CLEAR's; EWC acts with its trained weights");
            }
            if args.common.record.is_some() {
                anyhow::bail!(
                    "experiment ewc measures errors on the demonstrations and runs no episodes: --record has nothing to record"
                );
            }
            experiment::ewc::run(&EwcSettings {
                common: args.common.settings()?,
                lambdas: args.lambdas.clone(),
                eval_every: args.eval_every,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Wrapper {
        #[command(flatten)]
        common: CommonArgs,
    }

    fn profile(args: &[&str]) -> anyhow::Result<Profile> {
        let parsed = Wrapper::try_parse_from(std::iter::once("experiment").chain(args.iter().copied()))?;
        parsed.common.profile()
    }

    #[test]
    fn the_weight_average_flag_sets_clears_and_checks_the_profiles() {
        assert_eq!(profile(&[]).unwrap().weight_average, None);
        assert_eq!(
            profile(&["--weight-average", "0.99"]).unwrap().weight_average,
            Some(0.99)
        );
        assert_eq!(profile(&["--weight-average", "0"]).unwrap().weight_average, None);
        for bad in ["1", "-0.1", "NaN"] {
            let flag = format!("--weight-average={bad}");
            let err = profile(&[&flag]).unwrap_err().to_string();
            assert!(err.contains("--weight-average must be"), "{bad}: {err}");
        }
    }
}
