//! A supervisor's change to a recording's labels, the same from `saner demos label` and from
//! the page.

use crate::store::demonstrations::{self, DemoKind};
use crate::store::labels::{now_utc, read_labels, write_labels};
use crate::store::recording::summarize;
use anyhow::bail;
use saner_shared::labels::{Labels, Verdict};
use std::path::Path;

/// A change to a recording's labels, from the command line or the page.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LabelEdit {
    pub task: Option<String>,
    /// Frame stamps to mark as keyframes, and to unmark.
    pub mark: Vec<u64>,
    pub unmark: Vec<u64>,
    pub verdict: Option<Verdict>,
}

/// Apply `edit` to the labels of the recording `demo` on behalf of `by`, and store them
/// (atomically, beside the recording, which is never rewritten). Returns the stored labels.
pub fn apply_label(demo: &Path, edit: &LabelEdit, by: &str) -> anyhow::Result<Labels> {
    if demonstrations::kind_of(demo) != Some(DemoKind::Recording) {
        bail!(
            "{} is not a recording; only recordings carry labels",
            demo.display()
        );
    }
    let at = now_utc();
    let summary = summarize(demo)?;
    let mut labels = match read_labels(demo)? {
        Some(l) => l,
        None => Labels::new(None, summary.keyframe_marks.clone(), by, &at)?,
    };
    if labels.keyframes.is_empty() {
        // Labels without keyframes stand for the marks made while recording: edit those.
        labels.keyframes = summary.keyframe_marks.clone();
    }
    let mut changes = Vec::new();
    if let Some(task) = &edit.task {
        labels.task = Some(task.clone());
        changes.push(format!("task {task}"));
    }
    if !edit.mark.is_empty() || !edit.unmark.is_empty() {
        // A keyframe must be a frame of the recording: check against the stamps it holds.
        let recording = crate::store::recording::read_recording(demo)?;
        for &stamp in &edit.mark {
            if !recording.frames.iter().any(|f| f.stamp_ns == stamp) {
                bail!("{}: no frame has the stamp {stamp} ns", demo.display());
            }
        }
        labels.keyframes.extend(&edit.mark);
        labels.keyframes.retain(|k| !edit.unmark.contains(k));
        labels.keyframes.sort_unstable();
        labels.keyframes.dedup();
        if labels.keyframes.is_empty() {
            bail!(
                "{}: that would leave no keyframes; a demonstration needs at least two",
                demo.display()
            );
        }
        changes.push(format!("keyframes +{:?} -{:?}", edit.mark, edit.unmark));
    }
    match edit.verdict {
        Some(Verdict::Accepted) => changes.push("accepted".to_owned()),
        Some(Verdict::Rejected) => changes.push("rejected".to_owned()),
        Some(Verdict::Pending) => changes.push("back to pending".to_owned()),
        None => {}
    }
    if let Some(v) = edit.verdict {
        labels.verdict = v;
    }
    if changes.is_empty() {
        bail!("nothing to change: give a task, keyframes to mark or unmark, or a verdict");
    }
    labels.record(by, &at, &changes.join(", "))?;
    // Checked before writing, so a bad task name never reaches the disk.
    labels.validate()?;
    write_labels(demo, &labels)?;
    Ok(labels)
}
