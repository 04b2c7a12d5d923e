use super::plots::{self, ActivitySpan, Region, Series};
use super::{CommonArgs, EwcArgs, MethodChoice, SequentialArgs, SingleArgs};
use crate::cli::{Variant, variant_of};
use crate::device::select;
use crate::robot::Action;
use crate::robot::urdf::Urdf;
use crate::sim::episode::{self, Policy};
use crate::sim::task::{Setting, Task, settings};
use crate::sim_cmd::SimArgs;
use crate::store::write_atomically;
use crate::train::fit_report;
use anyhow::{Context, bail};
use burn::prelude::*;
use clap::ValueEnum;
use saner_shared::cloud::EndEffectorPrism;
use saner_shared::demo::{Demonstration, Observation};
use saner_shared::learn::{
    Clear, ClearConfig, ContinualLearner, DemoStore, Ewc, EwcConfig, LearnEvent, LearnerRef, LearnerSettings,
    ModuleScore, Networks, Saner, SanerConfig, StepReport, TaskStream,
};
use saner_shared::metrics::{SequentialScores, average, markdown_table};
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{AbipLossWeights, AbipVariant};
use saner_shared::pipeline::{Augmentation, CloudPipeline};
use saner_shared::rng::Rng;
use serde::{Deserialize, Serialize};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The paper's timesteps per task (T).
const PAPER_TASK_TIMESTEPS: u64 = 10_000;

/// The sizes a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProfileName {
    /// The main job's: SANER and CLEAR on the four tasks in about 9 minutes on two CPU cores
    /// (the budget is 20): 600 timesteps per task, 3 cm / 6 cm voxels (a bottle is a few
    /// dozen points, the oven handle a row; at 6 cm the bottle is a handful), 320 px frames, 3
    /// trials per setting, activations every 40 timesteps. It leaves half the budget for
    /// slower machines: the single-task runs that learned more needed far more updates than
    /// the budget holds (RESULTS.md: 1,500 updates of the plain trainer for 0.2 out of
    /// distribution on bottle to sink).
    Quick,
    /// The paper's: 10,000 timesteps per task, 1 cm / 2.5 cm voxels, 640 px, 3 trials.
    Paper,
}

/// Every size of a run, as recorded in its results.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    pub name: ProfileName,
    pub steps_per_task: u64,
    pub trials: usize,
    pub current_voxel: f32,
    pub context_voxel: f32,
    /// Spacing of the end-effector lattice the action stream inserts, m: no finer than the
    /// cloud around it, or the gripper outweighs the scene.
    pub lattice_spacing: f32,
    pub width: usize,
    pub policy_learning_rate: f64,
    pub critic_learning_rate: f64,
    /// The MRP stream's locality cost for every learner, in place of the paper's per-method
    /// value (100 single-task and EWC, 200 CLEAR, 1,200 SANER); `None` keeps the paper's.
    /// Absent in results written before it existed, which kept the paper's.
    #[serde(default)]
    pub mrp_locality: Option<f32>,
}

impl Profile {
    /// The profile `name` without overrides.
    pub fn named(name: ProfileName) -> Self {
        match name {
            ProfileName::Quick => Self {
                name: ProfileName::Quick,
                steps_per_task: 600,
                trials: 3,
                current_voxel: 0.03,
                context_voxel: 0.06,
                lattice_spacing: 0.04,
                width: 320,
                // A hundred updates per task instead of 2,500: the paper's rates would barely
                // move the networks.
                policy_learning_rate: 1e-3,
                critic_learning_rate: 1e-3,
                // The paper's per-learner values. An MRP locality of 1e4 makes the MRP follow a
                // moved bottle after 1,500 updates (RESULTS.md, "The MRP follows the object
                // when its locality is 100 times the paper's"), but at this profile's 150 it
                // measured no better (one seed of the main job, Table 1's bottle to sink
                // worse); `--mrp-locality-cost` sets it.
                mrp_locality: None,
            },
            ProfileName::Paper => Self {
                name: ProfileName::Paper,
                steps_per_task: 10_000,
                trials: 3,
                current_voxel: 0.01,
                context_voxel: 0.025,
                lattice_spacing: 0.02,
                width: 640,
                policy_learning_rate: 3e-4,
                critic_learning_rate: 1e-4,
                mrp_locality: None,
            },
        }
    }

    pub fn from_args(args: &CommonArgs) -> anyhow::Result<Self> {
        let mut p = Self::named(args.profile);
        if let Some(v) = args.steps_per_task {
            p.steps_per_task = v;
        }
        if let Some(v) = args.trials {
            p.trials = v;
        }
        if let Some(v) = args.current_voxel {
            p.current_voxel = v;
        }
        if let Some(v) = args.context_voxel {
            p.context_voxel = v;
        }
        if let Some(v) = args.width {
            p.width = v;
        }
        if let Some(v) = args.mrp_locality_cost {
            if !(v.is_finite() && v >= 0.0) {
                bail!("--mrp-locality-cost must be a finite, non-negative weight, not {v}");
            }
            p.mrp_locality = Some(v);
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

    /// This run's timesteps per task over the paper's.
    fn compression(&self) -> f64 {
        self.steps_per_task as f64 / PAPER_TASK_TIMESTEPS as f64
    }

    pub fn learner_settings(&self) -> LearnerSettings {
        LearnerSettings {
            pipeline: CloudPipeline {
                current_voxel: self.current_voxel,
                context_voxel: self.context_voxel,
                augmentation: Augmentation::training(),
                prism: EndEffectorPrism {
                    insertion_spacing: self.lattice_spacing,
                    ..EndEffectorPrism::default()
                },
                ..CloudPipeline::default()
            },
            plan: SamplingPlan::default(),
        }
    }

    /// SANER with this profile's learning rates and its clocks set for a shorter task (the
    /// paper's are 10,000 timesteps):
    /// - activations (each with a drift check) every 1.5 % of a task (150 timesteps in the
    ///   paper), but never more often than every 40 timesteps (10 updates), justified per
    ///   update: a drift check compares a critic with its anchor, and a few updates apart that
    ///   difference is noise;
    /// - the factors decay by the paper's amount per activation period (γ^150): they act only
    ///   at activations and drift checks, and exist to give the critic's uncertainty time to
    ///   converge, so what must be kept is how many activations a new module's bonus lasts
    ///   (3: 100 × 0.99^150 a period falls below 1 after 460 timesteps) and how many drift
    ///   checks a source's upper-bound protection lasts (k_s,ub = 100 × 0.995^150 a period:
    ///   6). Where the period is 1.5 % of the task this is also the paper's share of a task;
    ///   where the 40-timestep floor holds, the factors last longer in share of a task than in
    ///   the paper. A per-timestep scaling kept the share instead and measured worse: at 880
    ///   timesteps a task a source's protection lasted two checks, and SANER created six
    ///   modules within the first task (`events.jsonl`, 2026-12-20);
    /// - the chance of a sample exchange per activation raised by as much as activations are
    ///   fewer, so a task sees the paper's expected 6.7 exchanges (0.1 of 66.7 activations).
    pub fn saner_config(&self) -> SanerConfig {
        let c = self.compression().min(1.0);
        let paper = SanerConfig::default();
        let activation_every = ((paper.activation_every as f64 * c).round() as u64).max(40);
        let paper_activations = PAPER_TASK_TIMESTEPS as f64 / paper.activation_every as f64;
        let activations = self.steps_per_task as f64 / activation_every as f64;
        let exchange_probability = (f64::from(paper.exchange_probability) * paper_activations / activations)
            .clamp(f64::from(paper.exchange_probability), 1.0) as f32;
        let per_period = paper.activation_every as f64 / activation_every as f64;
        let per_timestep = |gamma: f32| (f64::from(gamma).powf(per_period)) as f32;
        SanerConfig {
            policy_weights: self.loss_weights(paper.policy_weights),
            policy_learning_rate: self.policy_learning_rate,
            critic_learning_rate: self.critic_learning_rate,
            activation_every,
            activation_decay: per_timestep(paper.activation_decay),
            upper_bound_decay: per_timestep(paper.upper_bound_decay),
            exchange_probability,
            ..paper
        }
    }

    pub fn clear_config(&self) -> ClearConfig {
        let paper = ClearConfig::default();
        ClearConfig {
            learning_rate: self.policy_learning_rate,
            weights: self.loss_weights(paper.weights),
            ..paper
        }
    }

    /// A learner's loss weights (the paper's column for it) with this profile's MRP locality.
    pub fn loss_weights(&self, paper: AbipLossWeights) -> AbipLossWeights {
        AbipLossWeights {
            mrp_locality: self.mrp_locality.unwrap_or(paper.mrp_locality),
            ..paper
        }
    }

    /// EWC with this profile's learning rate; its frames per task (4,000) and before the
    /// penalty (2,000) keep their share of a shorter task, and the quick profile averages 20
    /// batches into the Fisher instead of 100.
    pub fn ewc_config(&self, lambda: f32) -> EwcConfig {
        let c = self.compression().min(1.0);
        let paper = EwcConfig::default();
        EwcConfig {
            learning_rate: self.policy_learning_rate,
            weights: self.loss_weights(paper.weights),
            lambda,
            task_frames: ((paper.task_frames as f64 * c) as usize).max(16),
            min_frames: ((paper.min_frames as f64 * c) as u64).max(4),
            fisher_batches: if self.name == ProfileName::Quick { 20 } else { 100 },
            ..paper
        }
    }

    /// The simulator as the experiments run it. The IK accepts a target it meets within 3 cm
    /// and 0.5 rad (the expert's demonstrations use 1 cm): a learned target a little off the
    /// 5-degree-of-freedom arm's reach is carried out as nearly as the arm can, as the
    /// original system's optimising IK did, instead of ending the episode.
    pub fn sim_args(&self, urdf: Option<PathBuf>) -> SimArgs {
        SimArgs {
            urdf,
            depth_dropout: 0.0,
            width: self.width,
            ik_position_tolerance: 0.03,
            ik_angle_tolerance: 0.5,
        }
    }
}

/// The expert's two demonstrations of each task, recorded in the simulator, in one store.
pub fn prepare_demos(
    urdf: &Urdf,
    sim: &SimArgs,
    tasks: &[Task],
) -> anyhow::Result<(DemoStore, Vec<Vec<u32>>)> {
    // The expert's targets are exactly reachable: record with the simulator's strict IK.
    let sim = SimArgs {
        ik_position_tolerance: 0.01,
        ik_angle_tolerance: 0.35,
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

/// One scored episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalRecord {
    pub setting: String,
    pub trial: usize,
    pub score: f32,
    pub steps: usize,
    pub end: String,
    /// The module that acted (SANER's choice at the episode's start).
    pub module: Option<usize>,
    /// Why it acted: every module's critic on the episode's first observation.
    #[serde(default)]
    pub scores: Vec<ModuleScore>,
    /// Wall-clock seconds the episode took (building the scene, the policy, the simulator).
    #[serde(default)]
    pub wall_seconds: f64,
}

/// A task's score over its settings and trials.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Evaluation {
    pub task: Task,
    pub mean: f64,
    pub std: f64,
    pub episodes: Vec<EvalRecord>,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// A learner acting in the simulator: it picks its module on the episode's first observation.
struct LearnerPolicy<'a> {
    learner: &'a mut dyn ContinualLearner,
    rng: Rng,
    module: Option<usize>,
    scores: Vec<ModuleScore>,
}

impl Policy for LearnerPolicy<'_> {
    fn act(&mut self, context: &Observation, current: &Observation) -> anyhow::Result<Action> {
        if self.module.is_none() {
            let (module, scores) = self.learner.begin_episode(context, &mut self.rng)?;
            self.module = Some(module);
            self.scores = scores;
        }
        Ok(self.learner.act(context, current, &mut self.rng)?.decision.action)
    }
}

/// Scores learners in the simulator: `trials` episodes per setting.
#[derive(Debug)]
pub struct Evaluator<'a> {
    pub urdf: &'a Urdf,
    pub sim: SimArgs,
    pub trials: usize,
    pub seed: u64,
}

impl Evaluator<'_> {
    /// Score `learner` on `task` in the `chosen` settings; `keyframes` is the task's
    /// demonstration length (the episode's N).
    pub fn evaluate(
        &self,
        learner: &mut dyn ContinualLearner,
        task: Task,
        chosen: &[Setting],
        keyframes: usize,
    ) -> anyhow::Result<Evaluation> {
        let mut episodes = Vec::new();
        let modular = learner.method() == saner_shared::learn::Method::Saner;
        for s in chosen {
            for trial in 0..self.trials {
                let s = s.trial(trial);
                let started = Instant::now();
                let mut world = episode::simulate(self.urdf, &s, self.sim.options(s.seed)?)?;
                let mut policy = LearnerPolicy {
                    learner: &mut *learner,
                    rng: Rng::seed_from_u64(self.seed ^ s.seed),
                    module: None,
                    scores: Vec::new(),
                };
                let report = episode::run_episode(&mut world, &s, keyframes, &mut policy)
                    .with_context(|| format!("evaluating {task} in {} (trial {trial})", s.name))?;
                let wall_seconds = started.elapsed().as_secs_f64();
                episodes.push(EvalRecord {
                    setting: s.name.to_owned(),
                    trial,
                    score: report.score,
                    steps: report.steps,
                    end: format!("{:?}", report.end),
                    module: if modular { policy.module } else { None },
                    scores: policy.scores,
                    wall_seconds,
                });
            }
        }
        let scores: Vec<f64> = episodes.iter().map(|e| f64::from(e.score)).collect();
        let (mean, std) = mean_std(&scores);
        Ok(Evaluation {
            task,
            mean,
            std,
            episodes,
        })
    }
}

fn out_dir(args: &CommonArgs, kind: &str) -> anyhow::Result<PathBuf> {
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

fn write_json<T: Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    let json = serde_json::to_vec_pretty(value)?;
    write_atomically(path, &json).with_context(|| format!("writing {}", path.display()))
}

/// What a sequential run measured for one learner.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MethodResults {
    pub name: String,
    /// R_i, R_{i,∅}, R_{i,i-1}, R_{i,i}, R_{i,N}; null where not measured.
    #[serde(default)]
    pub single: Vec<Option<f64>>,
    #[serde(default)]
    pub untrained: Vec<Option<f64>>,
    #[serde(default)]
    pub before: Vec<Option<f64>>,
    #[serde(default)]
    pub after: Vec<Option<f64>>,
    #[serde(default)]
    pub last: Vec<Option<f64>>,
    /// Every evaluation: after which task, on which task, the episodes.
    #[serde(default)]
    pub evaluations: Vec<(String, Evaluation)>,
    #[serde(default)]
    pub modules: usize,
    #[serde(default)]
    pub train_seconds: f64,
    #[serde(default)]
    pub eval_seconds: f64,
}

/// `results.json` of a sequential run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SequentialResults {
    #[serde(default = "results_format")]
    pub format: String,
    #[serde(default = "one")]
    pub version: u32,
    pub tasks: Vec<String>,
    pub methods: Vec<MethodResults>,
    #[serde(default)]
    pub profile: Option<Profile>,
}

fn results_format() -> String {
    RESULTS_FORMAT.to_owned()
}

fn one() -> u32 {
    1
}

const RESULTS_FORMAT: &str = "saner-sequential-results";

impl MethodResults {
    pub fn scores(&self) -> SequentialScores {
        SequentialScores {
            single: self.single.clone(),
            untrained: self.untrained.clone(),
            before: self.before.clone(),
            after: self.after.clone(),
            last: self.last.clone(),
        }
    }
}

impl SequentialResults {
    /// Every method's name and R values, as the metrics tables take them.
    pub fn method_scores(&self) -> Vec<(String, SequentialScores)> {
        self.methods
            .iter()
            .map(|m| (m.name.clone(), m.scores()))
            .collect()
    }

    pub fn table(&self) -> String {
        markdown_table(&self.tasks, &self.method_scores())
    }
}

pub fn read_results(path: &Path) -> anyhow::Result<SequentialResults> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let results: SequentialResults = serde_json::from_slice(&bytes).with_context(|| {
        format!(
            "{} is not a results file (tasks and methods with R values)",
            path.display()
        )
    })?;
    if results.format != RESULTS_FORMAT || results.version > 1 {
        bail!(
            "{}: format {:?} version {}; this build reads {RESULTS_FORMAT:?} version 1",
            path.display(),
            results.format,
            results.version
        );
    }
    if results.tasks.is_empty() {
        bail!("{}: no tasks", path.display());
    }
    for m in &results.methods {
        for (name, values) in [
            ("single", &m.single),
            ("untrained", &m.untrained),
            ("before", &m.before),
            ("after", &m.after),
            ("last", &m.last),
        ] {
            if values.len() > results.tasks.len() {
                bail!(
                    "{}: {}'s {name} has {} values for {} tasks",
                    path.display(),
                    m.name,
                    values.len(),
                    results.tasks.len()
                );
            }
        }
    }
    Ok(results)
}

/// The learner a method names, on `device` (autodiff).
fn make_learner(
    method: MethodChoice,
    profile: &Profile,
    variant: AbipVariant,
    lambda: f32,
    seed: u64,
    device: &Device,
) -> Box<dyn ContinualLearner> {
    let networks = Networks::paper(variant, seed);
    let settings = profile.learner_settings();
    match method {
        MethodChoice::Saner => Box::new(Saner::new(profile.saner_config(), settings, networks, device)),
        MethodChoice::Clear => Box::new(Clear::new(profile.clear_config(), settings, networks, device)),
        MethodChoice::Ewc => Box::new(Ewc::new(profile.ewc_config(lambda), settings, networks, device)),
    }
}

/// The training log of one learner: every step's losses in a CSV file of its own, and every
/// learner event as a JSON line in the results folder's `events.jsonl`, which the runs of a
/// folder share.
struct TrainLog {
    file: std::fs::File,
    /// Unbuffered: each event is one `write` of a whole line to a file opened for appending,
    /// so the methods that run side by side never split each other's lines.
    events_file: std::fs::File,
    /// Who the events are of, in `events.jsonl` (`"method"`).
    learner: String,
    events: Vec<LearnEvent>,
    losses: Vec<(u64, f32)>,
}

impl TrainLog {
    fn new(path: &Path, learner: &str) -> anyhow::Result<Self> {
        let events_path = path.with_file_name("events.jsonl");
        let events_file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&events_path)
            .with_context(|| format!("opening {}", events_path.display()))?;
        let mut file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        file.write_all(
            b"timestep,task,module,policy_total,position,rotation,gripper,mrp_locality,action_locality,offset,penalty,critic_total,critic_score,critic_uncertainty\n",
        )?;
        Ok(Self {
            file,
            events_file,
            learner: learner.to_owned(),
            events: Vec::new(),
            losses: Vec::new(),
        })
    }

    /// `events` as JSON lines, each with the learner and the task it happened in, and kept
    /// for the plots.
    fn log_events(&mut self, task: usize, events: &[LearnEvent]) -> anyhow::Result<()> {
        for e in events {
            let mut line = serde_json::to_value(e)?;
            if let Some(fields) = line.as_object_mut() {
                fields.insert("method".into(), self.learner.clone().into());
                fields.insert("task".into(), task.into());
            }
            let mut bytes = serde_json::to_vec(&line)?;
            bytes.push(b'\n');
            self.events_file.write_all(&bytes)?;
        }
        self.events.extend_from_slice(events);
        Ok(())
    }

    fn flush(&mut self) -> anyhow::Result<()> {
        self.file.flush()?;
        self.events_file.flush()?;
        Ok(())
    }

    fn record(&mut self, task: usize, r: &StepReport) -> anyhow::Result<()> {
        let opt = |v: Option<f32>| v.map_or(String::new(), |v| v.to_string());
        let p = r.policy;
        writeln!(
            self.file,
            "{},{task},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.timesteps,
            r.module,
            opt(p.map(|l| l.total)),
            opt(p.map(|l| l.position)),
            opt(p.map(|l| l.rotation)),
            opt(p.map(|l| l.gripper)),
            opt(p.map(|l| l.mrp_locality)),
            opt(p.map(|l| l.action_locality)),
            opt(p.map(|l| l.offset)),
            opt(p.map(|l| l.penalty)),
            opt(r.critic.map(|c| c.total)),
            opt(r.critic.map(|c| c.score)),
            opt(r.critic.map(|c| c.uncertainty)),
        )?;
        if let Some(p) = p {
            self.losses.push((r.timesteps, p.position));
        }
        self.log_events(task, &r.events)
    }
}

/// Train `learner` on one task's stream for `steps` timesteps.
#[allow(clippy::too_many_arguments)]
fn train_task(
    learner: &mut dyn ContinualLearner,
    store: &DemoStore,
    demos: &[u32],
    steps: u64,
    task_index: usize,
    label: &str,
    seed: u64,
    log: &mut TrainLog,
) -> anyhow::Result<()> {
    let batch = 4;
    let mut stream = TaskStream::new(demos.to_vec(), seed ^ (task_index as u64) << 20);
    let mut rng = Rng::seed_from_u64(seed).fork(task_index as u64 + 1);
    let bar = progress(steps, label);
    let mut done = 0;
    while done < steps {
        let frames = stream.next_batch(store, batch)?;
        let report = learner.train(store, &frames, &mut rng)?;
        for e in &report.events {
            if let LearnEvent::Created {
                timestep,
                source,
                module,
                ..
            } = e
            {
                bar.suspend(|| {
                    tracing::info!(
                        timestep,
                        source,
                        module,
                        "drift: module {module} created from {source}"
                    )
                });
            }
        }
        log.record(task_index, &report)?;
        done += frames.len() as u64;
        bar.set_position(done.min(steps));
        if let Some(p) = report.policy {
            bar.set_message(format!(
                "{label} (position loss {:.1e}, {} modules)",
                p.position,
                learner.module_count()
            ));
        }
    }
    bar.finish_and_clear();
    Ok(())
}

fn ood_settings(task: Task) -> Vec<Setting> {
    settings(task)
        .into_iter()
        .filter(|s| !s.in_distribution)
        .collect()
}

fn keyframes_of(store: &DemoStore, demos: &[u32]) -> usize {
    demos
        .first()
        .and_then(|&d| store.demonstrations().get(d as usize))
        .map_or(10, |d| d.keyframes.len())
}

fn regions(tasks: &[Task], steps: u64) -> Vec<Region> {
    tasks
        .iter()
        .enumerate()
        .map(|(i, t)| Region {
            label: format!("{}: {}", i + 1, t.name()),
            start: (i as u64 * steps) as f64,
            end: ((i as u64 + 1) * steps) as f64,
        })
        .collect()
}

pub fn sequential(args: &SequentialArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let profile = Profile::from_args(&args.common)?;
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let out = out_dir(&args.common, "sequential")?;
    let urdf = crate::sim::load_urdf(args.common.urdf.as_deref())?;
    let sim = profile.sim_args(args.common.urdf.clone());
    let selected = select(args.common.device)?;
    let device = selected.device.clone().autodiff();
    let tasks = Task::ALL.to_vec();
    println!(
        "sequential: {} on {} ({} timesteps per task, {} trial(s) per setting, voxels {} / {} m, {} px, {} seed(s) from {}), results in {}",
        args.methods
            .iter()
            .map(|m| format!("{m:?}"))
            .collect::<Vec<_>>()
            .join(", "),
        selected.description,
        profile.steps_per_task,
        profile.trials,
        profile.current_voxel,
        profile.context_voxel,
        profile.width,
        args.seeds,
        args.common.seed,
        out.display()
    );
    let (store, ids) = prepare_demos(&urdf, &sim, &tasks)?;
    let single: Option<Vec<Option<f64>>> = match &args.single {
        Some(path) => Some(read_single(path, &tasks)?),
        None => None,
    };
    let mut runs = Vec::new();
    for k in 0..args.seeds {
        let seed = args.common.seed + k as u64;
        let dir = if args.seeds == 1 {
            out.clone()
        } else {
            let dir = out.join(format!("seed-{seed}"));
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            println!(
                "\nseed {seed} ({} of {}), results in {}",
                k + 1,
                args.seeds,
                dir.display()
            );
            dir
        };
        let run = SequentialRun {
            args,
            profile,
            urdf: &urdf,
            sim: &sim,
            device: &device,
            tasks: &tasks,
            store: &store,
            ids: &ids,
            single: single.as_deref(),
        };
        runs.push(run.run(seed, &dir)?);
    }
    let names: Vec<String> = tasks.iter().map(|t| t.name().to_owned()).collect();
    if args.seeds > 1 {
        let per_seed: Vec<_> = runs.iter().map(SequentialResults::method_scores).collect();
        let seeds_table = saner_shared::metrics::seeds_table(&per_seed);
        let mut md = format!(
            "# Sequential tasks over {} seeds (the paper's Table 3), simulated kitchen\n\nSeeds {} to {}; every seed's folder holds its own results.json, table.md and plots.\n\n{seeds_table}",
            args.seeds,
            args.common.seed,
            args.common.seed + args.seeds as u64 - 1
        );
        for (k, r) in runs.iter().enumerate() {
            md.push_str(&format!(
                "\n## Seed {}\n\n{}",
                args.common.seed + k as u64,
                r.table()
            ));
        }
        write_atomically(&out.join("summary.md"), md.as_bytes())?;
        println!("\n{seeds_table}");
    } else if let Some(r) = runs.first() {
        println!(
            "\n{}",
            saner_shared::metrics::comparison_table(&names, &r.method_scores())
        );
    }
    println!(
        "results: {} (results.json, table.md, events.jsonl, losses-*.csv, *.svg{}); {:.0} s in all",
        out.display(),
        if args.seeds > 1 {
            ", summary.md, one folder per seed"
        } else {
            ""
        },
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// What every seed of a sequential run shares.
struct SequentialRun<'a> {
    args: &'a SequentialArgs,
    profile: Profile,
    urdf: &'a Urdf,
    sim: &'a SimArgs,
    device: &'a Device,
    tasks: &'a [Task],
    store: &'a DemoStore,
    ids: &'a [Vec<u32>],
    single: Option<&'a [Option<f64>]>,
}

impl SequentialRun<'_> {
    /// One seed's run of every method, written to `out`. The methods run side by side, each
    /// on its own thread: their training shares the cores' thread pool, and their evaluation
    /// episodes (the simulator renders on one core) overlap, which is most of what running
    /// them in turn would leave idle.
    fn run(&self, seed: u64, out: &Path) -> anyhow::Result<SequentialResults> {
        let (args, profile, tasks) = (self.args, self.profile, self.tasks);
        let mut results = SequentialResults {
            format: RESULTS_FORMAT.to_owned(),
            version: 1,
            tasks: tasks.iter().map(|t| t.name().to_owned()).collect(),
            methods: Vec::new(),
            profile: Some(profile),
        };
        let finished: Vec<anyhow::Result<(MethodResults, TrainLog)>> = std::thread::scope(|scope| {
            let runs: Vec<_> = args
                .methods
                .iter()
                .map(|&method| scope.spawn(move || self.run_method(method, seed, out)))
                .collect();
            runs.into_iter()
                .map(|run| {
                    run.join()
                        .unwrap_or_else(|_| Err(anyhow::anyhow!("a method's thread panicked")))
                })
                .collect()
        });
        let mut all_logs = Vec::new();
        for run in finished {
            let (m, log) = run?;
            all_logs.push((m.name.clone(), log));
            results.methods.push(m);
        }
        write_json(&out.join("results.json"), &results)?;
        let table = results.table();
        let md = format!(
            "# Sequential tasks (the paper's Table 3), simulated kitchen\n\nProfile {:?}: {} timesteps per task, {} trial(s) on each of the 3 out-of-distribution settings, voxels {} / {} m, {} px. Single-task R_i: {}.\n\n{table}",
            profile.name,
            profile.steps_per_task,
            profile.trials,
            profile.current_voxel,
            profile.context_voxel,
            profile.width,
            if args.single.is_some() {
                "from --single"
            } else {
                "not measured (-I left out)"
            }
        );
        let md = format!(
            "{md}\n## Beside the paper's real robot\n\n{}",
            saner_shared::metrics::comparison_table(&results.tasks, &results.method_scores())
        );
        write_atomically(&out.join("table.md"), md.as_bytes())?;
        sequential_plots(out, tasks, profile.steps_per_task, &results, &all_logs)?;
        Ok(results)
    }

    /// One method's run over every task: train, then evaluate on the paper's schedule.
    fn run_method(
        &self,
        method: MethodChoice,
        seed: u64,
        out: &Path,
    ) -> anyhow::Result<(MethodResults, TrainLog)> {
        let (args, profile, tasks, store, ids) = (self.args, self.profile, self.tasks, self.store, self.ids);
        let evaluator = Evaluator {
            urdf: self.urdf,
            sim: self.sim.clone(),
            trials: profile.trials,
            seed,
        };
        let name = format!("{method:?}").to_uppercase();
        let mut learner = make_learner(
            method,
            &profile,
            AbipVariant::Full,
            args.lambda,
            seed,
            self.device,
        );
        let mut log = TrainLog::new(&out.join(format!("losses-{}.csv", name.to_lowercase())), &name)?;
        let n = tasks.len();
        let mut m = MethodResults {
            name: learner.method().name().to_owned(),
            single: self.single.map(<[Option<f64>]>::to_vec).unwrap_or_default(),
            untrained: Vec::new(),
            before: vec![None; n],
            after: vec![None; n],
            last: vec![None; n],
            evaluations: Vec::new(),
            modules: 0,
            train_seconds: 0.0,
            eval_seconds: 0.0,
        };
        for (i, &task) in tasks.iter().enumerate() {
            let t0 = Instant::now();
            let label = format!("{} {}/{} {}", m.name, i + 1, n, task.name());
            train_task(
                learner.as_mut(),
                store,
                &ids[i],
                profile.steps_per_task,
                i,
                &label,
                seed,
                &mut log,
            )?;
            if method == MethodChoice::Ewc {
                let mut rng = Rng::seed_from_u64(seed ^ 0xe3c).fork(i as u64);
                let events = learner.end_task(store, &mut rng)?;
                log.log_events(i, &events)?;
            }
            m.train_seconds += t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            // The paper's schedule: the task just trained and the next, then all at the end.
            let mut evaluate_task = |j: usize, after: &str, learner: &mut dyn ContinualLearner| {
                let e = evaluator.evaluate(
                    learner,
                    tasks[j],
                    &ood_settings(tasks[j]),
                    keyframes_of(store, &ids[j]),
                )?;
                println!(
                    "  {:<6} after {:<17} on {:<17} {:.2} ± {:.2}",
                    m.name,
                    after,
                    tasks[j].name(),
                    e.mean,
                    e.std
                );
                let mean = e.mean;
                m.evaluations.push((after.to_owned(), e));
                anyhow::Ok(mean)
            };
            let r = evaluate_task(i, task.name(), learner.as_mut())?;
            m.after[i] = Some(r);
            if i + 1 < n {
                let r = evaluate_task(i + 1, task.name(), learner.as_mut())?;
                m.before[i + 1] = Some(r);
            }
            if i + 1 == n {
                m.last[i] = Some(r);
                for j in 0..n - 1 {
                    let r = evaluate_task(j, task.name(), learner.as_mut())?;
                    m.last[j] = Some(r);
                }
            }
            m.eval_seconds += t1.elapsed().as_secs_f64();
            println!(
                "{}",
                account(learner.as_ref(), &m.name, task.name(), &m.evaluations)
            );
        }
        m.modules = learner.module_count();
        if args.save_library {
            let dir = out.join(format!("library-{}", name.to_lowercase()));
            crate::store::library::save(learner.as_ref(), &dir)?;
            println!("  {} skill library: {}", m.name, dir.display());
        }
        log.flush()?;
        Ok((m, log))
    }
}

/// A short account of a learner after a task: its modules, and which acted in each
/// evaluation made after that task, with the critics' mean score for the one that acted.
fn account(
    learner: &dyn ContinualLearner,
    method: &str,
    after: &str,
    evaluations: &[(String, Evaluation)],
) -> String {
    let modules = match learner.state() {
        LearnerRef::Saner(saner) => saner
            .modules
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let origin = match m.source {
                    Some(s) => format!("from {s} at {}", m.created_at),
                    None => "the first".to_owned(),
                };
                let state = if m.frozen { "frozen" } else { "learning" };
                format!("{i} ({state}, {origin})")
            })
            .collect::<Vec<_>>()
            .join(", "),
        _ => "one network".to_owned(),
    };
    let mut lines = vec![format!("    {method} after {after}: modules {modules}")];
    for (_, e) in evaluations.iter().filter(|(a, _)| a == after) {
        let mut acted: std::collections::BTreeMap<usize, (usize, f32)> = Default::default();
        for ep in &e.episodes {
            if let Some(module) = ep.module {
                let score = ep
                    .scores
                    .iter()
                    .find(|s| s.module == module)
                    .map_or(f32::NAN, |s| s.score);
                let entry = acted.entry(module).or_insert((0, 0.0));
                entry.0 += 1;
                entry.1 += score;
            }
        }
        if acted.is_empty() {
            continue;
        }
        let who = acted
            .iter()
            .map(|(module, (count, total))| {
                format!("module {module} x{count} (critic {:.2})", total / *count as f32)
            })
            .collect::<Vec<_>>()
            .join(", ");
        lines.push(format!("      on {}: {who}", e.task.name()));
    }
    lines.join("\n")
}

/// The critics over a SANER run: at every drift check, the active module's score v, its
/// anchor's and the band between the bounds; at every activation, each module's score.
fn critic_plot(path: &Path, name: &str, events: &[LearnEvent], regions: &[Region]) -> anyhow::Result<()> {
    let mut checks = [
        Series {
            name: "active module's v (drift check)".into(),
            points: Vec::new(),
        },
        Series {
            name: "its anchor's v".into(),
            points: Vec::new(),
        },
        Series {
            name: "lower bound v - |u|".into(),
            points: Vec::new(),
        },
        Series {
            name: "upper bound v + 2 (1 + f_ub) |u| (capped at 4)".into(),
            points: Vec::new(),
        },
    ];
    let mut per_module: Vec<Series> = Vec::new();
    for e in events {
        match e {
            LearnEvent::DriftChecked {
                timestep,
                score,
                anchor_score,
                lower,
                upper,
                ..
            } => {
                let t = *timestep as f64;
                for (series, value) in checks
                    .iter_mut()
                    .zip([*score, *anchor_score, *lower, upper.min(4.0)])
                {
                    series.points.push((t, f64::from(value)));
                }
            }
            LearnEvent::Activated { timestep, scores, .. } => {
                for s in scores {
                    while per_module.len() <= s.module {
                        per_module.push(Series {
                            name: format!("module {}'s v (activation)", per_module.len()),
                            points: Vec::new(),
                        });
                    }
                    per_module[s.module]
                        .points
                        .push((*timestep as f64, f64::from(s.score)));
                }
            }
            _ => {}
        }
    }
    let series: Vec<Series> = checks
        .into_iter()
        .chain(per_module)
        .filter(|s| !s.points.is_empty())
        .collect();
    if series.is_empty() {
        return Ok(());
    }
    plots::line_chart(
        path,
        &format!("{name}: critic scores and drift bounds over training"),
        "timestep",
        "activation score",
        &series,
        regions,
        false,
    )?;
    Ok(())
}

fn read_single(path: &Path, tasks: &[Task]) -> anyhow::Result<Vec<Option<f64>>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let single: SingleResults = serde_json::from_slice(&bytes)
        .with_context(|| format!("{} is not a single-task results file", path.display()))?;
    if single.format != "saner-single-results" || single.version > 1 {
        bail!(
            "{}: format {:?} version {}; --single takes a `saner experiment single` results.json",
            path.display(),
            single.format,
            single.version
        );
    }
    Ok(tasks
        .iter()
        .map(|t| single.tasks.iter().find(|r| r.task == *t).map(|r| r.ood.mean))
        .collect())
}

fn sequential_plots(
    out: &Path,
    tasks: &[Task],
    steps: u64,
    results: &SequentialResults,
    logs: &[(String, TrainLog)],
) -> anyhow::Result<()> {
    let regions = regions(tasks, steps);
    let series: Vec<Series> = logs
        .iter()
        .map(|(name, log)| Series {
            name: format!("{name} position loss"),
            points: log
                .losses
                .iter()
                .map(|&(t, l)| (t as f64, f64::from(l)))
                .collect(),
        })
        .collect();
    if let Err(e) = plots::line_chart(
        &out.join("losses.svg"),
        "Policy position loss (squared error, m²) over training",
        "timestep",
        "position loss",
        &series,
        &regions,
        true,
    ) {
        tracing::warn!(error = %e, "no loss plot");
    }
    for (name, log) in logs {
        let mut spans = Vec::new();
        let mut created = Vec::new();
        let mut current: Option<(usize, u64)> = None;
        for e in &log.events {
            match e {
                LearnEvent::Activated { timestep, module, .. } => {
                    if let Some((m, start)) = current {
                        spans.push(ActivitySpan {
                            module: m,
                            start: start as f64,
                            end: *timestep as f64,
                        });
                    }
                    current = Some((*module, *timestep));
                }
                LearnEvent::Created { timestep, module, .. } => created.push((*timestep as f64, *module)),
                _ => {}
            }
        }
        if let Some((m, start)) = current {
            spans.push(ActivitySpan {
                module: m,
                start: start as f64,
                end: (steps * tasks.len() as u64) as f64,
            });
        }
        if let Err(e) = critic_plot(
            &out.join(format!("critics-{}.svg", name.to_lowercase())),
            name,
            &log.events,
            &regions,
        ) {
            tracing::warn!(error = %e, "no critic plot");
        }
        if !spans.is_empty() {
            plots::module_activity(
                &out.join(format!("modules-{}.svg", name.to_lowercase())),
                &format!("{name}: active module over training"),
                &spans,
                &created,
                &regions,
            )?;
        }
    }
    let categories: Vec<String> = ["R_final", "ΔR", "ZSFT", "−F", "−I"].map(String::from).to_vec();
    let groups: Vec<(String, Vec<Option<f64>>)> = results
        .methods
        .iter()
        .map(|m| {
            let a = average(&m.scores().metrics());
            (
                m.name.clone(),
                vec![a.r_final, a.delta_r, a.zsft, a.recall, a.plasticity],
            )
        })
        .collect();
    for m in &results.methods {
        let per_task = m.scores().metrics();
        let series = |f: fn(&saner_shared::metrics::TaskMetrics) -> Option<f64>| {
            per_task.iter().map(f).collect::<Vec<_>>()
        };
        let groups = vec![
            ("R_final".to_owned(), series(|t| t.r_final)),
            ("ΔR".to_owned(), series(|t| t.delta_r)),
            ("ZSFT".to_owned(), series(|t| t.zsft)),
            ("−F".to_owned(), series(|t| t.recall)),
            ("−I".to_owned(), series(|t| t.plasticity)),
        ];
        if let Err(e) = plots::grouped_bars(
            &out.join(format!("metrics-{}.svg", m.name.to_lowercase())),
            &format!("{}: the five metrics per task", m.name),
            "score",
            &results.tasks,
            &groups,
        ) {
            tracing::warn!(error = %e, "no per-task metrics plot");
        }
    }
    if let Err(e) = plots::grouped_bars(
        &out.join("metrics.svg"),
        "The five metrics, averaged over the tasks",
        "score",
        &categories,
        &groups,
    ) {
        tracing::warn!(error = %e, "no metrics plot");
    }
    Ok(())
}

/// One task's single-task scores.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SingleTaskResult {
    pub task: Task,
    pub variant: Variant,
    /// Per setting.
    pub settings: Vec<Evaluation>,
    /// demo-0 and demo-1 together, and the out-of-distribution settings together.
    pub in_distribution: Evaluation,
    pub ood: Evaluation,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SingleResults {
    pub format: String,
    pub version: u32,
    pub profile: Profile,
    pub tasks: Vec<SingleTaskResult>,
}

fn pooled(task: Task, evals: &[&Evaluation]) -> Evaluation {
    let episodes: Vec<EvalRecord> = evals.iter().flat_map(|e| e.episodes.clone()).collect();
    let scores: Vec<f64> = episodes.iter().map(|e| f64::from(e.score)).collect();
    let (mean, std) = mean_std(&scores);
    Evaluation {
        task,
        mean,
        std,
        episodes,
    }
}

/// What a single-task run shares between its tasks or variants.
struct SingleRun<'a> {
    profile: &'a Profile,
    common: &'a CommonArgs,
    urdf: &'a Urdf,
    device: &'a Device,
    out: &'a Path,
}

impl SingleRun<'_> {
    /// Train ABIP `variant` with CLEAR on `task` alone and score it, on every setting or on the
    /// out-of-distribution ones only.
    fn run(&self, task: Task, variant: Variant, ood_only: bool) -> anyhow::Result<SingleTaskResult> {
        let (profile, common) = (self.profile, self.common);
        let sim = profile.sim_args(common.urdf.clone());
        let (store, ids) = prepare_demos(self.urdf, &sim, &[task])?;
        // ABIP alone, as the paper's Tables 1 and 2 train it: CLEAR on the one task, with the
        // ablation table's loss weights (MRP locality 100, action locality 10, offset 100, the
        // MRP locality as the profile sets it), not the continual-learning table's CLEAR
        // column.
        let networks = Networks::paper(variant_of(variant), common.seed);
        let config = ClearConfig {
            weights: profile.loss_weights(AbipLossWeights::SINGLE_TASK),
            ..profile.clear_config()
        };
        let mut learner: Box<dyn ContinualLearner> = Box::new(Clear::new(
            config,
            profile.learner_settings(),
            networks,
            self.device,
        ));
        let variant_name = variant
            .to_possible_value()
            .map_or(String::new(), |v| v.get_name().to_owned());
        let label = format!("CLEAR {} {variant_name}", task.name());
        let mut log = TrainLog::new(
            &self
                .out
                .join(format!("losses-{}-{variant_name}.csv", task.name())),
            &label,
        )?;
        train_task(
            learner.as_mut(),
            &store,
            &ids[0],
            profile.steps_per_task,
            0,
            &label,
            common.seed,
            &mut log,
        )?;
        log.flush()?;
        let n = keyframes_of(&store, &ids[0]);
        let evaluator = Evaluator {
            urdf: self.urdf,
            sim,
            trials: profile.trials,
            seed: common.seed,
        };
        let mut per_setting = Vec::new();
        for s in settings(task)
            .into_iter()
            .filter(|s| !ood_only || !s.in_distribution)
        {
            let e = evaluator.evaluate(learner.as_mut(), task, std::slice::from_ref(&s), n)?;
            println!("  {label:<36} {:<7} {:.2} ± {:.2}", s.name, e.mean, e.std);
            per_setting.push((s.in_distribution, e));
        }
        let ind: Vec<&Evaluation> = per_setting.iter().filter(|(i, _)| *i).map(|(_, e)| e).collect();
        let ood: Vec<&Evaluation> = per_setting.iter().filter(|(i, _)| !*i).map(|(_, e)| e).collect();
        Ok(SingleTaskResult {
            task,
            variant,
            in_distribution: pooled(task, &ind),
            ood: pooled(task, &ood),
            settings: per_setting.into_iter().map(|(_, e)| e).collect(),
        })
    }
}

fn cell(e: &Evaluation) -> String {
    format!("{:.2} ± {:.2}", e.mean, e.std)
}

pub fn single(args: &SingleArgs) -> anyhow::Result<()> {
    let profile = Profile::from_args(&args.common)?;
    let out = out_dir(&args.common, "single")?;
    let urdf = crate::sim::load_urdf(args.common.urdf.as_deref())?;
    let device = select(args.common.device)?.device.autodiff();
    let tasks = if args.tasks.is_empty() {
        Task::ALL.to_vec()
    } else {
        args.tasks.clone()
    };
    let mut results = SingleResults {
        format: "saner-single-results".to_owned(),
        version: 1,
        profile,
        tasks: Vec::new(),
    };
    let run = SingleRun {
        profile: &profile,
        common: &args.common,
        urdf: &urdf,
        device: &device,
        out: &out,
    };
    for task in tasks {
        results.tasks.push(run.run(task, Variant::Full, false)?);
        write_json(&out.join("results.json"), &results)?;
    }
    let mut md = String::from(
        "# Single task (the paper's Table 1), simulated kitchen\n\n| task | demo settings | out of distribution | per setting |\n| --- | --- | --- | --- |\n",
    );
    for r in &results.tasks {
        let per: Vec<String> = r
            .settings
            .iter()
            .map(|e| {
                format!(
                    "{} {}",
                    e.episodes.first().map_or("", |x| x.setting.as_str()),
                    cell(e)
                )
            })
            .collect();
        md.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            r.task.name(),
            cell(&r.in_distribution),
            cell(&r.ood),
            per.join(", ")
        ));
    }
    write_atomically(&out.join("table.md"), md.as_bytes())?;
    println!("\n{md}\nresults: {}", out.display());
    Ok(())
}

pub fn ablations(args: &CommonArgs) -> anyhow::Result<()> {
    let profile = Profile::from_args(args)?;
    let out = out_dir(args, "ablations")?;
    let urdf = crate::sim::load_urdf(args.urdf.as_deref())?;
    let device = select(args.device)?.device.autodiff();
    let mut results = SingleResults {
        format: "saner-ablation-results".to_owned(),
        version: 1,
        profile,
        tasks: Vec::new(),
    };
    for variant in [
        Variant::Full,
        Variant::NoMrpLocality,
        Variant::NoOffsetLocality,
        Variant::SingleStream,
        Variant::NoMrp,
    ] {
        let run = SingleRun {
            profile: &profile,
            common: args,
            urdf: &urdf,
            device: &device,
            out: &out,
        };
        results.tasks.push(run.run(Task::BottleToSink, variant, true)?);
        write_json(&out.join("results.json"), &results)?;
    }
    let mut md = String::from(
        "# ABIP ablations (the paper's Table 2): bottle to sink, out of distribution\n\n| variant | score |\n| --- | --- |\n",
    );
    for r in &results.tasks {
        let name = r
            .variant
            .to_possible_value()
            .map_or(String::new(), |v| v.get_name().to_owned());
        md.push_str(&format!("| {name} | {} |\n", cell(&r.ood)));
    }
    write_atomically(&out.join("table.md"), md.as_bytes())?;
    println!("\n{md}\nresults: {}", out.display());
    Ok(())
}

pub fn ewc(args: &EwcArgs) -> anyhow::Result<()> {
    let profile = Profile::from_args(&args.common)?;
    let out = out_dir(&args.common, "ewc")?;
    let urdf = crate::sim::load_urdf(args.common.urdf.as_deref())?;
    let sim = profile.sim_args(args.common.urdf.clone());
    let selected = select(args.common.device)?;
    let device = selected.device.clone().autodiff();
    let inference = selected.device.clone();
    let tasks = Task::ALL.to_vec();
    let (store, ids) = prepare_demos(&urdf, &sim, &tasks)?;
    // Each task's demonstrations once, for the error measured again and again below.
    let task_demos: Vec<Vec<Demonstration>> = ids
        .iter()
        .map(|task| {
            task.iter()
                .filter_map(|&d| store.demonstrations().get(d as usize).cloned())
                .collect()
        })
        .collect();
    // Mean position error (cm) of the EWC policy over every transition of task j's
    // demonstrations, without augmentation.
    let demo_error = |ewc: &Ewc, j: usize| -> anyhow::Result<f64> {
        let fit = fit_report(
            &ewc.trainer.model.valid(),
            &task_demos[j],
            &ewc.settings.pipeline,
            1,
            args.common.seed,
            &inference,
        )?;
        Ok(f64::from(fit.mean_error) * 100.0)
    };
    let mut curves: Vec<serde_json::Value> = Vec::new();
    for &lambda in &args.lambdas {
        let networks = Networks::paper(AbipVariant::Full, args.common.seed);
        let mut ewc = Ewc::new(
            profile.ewc_config(lambda),
            profile.learner_settings(),
            networks,
            &device,
        );
        let mut series: Vec<Series> = tasks
            .iter()
            .map(|t| Series {
                name: format!("error on {}", t.name()),
                points: Vec::new(),
            })
            .collect();
        let mut log = TrainLog::new(
            &out.join(format!("losses-lambda-{lambda:e}.csv")),
            &format!("EWC lambda {lambda:e}"),
        )?;
        let bar = progress(
            profile.steps_per_task * tasks.len() as u64,
            &format!("EWC λ {lambda:e}"),
        );
        let mut rng = Rng::seed_from_u64(args.common.seed);
        for (i, _) in tasks.iter().enumerate() {
            let mut stream = TaskStream::new(ids[i].clone(), args.common.seed ^ (i as u64) << 20);
            let mut done = 0;
            while done < profile.steps_per_task {
                if ewc.timesteps.is_multiple_of(args.eval_every.max(4)) {
                    for (j, s) in series.iter_mut().enumerate() {
                        let e = demo_error(&ewc, j)?;
                        s.points.push((ewc.timesteps as f64, e));
                    }
                }
                let frames = stream.next_batch(&store, 4)?;
                let report = ewc.train(&store, &frames, &mut rng)?;
                log.record(i, &report)?;
                done += frames.len() as u64;
                bar.inc(frames.len() as u64);
            }
            let events = ewc.end_task(&store, &mut rng)?;
            log.log_events(i, &events)?;
        }
        log.flush()?;
        bar.finish_and_clear();
        for (j, s) in series.iter_mut().enumerate() {
            let e = demo_error(&ewc, j)?;
            s.points.push((ewc.timesteps as f64, e));
        }
        plots::line_chart(
            &out.join(format!("ewc-lambda-{lambda:e}.svg")),
            &format!("EWC, λ = {lambda:e}: error on the demonstrations"),
            "timestep",
            "mean position error (cm)",
            &series,
            &regions(&tasks, profile.steps_per_task),
            false,
        )?;
        println!(
            "EWC λ {lambda:e}: final error per task (cm): {}",
            series
                .iter()
                .map(|s| format!("{:.1}", s.points.last().map_or(f64::NAN, |p| p.1)))
                .collect::<Vec<_>>()
                .join(", ")
        );
        curves.push(serde_json::json!({
            "lambda": lambda,
            "series": series.iter().map(|s| serde_json::json!({"name": s.name, "points": s.points})).collect::<Vec<_>>(),
        }));
    }
    write_json(
        &out.join("results.json"),
        &serde_json::json!({"format": "saner-ewc-results", "version": 1, "profile": profile, "curves": curves}),
    )?;
    println!("results: {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Timesteps until `factor`, decaying by `gamma` a timestep, falls below 1.
    fn until_below_one(factor: f64, gamma: f32) -> f64 {
        factor.ln() / -f64::from(gamma).ln()
    }

    /// `--mrp-locality-cost` gives every learner one MRP locality and keeps the rest of each
    /// learner's column; without it both profiles keep the paper's columns whole.
    #[test]
    fn an_mrp_locality_override_reaches_every_learner_and_nothing_else() {
        for name in [ProfileName::Quick, ProfileName::Paper] {
            let paper = Profile::named(name);
            assert_eq!(paper.clear_config().weights, AbipLossWeights::CLEAR);
            assert_eq!(paper.saner_config().policy_weights, AbipLossWeights::SANER);
            assert_eq!(paper.ewc_config(1e4).weights, AbipLossWeights::EWC);
            let set = Profile {
                mrp_locality: Some(1e4),
                ..paper
            };
            for (weights, column) in [
                (set.clear_config().weights, AbipLossWeights::CLEAR),
                (set.saner_config().policy_weights, AbipLossWeights::SANER),
                (set.ewc_config(1e4).weights, AbipLossWeights::EWC),
                (
                    set.loss_weights(AbipLossWeights::SINGLE_TASK),
                    AbipLossWeights::SINGLE_TASK,
                ),
            ] {
                assert_eq!(weights.mrp_locality, 1e4);
                assert_eq!(
                    (weights.actor, weights.action_locality, weights.offset),
                    (column.actor, column.action_locality, column.offset)
                );
            }
        }
    }

    /// A shorter run keeps the paper's clocks per activation: a new module's activation bonus
    /// and a source's upper-bound factor fade over as many activation periods as in the
    /// paper (at 600 timesteps a task, where the 40-timestep floor holds, and at 4,000, where
    /// the period is the paper's 1.5 % of a task and so is the share), and a task sees as
    /// many sample exchanges.
    #[test]
    fn a_compressed_run_keeps_the_papers_clocks_per_activation() {
        let paper = SanerConfig::default();
        let mut profile = Profile::named(ProfileName::Quick);
        let periods = |config: &SanerConfig, factor: f64, decay: fn(&SanerConfig) -> f32| {
            until_below_one(factor, decay(config)) / config.activation_every as f64
        };
        for steps in [600, 4_000] {
            profile.steps_per_task = steps;
            let config = profile.saner_config();
            for (what, factor, decay) in [
                (
                    "f_act",
                    100.0,
                    (|c: &SanerConfig| c.activation_decay) as fn(&SanerConfig) -> f32,
                ),
                ("f_ub", 100.0, |c: &SanerConfig| c.upper_bound_decay),
            ] {
                let (theirs, ours) = (periods(&paper, factor, decay), periods(&config, factor, decay));
                assert!(
                    (ours / theirs - 1.0).abs() < 1e-3,
                    "{what} at {steps} timesteps a task: {ours} periods against {theirs}"
                );
            }
        }
        profile.steps_per_task = 4_000;
        let config = profile.saner_config();
        assert_eq!(config.activation_every, 60, "1.5 % of 4,000 timesteps");
        profile.steps_per_task = 600;
        let config = profile.saner_config();
        let exchanges = |config: &SanerConfig, steps: u64| {
            f64::from(config.exchange_probability) * steps as f64 / config.activation_every as f64
        };
        let (theirs, ours) = (exchanges(&paper, 10_000), exchanges(&config, 600));
        assert!(
            (ours - theirs).abs() < 0.05,
            "{ours} exchanges a task against {theirs}"
        );
        assert!(
            config.activation_every >= 40,
            "a drift check every {} timesteps",
            config.activation_every
        );
        // The paper's own length keeps the paper's values.
        profile.steps_per_task = 10_000;
        let full = profile.saner_config();
        assert_eq!(
            (
                full.activation_decay,
                full.upper_bound_decay,
                full.activation_every,
                full.exchange_probability
            ),
            (
                paper.activation_decay,
                paper.upper_bound_decay,
                paper.activation_every,
                paper.exchange_probability
            )
        );
    }
}
