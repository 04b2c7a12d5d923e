//! The demonstrations a learner has been shown, and references to their frames.
//!
//! Replay buffers hold references, not copies: a task's two demonstrations have about 20
//! keyframes, while the buffers hold thousands of draws from them (2,500 for CLEAR), and a
//! 640 x 480 RGB-D frame is 1.5 MB.

use crate::demo::{Demonstration, Transition, transition};
use crate::pipeline::FrameVoxelCache;

/// One transition of a stored demonstration: keyframe `step` and the action to the next.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub struct FrameRef {
    pub demo: u32,
    pub step: u32,
}

/// Why a reference does not resolve.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StreamError {
    #[error("frame {step} of demonstration {demo} is not in the store ({demos} demonstrations)")]
    UnknownFrame { demo: u32, step: u32, demos: usize },
    #[error("demonstration {index} has {keyframes} keyframe(s); a transition needs at least 2")]
    TooShort { index: usize, keyframes: usize },
}

/// Every demonstration the learner has been shown, in arrival order; only ever appended to,
/// so a reference stays valid for the learner's lifetime.
#[derive(Debug, Clone, Default)]
pub struct DemoStore {
    demos: Vec<Demonstration>,
    /// Beside each keyframe, its voxel indexes: the frames never change once stored, so an
    /// index built once stays the frame's.
    voxel_caches: Vec<Vec<FrameVoxelCache>>,
}

impl DemoStore {
    pub fn new() -> Self {
        Self::default()
    }

    /// Append a demonstration; its index is what references name.
    pub fn add(&mut self, demo: Demonstration) -> Result<u32, StreamError> {
        if demo.keyframes.len() < 2 {
            return Err(StreamError::TooShort {
                index: self.demos.len(),
                keyframes: demo.keyframes.len(),
            });
        }
        self.voxel_caches.push(
            demo.keyframes
                .iter()
                .map(|_| FrameVoxelCache::default())
                .collect(),
        );
        self.demos.push(demo);
        Ok((self.demos.len() - 1) as u32)
    }

    pub fn len(&self) -> usize {
        self.demos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.demos.is_empty()
    }

    pub fn demonstrations(&self) -> &[Demonstration] {
        &self.demos
    }

    pub fn transition(&self, frame: FrameRef) -> Result<Transition<'_>, StreamError> {
        let mut t = transition(&self.demos, frame.demo as usize, frame.step as usize).ok_or(
            StreamError::UnknownFrame {
                demo: frame.demo,
                step: frame.step,
                demos: self.demos.len(),
            },
        )?;
        t.demo = frame.demo as usize;
        let caches = &self.voxel_caches[t.demo];
        t.voxel_caches = Some([&caches[0], &caches[t.step]]);
        Ok(t)
    }

    pub fn transitions(&self, frames: &[FrameRef]) -> Result<Vec<Transition<'_>>, StreamError> {
        frames.iter().map(|&f| self.transition(f)).collect()
    }

    /// Every transition of the demonstrations in `demos`.
    pub fn all_frames(&self, demos: impl IntoIterator<Item = u32>) -> Vec<FrameRef> {
        demos
            .into_iter()
            .filter_map(|d| self.demos.get(d as usize).map(|demo| (d, demo.keyframes.len())))
            .flat_map(|(demo, n)| (0..n.saturating_sub(1) as u32).map(move |step| FrameRef { demo, step }))
            .collect()
    }
}
