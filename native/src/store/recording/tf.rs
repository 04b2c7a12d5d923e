//! A small TF buffer: the latest transform of each child frame at or before a time, composed
//! up to a root frame. `/tf_static` transforms hold at all times.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use saner_shared::ros::geometry_msgs::Transform;
use std::collections::HashMap;

/// The most frames a live buffer keeps (a Stretch's tree has about 60).
pub(crate) const MAX_LIVE_FRAMES: usize = 1024;

/// Longer parent chains than this are taken for a cycle.
const MAX_CHAIN: usize = 64;

pub(crate) type Pose64 = Isometry3<f64>;

/// A TF frame id as tf2 compares them: without a leading `/`.
pub(crate) fn frame_name(id: &str) -> &str {
    id.trim_start_matches('/')
}

/// `parent <- child` from a ROS transform, or what is wrong with it.
pub(crate) fn pose_from_transform(t: &Transform) -> Result<Pose64, &'static str> {
    let (v, q) = (&t.translation, &t.rotation);
    if ![v.x, v.y, v.z, q.x, q.y, q.z, q.w].iter().all(|x| x.is_finite()) {
        return Err("not finite");
    }
    let q = Quaternion::new(q.w, q.x, q.y, q.z);
    if q.norm() < 1e-9 {
        return Err("the rotation quaternion has zero length");
    }
    Ok(Isometry3::from_parts(
        Translation3::new(v.x, v.y, v.z),
        UnitQuaternion::from_quaternion(q),
    ))
}

#[derive(Debug, Default)]
pub(crate) struct TfBuffer {
    /// child -> (parent, pose).
    fixed: HashMap<String, (String, Pose64)>,
    /// child -> (stamp, parent, pose), sorted by stamp once `seal` ran.
    moving: HashMap<String, Vec<(u64, String, Pose64)>>,
}

impl TfBuffer {
    pub fn insert_static(&mut self, parent: &str, child: &str, pose: Pose64) {
        self.fixed.insert(
            frame_name(child).to_owned(),
            (frame_name(parent).to_owned(), pose),
        );
    }

    pub fn insert(&mut self, stamp_ns: u64, parent: &str, child: &str, pose: Pose64) {
        self.moving
            .entry(frame_name(child).to_owned())
            .or_default()
            .push((stamp_ns, frame_name(parent).to_owned(), pose));
    }

    /// Add a transform as it arrives live: kept in stamp order, and at most `keep` per frame
    /// (the oldest go), so a buffer fed for hours stays small.
    /// Frames from the network beyond [`MAX_LIVE_FRAMES`] are ignored (false), so a
    /// publisher of ever new frame names cannot grow the buffer without bound.
    pub fn insert_live(
        &mut self,
        stamp_ns: u64,
        parent: &str,
        child: &str,
        pose: Pose64,
        keep: usize,
    ) -> bool {
        let child = frame_name(child);
        if !self.moving.contains_key(child) && self.moving.len() >= MAX_LIVE_FRAMES {
            return false;
        }
        let list = self.moving.entry(child.to_owned()).or_default();
        let at = list.partition_point(|(stamp, _, _)| *stamp <= stamp_ns);
        list.insert(at, (stamp_ns, frame_name(parent).to_owned(), pose));
        if list.len() > keep.max(1) {
            let excess = list.len() - keep.max(1);
            list.drain(..excess);
        }
        true
    }

    /// [`TfBuffer::insert_static`] for transforms from the network: false, and ignored,
    /// beyond [`MAX_LIVE_FRAMES`] frames.
    pub fn insert_static_live(&mut self, parent: &str, child: &str, pose: Pose64) -> bool {
        if !self.fixed.contains_key(frame_name(child)) && self.fixed.len() >= MAX_LIVE_FRAMES {
            return false;
        }
        self.insert_static(parent, child, pose);
        true
    }

    /// Sort by stamp (stable, so of equal stamps the later message wins).
    pub fn seal(&mut self) {
        for list in self.moving.values_mut() {
            list.sort_by_key(|(stamp, _, _)| *stamp);
        }
    }

    /// `parent <- child` at `at`: the latest `/tf` transform at or before it, else the static one.
    fn lookup(&self, child: &str, at: u64) -> Option<(&str, &Pose64)> {
        if let Some(list) = self.moving.get(child) {
            let n = list.partition_point(|(stamp, _, _)| *stamp <= at);
            if let Some((_, parent, pose)) = n.checked_sub(1).and_then(|i| list.get(i)) {
                return Some((parent, pose));
            }
        }
        self.fixed
            .get(child)
            .map(|(parent, pose)| (parent.as_str(), pose))
    }

    /// `root <- frame` at `at`, composed along the parent chain.
    pub fn resolve(&self, root: &str, frame: &str, at: u64) -> Result<Pose64, String> {
        let root = frame_name(root);
        let mut current = frame_name(frame);
        let mut pose = Pose64::identity();
        for _ in 0..MAX_CHAIN {
            if current == root {
                return Ok(pose);
            }
            let Some((parent, step)) = self.lookup(current, at) else {
                return Err(format!(
                    "no transform to {current} (on the way from {frame} to {root}) at or before {at} ns"
                ));
            };
            pose = step * pose;
            current = parent;
        }
        Err(format!(
            "the frames from {frame} up to {root} form a cycle or a chain over {MAX_CHAIN} long"
        ))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn composes_the_latest_transforms_up_the_chain() {
        let mut tf = TfBuffer::default();
        let shift = |x: f64| Pose64::translation(x, 0.0, 0.0);
        tf.insert(10, "base_link", "head", shift(1.0));
        tf.insert(20, "/base_link", "head", shift(2.0));
        tf.insert_static("head", "camera", shift(0.5));
        tf.seal();
        let at = |t| tf.resolve("base_link", "camera", t).map(|p| p.translation.vector);
        assert_eq!(at(15).unwrap(), Vector3::new(1.5, 0.0, 0.0));
        assert_eq!(at(20).unwrap(), Vector3::new(2.5, 0.0, 0.0));
        assert!(at(5).unwrap_err().contains("no transform to head"));
        assert_eq!(
            tf.resolve("base_link", "base_link", 0).unwrap(),
            Pose64::identity()
        );
        let mut live = TfBuffer::default();
        for stamp in [30, 10, 20, 40] {
            live.insert_live(stamp, "base_link", "head", shift(stamp as f64), 3);
        }
        let live_at = |t| live.resolve("base_link", "head", t).map(|p| p.translation.x);
        assert_eq!(live_at(25).unwrap(), 20.0, "inserted in stamp order");
        assert!(live_at(15).is_err(), "the oldest of four was dropped");
        tf.insert_static("camera", "base_link", shift(1.0));
        assert!(tf.resolve("nowhere", "camera", 30).unwrap_err().contains("cycle"));
    }
}
