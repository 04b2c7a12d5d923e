//! `saner sim`: the simulated kitchen from the command line.

use super::flags::{DdsFlags, SimFlags};
use crate::device::{DeviceChoice, select};
use crate::ros2::sim_server::SimServerConfig;
use crate::sim::SimConfig;
use crate::sim::episode::{self, EpisodeReport, ExpertPolicy, Policy, PolicyStep};
use crate::sim::task::{Setting, Task, probes, setting, settings};
use crate::store::checkpoint::load_module;
use crate::store::demonstrations::write_recorded;
use crate::store::episode_recorder::{episode_status, run_recorded};
use crate::store::training::{PolicySource, Variant};
use anyhow::Context;
use clap::{Args, Subcommand};
use saner_shared::demo::Observation;
use saner_shared::labels::Verdict;
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{Abip, AbipConfig, act};
use saner_shared::pipeline::CloudPipeline;
use saner_shared::rng::Rng;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// List every task's settings: the two demonstrations' (in distribution) and the
    /// out-of-distribution ones, each a seed and a description.
    List,
    /// Write the scripted expert's two demonstrations of each task (the demo-0 and demo-1
    /// settings), or its run in any other --setting, as keyframe folders under --out.
    Demos(DemosArgs),
    /// Run a policy in the simulated kitchen and score each episode with the paper's rubric.
    Eval(EvalArgs),
    /// The main job: write the expert's demonstrations, then replay one episode of each task
    /// with the expert and print its score.
    Run(RunArgs),
    /// Describe one setting as the simulator builds it: where every object is (base frame),
    /// the expert's keyframes, and how much of the head camera's frame each thing fills;
    /// optionally save that frame as a PNG.
    Show(ShowArgs),
    /// Serve the simulated Stretch over ROS 2 (DDS on loopback by default), in real time: the
    /// camera, joint state and TF topics, the FollowJointTrajectory action and the mode
    /// services of the stretch_ros2 driver, so that `saner robot --ros2` runs against it as
    /// against the real robot. Runs until Ctrl-C.
    Serve(SimServeArgs),
}

#[derive(Debug, Args)]
pub struct ShowArgs {
    #[arg(long, value_enum)]
    pub task: Task,

    #[arg(long, default_value = "demo-0")]
    pub setting: String,

    /// Save the head camera's colour frame (as stored: upright) here.
    #[arg(long, value_name = "FILE")]
    pub png: Option<PathBuf>,

    #[command(flatten)]
    pub sim: SimFlags,
}

#[derive(Debug, Args)]
pub struct DemosArgs {
    #[arg(long, value_name = "DIR", default_value = "saner-sim-demos")]
    pub out: PathBuf,

    /// Replace demonstration folders that already exist (each old folder is removed only
    /// after its replacement is complete). Without it an existing folder is an error.
    #[arg(long)]
    pub replace: bool,

    /// Only these tasks (all four by default).
    #[arg(long, value_enum)]
    pub task: Vec<Task>,

    /// Record the expert in these settings instead of the two demonstrations' (`demo-0`,
    /// `demo-1`): a setting's name (see `saner sim list`), `unseen` for every
    /// out-of-distribution one, `all`, or `probes` (the diagnostic settings). Recordings of
    /// unseen settings measure how a policy generalises (`saner train-policy --holdout`); a
    /// policy scored on those settings must never train on them.
    #[arg(long, value_name = "NAME")]
    pub setting: Vec<String>,

    #[command(flatten)]
    pub sim: SimFlags,
}

/// Which settings `sim demos` records for a task: the demonstrations' by default.
fn chosen_settings(task: Task, names: &[String]) -> anyhow::Result<Vec<Setting>> {
    if names.is_empty() {
        return Ok(settings(task).into_iter().filter(|s| s.in_distribution).collect());
    }
    let mut chosen: Vec<Setting> = Vec::new();
    for name in names {
        let found: Vec<Setting> = match name.as_str() {
            "all" => settings(task),
            "probes" => probes(task),
            "unseen" => settings(task)
                .into_iter()
                .filter(|s| !s.in_distribution)
                .collect(),
            one => vec![setting(task, one).with_context(|| {
                format!(
                    "{task} has no setting {one:?}; it has {}, or pass `unseen`, `all` or `probes`",
                    setting_names(task)
                )
            })?],
        };
        for s in found {
            if !chosen.iter().any(|c| c.name == s.name) {
                chosen.push(s);
            }
        }
    }
    Ok(chosen)
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A policy: a `saner train-policy` output folder (its newest checkpoint and variant) or a
    /// burnpack file; or `expert` for the scripted expert.
    #[arg(long, value_name = "DIR|FILE|expert")]
    pub policy: String,

    /// The ABIP variant of a --policy file (a training folder says which it is).
    #[arg(long, value_enum, default_value_t = Variant::Full)]
    pub variant: Variant,

    #[arg(long, value_enum)]
    pub task: Task,

    /// A setting of the task (see `saner sim list`), `all` (the demonstrations' and the
    /// unseen ones, as an experiment scores them) or `probes` (the diagnostic settings, each
    /// one change of an unseen setting: which of them a policy fails says why it fails an
    /// unseen one).
    #[arg(long, default_value = "all")]
    pub setting: String,

    /// Episodes per setting; each trial jitters the objects with its own seed.
    #[arg(long, default_value_t = 3)]
    pub trials: usize,

    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,

    /// Write every episode's report here as JSON.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,

    /// Record every episode as a ROS 2 bag under DIR, one folder each: the frames the policy
    /// saw, the agent's /saner/cloud, /saner/markers and /saner/status for a learned policy,
    /// each /saner/action, and labels.json with the task, every frame as a keyframe (pending)
    /// and the score. `saner demos list DIR` lists them.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,

    #[command(flatten)]
    pub sim: SimFlags,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Where the demonstrations go.
    #[arg(long, value_name = "DIR", default_value = "saner-sim-demos")]
    pub out: PathBuf,

    #[command(flatten)]
    pub sim: SimFlags,
}

pub fn run(command: &SimCommand) -> anyhow::Result<()> {
    match command {
        SimCommand::List => {
            for task in Task::ALL {
                println!("{task}");
                for s in settings(task).into_iter().chain(probes(task)) {
                    let kind = if s.probe {
                        "probe (diagnostic)"
                    } else if s.in_distribution {
                        "in distribution"
                    } else {
                        "out of distribution"
                    };
                    println!("  {:<14} seed {:<5} {kind:<20} {}", s.name, s.seed, s.description);
                }
            }
            Ok(())
        }
        SimCommand::Demos(args) => {
            let tasks = if args.task.is_empty() {
                Task::ALL.to_vec()
            } else {
                args.task.clone()
            };
            write_demos(
                &args.out,
                &tasks,
                &args.setting,
                &args.sim.config()?,
                args.replace,
            )
        }
        SimCommand::Eval(args) => eval(args),
        SimCommand::Show(args) => show(args),
        SimCommand::Serve(args) => crate::ros2::sim_server::run(&args.config()?),
        SimCommand::Run(args) => {
            // The expert's demonstrations are the same every run: a rerun replaces them.
            write_demos(&args.out, &Task::ALL, &[], &args.sim.config()?, true)?;
            println!("\nreplaying one episode of each task with the scripted expert:");
            let urdf = crate::sim::load_urdf(args.sim.urdf.as_deref())?;
            for task in Task::ALL {
                let s = setting(task, "demo-0").context("every task has a demo-0 setting")?;
                let report = expert_episode(&urdf, &s, &args.sim.config()?)?;
                print_report(&report);
            }
            Ok(())
        }
    }
}

fn write_demos(
    out: &Path,
    tasks: &[Task],
    setting_names: &[String],
    sim: &SimConfig,
    replace: bool,
) -> anyhow::Result<()> {
    let chosen: Vec<(Task, Vec<Setting>)> = tasks
        .iter()
        .map(|&task| Ok((task, chosen_settings(task, setting_names)?)))
        .collect::<anyhow::Result<_>>()?;
    let urdf = crate::sim::load_urdf(sim.urdf.as_deref())?;
    for (task, task_settings) in chosen {
        for s in task_settings {
            let started = Instant::now();
            let demo = episode::record_demonstration(&urdf, &s, sim.options(s.seed)?)
                .with_context(|| format!("recording {task} in {}", s.name))?;
            let folder = out.join(format!("{task}-{}", s.name));
            if folder.exists() && !replace {
                anyhow::bail!(
                    "{} already exists: pass --replace to write a new one in its place",
                    folder.display()
                );
            }
            let what = format!("recorded by the scripted expert in {}", s.name);
            replace_demonstration(&folder, &demo, &what)
                .with_context(|| format!("writing {}", folder.display()))?;
            println!(
                "{}: {} keyframes ({:.1} s)",
                folder.display(),
                demo.keyframes.len(),
                started.elapsed().as_secs_f64()
            );
        }
    }
    Ok(())
}

/// Write `demo` as the recording `folder`, accepted, replacing a folder already there only
/// once the new one is complete: a crash leaves either the old folder or the new one under
/// that name (and at worst a hidden leftover beside it).
fn replace_demonstration(
    folder: &Path,
    demo: &saner_shared::demo::Demonstration,
    what: &str,
) -> anyhow::Result<()> {
    let write = |to: &Path| write_recorded(to, demo, Verdict::Accepted, what);
    if !folder.exists() {
        return write(folder);
    }
    let name = folder
        .file_name()
        .and_then(|n| n.to_str())
        .context("a demonstration folder has a name")?;
    let parent = folder.parent().unwrap_or(Path::new("."));
    let fresh = parent.join(format!(".{name}.new"));
    let old = parent.join(format!(".{name}.old"));
    for leftover in [&fresh, &old] {
        if leftover.exists() {
            std::fs::remove_dir_all(leftover).with_context(|| format!("removing {}", leftover.display()))?;
        }
    }
    write(&fresh)?;
    std::fs::rename(folder, &old).with_context(|| format!("moving {} aside", folder.display()))?;
    std::fs::rename(&fresh, folder).with_context(|| format!("moving the new {} in", folder.display()))?;
    std::fs::remove_dir_all(&old).with_context(|| format!("removing {}", old.display()))?;
    Ok(())
}

fn expert_episode(
    urdf: &crate::robot::urdf::Urdf,
    s: &Setting,
    sim: &SimConfig,
) -> anyhow::Result<EpisodeReport> {
    let mut world = episode::simulate(urdf, s, sim.options(s.seed)?)?;
    let mut expert = ExpertPolicy::for_sim(&world, s.task)?;
    let keyframes = expert.keyframe_count();
    Ok(episode::run_episode(&mut world, s, keyframes, &mut expert)?)
}

fn print_report(r: &EpisodeReport) {
    println!(
        "{:<17} {:<7} score {:.1}  ({} steps, {:?}, {:.1} s simulated)",
        r.task.name(),
        r.setting,
        r.score,
        r.steps,
        r.end,
        r.seconds
    );
}

/// An ABIP policy acting in the simulator.
struct AbipPolicy {
    policy: Abip,
    /// The cloud pipeline the policy was trained with.
    pipeline: CloudPipeline,
    device: burn::prelude::Device,
    rng: Rng,
}

impl Policy for AbipPolicy {
    fn act(&mut self, context: &Observation, current: &Observation) -> anyhow::Result<PolicyStep> {
        let decision = act(
            &self.policy,
            &self.pipeline,
            &SamplingPlan::default(),
            context,
            current,
            &mut self.rng,
            &self.device,
        )?;
        Ok(PolicyStep::Learned {
            decision: Box::new(decision),
            module: None,
        })
    }
}

/// The setting `name` of `task`, or an error that lists the ones there are.
fn find_setting(task: Task, name: &str) -> anyhow::Result<Setting> {
    setting(task, name)
        .with_context(|| format!("{task} has no setting {name:?}; it has {}", setting_names(task)))
}

/// Every setting's and probe's name of `task`, for an error that says what there is.
fn setting_names(task: Task) -> String {
    let names: Vec<&str> = settings(task)
        .iter()
        .chain(&probes(task))
        .map(|s| s.name)
        .collect();
    names.join(", ")
}

fn show(args: &ShowArgs) -> anyhow::Result<()> {
    let urdf = crate::sim::load_urdf(args.sim.urdf.as_deref())?;
    let s = find_setting(args.task, &args.setting)?;
    let mut world = episode::simulate(&urdf, &s, args.sim.config()?.options(s.seed)?)?;
    let kitchen = world.kitchen().clone();
    let fmt = |p: [f64; 3]| format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2]);
    println!("{} {}: {} (seed {})", s.task, s.name, s.description, s.seed);
    let truth = world.truth();
    if let Some(base) = truth.bottle_base {
        println!("  bottle bottom at {} m", fmt(base));
    }
    println!(
        "  {} hinge at {} m, door at {:.2} rad, handle at {} m",
        kitchen.oven.name,
        fmt(kitchen.to_base(kitchen.oven.front_bottom)),
        truth.door_angle,
        fmt(truth.handle)
    );
    let sink = kitchen.sink_floor_centre();
    println!("  sink basin floor centre at {} m", fmt(sink));
    for d in &kitchen.distractors {
        println!("  {} at {} m", d.name, fmt(kitchen.to_base(d.base)));
    }
    let plan = episode::expert_plan(&world, s.task)?;
    println!(
        "expert keyframes after the start ({} in all):",
        plan.keyframe_count()
    );
    for t in &plan.targets {
        println!(
            "  {:<20} grasp centre {} m, gripper {:+.2}",
            t.label,
            fmt(t.pose.translation.vector.into()),
            t.gripper
        );
    }
    println!("head camera frame, share of pixels:");
    let histogram = world.geom_histogram();
    let total: usize = histogram.iter().map(|(_, n)| n).sum::<usize>().max(1);
    for (name, n) in histogram.iter().take(12) {
        println!("  {name:<32} {:5.1} %", 100.0 * *n as f64 / total as f64);
    }
    if let Some(path) = &args.png {
        use crate::robot::Robot;
        let o = world.observe()?;
        let png = crate::store::keyframe_folder::encode_png(
            o.width,
            o.height,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &o.rgb,
        )?;
        crate::store::write_atomically(path, &png)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn eval(args: &EvalArgs) -> anyhow::Result<()> {
    let urdf = crate::sim::load_urdf(args.sim.urdf.as_deref())?;
    let chosen: Vec<Setting> = match args.setting.as_str() {
        "all" => settings(args.task),
        "probes" => probes(args.task),
        one => vec![find_setting(args.task, one)?],
    };
    if args.trials == 0 {
        anyhow::bail!("--trials must be at least 1");
    }
    let expert = args.policy == "expert";
    let mut abip = None;
    if !expert {
        let path = Path::new(&args.policy);
        // A training folder says which variant it trained and with which clouds. As in the
        // original system, whose test episodes ran the model in training mode, a policy
        // trained with augmentation also acts with it.
        let PolicySource {
            file,
            variant,
            pipeline,
        } = PolicySource::resolve(path, args.variant)?;
        let selected = select(args.device)?;
        let model = AbipConfig::new().init(Variant::abip(variant), &selected.device);
        let model =
            load_module(model, &file).with_context(|| format!("loading the policy {}", file.display()))?;
        tracing::info!(policy = %file.display(), device = %selected.description, "evaluating");
        abip = Some(AbipPolicy {
            policy: model,
            pipeline,
            device: selected.device,
            rng: Rng::seed_from_u64(0),
        });
    }
    let mut reports = Vec::new();
    for s in &chosen {
        let mut scores = Vec::new();
        for trial in 0..args.trials {
            let trial_setting = s.trial(trial);
            let mut world = episode::simulate(
                &urdf,
                &trial_setting,
                args.sim.config()?.options(trial_setting.seed)?,
            )?;
            // N of the stopping rule: the keyframes of this setting's demonstration.
            let mut expert = ExpertPolicy::for_sim(&world, s.task)?;
            let keyframes = expert.keyframe_count();
            let policy: &mut dyn Policy = match &mut abip {
                Some(policy) => {
                    policy.rng = Rng::seed_from_u64(trial_setting.seed);
                    policy
                }
                None => &mut expert,
            };
            let trial_name = format!("trial{trial}");
            let report = run_recorded(
                args.record.as_deref(),
                &[s.task.name(), s.name, &trial_name],
                Some(s.task.name()),
                episode_status(trial as u64, s.name, keyframes),
                trial_setting.seed,
                |observer| {
                    episode::run_watched_episode(&mut world, &trial_setting, keyframes, policy, observer)
                },
                |r| (Some(r.score), format!("{:?}", r.end)),
            )??;
            print_report(&report);
            scores.push(report.score);
            reports.push(report);
        }
        let mean = scores.iter().sum::<f32>() / scores.len() as f32;
        let var = scores.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / scores.len() as f32;
        println!(
            "{} {}: {mean:.2} ± {:.2} over {} trials",
            args.task,
            s.name,
            var.sqrt(),
            scores.len()
        );
    }
    if let Some(path) = &args.report {
        let json = serde_json::to_vec_pretty(&reports)?;
        crate::store::write_atomically(path, &json)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct SimServeArgs {
    /// The task whose kitchen is simulated (and scored).
    #[arg(long, value_enum, default_value_t = Task::BottleToSink)]
    pub task: Task,

    /// The task's setting (`saner sim list`).
    #[arg(long, default_value = "demo-0")]
    pub setting: String,

    /// Camera frames per second (colour, aligned depth, camera info). A 640 x 480 frame
    /// takes about 90 ms to ray cast on one core, so below about 320 pixels wide (--width)
    /// the rate holds on a small machine; a frame that is late is sent late, never skipped
    /// silently (the log says the rate reached).
    #[arg(long, default_value_t = 15.0)]
    pub camera_hz: f64,

    /// Joint states and TF per second.
    #[arg(long, default_value_t = 30.0)]
    pub joint_hz: f64,

    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,

    #[command(flatten)]
    pub sim: SimFlags,

    #[command(flatten)]
    pub dds: DdsFlags,
}

impl SimServeArgs {
    fn config(&self) -> anyhow::Result<SimServerConfig> {
        Ok(SimServerConfig {
            task: self.task,
            setting: self.setting.clone(),
            camera_hz: self.camera_hz,
            joint_hz: self.joint_hz,
            speed: self.speed,
            sim: self.sim.config()?,
            dds: self.dds.config()?,
        })
    }
}
