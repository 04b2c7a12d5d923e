//! Scoring a learner in the simulator: episodes on chosen settings, each scored with the
//! paper's rubric, and which module acted.

use crate::robot::episode::LearnerPolicy;
use crate::robot::urdf::Urdf;
use crate::sim::SimConfig;
use crate::sim::episode;
use crate::sim::task::{Setting, Task};
use crate::store::episode_recorder::{episode_status, run_recorded};
use anyhow::Context;
use saner_shared::learn::{ContinualLearner, ModuleScore};
use saner_shared::rng::Rng;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Instant;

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

pub(super) fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Scores learners in the simulator: `trials` episodes per setting.
#[derive(Debug)]
pub struct Evaluator<'a> {
    pub urdf: &'a Urdf,
    pub sim: SimConfig,
    pub trials: usize,
    pub seed: u64,
    /// Record every episode as a ROS 2 bag under this folder.
    pub record: Option<PathBuf>,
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
                let mut policy = LearnerPolicy::new(&mut *learner, Rng::seed_from_u64(self.seed ^ s.seed));
                let method = policy.method().name();
                let trial_name = format!("trial{trial}");
                let report = run_recorded(
                    self.record.as_deref(),
                    &[method, task.name(), s.name, &trial_name],
                    Some(task.name()),
                    episode_status(trial as u64, s.name, keyframes),
                    self.seed ^ s.seed,
                    |observer| episode::run_watched_episode(&mut world, &s, keyframes, &mut policy, observer),
                    |r| (Some(r.score), format!("{:?}", r.end)),
                )?
                .with_context(|| format!("evaluating {task} in {} (trial {trial})", s.name))?;
                let wall_seconds = started.elapsed().as_secs_f64();
                let start = policy.start().cloned().unwrap_or_default();
                episodes.push(EvalRecord {
                    setting: s.name.to_owned(),
                    trial,
                    score: report.score,
                    steps: report.steps,
                    end: format!("{:?}", report.end),
                    module: if modular { start.module } else { None },
                    scores: start.scores,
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
