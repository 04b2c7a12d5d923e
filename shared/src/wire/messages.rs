//! What travels on each key, version 1.
//!
//! Kept whole: every message of the wire's version 1, so that a version change is made and
//! reviewed in one file.
//!
//! The cloud frame is binary (it is most of the traffic: 10 bytes a point); everything else
//! is a JSON object with a `"version"` member, so a Zenoh tool can read it as it is. A
//! message of another version is refused with [`WireError::Version`], which names both.

use super::WireError;
use super::bytes::{Reader, Writer};
use crate::labels::{LabelChange, Verdict};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The version of every message this build writes and the only one it reads.
pub const VERSION: u32 = 1;

const CLOUD_MAGIC: &[u8; 4] = b"SNCF";

/// The most points a cloud frame may carry (the page draws 20,000 smoothly; this leaves room).
pub const MAX_CLOUD_POINTS: usize = 200_000;
/// The largest thumbnail side.
pub const MAX_THUMBNAIL_SIDE: u16 = 1024;

/// Where a cloud frame's points come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CloudSource {
    /// The robot's camera now.
    Live,
    /// Frame `index` of `frames` in a recording, for labelling.
    Recording { name: String, index: u32, frames: u32 },
}

/// The predicted end-effector target, drawn as an arrow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub position: [f32; 3],
    /// The gripper's approach axis, a unit vector.
    pub direction: [f32; 3],
}

/// A small colour image: `width * height` RGB pixels, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Thumbnail {
    pub width: u16,
    pub height: u16,
    pub rgb: Vec<u8>,
}

/// One cloud for the page: positions quantised to 16 bits inside their bounding box (under
/// 0.1 mm over a 3 m box), colours, and each stream's attention mapped onto the points and
/// scaled so the stream's largest weight is 255.
#[derive(Debug, Clone, PartialEq)]
pub struct CloudFrame {
    pub source: CloudSource,
    pub sequence: u64,
    /// The observation's stamp, ns in the robot's clock.
    pub stamp_ns: u64,
    /// When the agent sent it, ns since the Unix epoch, for the page's latency figure.
    pub sent_unix_ns: u64,
    pub frame_id: String,
    pub mrp: Option<[f32; 3]>,
    pub target: Option<Target>,
    pub gripper: f32,
    pub completion: f32,
    /// The box the positions are quantised in.
    pub min: [f32; 3],
    pub max: [f32; 3],
    pub positions: Vec<[u16; 3]>,
    pub colours: Vec<[u8; 3]>,
    /// Empty, or one per point.
    pub mrp_attention: Vec<u8>,
    pub action_attention: Vec<u8>,
    /// The largest weight of each stream before scaling (0 when there is none).
    pub mrp_attention_max: f32,
    pub action_attention_max: f32,
    pub thumbnail: Option<Thumbnail>,
}

/// The parts of a frame other than the points, for [`CloudFrame::build`].
#[derive(Debug, Clone, PartialEq)]
pub struct CloudMeta {
    pub source: CloudSource,
    pub sequence: u64,
    pub stamp_ns: u64,
    pub sent_unix_ns: u64,
    pub frame_id: String,
    pub mrp: Option<[f32; 3]>,
    pub target: Option<Target>,
    pub gripper: f32,
    pub completion: f32,
    pub thumbnail: Option<Thumbnail>,
}

fn scale_attention(weights: &[f32]) -> (Vec<u8>, f32) {
    let max = weights
        .iter()
        .copied()
        .filter(|w| w.is_finite())
        .fold(0.0f32, f32::max);
    if max <= 0.0 {
        return (vec![0; weights.len()], 0.0);
    }
    let scaled = weights
        .iter()
        .map(|w| {
            if w.is_finite() {
                (w / max * 255.0).round().clamp(0.0, 255.0) as u8
            } else {
                0
            }
        })
        .collect();
    (scaled, max)
}

impl CloudFrame {
    /// Quantise `points` (with their colours and, when given, each stream's attention per
    /// point). Points with a non-finite coordinate are left out, with their colour and weights.
    pub fn build(
        meta: CloudMeta,
        points: &[[f32; 3]],
        colours: &[[u8; 3]],
        mrp_attention: Option<&[f32]>,
        action_attention: Option<&[f32]>,
    ) -> Result<Self, WireError> {
        let n = points.len();
        let lengths_agree = colours.len() == n
            && mrp_attention.is_none_or(|a| a.len() == n)
            && action_attention.is_none_or(|a| a.len() == n);
        if !lengths_agree {
            return Err(WireError::Invalid {
                what: "cloud frame",
                why: "colours and attention must have one entry per point".into(),
            });
        }
        let keep: Vec<usize> = (0..n)
            .filter(|&i| points[i].iter().all(|c| c.is_finite()))
            .collect();
        if keep.len() > MAX_CLOUD_POINTS {
            return Err(WireError::TooLarge {
                what: "cloud frame points",
                size: keep.len(),
                limit: MAX_CLOUD_POINTS,
            });
        }
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        for &i in &keep {
            for a in 0..3 {
                min[a] = min[a].min(points[i][a]);
                max[a] = max[a].max(points[i][a]);
            }
        }
        if keep.is_empty() {
            min = [0.0; 3];
            max = [0.0; 3];
        }
        let positions = keep
            .iter()
            .map(|&i| {
                std::array::from_fn(|a| {
                    let extent = max[a] - min[a];
                    if extent > 0.0 {
                        ((points[i][a] - min[a]) / extent * 65535.0)
                            .round()
                            .clamp(0.0, 65535.0) as u16
                    } else {
                        0
                    }
                })
            })
            .collect();
        let pick = |w: Option<&[f32]>| {
            w.map(|w| scale_attention(&keep.iter().map(|&i| w[i]).collect::<Vec<_>>()))
                .unwrap_or((Vec::new(), 0.0))
        };
        let (mrp_attention, mrp_attention_max) = pick(mrp_attention);
        let (action_attention, action_attention_max) = pick(action_attention);
        Ok(Self {
            source: meta.source,
            sequence: meta.sequence,
            stamp_ns: meta.stamp_ns,
            sent_unix_ns: meta.sent_unix_ns,
            frame_id: meta.frame_id,
            mrp: meta.mrp,
            target: meta.target,
            gripper: meta.gripper,
            completion: meta.completion,
            min,
            max,
            positions,
            colours: keep.iter().map(|&i| colours[i]).collect(),
            mrp_attention,
            action_attention,
            mrp_attention_max,
            action_attention_max,
            thumbnail: meta.thumbnail,
        })
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Point `i` back in metres.
    pub fn position(&self, i: usize) -> [f32; 3] {
        let q = self.positions[i];
        std::array::from_fn(|a| self.min[a] + f32::from(q[a]) / 65535.0 * (self.max[a] - self.min[a]))
    }

    pub fn encode(&self) -> Vec<u8> {
        let n = self.positions.len();
        let mut w = Writer::with_capacity(128 + n * 10);
        w.raw(CLOUD_MAGIC);
        w.u32(VERSION);
        match &self.source {
            CloudSource::Live => w.u8(0),
            CloudSource::Recording { name, index, frames } => {
                w.u8(1);
                w.str(name);
                w.u32(*index);
                w.u32(*frames);
            }
        }
        w.u64(self.sequence);
        w.u64(self.stamp_ns);
        w.u64(self.sent_unix_ns);
        w.str(&self.frame_id);
        match self.mrp {
            Some(m) => {
                w.bool(true);
                m.iter().for_each(|&v| w.f32(v));
            }
            None => w.bool(false),
        }
        match self.target {
            Some(t) => {
                w.bool(true);
                t.position.iter().chain(&t.direction).for_each(|&v| w.f32(v));
            }
            None => w.bool(false),
        }
        w.f32(self.gripper);
        w.f32(self.completion);
        self.min.iter().chain(&self.max).for_each(|&v| w.f32(v));
        w.len(n);
        for p in &self.positions {
            p.iter().for_each(|&v| w.u16(v));
        }
        for c in &self.colours {
            w.raw(c);
        }
        w.bytes(&self.mrp_attention);
        w.f32(self.mrp_attention_max);
        w.bytes(&self.action_attention);
        w.f32(self.action_attention_max);
        match &self.thumbnail {
            Some(t) => {
                w.bool(true);
                w.u16(t.width);
                w.u16(t.height);
                w.bytes(&t.rgb);
            }
            None => w.bool(false),
        }
        w.finish()
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        let mut r = Reader::new(bytes);
        if r.take(4, "cloud frame magic")? != CLOUD_MAGIC {
            return Err(WireError::Invalid {
                what: "cloud frame",
                why: "it does not start with SNCF".into(),
            });
        }
        let version = r.u32("cloud frame version")?;
        if version != VERSION {
            return Err(WireError::Version {
                what: "cloud frame",
                found: version,
                supported: VERSION,
            });
        }
        let source = match r.u8("cloud source")? {
            0 => CloudSource::Live,
            1 => CloudSource::Recording {
                name: r.str("recording name")?.to_owned(),
                index: r.u32("frame index")?,
                frames: r.u32("frame count")?,
            },
            other => {
                return Err(WireError::Invalid {
                    what: "cloud source",
                    why: format!("{other} is neither live (0) nor a recording (1)"),
                });
            }
        };
        let sequence = r.u64("sequence")?;
        let stamp_ns = r.u64("stamp")?;
        let sent_unix_ns = r.u64("sent time")?;
        let frame_id = r.str("frame id")?.to_owned();
        let vec3 = |r: &mut Reader<'_>, what| -> Result<[f32; 3], WireError> {
            Ok([r.f32(what)?, r.f32(what)?, r.f32(what)?])
        };
        let mrp = if r.bool("mrp present")? {
            Some(vec3(&mut r, "mrp")?)
        } else {
            None
        };
        let target = if r.bool("target present")? {
            Some(Target {
                position: vec3(&mut r, "target position")?,
                direction: vec3(&mut r, "target direction")?,
            })
        } else {
            None
        };
        let gripper = r.f32("gripper")?;
        let completion = r.f32("completion")?;
        let min = vec3(&mut r, "bounds")?;
        let max = vec3(&mut r, "bounds")?;
        if min.iter().chain(&max).any(|v| !v.is_finite()) || (0..3).any(|a| min[a] > max[a]) {
            return Err(WireError::Invalid {
                what: "cloud bounds",
                why: format!("{min:?} to {max:?} is not a box"),
            });
        }
        let n = r.len("point count", 9)?;
        if n > MAX_CLOUD_POINTS {
            return Err(WireError::TooLarge {
                what: "cloud frame points",
                size: n,
                limit: MAX_CLOUD_POINTS,
            });
        }
        let raw = r.take(n * 6, "positions")?;
        let positions = raw
            .chunks_exact(6)
            .map(|c| {
                [
                    u16::from_le_bytes([c[0], c[1]]),
                    u16::from_le_bytes([c[2], c[3]]),
                    u16::from_le_bytes([c[4], c[5]]),
                ]
            })
            .collect();
        let colours = r
            .take(n * 3, "colours")?
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        let mut attention = |what| -> Result<(Vec<u8>, f32), WireError> {
            let a = r.bytes(what)?.to_vec();
            if !a.is_empty() && a.len() != n {
                return Err(WireError::Invalid {
                    what,
                    why: format!("{} weights for {n} points", a.len()),
                });
            }
            Ok((a, r.f32(what)?))
        };
        let (mrp_attention, mrp_attention_max) = attention("mrp attention")?;
        let (action_attention, action_attention_max) = attention("action attention")?;
        let thumbnail = if r.bool("thumbnail present")? {
            let width = r.u16("thumbnail width")?;
            let height = r.u16("thumbnail height")?;
            let rgb = r.bytes("thumbnail pixels")?.to_vec();
            if width > MAX_THUMBNAIL_SIDE
                || height > MAX_THUMBNAIL_SIDE
                || rgb.len() != usize::from(width) * usize::from(height) * 3
            {
                return Err(WireError::Invalid {
                    what: "thumbnail",
                    why: format!("{width} x {height} with {} bytes", rgb.len()),
                });
            }
            Some(Thumbnail { width, height, rgb })
        } else {
            None
        };
        r.end("cloud frame")?;
        Ok(Self {
            source,
            sequence,
            stamp_ns,
            sent_unix_ns,
            frame_id,
            mrp,
            target,
            gripper,
            completion,
            min,
            max,
            positions,
            colours,
            mrp_attention,
            action_attention,
            mrp_attention_max,
            action_attention_max,
            thumbnail,
        })
    }
}

/// Each of `points` gets the weight of the nearest `attended` point within `radius` (0 when
/// none is that near), so a stream's attention over its reduced cloud can colour the full
/// cloud the page draws. A hash grid of `radius` cells keeps it linear in both counts.
pub fn spread_attention(points: &[[f32; 3]], attended: &[([f32; 3], f32)], radius: f32) -> Vec<f32> {
    use std::collections::HashMap;
    if attended.is_empty() || radius.is_nan() || radius <= 0.0 {
        return vec![0.0; points.len()];
    }
    // Clamped so that neighbouring cells never overflow, however far out a point lies.
    let cell = |p: &[f32; 3]| -> [i64; 3] {
        std::array::from_fn(|a| ((p[a] / radius).floor() as i64).clamp(-(1 << 40), 1 << 40))
    };
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (i, (p, w)) in attended.iter().enumerate() {
        if p.iter().all(|c| c.is_finite()) && w.is_finite() {
            grid.entry(cell(p)).or_default().push(i);
        }
    }
    let r2 = radius * radius;
    points
        .iter()
        .map(|p| {
            if !p.iter().all(|c| c.is_finite()) {
                return 0.0;
            }
            let c = cell(p);
            let mut best = (f32::INFINITY, 0.0);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let Some(ids) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else {
                            continue;
                        };
                        for &i in ids {
                            let (q, w) = attended[i];
                            let d2 = (0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f32>();
                            if d2 < best.0 {
                                best = (d2, w);
                            }
                        }
                    }
                }
            }
            if best.0 <= r2 { best.1 } else { 0.0 }
        })
        .collect()
}

/// A JSON message of the link.
pub trait JsonMessage: Serialize + DeserializeOwned {
    /// Its name in errors and logs.
    const WHAT: &'static str;

    /// The JSON object with `"version"` added.
    fn encode(&self) -> Vec<u8> {
        let mut value = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        if let serde_json::Value::Object(map) = &mut value {
            map.insert("version".into(), VERSION.into());
        }
        serde_json::to_vec(&value).unwrap_or_default()
    }

    fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        let json = |e: serde_json::Error| WireError::Json {
            what: Self::WHAT,
            why: e.to_string(),
        };
        let mut value: serde_json::Value = serde_json::from_slice(bytes).map_err(json)?;
        let serde_json::Value::Object(map) = &mut value else {
            return Err(WireError::Json {
                what: Self::WHAT,
                why: "not a JSON object".into(),
            });
        };
        let version = map
            .remove("version")
            .and_then(|v| v.as_u64())
            .ok_or(WireError::Json {
                what: Self::WHAT,
                why: "no \"version\" number".into(),
            })?;
        if version != u64::from(VERSION) {
            return Err(WireError::Version {
                what: Self::WHAT,
                found: u32::try_from(version).unwrap_or(u32::MAX),
                supported: VERSION,
            });
        }
        serde_json::from_value(value).map_err(json)
    }
}

/// The agent's heartbeat, about once a second.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentStatus {
    pub agent_version: String,
    pub robot: String,
    /// What drives the robot: `simulator` or `ros2`.
    pub robot_kind: String,
    /// What the agent is doing, in words.
    pub activity: String,
    pub paused: bool,
    pub stopped: bool,
    /// Malformed client frames dropped since start.
    pub refused_frames: u64,
}
impl JsonMessage for AgentStatus {
    const WHAT: &'static str = "agent status";
}

/// The action the policy predicted.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionMessage {
    pub sequence: u64,
    pub module: usize,
    pub position: [f32; 3],
    /// `(x, y, z, w)`.
    pub quaternion: [f32; 4],
    pub gripper: f32,
    pub completion: f32,
}
impl JsonMessage for ActionMessage {
    const WHAT: &'static str = "action";
}

/// One skill module.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModuleStatus {
    pub index: usize,
    pub name: String,
    /// The critic's last activation score v on this episode's first observation.
    pub score: Option<f32>,
    /// Its predicted uncertainty |u|.
    pub uncertainty: Option<f32>,
    /// `v - |u|` and `v + |u|`.
    pub lower: Option<f32>,
    pub upper: Option<f32>,
    pub active: bool,
    /// Its policy no longer learns (SANER froze it at a drift).
    pub frozen: bool,
    /// Frames in its replay buffer.
    pub buffer_frames: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModulesStatus {
    /// `saner`, `clear` or `ewc`.
    pub method: String,
    pub timesteps: u64,
    pub modules: Vec<ModuleStatus>,
}
impl JsonMessage for ModulesStatus {
    const WHAT: &'static str = "modules";
}

/// One training update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingProgress {
    pub timesteps: u64,
    pub task_index: usize,
    pub tasks: usize,
    pub task: Option<String>,
    pub module: usize,
    /// The policy's total loss; `None` when the module is frozen.
    pub policy_loss: Option<f32>,
    pub critic_loss: Option<f32>,
}
impl JsonMessage for TrainingProgress {
    const WHAT: &'static str = "training progress";
}

/// The episode in progress, or the one just ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeStatus {
    pub episode: u64,
    /// The task the active module was trained on, as far as the agent knows.
    pub task_guess: Option<String>,
    /// The simulator's setting, when there is one.
    pub setting: Option<String>,
    pub module: usize,
    pub step: usize,
    pub max_steps: usize,
    pub completion: f32,
    /// The rubric's score, once the episode ended.
    pub score: Option<f32>,
    /// Why it ended: `completed`, `step-limit`, `unreachable`, `stopped`.
    pub end: Option<String>,
}
impl JsonMessage for EpisodeStatus {
    const WHAT: &'static str = "episode";
}

/// A recording as the list shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingSummary {
    pub name: String,
    pub task: Option<String>,
    pub frames: usize,
    pub keyframes: usize,
    pub verdict: Verdict,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingList {
    pub recordings: Vec<RecordingSummary>,
    /// Task names already in use, offered when naming one.
    pub tasks: Vec<String>,
}
impl JsonMessage for RecordingList {
    const WHAT: &'static str = "recording list";
}

/// A recording opened for labelling: its frames' stamps and its stored labels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingDetail {
    pub name: String,
    pub frame_stamps: Vec<u64>,
    pub task: Option<String>,
    pub keyframes: Vec<u64>,
    pub verdict: Verdict,
    pub history: Vec<LabelChange>,
}
impl JsonMessage for RecordingDetail {
    const WHAT: &'static str = "recording";
}

/// A request from the page; the agent answers on the reply key with the same id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Request {
    pub id: u64,
    pub body: RequestBody,
}
impl JsonMessage for Request {
    const WHAT: &'static str = "request";
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RequestBody {
    /// Publish the recording list again.
    ListRecordings,
    /// Publish one recording's detail.
    OpenRecording { name: String },
    /// Publish one frame of a recording, with its thumbnail.
    Frame { name: String, index: u32 },
    /// Change labels: name the task, mark and unmark keyframes (frame stamps), give a verdict.
    Label {
        name: String,
        task: Option<String>,
        #[serde(default)]
        mark: Vec<u64>,
        #[serde(default)]
        unmark: Vec<u64>,
        verdict: Option<Verdict>,
        /// Who, as the page knows them; the agent's user name otherwise.
        by: Option<String>,
    },
}

/// A command to the agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Command {
    pub id: u64,
    pub action: CommandAction,
}
impl JsonMessage for Command {
    const WHAT: &'static str = "command";
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandAction {
    /// Stop the robot now: cancel the motion and hold until resumed.
    Stop,
    Pause,
    Resume,
}

/// The answer to a request or command.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reply {
    pub id: u64,
    /// `None` when it worked; the reason otherwise.
    pub error: Option<String>,
}
impl JsonMessage for Reply {
    const WHAT: &'static str = "reply";
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta() -> CloudMeta {
        CloudMeta {
            source: CloudSource::Recording {
                name: "demo-1".into(),
                index: 3,
                frames: 10,
            },
            sequence: 42,
            stamp_ns: 1_000,
            sent_unix_ns: 2_000,
            frame_id: "base_link".into(),
            mrp: Some([0.1, 0.2, 0.3]),
            target: Some(Target {
                position: [0.4, 0.5, 0.6],
                direction: [0.0, 0.0, -1.0],
            }),
            gripper: 0.5,
            completion: 0.25,
            thumbnail: Some(Thumbnail {
                width: 2,
                height: 1,
                rgb: vec![1, 2, 3, 4, 5, 6],
            }),
        }
    }

    #[test]
    fn a_cloud_frame_round_trips_within_its_quantum() {
        let points: Vec<[f32; 3]> = (0..1000)
            .map(|i| [i as f32 * 0.003, -(i as f32) * 0.001, 1.5])
            .collect();
        let colours: Vec<[u8; 3]> = (0..1000).map(|i| [(i % 256) as u8, 7, 9]).collect();
        let weights: Vec<f32> = (0..1000).map(|i| i as f32 / 1000.0).collect();
        let frame = CloudFrame::build(meta(), &points, &colours, Some(&weights), None).expect("builds");
        let bytes = frame.encode();
        assert_eq!(bytes.len(), frame.encode().len());
        let back = CloudFrame::decode(&bytes).expect("decodes");
        assert_eq!(back, frame);
        for (i, p) in points.iter().enumerate() {
            let q = back.position(i);
            for a in 0..3 {
                assert!((q[a] - p[a]).abs() < 3.0 / 65535.0 + 1e-6, "point {i} axis {a}");
            }
        }
        assert_eq!(back.mrp_attention[999], 255);
        assert!((back.mrp_attention_max - 0.999).abs() < 1e-6);
        assert!(back.action_attention.is_empty());
    }

    #[test]
    fn non_finite_points_are_left_out_with_their_colours() {
        let points = [[0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0], [1.0, 1.0, 1.0]];
        let colours = [[1, 1, 1], [2, 2, 2], [3, 3, 3]];
        let f = CloudFrame::build(meta(), &points, &colours, None, None).expect("builds");
        assert_eq!(f.len(), 2);
        assert_eq!(f.colours, vec![[1, 1, 1], [3, 3, 3]]);
        assert!(CloudFrame::build(meta(), &points, &colours[..2], None, None).is_err());
        let empty = CloudFrame::build(meta(), &[], &[], None, None).expect("an empty cloud is a frame");
        assert!(CloudFrame::decode(&empty.encode()).expect("decodes").is_empty());
    }

    #[test]
    fn every_cut_and_a_wrong_version_are_errors() {
        let f = CloudFrame::build(meta(), &[[0.0, 1.0, 2.0]; 5], &[[0; 3]; 5], None, Some(&[1.0; 5]))
            .expect("builds");
        let bytes = f.encode();
        for cut in 0..bytes.len() {
            assert!(CloudFrame::decode(&bytes[..cut]).is_err(), "cut {cut}");
        }
        let mut v2 = bytes.clone();
        v2[4] = 2;
        assert!(matches!(
            CloudFrame::decode(&v2),
            Err(WireError::Version {
                found: 2,
                supported: 1,
                ..
            })
        ));
    }

    #[test]
    fn attention_spreads_to_the_nearest_point_within_reach() {
        let attended = [([0.0, 0.0, 0.0], 0.25), ([1.0, 0.0, 0.0], 0.75)];
        let points = [
            [0.01, 0.0, 0.0],
            [0.98, 0.01, 0.0],
            [0.5, 0.0, 0.0],
            [f32::NAN, 0.0, 0.0],
        ];
        assert_eq!(
            spread_attention(&points, &attended, 0.05),
            vec![0.25, 0.75, 0.0, 0.0]
        );
        assert_eq!(spread_attention(&points, &[], 0.05), vec![0.0; 4]);
    }

    #[test]
    fn json_messages_carry_their_version() {
        let r = Request {
            id: 9,
            body: RequestBody::Label {
                name: "demo-1".into(),
                task: Some("open-oven".into()),
                mark: vec![5],
                unmark: vec![],
                verdict: Some(Verdict::Accepted),
                by: None,
            },
        };
        let bytes = r.encode();
        let text = String::from_utf8(bytes.clone()).expect("utf8");
        assert!(text.contains("\"version\":1"), "{text}");
        assert_eq!(Request::decode(&bytes).expect("decodes"), r);
        let newer = text.replace("\"version\":1", "\"version\":2");
        assert!(matches!(
            Request::decode(newer.as_bytes()),
            Err(WireError::Version { found: 2, .. })
        ));
        assert!(Request::decode(b"{\"id\":1}").is_err());
        assert!(Request::decode(b"[1]").is_err());
        assert!(Command::decode(br#"{"version":1,"id":1,"action":"stop"}"#).is_ok());
        assert!(Command::decode(br#"{"version":1,"id":1,"action":"explode"}"#).is_err());
    }
}
