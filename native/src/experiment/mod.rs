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

pub mod ablations;
pub mod evaluation;
pub mod ewc;
pub mod fit;
pub mod plots;
pub mod profile;
pub mod results;
pub mod sequential;
pub mod single;
pub mod task_training;

pub use evaluation::{EvalRecord, Evaluation, Evaluator};
pub use profile::{NetworkSize, Profile, ProfileName};
pub use results::{MethodResults, SequentialResults};

use evaluation::mean_std;
use results::RESULTS_FORMAT;
use single::{SingleResults, SingleRun, cell};
use task_training::{TrainLog, keyframes_of, make_learner, ood_settings, regions, train_task};

use crate::device::DeviceChoice;
use crate::robot::kinematics::IkOptions;
use crate::robot::urdf::Urdf;
use crate::sim::SimConfig;
use crate::sim::episode;
use crate::sim::task::{Task, settings};
use crate::store::write_atomically;
use anyhow::{Context, bail};
use clap::ValueEnum;
use saner_shared::learn::DemoStore;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Which learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodChoice {
    Saner,
    Clear,
    Ewc,
}

/// What every experiment is run with.
#[derive(Debug, Clone)]
pub struct ExperimentSettings {
    pub profile: Profile,
    /// The robot's URDF; `None` is the default (see [`crate::sim::urdf_path`]).
    pub urdf: Option<PathBuf>,
    pub device: DeviceChoice,
    /// Seeds the weights, the stream of transitions, augmentation and sampling.
    pub seed: u64,
    /// The results folder; `None` is `saner-results/<experiment>-<time>`. It must not exist.
    pub out: Option<PathBuf>,
    /// Record every evaluation episode as a ROS 2 bag under this folder.
    pub record: Option<PathBuf>,
}

/// Table 3's run.
#[derive(Debug, Clone)]
pub struct SequentialSettings {
    pub common: ExperimentSettings,
    /// The learners to compare, in this order.
    pub methods: Vec<MethodChoice>,
    /// EWC's λ when EWC is among the methods.
    pub lambda: f32,
    /// A `saner experiment single` results.json with the R_i of the -I column.
    pub single: Option<PathBuf>,
    /// Save each learner's final skill library under the results folder.
    pub save_library: bool,
    /// Seeds `seed`, `seed + 1`, ...: each a folder `seed-<s>`, metrics as mean ± spread.
    pub seeds: usize,
}

/// Table 1's run.
#[derive(Debug, Clone)]
pub struct SingleSettings {
    pub common: ExperimentSettings,
    /// The tasks; empty means all four.
    pub tasks: Vec<Task>,
    /// Seeds run one after another, from `common.seed` up.
    pub seeds: usize,
}

/// The appendix figure's run.
#[derive(Debug, Clone)]
pub struct EwcSettings {
    pub common: ExperimentSettings,
    pub lambdas: Vec<f32>,
    /// Measure the error on every task's demonstrations every this many timesteps.
    pub eval_every: u64,
}

/// The expert's two demonstrations of each task, recorded in the simulator, in one store.
pub fn prepare_demos(
    urdf: &Urdf,
    sim: &SimConfig,
    tasks: &[Task],
) -> anyhow::Result<(DemoStore, Vec<Vec<u32>>)> {
    // The expert's targets are exactly reachable: record with the simulator's strict IK.
    let sim = SimConfig {
        ik: IkOptions::default(),
        ..sim.clone()
    };
    let mut store = DemoStore::new();
    let mut ids = Vec::new();
    let bar = progress((tasks.len() * 2) as u64, "recording the expert's demonstrations");
    for &task in tasks {
        let mut task_ids = Vec::new();
        for s in settings(task).into_iter().filter(|s| s.in_distribution) {
            let demo = episode::record_demonstration(urdf, &s, sim.options(s.seed)?)
                .with_context(|| format!("recording {task} in {}", s.name))?;
            task_ids.push(store.add(demo)?);
            bar.inc(1);
        }
        ids.push(task_ids);
    }
    bar.finish_and_clear();
    Ok((store, ids))
}

/// Every progress bar of the process, so the bars of methods that run side by side are drawn
/// one under the other instead of over each other.
static BARS: std::sync::LazyLock<indicatif::MultiProgress> =
    std::sync::LazyLock::new(indicatif::MultiProgress::new);

pub fn progress(len: u64, message: &str) -> indicatif::ProgressBar {
    let bar = BARS.add(indicatif::ProgressBar::new(len));
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg:40} {bar:30} {pos}/{len} {elapsed_precise} eta {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(message.to_owned());
    bar
}

/// The results folder, made now. Callers check what can fail before any work (the URDF, the
/// device, the files they read) first, so a run that could not start leaves no empty folder
/// that would refuse its retry with the same `--out`.
fn out_dir(args: &ExperimentSettings, kind: &str) -> anyhow::Result<PathBuf> {
    let dir = match &args.out {
        Some(d) => d.clone(),
        None => {
            let secs = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0);
            PathBuf::from("saner-results").join(format!("{kind}-{secs}"))
        }
    };
    if dir.exists() {
        bail!("{} already exists; choose another --out", dir.display());
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

/// The folder the `k`-th of `seeds` seeds (seed `seed`) writes into: the results folder itself
/// when there is one seed, else its `seed-<s>` folder, made now and announced.
fn seed_dir(out: &Path, seeds: usize, k: usize, seed: u64) -> anyhow::Result<PathBuf> {
    if seeds == 1 {
        return Ok(out.to_path_buf());
    }
    let dir = out.join(format!("seed-{seed}"));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    println!(
        "\nseed {seed} ({} of {seeds}), results in {}",
        k + 1,
        dir.display()
    );
    Ok(dir)
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    let json = serde_json::to_vec_pretty(value)?;
    write_atomically(path, &json).with_context(|| format!("writing {}", path.display()))
}
