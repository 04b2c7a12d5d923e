//! `saner experiment …` and `saner metrics`: the paper's experiments in the simulated kitchen.
//!
//! - `single` (Table 1): ABIP trained with CLEAR on one task, scored on the demonstrations'
//!   settings and the out-of-distribution ones.
//! - `ablations` (Table 2): the ABIP variants on bottle to sink, out of distribution.
//! - `sequential` (Table 3): the four tasks in the paper's order, SANER against CLEAR (and EWC),
//!   evaluated before and after each task on the task just trained and the next, and on every
//!   task at the end, with the five metrics.
//! - `ewc` (the appendix figure): EWC's error on the demonstrations over training, per λ.
//!
//! Each run writes a results folder: `results.json` (every score), `table.md` (the paper's
//! layout), `losses.csv`, and SVG plots.

pub mod plots;
mod run;

pub use run::{
    EvalRecord, Evaluation, Evaluator, MethodResults, Profile, ProfileName, SequentialResults, prepare_demos,
    progress,
};

use crate::device::DeviceChoice;
use crate::sim::task::Task;
use clap::{Args, Subcommand, ValueEnum};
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

/// Which learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodChoice {
    Saner,
    Clear,
    Ewc,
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

#[derive(Debug, Clone, Args)]
pub struct MetricsArgs {
    /// A results.json (from `saner experiment sequential`, or written by hand: `tasks` and, per
    /// method, `name` and the lists `single` (R_i), `untrained` (R_{i,∅}), `before`
    /// (R_{i,i-1}), `after` (R_{i,i}) and `last` (R_{i,N}), null where not measured). Repeat
    /// the option for several runs (seeds): each table, then the averages' mean ± spread.
    #[arg(long, value_name = "FILE", required = true)]
    pub from: Vec<PathBuf>,
}

pub fn run(command: &ExperimentCommand) -> anyhow::Result<()> {
    match command {
        ExperimentCommand::Sequential(args) => run::sequential(args),
        ExperimentCommand::Single(args) => run::single(args),
        ExperimentCommand::Ablations(args) => run::ablations(args),
        ExperimentCommand::Ewc(args) => run::ewc(args),
    }
}

pub fn metrics(args: &MetricsArgs) -> anyhow::Result<()> {
    let mut runs = Vec::new();
    for path in &args.from {
        let results = run::read_results(path)?;
        if args.from.len() > 1 {
            println!("{}\n", path.display());
        }
        print!("{}", results.table());
        let scores = results.method_scores();
        if scores
            .iter()
            .any(|(name, _)| saner_shared::metrics::paper::rows(name).is_some())
        {
            print!(
                "\n{}",
                saner_shared::metrics::comparison_table(&results.tasks, &scores)
            );
        }
        runs.push(scores);
        println!();
    }
    if runs.len() > 1 {
        print!("{}", saner_shared::metrics::seeds_table(&runs));
    }
    Ok(())
}
