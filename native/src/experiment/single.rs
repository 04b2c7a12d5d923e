//! Table 1: ABIP trained with CLEAR on each task alone.

use super::*;
use crate::device::select;
use crate::robot::urdf::Urdf;
use crate::sim::task::{Task, settings};
use crate::store::training::Variant;
use crate::store::write_atomically;
use burn::prelude::*;
use clap::ValueEnum;
use saner_shared::learn::{ClearConfig, LearnerConfig, Networks};
use saner_shared::model::AbipLossWeights;
use serde::{Deserialize, Serialize};
use std::path::Path;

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

pub(super) fn pooled(task: Task, evals: &[&Evaluation]) -> Evaluation {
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
pub(super) struct SingleRun<'a> {
    pub(super) profile: &'a Profile,
    pub(super) common: &'a ExperimentSettings,
    pub(super) urdf: &'a Urdf,
    pub(super) device: &'a Device,
    pub(super) out: &'a Path,
    /// The weights', the transitions' and the evaluation's seed.
    pub(super) seed: u64,
}

impl SingleRun<'_> {
    /// Train ABIP `variant` with CLEAR on `task` alone and score it, on every setting or on the
    /// out-of-distribution ones only.
    pub(super) fn run(
        &self,
        task: Task,
        variant: Variant,
        ood_only: bool,
    ) -> anyhow::Result<SingleTaskResult> {
        let (profile, common) = (self.profile, self.common);
        let sim = profile.sim_config(common.urdf.clone());
        let (store, ids) = prepare_demos(self.urdf, &sim, &[task])?;
        // ABIP alone, as the paper's Tables 1 and 2 train it: CLEAR on the one task, with the
        // ablation table's loss weights (MRP locality 100, action locality 10, offset 100, the
        // MRP locality as the profile sets it), not the continual-learning table's CLEAR
        // column.
        let networks = Networks::paper(variant.abip(), self.seed);
        let config = ClearConfig {
            weights: profile.loss_weights(AbipLossWeights::SINGLE_TASK),
            ..profile.clear_config()
        };
        let mut learner =
            LearnerConfig::Clear(config).build(profile.learner_settings(), networks, self.device);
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
            self.seed,
            &mut log,
        )?;
        log.flush()?;
        let n = keyframes_of(&store, &ids[0]);
        let evaluator = Evaluator {
            urdf: self.urdf,
            sim,
            trials: profile.trials,
            seed: self.seed,
            record: common.record.clone(),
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

pub(super) fn cell(e: &Evaluation) -> String {
    format!("{:.2} ± {:.2}", e.mean, e.std)
}

pub fn run(args: &SingleSettings) -> anyhow::Result<()> {
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let profile = args.common.profile;
    let urdf = crate::sim::load_urdf(args.common.urdf.as_deref())?;
    let device = select(args.common.device)?.device.autodiff();
    let out = out_dir(&args.common, "single")?;
    let tasks = if args.tasks.is_empty() {
        Task::ALL.to_vec()
    } else {
        args.tasks.clone()
    };
    let mut runs = Vec::new();
    for k in 0..args.seeds {
        let seed = args.common.seed + k as u64;
        let dir = seed_dir(&out, args.seeds, k, seed)?;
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
            out: &dir,
            seed,
        };
        for &task in &tasks {
            results.tasks.push(run.run(task, Variant::Full, false)?);
            write_json(&dir.join("results.json"), &results)?;
        }
        let md = results.table();
        write_atomically(&dir.join("table.md"), md.as_bytes())?;
        println!("\n{md}");
        runs.push(results);
    }
    if args.seeds > 1 {
        let md = format!(
            "# Single task over {} seeds (the paper's Table 1), simulated kitchen\n\nSeeds {} to {}; every seed's folder holds its own results.json and table.md.\n\n{}",
            args.seeds,
            args.common.seed,
            args.common.seed + args.seeds as u64 - 1,
            seeds_table(&runs)
        );
        write_atomically(&out.join("summary.md"), md.as_bytes())?;
        println!("\n{md}");
    }
    println!("results: {}", out.display());
    Ok(())
}

impl SingleResults {
    /// Table 1 for this seed: each task's mean and spread over its episodes.
    pub fn table(&self) -> String {
        let profile = &self.profile;
        let mut md = format!(
            "# Single task (the paper's Table 1), simulated kitchen\n\nProfile {:?}: {} timesteps per task, {} trial(s) per setting, voxels {} / {} m, the gripper's box cut at {}{}, {} px.\n\n| task | demo settings | out of distribution | per setting |\n| --- | --- | --- | --- |\n",
            profile.name,
            profile.steps_per_task,
            profile.trials,
            profile.current_voxel,
            profile.context_voxel,
            profile.prism_pose.described(),
            profile.augmentation_described(),
            profile.width,
        );
        for r in &self.tasks {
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
        md
    }
}

/// Table 1 over seeds: per task, the mean and spread (population standard deviation) over the
/// seeds of each seed's mean score, with every seed's own out-of-distribution mean.
pub fn seeds_table(runs: &[SingleResults]) -> String {
    let mut tasks: Vec<Task> = Vec::new();
    for r in runs.iter().flat_map(|run| &run.tasks) {
        if !tasks.contains(&r.task) {
            tasks.push(r.task);
        }
    }
    let mut md = format!(
        "Per task, mean ± standard deviation over {} seed(s) of each seed's mean score (the out-of-distribution mean of each seed in brackets, in seed order)\n\n| task | demo settings | out of distribution |\n| --- | --- | --- |\n",
        runs.len()
    );
    for task in tasks {
        let of_task: Vec<&SingleTaskResult> = runs
            .iter()
            .filter_map(|run| run.tasks.iter().find(|r| r.task == task))
            .collect();
        let column = |score: fn(&SingleTaskResult) -> f64| {
            let values: Vec<Option<f64>> = of_task.iter().map(|r| Some(score(r))).collect();
            saner_shared::metrics::mean_and_spread(&values)
                .map_or_else(|| "---".to_owned(), |(m, s)| format!("{m:.2} ± {s:.2}"))
        };
        let each: Vec<String> = of_task.iter().map(|r| format!("{:.2}", r.ood.mean)).collect();
        md.push_str(&format!(
            "| {} | {} | {} ({}) |\n",
            task.name(),
            column(|r| r.in_distribution.mean),
            column(|r| r.ood.mean),
            each.join(", ")
        ));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn evaluation(task: Task, scores: &[f32]) -> Evaluation {
        let episodes: Vec<EvalRecord> = scores
            .iter()
            .enumerate()
            .map(|(trial, &score)| EvalRecord {
                setting: "ood-1".to_owned(),
                trial,
                score,
                steps: 9,
                end: "completed".to_owned(),
                module: None,
                scores: Vec::new(),
                wall_seconds: 0.0,
            })
            .collect();
        let (mean, std) = mean_std(&scores.iter().map(|&s| f64::from(s)).collect::<Vec<_>>());
        Evaluation {
            task,
            mean,
            std,
            episodes,
        }
    }

    fn seed(demo: &[f32], ood: &[f32]) -> SingleResults {
        let task = Task::BottleToSink;
        SingleResults {
            format: "saner-single-results".to_owned(),
            version: 1,
            profile: Profile::named(ProfileName::Quick),
            tasks: vec![SingleTaskResult {
                task,
                variant: Variant::Full,
                settings: vec![evaluation(task, demo), evaluation(task, ood)],
                in_distribution: evaluation(task, demo),
                ood: evaluation(task, ood),
            }],
        }
    }

    /// Over seeds a task's cell is the mean and population spread of the seeds' own means,
    /// not of their pooled episodes: the second seed's four episodes out of distribution weigh
    /// no more than the first's two.
    #[test]
    fn the_seeds_table_averages_each_seeds_mean() {
        let runs = [
            seed(&[1.0, 1.0], &[1.0, 0.0]),
            seed(&[0.0, 0.0, 1.0], &[1.0, 1.0, 1.0, 1.0]),
        ];
        let table = seeds_table(&runs);
        assert!(table.contains("over 2 seed(s)"), "{table}");
        assert!(
            table.contains("| bottle-to-sink | 0.67 ± 0.33 | 0.75 ± 0.25 (0.50, 1.00) |"),
            "{table}"
        );
    }
}
