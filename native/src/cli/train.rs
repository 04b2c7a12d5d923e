//! `saner train`: teach a skill library its tasks one after another, as the robot would learn
//! them, with a generation saved every few updates so that nothing is lost on a crash, and
//! `--resume` to go on from the newest complete generation.
//!
//! A resumed run continues exactly: besides the learner (weights, both Adams, anchors, the
//! factors, every replay buffer with its keys, SANER's schedule), each generation stores where
//! the run stands (task, timesteps drawn in it) and the state of both generators, the one that
//! draws the stream of transitions and the one behind augmentation, sampling and SANER's
//! coin flips. So a run killed and resumed any number of times ends with the same library, bit
//! for bit, as one that ran straight through (the `train_resume` test checks it). Nothing is
//! reseeded on resume.

use crate::device::{DeviceChoice, select};
use crate::experiment::{MethodChoice, NetworkSize, Profile, ProfileName};
use crate::store::demonstrations::{self, read_for_training};
use crate::store::library::{self, DemoSource, GenerationExtras};
use anyhow::{Context, bail};
use burn::prelude::*;
use clap::{Args, ValueEnum};
use saner_shared::camera::ImageOrientation;
use saner_shared::demo::Demonstration;
use saner_shared::learn::{self as learn, ContinualLearner, DemoStore, LearnEvent, TaskStream, task_rng};
use saner_shared::model::AbipVariant;
use saner_shared::rng::Rng;
use saner_shared::synthetic::SyntheticKitchen;
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The skill library folder. A new run needs it absent or empty; --resume continues the
    /// run in it.
    #[arg(long, value_name = "DIR", default_value = "saner-library")]
    pub library: PathBuf,

    /// Continue the interrupted run in --library from its newest complete generation, with the
    /// demonstrations, tasks and settings it was started with. Of the other options only
    /// --device and --save-every apply; the run is bit-exact on the device it began on.
    #[arg(long)]
    pub resume: bool,

    #[arg(long, value_enum, default_value_t = LibraryMethod::Saner)]
    pub method: LibraryMethod,

    /// One task's demonstrations: a folder of recordings (with their labels) or keyframe
    /// folders; rejected ones are left out. Repeat the option for
    /// each task, in the order the robot learns them; the learner is never told which task a
    /// transition belongs to.
    #[arg(long = "demos", value_name = "DIR", required_unless_present_any = ["synthetic", "resume"])]
    pub demos: Vec<PathBuf>,

    /// Instead of --demos, two built-in synthetic tasks: reach a bottle on a counter, then
    /// reach a toaster oven's handle (two demonstrations each, rendered in memory).
    #[arg(long, conflicts_with = "demos")]
    pub synthetic: bool,

    /// Sizes and learning rates: `paper` is the paper's (10,000 timesteps per task, 1 cm
    /// voxels, 3e-4), `quick` trains in minutes on a CPU (600 timesteps, 6 cm voxels, 1e-3).
    #[arg(long, value_enum, default_value_t = ProfileName::Paper)]
    pub profile: ProfileName,

    /// Timesteps (demonstrated transitions drawn, 4 per update) per task; overrides the
    /// profile.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps_per_task: Option<u64>,

    /// Grid pooling voxel of the current frame, m; overrides the profile.
    #[arg(long)]
    pub current_voxel: Option<f32>,

    /// Grid pooling voxel of the context frame, m; overrides the profile.
    #[arg(long)]
    pub context_voxel: Option<f32>,

    /// Network widths: the paper's, or about a tenth of them (for tests and a first try).
    #[arg(long, value_enum, default_value_t = NetworkSize::Paper)]
    pub network: NetworkSize,

    /// Write a generation every this many updates (and always at the end of each task, at the
    /// end, and on Ctrl-C).
    #[arg(long, default_value_t = 25, value_parser = clap::value_parser!(u64).range(1..))]
    pub save_every: u64,

    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,

    /// Seed for the weights, the stream of transitions, augmentation and sampling.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LibraryMethod {
    /// The ensemble of ABIP modules with critics, which creates and freezes modules itself.
    Saner,
    /// One ABIP with a reservoir replay buffer (the paper's baseline).
    Clear,
}

const RUN_FORMAT: &str = "saner-training-run";
const RUN_VERSION: u32 = 1;

/// Where a run stands, stored in every generation it writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    pub format: String,
    pub version: u32,
    pub method: LibraryMethod,
    pub seed: u64,
    pub tasks: Vec<RunTask>,
    /// The task in progress; `tasks.len()` when the run is done.
    pub task: usize,
    /// Timesteps drawn so far in the task in progress.
    pub task_timesteps: u64,
    /// The generators of the task in progress, after the last update; `None` at a task's
    /// start, where they are seeded from `seed` and the task's index.
    pub stream_rng: Option<[u64; 4]>,
    pub train_rng: Option<[u64; 4]>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunTask {
    pub name: String,
    /// Indices into the library's demonstrations.
    pub demos: Vec<u32>,
    pub steps: u64,
}

impl RunState {
    fn done(&self) -> bool {
        self.task >= self.tasks.len()
    }

    /// The stream and generator of the task in progress, fresh or as saved.
    fn generators(&self) -> anyhow::Result<(TaskStream, Rng)> {
        let task = &self.tasks[self.task];
        let fresh_stream = || TaskStream::for_task(task.demos.clone(), self.seed, self.task);
        let fresh_rng = || task_rng(self.seed, self.task);
        let stream = match self.stream_rng {
            Some(state) => TaskStream::from_state(task.demos.clone(), state)
                .context("the saved stream generator state is impossible (all zero)")?,
            None => fresh_stream(),
        };
        let rng = match self.train_rng {
            Some(state) => {
                Rng::from_state(state).context("the saved generator state is impossible (all zero)")?
            }
            None => fresh_rng(),
        };
        Ok((stream, rng))
    }
}

/// The two built-in synthetic tasks, as named sources.
fn synthetic_demonstrations() -> Vec<(String, Demonstration)> {
    let o = ImageOrientation::RotatedClockwise;
    let mut demos = Vec::new();
    for (i, (seed, shift)) in [(1, [0.0, 0.0]), (2, [-0.04, 0.03])].into_iter().enumerate() {
        let mut d = SyntheticKitchen::with_bottle_shift(seed, shift)
            .without_oven()
            .reach_demonstration(o);
        d.task = "bottle-reach".to_owned();
        demos.push((format!("synthetic:bottle-reach/{i}"), d));
    }
    for (i, seed) in [3, 4].into_iter().enumerate() {
        let mut d = SyntheticKitchen::new(seed).handle_reach_demonstration(o);
        d.task = "handle-reach".to_owned();
        demos.push((format!("synthetic:handle-reach/{i}"), d));
    }
    demos
}

/// Read the demonstrations a source string names: a folder, or a built-in synthetic one.
fn read_source(source: &str, synthetic: &[(String, Demonstration)]) -> anyhow::Result<Demonstration> {
    if source.starts_with("synthetic:") {
        return synthetic
            .iter()
            .find(|(s, _)| s == source)
            .map(|(_, d)| d.clone())
            .with_context(|| format!("no built-in demonstration {source:?}"));
    }
    demonstrations::read(Path::new(source))
        .map(|(d, _)| d)
        .with_context(|| format!("reading the demonstration {source}"))
}

/// Demonstrations with the source each was read from.
type Sourced = Vec<(String, Demonstration)>;
/// Tasks by name, each with its demonstrations' indices.
type Tasks = Vec<(String, Vec<u32>)>;

/// The demonstrations of a new run, grouped into tasks in the order given.
fn gather(args: &TrainArgs) -> anyhow::Result<(Sourced, Tasks)> {
    let mut all: Vec<(String, Demonstration)> = Vec::new();
    let mut tasks = Vec::new();
    if args.synthetic {
        for (source, demo) in synthetic_demonstrations() {
            let index = all.len() as u32;
            match tasks
                .iter_mut()
                .find(|(name, _): &&mut (String, Vec<u32>)| *name == demo.task)
            {
                Some((_, ids)) => ids.push(index),
                None => tasks.push((demo.task.clone(), vec![index])),
            }
            all.push((source, demo));
        }
        return Ok((all, tasks));
    }
    for dir in &args.demos {
        let found = read_for_training(dir)
            .with_context(|| format!("reading demonstrations from {}", dir.display()))?;
        if found.is_empty() {
            bail!("{} holds no demonstrations", dir.display());
        }
        let name = found[0].1.task.clone();
        if let Some((path, other)) = found.iter().find(|(_, d)| d.task != name) {
            bail!(
                "{} mixes tasks: {} is {:?}, the first is {name:?}; give each task its own --demos folder",
                dir.display(),
                path.display(),
                other.task
            );
        }
        let mut ids = Vec::new();
        for (path, demo) in found {
            ids.push(all.len() as u32);
            let source = std::path::absolute(&path).unwrap_or(path);
            all.push((source.to_string_lossy().into_owned(), demo));
        }
        tasks.push((name, ids));
    }
    Ok((all, tasks))
}

fn store_of(demos: &[(String, Demonstration)]) -> anyhow::Result<(DemoStore, Vec<DemoSource>)> {
    let mut store = DemoStore::new();
    let mut sources = Vec::new();
    for (source, demo) in demos {
        sources.push(DemoSource {
            source: source.clone(),
            task: demo.task.clone(),
            keyframes: demo.keyframes.len(),
            crc32: Some(library::demonstration_crc32(demo)),
        });
        store
            .add(demo.clone())
            .with_context(|| format!("the demonstration {source}"))?;
    }
    Ok((store, sources))
}

fn profile_of(args: &TrainArgs) -> Profile {
    let mut profile = Profile::named(args.profile);
    if let Some(s) = args.steps_per_task {
        profile.steps_per_task = s;
    }
    if let Some(v) = args.current_voxel {
        profile.current_voxel = v;
    }
    if let Some(v) = args.context_voxel {
        profile.context_voxel = v;
    }
    profile
}

fn new_learner(args: &TrainArgs, profile: &Profile, device: &Device) -> Box<dyn ContinualLearner> {
    let method = match args.method {
        LibraryMethod::Saner => MethodChoice::Saner,
        LibraryMethod::Clear => MethodChoice::Clear,
    };
    profile.learner_config(method, 0.0).build(
        profile.learner_settings(),
        args.network.networks(AbipVariant::Full, args.seed),
        device,
    )
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let selected = select(args.device)?;
    let device = selected.device.clone().autodiff();
    let dir = &args.library;

    if dir
        .file_name()
        .is_some_and(|n| n.to_string_lossy().starts_with("gen-"))
        && dir.parent().is_some_and(|p| p.join(library::POINTER).exists())
    {
        bail!(
            "{} is one generation of a library; pass the library folder, {}",
            dir.display(),
            dir.parent().map_or_else(String::new, |p| p.display().to_string())
        );
    }
    if dir.exists() && !dir.is_dir() {
        bail!("{} is a file, not a library folder", dir.display());
    }
    let (mut learner, store, sources, mut state) = if args.resume {
        let loaded = library::load_library(dir, &device)
            .with_context(|| format!("--resume: loading {}", dir.display()))?;
        let run = loaded.run.with_context(|| {
            format!(
                "{} was not written by `saner train` (it has no training run to resume)",
                loaded.generation.display()
            )
        })?;
        let state: RunState = serde_json::from_value(run)
            .with_context(|| format!("{}: the training run's record", loaded.generation.display()))?;
        if state.format != RUN_FORMAT || state.version > RUN_VERSION {
            bail!(
                "{}: training run format {:?} version {}; this build reads {RUN_FORMAT:?} up to {RUN_VERSION}",
                loaded.generation.display(),
                state.format,
                state.version
            );
        }
        let synthetic = if loaded
            .demonstrations
            .iter()
            .any(|d| d.source.starts_with("synthetic:"))
        {
            synthetic_demonstrations()
        } else {
            Vec::new()
        };
        let mut demos = Vec::new();
        for d in &loaded.demonstrations {
            let demo = read_source(&d.source, &synthetic)?;
            let changed = d.crc32.is_some_and(|c| c != library::demonstration_crc32(&demo));
            if changed {
                bail!(
                    "{} changed since the run began (relabelled or re-recorded): resuming would not continue the same run",
                    d.source
                );
            }
            if demo.task != d.task || demo.keyframes.len() != d.keyframes {
                bail!(
                    "{} changed since the run began: task {:?} with {} keyframes, the library expects {:?} with {}",
                    d.source,
                    demo.task,
                    demo.keyframes.len(),
                    d.task,
                    d.keyframes
                );
            }
            demos.push((d.source.clone(), demo));
        }
        let (store, sources) = store_of(&demos)?;
        tracing::info!(
            generation = %loaded.generation.display(),
            timesteps = loaded.learner.timesteps(),
            "resuming"
        );
        (loaded.learner, store, sources, state)
    } else {
        if dir.exists() && library::holds_library(dir) {
            bail!(
                "{} already holds a skill library; pass --resume to continue its run, or choose another --library",
                dir.display()
            );
        }
        let has_other_files = std::fs::read_dir(dir).is_ok_and(|mut entries| {
            entries.any(|e| e.is_ok_and(|e| !e.file_name().to_string_lossy().starts_with('.')))
        });
        if has_other_files {
            bail!(
                "{} is not empty and holds no library; a new library needs an absent or empty folder",
                dir.display()
            );
        }
        let (demos, tasks) = gather(args)?;
        let profile = profile_of(args);
        let (store, sources) = store_of(&demos)?;
        let state = RunState {
            format: RUN_FORMAT.to_owned(),
            version: RUN_VERSION,
            method: args.method,
            seed: args.seed,
            tasks: tasks
                .into_iter()
                .map(|(name, demos)| RunTask {
                    name,
                    demos,
                    steps: profile.steps_per_task,
                })
                .collect(),
            task: 0,
            task_timesteps: 0,
            stream_rng: None,
            train_rng: None,
        };
        (new_learner(args, &profile, &device), store, sources, state)
    };
    tracing::info!(
        device = %selected.description,
        method = ?state.method,
        tasks = state.tasks.len(),
        demonstrations = store.len(),
        "training the skill library {}",
        dir.display()
    );

    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst)) {
            tracing::warn!(error = %e, "Ctrl-C will stop without a final generation");
        }
    }
    let save = |learner: &dyn ContinualLearner, state: &RunState| -> anyhow::Result<PathBuf> {
        let extras = GenerationExtras {
            demonstrations: sources.clone(),
            run: Some(serde_json::to_value(state)?),
        };
        let folder = library::write_generation(dir, learner, &extras)?;
        tracing::info!(timesteps = learner.timesteps(), "saved {}", folder.display());
        Ok(folder)
    };

    let mut updates_since_save = 0;
    while !state.done() && !interrupted.load(Ordering::SeqCst) {
        let (mut stream, mut rng) = state.generators()?;
        let task = state.tasks[state.task].clone();
        let bar = crate::experiment::progress(task.steps, &task.name);
        bar.set_position(state.task_timesteps);
        let drawn = learn::train_task(
            learner.as_mut(),
            &store,
            &mut stream,
            &mut rng,
            state.task_timesteps,
            task.steps,
            |p| {
                for e in &p.report.events {
                    if let LearnEvent::Created { source, module, .. } = e {
                        bar.suspend(|| {
                            tracing::info!(source, module, "drift: module {module} created from {source}")
                        });
                    }
                }
                state.task_timesteps = p.drawn;
                state.stream_rng = Some(p.stream.state().1);
                state.train_rng = Some(p.rng.state());
                bar.set_position(p.drawn.min(task.steps));
                if let Some(l) = p.report.policy {
                    bar.set_message(format!(
                        "{} (position loss {:.1e}, {} modules)",
                        task.name,
                        l.position,
                        p.learner.module_count()
                    ));
                }
                updates_since_save += 1;
                if updates_since_save >= args.save_every && p.drawn < task.steps {
                    bar.suspend(|| save(p.learner, &state))?;
                    updates_since_save = 0;
                }
                anyhow::Ok(if interrupted.load(Ordering::SeqCst) {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                })
            },
        )
        .with_context(|| format!("training on {}", task.name))?;
        state.task_timesteps = drawn;
        bar.finish_and_clear();
        if state.task_timesteps >= task.steps {
            state.task += 1;
            state.task_timesteps = 0;
            state.stream_rng = None;
            state.train_rng = None;
            println!(
                "learned {} ({} timesteps): {} module(s)",
                task.name,
                task.steps,
                learner.module_count()
            );
        }
        save(learner.as_ref(), &state)?;
        updates_since_save = 0;
    }
    if interrupted.load(Ordering::SeqCst) && !state.done() {
        println!(
            "interrupted at timestep {}; `saner train --library {} --resume` goes on",
            learner.timesteps(),
            dir.display()
        );
    } else {
        println!(
            "the skill library {} knows {} task(s) after {} timesteps, with {} module(s)",
            dir.display(),
            state.tasks.len(),
            learner.timesteps(),
            learner.module_count()
        );
    }
    Ok(())
}
