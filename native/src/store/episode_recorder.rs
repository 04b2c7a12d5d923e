//! Episodes recorded as ROS 2 bags, so a failure can be replayed in Foxglove or `ros2 bag
//! play` and an episode can be labelled and trained on like a demonstration.
//!
//! An [`EpisodeRecorder`] is an observer of the episode loop: it writes every observation
//! the policy saw as a frame of a recording (the same topics as a demonstration's), and with
//! each learned step the agent's state as [`crate::store::agent_view`] builds it
//! (`/saner/cloud`, `/saner/markers`, `/saner/status`) and the action (`/saner/action`). At
//! the end, `labels.json` holds the task, every frame as a keyframe, the verdict pending, and
//! the score and how the episode ended in its history; the recording appears under its name
//! only then. An episode that fails still ends its recording, saying why.

use crate::clock::unix_ns;
use crate::robot::episode::{EpisodeObserver, EpisodeStart, PolicyStep};
use crate::store::agent_view::{
    ACTION_TOPIC, CLOUD_TOPIC, LiveCloud, MARKERS_TOPIC, STATUS_TOPIC, action_message, advance,
    cloud_message, live_cloud, markers_message, status_message,
};
use crate::store::labels::{LABELS_FILE, current_user, now_utc};
use crate::store::recording::{RecordingError, RecordingWriter};
use anyhow::Context;
use saner_shared::demo::Observation;
use saner_shared::labels::Labels;
use saner_shared::rng::Rng;
use saner_shared::wire::messages::EpisodeStatus;
use std::path::{Path, PathBuf};

/// A new recording's folder under `root` for an episode named by `parts` (task, setting,
/// trial…): their words joined by `-`, anything but letters, digits, `-` and `_` made `_`,
/// and the wall clock in ms last, so that runs into one folder never collide.
pub fn episode_folder(root: &Path, parts: &[&str]) -> PathBuf {
    let name: Vec<String> = parts
        .iter()
        .map(|p| {
            p.chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect()
        })
        .collect();
    root.join(format!("{}-{}", name.join("-"), unix_ns() / 1_000_000))
}

/// The most points of a step's cloud a recording keeps: the page's default.
pub const RECORDED_POINTS: usize = 20_000;

/// The status a recorded episode starts from: episode `index` in `setting`, `keyframes` the N
/// of its stopping rule.
pub fn episode_status(index: u64, setting: &str, keyframes: usize) -> EpisodeStatus {
    EpisodeStatus {
        episode: index,
        task_guess: None,
        setting: Some(setting.to_owned()),
        module: 0,
        step: 0,
        max_steps: 2 * keyframes.max(2) + 1,
        completion: 0.0,
        score: None,
        end: None,
    }
}

/// Run an episode (`run`, given the observer to run it with) recorded into a new folder
/// under `root` named by `parts`, or unrecorded without a root; `outcome` says how a run that
/// returned ended (its score and end), an error ends the recording with the error.
pub fn run_recorded<R, E: std::fmt::Display>(
    root: Option<&Path>,
    parts: &[&str],
    task: Option<&str>,
    status: EpisodeStatus,
    seed: u64,
    run: impl FnOnce(&mut dyn EpisodeObserver) -> Result<R, E>,
    outcome: impl Fn(&R) -> (Option<f32>, String),
) -> anyhow::Result<Result<R, E>> {
    let Some(root) = root else {
        return Ok(run(&mut crate::robot::episode::Unwatched));
    };
    let mut recorder = EpisodeRecorder::start(root, parts, task, status, RECORDED_POINTS, seed)?;
    let result = run(&mut recorder);
    let (score, end) = match &result {
        Ok(r) => outcome(r),
        Err(e) => (None, format!("error: {e}")),
    };
    let dir = recorder.finish(score, &end)?;
    tracing::info!(recording = %dir.display(), "episode recorded");
    Ok(result)
}

/// Records one episode into a recording folder.
pub struct EpisodeRecorder {
    writer: Option<RecordingWriter>,
    dir: PathBuf,
    task: Option<String>,
    /// The episode as the page would show it, step by step.
    status: EpisodeStatus,
    /// At most this many points of each step's cloud.
    points: usize,
    rng: Rng,
    /// The stamps of the frames written, in order.
    frames: Vec<u64>,
}

impl std::fmt::Debug for EpisodeRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeRecorder")
            .field("dir", &self.dir)
            .field("frames", &self.frames.len())
            .finish_non_exhaustive()
    }
}

impl EpisodeRecorder {
    /// A recorder of the episode `status` describes, of `task` when it is known, into the
    /// recording `dir`, which must not exist yet.
    pub fn create(
        dir: &Path,
        task: Option<&str>,
        status: EpisodeStatus,
        points: usize,
        seed: u64,
    ) -> Result<Self, RecordingError> {
        Ok(Self {
            writer: Some(RecordingWriter::create(dir)?),
            dir: dir.to_owned(),
            task: task.map(str::to_owned),
            status,
            points,
            rng: Rng::seed_from_u64(seed),
            frames: Vec::new(),
        })
    }

    /// [`Self::create`] in a new folder under `root` named by `parts` ([`episode_folder`]).
    pub fn start(
        root: &Path,
        parts: &[&str],
        task: Option<&str>,
        status: EpisodeStatus,
        points: usize,
        seed: u64,
    ) -> anyhow::Result<Self> {
        let dir = episode_folder(root, parts);
        Self::create(&dir, task, status, points, seed)
            .with_context(|| format!("recording the episode into {}", dir.display()))
    }

    fn writer(&mut self) -> anyhow::Result<&mut RecordingWriter> {
        self.writer
            .as_mut()
            .context("the episode's recording is finished")
    }

    /// A stamp after every one written: the wall clock, or a microsecond past the last.
    fn next_stamp(&self) -> u64 {
        let last = self.frames.last().copied().unwrap_or(0);
        unix_ns().max(last + 1_000)
    }

    fn write_status(&mut self, stamp: u64) -> anyhow::Result<()> {
        let message = status_message(None, &self.status);
        self.writer()?.write_extra(STATUS_TOPIC, stamp, &message)?;
        Ok(())
    }

    /// How many frames are recorded so far.
    pub fn frames_written(&self) -> usize {
        self.frames.len()
    }

    /// End the recording of an episode that never began (no frame): nothing is kept.
    pub fn abandon(mut self) -> anyhow::Result<()> {
        if let Some(writer) = self.writer.take() {
            writer.abandon()?;
        }
        Ok(())
    }

    /// End the recording: the episode's score (when it was scored) and how it ended go into
    /// the last status and the labels' history, and the recording moves to its name.
    pub fn finish(mut self, score: Option<f32>, end: &str) -> anyhow::Result<PathBuf> {
        let Some(&last) = self.frames.last() else {
            self.abandon()?;
            anyhow::bail!("the episode ended ({end}) before its first observation: nothing recorded");
        };
        self.status.score = score;
        self.status.end = Some(end.to_owned());
        self.write_status(last + 1)?;
        let by = current_user();
        let at = now_utc();
        let mut labels = Labels::new(self.task.clone(), self.frames.clone(), &by, &at)
            .with_context(|| format!("the labels of {}", self.dir.display()))?;
        let score = score.map_or_else(|| "not scored".to_owned(), |s| format!("score {s:.2}"));
        labels.record(&by, &at, &format!("recorded episode: {score}, ended {end}"))?;
        let json = labels
            .to_json()
            .with_context(|| format!("the labels of {}", self.dir.display()))?;
        let writer = self
            .writer
            .take()
            .context("the episode's recording is finished")?;
        writer.finish_with(&[(LABELS_FILE, &json)])?;
        Ok(self.dir)
    }
}

impl EpisodeObserver for EpisodeRecorder {
    fn began(&mut self, context: &Observation, start: &EpisodeStart) -> anyhow::Result<()> {
        let stamp = self.next_stamp();
        self.writer()?.write_frame(stamp, context)?;
        // Every frame is a keyframe of the episode until a person relabels it.
        self.writer()?.mark_keyframe(stamp)?;
        self.frames.push(stamp);
        self.status.module = start.module.unwrap_or(0);
        self.write_status(stamp)
    }

    fn stepped(&mut self, step: usize, current: &Observation, decided: &PolicyStep) -> anyhow::Result<()> {
        let cloud = match decided {
            PolicyStep::Learned { decision, .. } => Some(live_cloud(decision, self.points, &mut self.rng)),
            PolicyStep::Planned(_) => None,
        };
        self.record_step(step, current, decided, cloud.as_ref())
    }
}

impl EpisodeRecorder {
    /// Record step `step`, whose learned decision (if it is one) is shown as `cloud`: the
    /// agent hands over the cloud its page got, so that the two are one.
    pub fn record_step(
        &mut self,
        step: usize,
        current: &Observation,
        decided: &PolicyStep,
        cloud: Option<&LiveCloud>,
    ) -> anyhow::Result<()> {
        // The first step acts on the context frame, already written.
        let stamp = if step > 1 {
            let stamp = self.next_stamp();
            self.writer()?.write_frame(stamp, current)?;
            self.writer()?.mark_keyframe(stamp)?;
            self.frames.push(stamp);
            stamp
        } else {
            self.frames.last().copied().context("the episode was not begun")?
        };
        let module = match (decided, cloud) {
            (PolicyStep::Learned { decision, module }, Some(cloud)) => {
                let view = cloud.view(decision, stamp);
                let (cloud_msg, markers) = (cloud_message(&view), markers_message(&view));
                let writer = self.writer()?;
                writer.write_extra(CLOUD_TOPIC, stamp, &cloud_msg)?;
                writer.write_extra(MARKERS_TOPIC, stamp, &markers)?;
                *module
            }
            (PolicyStep::Learned { module, .. }, None) => *module,
            (PolicyStep::Planned(_), _) => None,
        };
        let action = *decided.action();
        self.writer()?
            .write_extra(ACTION_TOPIC, stamp, &action_message(&action, module))?;
        advance(&mut self.status, step, &action);
        self.write_status(stamp)
    }
}
