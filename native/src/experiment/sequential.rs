//! Table 3: the four tasks in sequence, each learner evaluated before and after every task.

use super::plots::{self, ActivitySpan, Region, Series};
use super::*;
use crate::device::select;
use crate::robot::urdf::Urdf;
use crate::sim::SimConfig;
use crate::sim::task::Task;
use crate::store::write_atomically;
use anyhow::{Context, bail};
use burn::prelude::*;
use saner_shared::learn::{ContinualLearner, DemoStore, LearnEvent, Method};
use saner_shared::metrics::average;
use saner_shared::model::AbipVariant;
use saner_shared::rng::Rng;
use std::path::Path;
use std::time::Instant;

pub fn run(args: &SequentialSettings) -> anyhow::Result<()> {
    let started = Instant::now();
    let profile = args.common.profile;
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let urdf = crate::sim::load_urdf(args.common.urdf.as_deref())?;
    let sim = profile.sim_config(args.common.urdf.clone());
    let selected = select(args.common.device)?;
    let tasks = Task::ALL.to_vec();
    let single: Option<Vec<Option<f64>>> = match &args.single {
        Some(path) => Some(read_single(path, &tasks)?),
        None => None,
    };
    let out = out_dir(&args.common, "sequential")?;
    let device = selected.device.clone().autodiff();
    println!(
        "sequential: {} on {} ({} timesteps per task, {} trial(s) per setting, voxels {} / {} m, the gripper's box at {}{}, {} px, {} seed(s) from {}), results in {}",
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
        profile.prism_pose.described(),
        profile.augmentation_described(),
        profile.width,
        args.seeds,
        args.common.seed,
        out.display()
    );
    let (store, ids) = prepare_demos(&urdf, &sim, &tasks)?;
    let mut runs = Vec::new();
    for k in 0..args.seeds {
        let seed = args.common.seed + k as u64;
        let dir = seed_dir(&out, args.seeds, k, seed)?;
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
    args: &'a SequentialSettings,
    profile: Profile,
    urdf: &'a Urdf,
    sim: &'a SimConfig,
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
            "# Sequential tasks (the paper's Table 3), simulated kitchen\n\nProfile {:?}: {} timesteps per task, {} trial(s) on each of the 3 out-of-distribution settings, voxels {} / {} m, the gripper's box cut at {}{}, {} px. Single-task R_i: {}.\n\n{table}",
            profile.name,
            profile.steps_per_task,
            profile.trials,
            profile.current_voxel,
            profile.context_voxel,
            profile.prism_pose.described(),
            profile.augmentation_described(),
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
            record: args.common.record.clone(),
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
    let modules = if learner.method() == Method::Saner {
        learner
            .modules()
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
            .join(", ")
    } else {
        "one network".to_owned()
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
