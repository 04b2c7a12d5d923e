//! Demonstrations on disk: a recording (a ROS 2 bag, see [`super::recording`]) with its labels
//! beside it, or a keyframe folder (PNG images and a `demo.json`, the simple exchange format
//! `saner demos export` writes). Training, listing and labelling go through here, so they
//! treat both the same way.

use super::keyframe_folder::{self, MANIFEST as KEYFRAME_MANIFEST};
use super::labels::{LABELS_FILE, current_user, now_utc, read_labels};
use super::recording::{RecordingWriter, read_recording};
use anyhow::{Context, bail};
use saner_shared::demo::{Demonstration, Keyframe};
use saner_shared::labels::{Labels, Verdict};
use std::path::{Path, PathBuf};

/// Which kind of demonstration a folder holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum DemoKind {
    Recording,
    KeyframeFolder,
}

/// The kind of demonstration `dir` is, if it is one.
pub fn kind_of(dir: &Path) -> Option<DemoKind> {
    if dir.join("metadata.yaml").is_file() {
        Some(DemoKind::Recording)
    } else if dir.join(KEYFRAME_MANIFEST).is_file() {
        Some(DemoKind::KeyframeFolder)
    } else {
        None
    }
}

/// The demonstrations under `root`: `root` itself when it is one, else its subfolders that
/// are, sorted by name. Hidden folders (a recording still being written) are skipped.
pub fn find(root: &Path) -> anyhow::Result<Vec<(PathBuf, DemoKind)>> {
    if let Some(kind) = kind_of(root) {
        return Ok(vec![(root.to_owned(), kind)]);
    }
    let mut found = Vec::new();
    for entry in std::fs::read_dir(root).with_context(|| format!("listing {}", root.display()))? {
        let path = entry
            .with_context(|| format!("listing {}", root.display()))?
            .path();
        let hidden = path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with('.'));
        if let (false, Some(kind)) = (hidden, kind_of(&path)) {
            found.push((path, kind));
        }
    }
    found.sort();
    Ok(found)
}

/// A recording as a demonstration: its labelled keyframes (or, unlabelled, the keyframes
/// marked while recording) and its task. `None` for the task when nobody named it.
pub fn read_recorded(dir: &Path) -> anyhow::Result<(Demonstration, Option<Labels>)> {
    let labels = read_labels(dir)?;
    let recording = read_recording(dir)?;
    let stamps = match &labels {
        Some(l) if !l.keyframes.is_empty() => l.keyframes.clone(),
        _ => recording.keyframe_marks.clone(),
    };
    let mut keyframes = Vec::with_capacity(stamps.len());
    for stamp in stamps {
        let frame = recording
            .frames
            .iter()
            .find(|f| f.stamp_ns == stamp)
            .with_context(|| {
                format!(
                    "{}: keyframe {stamp} ns names no frame of the recording",
                    dir.display()
                )
            })?;
        keyframes.push(Keyframe {
            stamp_ns: stamp,
            observation: frame.observation.clone(),
        });
    }
    let task = labels.as_ref().and_then(|l| l.task.clone()).unwrap_or_default();
    Ok((Demonstration { task, keyframes }, labels))
}

/// Any demonstration folder, read whole.
pub fn read(dir: &Path) -> anyhow::Result<(Demonstration, Option<Labels>)> {
    match kind_of(dir) {
        Some(DemoKind::Recording) => read_recorded(dir),
        Some(DemoKind::KeyframeFolder) => Ok((keyframe_folder::read_demonstration(dir)?, None)),
        None => bail!(
            "{} is not a demonstration (no metadata.yaml of a recording, no {KEYFRAME_MANIFEST})",
            dir.display()
        ),
    }
}

/// The demonstrations under `root` that training may use: rejected ones are left out, and
/// one without a task name is an error that says how to name it.
pub fn read_for_training(root: &Path) -> anyhow::Result<Vec<(PathBuf, Demonstration)>> {
    let mut out = Vec::new();
    for (path, _) in find(root)? {
        let (demo, labels) = read(&path)?;
        match labels.as_ref().map(|l| l.verdict) {
            Some(Verdict::Rejected) => {
                tracing::info!("{} was rejected; not training on it", path.display());
                continue;
            }
            Some(Verdict::Pending) => {
                tracing::info!("{} is not reviewed yet; training on it", path.display())
            }
            _ => {}
        }
        if demo.task.is_empty() {
            bail!(
                "{} has no task name; name it with `saner demos label {} --task NAME`",
                path.display(),
                path.display()
            );
        }
        if demo.keyframes.len() < 2 {
            bail!(
                "{} has {} keyframe(s); a demonstration needs at least 2 (mark them with `saner demos label --keyframe`)",
                path.display(),
                demo.keyframes.len()
            );
        }
        out.push((path, demo));
    }
    Ok(out)
}

/// Write `demo` as a recording at `dir` (which must not exist): one frame per keyframe, each
/// marked, and labels naming its task, with `verdict` and `what` in their history. Recording
/// and labels are written together under the writer's hidden name and renamed into place, so
/// `dir` never holds a recording without its labels.
pub fn write_recorded(dir: &Path, demo: &Demonstration, verdict: Verdict, what: &str) -> anyhow::Result<()> {
    if dir.exists() {
        bail!(
            "{} already exists; a recording is never written over",
            dir.display()
        );
    }
    // A recording's stamps must increase; keyframes made without a clock get a second each.
    let increasing = demo.keyframes.windows(2).all(|w| w[1].stamp_ns > w[0].stamp_ns);
    let stamps: Vec<u64> = if increasing {
        demo.keyframes.iter().map(|k| k.stamp_ns).collect()
    } else {
        (0..demo.keyframes.len() as u64)
            .map(|i| i * 1_000_000_000)
            .collect()
    };
    // The labels first: a task name they refuse must not leave a recording behind.
    let task = (!demo.task.is_empty()).then(|| demo.task.clone());
    let by = current_user();
    let at = now_utc();
    let mut labels = Labels::new(task, stamps.clone(), &by, &at)
        .with_context(|| format!("the labels of {}", dir.display()))?;
    labels.verdict = verdict;
    labels.record(&by, &at, what)?;

    let labels_json = labels
        .to_json()
        .with_context(|| format!("the labels of {}", dir.display()))?;
    let mut writer = RecordingWriter::create(dir)?;
    for (k, &stamp) in demo.keyframes.iter().zip(&stamps) {
        writer.write_frame(stamp, &k.observation)?;
    }
    for &stamp in &stamps {
        writer.mark_keyframe(stamp)?;
    }
    writer.finish_with(&[(LABELS_FILE, &labels_json)])?;
    Ok(())
}
