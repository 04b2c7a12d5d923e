//! Teaching a learner one task's stream of demonstrated transitions, logging its losses
//! and events: the step every experiment shares.

use super::plots::Region;
use super::*;
use crate::sim::task::{Setting, Task, settings};
use anyhow::Context;
use burn::prelude::*;
use saner_shared::learn::{
    self as learn, ContinualLearner, DemoStore, LearnEvent, Networks, StepReport, TaskStream, task_rng,
};
use saner_shared::model::AbipVariant;
use std::io::Write as _;
use std::ops::ControlFlow;
use std::path::Path;

/// The learner a method names, on `device` (autodiff).
pub(super) fn make_learner(
    method: MethodChoice,
    profile: &Profile,
    variant: AbipVariant,
    lambda: f32,
    seed: u64,
    device: &Device,
) -> Box<dyn ContinualLearner> {
    profile.learner_config(method, lambda).build(
        profile.learner_settings(),
        Networks::paper(variant, seed),
        device,
    )
}

/// The training log of one learner: every step's losses in a CSV file of its own, and every
/// learner event as a JSON line in the results folder's `events.jsonl`, which the runs of a
/// folder share.
pub(super) struct TrainLog {
    pub(super) file: std::fs::File,
    /// Unbuffered: each event is one `write` of a whole line to a file opened for appending,
    /// so the methods that run side by side never split each other's lines.
    pub(super) events_file: std::fs::File,
    /// Who the events are of, in `events.jsonl` (`"method"`).
    pub(super) learner: String,
    pub(super) events: Vec<LearnEvent>,
    pub(super) losses: Vec<(u64, f32)>,
}

impl TrainLog {
    pub(super) fn new(path: &Path, learner: &str) -> anyhow::Result<Self> {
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
    pub(super) fn log_events(&mut self, task: usize, events: &[LearnEvent]) -> anyhow::Result<()> {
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

    pub(super) fn flush(&mut self) -> anyhow::Result<()> {
        self.file.flush()?;
        self.events_file.flush()?;
        Ok(())
    }

    pub(super) fn record(&mut self, task: usize, r: &StepReport) -> anyhow::Result<()> {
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
pub(super) fn train_task(
    learner: &mut dyn ContinualLearner,
    store: &DemoStore,
    demos: &[u32],
    steps: u64,
    task_index: usize,
    label: &str,
    seed: u64,
    log: &mut TrainLog,
) -> anyhow::Result<()> {
    let mut stream = TaskStream::for_task(demos.to_vec(), seed, task_index);
    let mut rng = task_rng(seed, task_index);
    let bar = progress(steps, label);
    learn::train_task(learner, store, &mut stream, &mut rng, 0, steps, |p| {
        for e in &p.report.events {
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
        log.record(task_index, p.report)?;
        bar.set_position(p.drawn.min(steps));
        if let Some(l) = p.report.policy {
            bar.set_message(format!(
                "{label} (position loss {:.1e}, {} modules)",
                l.position,
                p.learner.module_count()
            ));
        }
        anyhow::Ok(ControlFlow::Continue(()))
    })?;
    bar.finish_and_clear();
    Ok(())
}

pub(super) fn ood_settings(task: Task) -> Vec<Setting> {
    settings(task)
        .into_iter()
        .filter(|s| !s.in_distribution)
        .collect()
}

pub(super) fn keyframes_of(store: &DemoStore, demos: &[u32]) -> usize {
    demos
        .first()
        .and_then(|&d| store.demonstrations().get(d as usize))
        .map_or(10, |d| d.keyframes.len())
}

pub(super) fn regions(tasks: &[Task], steps: u64) -> Vec<Region> {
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
