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
        let networks = Networks::paper(variant.abip(), common.seed);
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
    let profile = args.common.profile;
    let urdf = crate::sim::load_urdf(args.common.urdf.as_deref())?;
    let device = select(args.common.device)?.device.autodiff();
    let out = out_dir(&args.common, "single")?;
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
