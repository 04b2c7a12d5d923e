//! The page's requests: the recordings to browse, label edits, and the operator's commands.

use super::*;
use crate::clock::unix_ns;
use crate::link::Link;
use crate::sim::task::Task;
use crate::store::demonstrations::{self, DemoKind};
use crate::store::label_edit::{LabelEdit, apply_label};
use crate::store::labels::{current_user, read_labels};
use crate::store::recording::{Recording, read_recording, summarize};
use anyhow::Context;
use saner_shared::rng::Rng;
use saner_shared::wire::keys::{RequestKey, Stream};
use saner_shared::wire::messages::{
    CloudFrame, CloudMeta, CloudSource, Command, CommandAction, JsonMessage, RecordingDetail, RecordingList,
    RecordingSummary, Reply, Request, RequestBody,
};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

/// The recordings under the demos folder, by name (their path below it).
pub(super) fn recordings(root: &Path) -> anyhow::Result<Vec<(String, PathBuf)>> {
    if !root.exists() {
        return Ok(Vec::new());
    }
    Ok(demonstrations::find(root)?
        .into_iter()
        .filter(|(_, k)| *k == DemoKind::Recording)
        .filter_map(|(p, _)| {
            let name = p.strip_prefix(root).ok()?.to_string_lossy().into_owned();
            Some((name, p))
        })
        .collect())
}

pub(super) fn recording_list(root: &Path) -> anyhow::Result<RecordingList> {
    let mut list = Vec::new();
    let mut tasks: BTreeSet<String> = Task::ALL.iter().map(|t| t.to_string()).collect();
    for (name, path) in recordings(root)? {
        let summary = summarize(&path)?;
        let labels = read_labels(&path)?;
        if let Some(t) = labels.as_ref().and_then(|l| l.task.clone()) {
            tasks.insert(t);
        }
        list.push(RecordingSummary {
            name,
            task: labels.as_ref().and_then(|l| l.task.clone()),
            frames: summary.frame_count as usize,
            keyframes: labels
                .as_ref()
                .filter(|l| !l.keyframes.is_empty())
                .map_or(summary.keyframe_marks.len(), |l| l.keyframes.len()),
            verdict: labels.map(|l| l.verdict).unwrap_or_default(),
        });
    }
    Ok(RecordingList {
        recordings: list,
        tasks: tasks.into_iter().collect(),
    })
}

/// The page's requests against the recordings.
pub(super) struct Browser {
    pub(super) root: PathBuf,
    pub(super) points: usize,
    pub(super) open: Mutex<Option<(String, Recording)>>,
}

impl Browser {
    pub(super) fn path_of(&self, name: &str) -> anyhow::Result<PathBuf> {
        recordings(&self.root)?
            .into_iter()
            .find(|(n, _)| n == name)
            .map(|(_, p)| p)
            .with_context(|| format!("no recording named {name:?} in {}", self.root.display()))
    }

    pub(super) fn detail(&self, name: &str) -> anyhow::Result<RecordingDetail> {
        let path = self.path_of(name)?;
        let recording = read_recording(&path)?;
        let labels = read_labels(&path)?;
        let detail = RecordingDetail {
            name: name.to_owned(),
            frame_stamps: recording.frames.iter().map(|f| f.stamp_ns).collect(),
            task: labels.as_ref().and_then(|l| l.task.clone()),
            keyframes: labels
                .as_ref()
                .filter(|l| !l.keyframes.is_empty())
                .map_or_else(|| recording.keyframe_marks.clone(), |l| l.keyframes.clone()),
            verdict: labels.as_ref().map(|l| l.verdict).unwrap_or_default(),
            history: labels.map(|l| l.history).unwrap_or_default(),
        };
        if let Ok(mut open) = self.open.lock() {
            *open = Some((name.to_owned(), recording));
        }
        Ok(detail)
    }

    pub(super) fn frame(&self, name: &str, index: u32, rng: &mut Rng) -> anyhow::Result<CloudFrame> {
        let needs_read = self
            .open
            .lock()
            .map(|o| o.as_ref().map(|(n, _)| n.as_str()) != Some(name))
            .unwrap_or(true);
        if needs_read {
            self.detail(name)?;
        }
        let open = self
            .open
            .lock()
            .map_err(|_| anyhow::anyhow!("the recording cache is poisoned"))?;
        let (_, recording) = open.as_ref().context("no recording open")?;
        let frames = recording.frames.len();
        let frame = recording
            .frames
            .get(index as usize)
            .with_context(|| format!("{name} has {frames} frames; there is no frame {index}"))?;
        let (points, colours) = display_cloud(&frame.observation, self.points, rng)?;
        Ok(CloudFrame::build(
            CloudMeta {
                source: CloudSource::Recording {
                    name: name.to_owned(),
                    index,
                    frames: frames as u32,
                },
                sequence: u64::from(index),
                stamp_ns: frame.stamp_ns,
                sent_unix_ns: unix_ns(),
                frame_id: "base_link".into(),
                mrp: None,
                target: None,
                gripper: frame.observation.gripper,
                completion: 0.0,
                thumbnail: thumbnail(&frame.observation, 160),
            },
            &points,
            &colours,
            None,
            None,
        )?)
    }

    /// Handle one request; what it publishes goes through `link`.
    pub(super) fn handle(&self, link: &Link, request: &Request, rng: &mut Rng) -> anyhow::Result<()> {
        match &request.body {
            RequestBody::ListRecordings => link.publish(Stream::Recordings, &recording_list(&self.root)?)?,
            RequestBody::OpenRecording { name } => link.publish(Stream::Recording, &self.detail(name)?)?,
            RequestBody::Frame { name, index } => {
                link.publish_cloud(Stream::RecordingFrame, &self.frame(name, *index, rng)?)?
            }
            RequestBody::Label {
                name,
                task,
                mark,
                unmark,
                verdict,
                by,
            } => {
                let path = self.path_of(name)?;
                let edit = LabelEdit {
                    task: task.clone(),
                    mark: mark.clone(),
                    unmark: unmark.clone(),
                    verdict: *verdict,
                };
                let by = by
                    .clone()
                    .unwrap_or_else(|| format!("{} via page", current_user()));
                apply_label(&path, &edit, &by)?;
                tracing::info!(recording = name.as_str(), by = by.as_str(), "labels stored");
                link.publish(Stream::Recording, &self.detail(name)?)?;
                link.publish(Stream::Recordings, &recording_list(&self.root)?)?;
            }
        }
        Ok(())
    }
}

/// The request subscriptions, declared before the robot moves: an agent the page cannot stop
/// must not start.
pub(super) struct Requests {
    _subscribers: Vec<crate::link::RequestSubscriber>,
    browse: tokio::sync::mpsc::Receiver<zenoh::sample::Sample>,
    label: tokio::sync::mpsc::Receiver<zenoh::sample::Sample>,
    run: tokio::sync::mpsc::Receiver<zenoh::sample::Sample>,
    stops: tokio::sync::mpsc::Receiver<zenoh::sample::Sample>,
}

pub(super) async fn subscribe_requests(link: &Link, control: &Arc<Control>) -> anyhow::Result<Requests> {
    let (browse_sub, browse) = link.subscribe(RequestKey::Browse, 16).await?;
    let (label_sub, label) = link.subscribe(RequestKey::Label, 16).await?;
    let (run_sub, run) = link.subscribe(RequestKey::Run, 16).await?;
    let (stop_tx, stops) = tokio::sync::mpsc::channel(16);
    let stop_control = control.clone();
    // A stop takes effect in Zenoh's delivery itself, whatever its body says (the page may be
    // older or newer) and however busy the request loop is; only its reply waits.
    let stop_sub = link
        .subscribe_with(RequestKey::Stop, move |sample| {
            stop_control.stopped.store(true, Ordering::Relaxed);
            let _ = stop_tx.try_send(sample);
        })
        .await?;
    Ok(Requests {
        _subscribers: vec![browse_sub, label_sub, run_sub, stop_sub],
        browse,
        label,
        run,
        stops,
    })
}

/// Answer the page's requests and commands until the runtime ends.
pub(super) async fn serve_requests(
    link: Arc<Link>,
    browser: Arc<Browser>,
    control: Arc<Control>,
    mut requests: Requests,
) {
    let mut rng = Rng::seed_from_u64(0x5e12e);
    loop {
        tokio::select! {
            Some(s) = requests.stops.recv() => {
                tracing::warn!("stop requested from the page");
                if let Ok(c) = Command::decode(&s.payload().to_bytes()) {
                    reply(&link, c.id, None).await;
                }
            }
            Some(s) = requests.browse.recv() => {
                handle_request(&link, &browser, &s.payload().to_bytes(), &mut rng).await;
            }
            Some(s) = requests.label.recv() => {
                handle_request(&link, &browser, &s.payload().to_bytes(), &mut rng).await;
            }
            Some(s) = requests.run.recv() => {
                match Command::decode(&s.payload().to_bytes()) {
                    Ok(c) => {
                        match c.action {
                            CommandAction::Stop => control.stopped.store(true, Ordering::Relaxed),
                            CommandAction::Pause => control.paused.store(true, Ordering::Relaxed),
                            CommandAction::Resume => {
                                control.paused.store(false, Ordering::Relaxed);
                                control.stopped.store(false, Ordering::Relaxed);
                            }
                        }
                        tracing::info!(?c.action, "command from the page");
                        reply(&link, c.id, None).await;
                    }
                    Err(e) => tracing::warn!("refused a command: {e}"),
                }
            }
            else => break,
        }
    }
}

/// Answer request `id` on the reply key.
pub(super) async fn reply(link: &Link, id: u64, error: Option<String>) {
    if let Err(e) = link.publish_async(Stream::Reply, &Reply { id, error }).await {
        tracing::warn!("replying to request {id}: {e}");
    }
}

pub(super) async fn handle_request(link: &Arc<Link>, browser: &Arc<Browser>, payload: &[u8], rng: &mut Rng) {
    let request = match Request::decode(payload) {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!("refused a request from the page: {e}");
            return;
        }
    };
    let (link2, browser2, mut rng2) = (link.clone(), browser.clone(), rng.fork(request.id));
    let r2 = request.clone();
    let result = tokio::task::spawn_blocking(move || browser2.handle(&link2, &r2, &mut rng2)).await;
    let error = match result {
        Ok(Ok(())) => None,
        Ok(Err(e)) => Some(format!("{e:#}")),
        Err(e) => Some(format!("the request's task failed: {e}")),
    };
    if let Some(e) = &error {
        tracing::warn!(id = request.id, "request refused: {e}");
    }
    reply(link, request.id, error).await;
}
