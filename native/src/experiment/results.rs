//! `results.json` of a sequential run: what each learner measured, read back by `saner
//! metrics`.

use super::*;
use anyhow::{Context, bail};
use saner_shared::metrics::{SequentialScores, markdown_table};
use serde::{Deserialize, Serialize};
use std::path::Path;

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

pub(super) const RESULTS_FORMAT: &str = "saner-sequential-results";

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
