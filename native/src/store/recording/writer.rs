//! Writing a recording: one MCAP file and `metadata.yaml` in a staging folder, renamed into
//! place by `finish`.

use mcap::records::MessageHeader;
use saner_shared::demo::Observation;
use saner_shared::ros::builtin_interfaces::Time;
use saner_shared::ros::sensor_msgs::{CameraInfo, Image, JointState};
use saner_shared::ros::std_msgs::Header;
use saner_shared::ros::tf2_msgs::TFMessage;
use saner_shared::ros::{RosMessage, encode};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::store::recording::convert::frame_messages;
use crate::store::recording::error::{RecordingError, io_error};
use crate::store::recording::metadata::{self, TopicCount};
use crate::store::recording::topics::{CAMERA_INFO, COLOR_IMAGE, DEPTH_IMAGE, JOINT_STATES, KEYFRAME, TF};
use crate::store::recording::{RecordingSummary, TopicSummary};
use crate::store::write_atomically;

/// The written topics, in the order of [`RecordingWriter`]'s channel table.
const TOPICS: [(&str, &str); 6] = [
    (COLOR_IMAGE, Image::TYPE),
    (DEPTH_IMAGE, Image::TYPE),
    (CAMERA_INFO, CameraInfo::TYPE),
    (JOINT_STATES, JointState::TYPE),
    (TF, TFMessage::TYPE),
    (KEYFRAME, Header::TYPE),
];
const COLOR: usize = 0;
const DEPTH: usize = 1;
const INFO: usize = 2;
const JOINTS: usize = 3;
const TRANSFORMS: usize = 4;
const MARKS: usize = 5;

fn definitions() -> [String; 6] {
    [
        Image::definition(),
        Image::definition(),
        CameraInfo::definition(),
        JointState::definition(),
        TFMessage::definition(),
        Header::definition(),
    ]
}

/// A channel's metadata: rosbag2 (Humble) keeps each topic's QoS there; an empty string
/// means "the default" to `ros2 bag play`.
fn channel_metadata() -> BTreeMap<String, String> {
    BTreeMap::from([("offered_qos_profiles".to_owned(), String::new())])
}

/// Writes one recording (a ROS 2 bag) frame by frame.
///
/// Everything goes to a hidden staging folder `.NAME.partial` beside `NAME`; [`finish`]
/// writes `metadata.yaml` and renames the folder into place, so `NAME` only ever holds a
/// complete recording. A writer dropped without `finish` (or a crash) leaves the staging folder,
/// whose MCAP file the `mcap recover` tool can salvage; a later `create` of the same name
/// refuses to start until it is removed.
///
/// [`finish`]: RecordingWriter::finish
pub struct RecordingWriter {
    dir: PathBuf,
    staging: PathBuf,
    file_name: String,
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    channels: [u16; 6],
    counts: [u64; 6],
    frames: Vec<u64>,
    marks: Vec<u64>,
    first_ns: Option<u64>,
    last_ns: Option<u64>,
    /// Topics beyond the frame's, added as first written (a recorded episode's agent state).
    extra: Vec<ExtraTopic>,
}

/// A topic written with [`RecordingWriter::write_extra`].
#[derive(Debug)]
struct ExtraTopic {
    name: String,
    type_name: &'static str,
    channel: u16,
    count: u64,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("dir", &self.dir)
            .field("staging", &self.staging)
            .field("frames", &self.frames.len())
            .field("marks", &self.marks)
            .finish_non_exhaustive()
    }
}

impl RecordingWriter {
    /// Start the recording `dir` (which must not exist) in the hidden folder `.NAME.partial`
    /// beside it. `finish` writes `metadata.yaml` and renames it into place.
    pub fn create(dir: &Path) -> Result<Self, RecordingError> {
        let name = dir
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| RecordingError::BadName(dir.to_owned()))?
            .to_owned();
        if fs::symlink_metadata(dir).is_ok() {
            return Err(RecordingError::Exists(dir.to_owned()));
        }
        let parent = match dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
            _ => PathBuf::from("."),
        };
        fs::create_dir_all(&parent).map_err(io_error(&parent))?;
        let staging = parent.join(format!(".{name}.partial"));
        // Creating the folder is the lock: a second writer of the same name fails here.
        fs::create_dir(&staging).map_err(|source| {
            if source.kind() == std::io::ErrorKind::AlreadyExists {
                RecordingError::PartialExists(staging.clone())
            } else {
                RecordingError::Io {
                    path: staging.clone(),
                    source,
                }
            }
        })?;
        let file_name = format!("{name}_0.mcap");
        let path = staging.join(&file_name);
        let file = File::create_new(&path).map_err(io_error(&path))?;
        let mcap_error = |source| RecordingError::Mcap {
            path: path.clone(),
            source,
        };
        let mut mcap = mcap::WriteOptions::new()
            .profile("ros2")
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(mcap_error)?;
        let channel_metadata = channel_metadata();
        let mut channels = [0u16; 6];
        for ((slot, (topic, type_name)), definition) in channels.iter_mut().zip(TOPICS).zip(definitions()) {
            let schema = mcap
                .add_schema(type_name, "ros2msg", definition.as_bytes())
                .map_err(mcap_error)?;
            *slot = mcap
                .add_channel(schema, topic, "cdr", &channel_metadata)
                .map_err(mcap_error)?;
        }
        Ok(Self {
            dir: dir.to_owned(),
            staging,
            file_name,
            mcap: Some(mcap),
            channels,
            counts: [0; 6],
            frames: Vec::new(),
            marks: Vec::new(),
            first_ns: None,
            last_ns: None,
            extra: Vec::new(),
        })
    }

    /// Record `message` on `topic` (not one of the frame's) at `stamp_ns`: the channel and
    /// its schema are added the first time a topic is written. The reader passes such topics
    /// by, so a recording with them still reads as frames.
    pub fn write_extra<T: RosMessage>(
        &mut self,
        topic: &str,
        stamp_ns: u64,
        message: &T,
    ) -> Result<(), RecordingError> {
        if TOPICS.iter().any(|(name, _)| *name == topic) {
            return Err(self.invalid_frame(stamp_ns, format!("{topic} is a frame's topic")));
        }
        let path = self.mcap_path();
        let index = match self.extra.iter().position(|t| t.name == topic) {
            Some(index) => index,
            None => {
                let Some(mcap) = self.mcap.as_mut() else {
                    return Err(self.invalid_frame(stamp_ns, "the writer is finished"));
                };
                let mcap_error = |source| RecordingError::Mcap {
                    path: path.clone(),
                    source,
                };
                let schema = mcap
                    .add_schema(T::TYPE, "ros2msg", T::definition().as_bytes())
                    .map_err(mcap_error)?;
                let channel = mcap
                    .add_channel(schema, topic, "cdr", &channel_metadata())
                    .map_err(mcap_error)?;
                self.extra.push(ExtraTopic {
                    name: topic.to_owned(),
                    type_name: T::TYPE,
                    channel,
                    count: 0,
                });
                self.extra.len() - 1
            }
        };
        let (channel, count) = (self.extra[index].channel, self.extra[index].count);
        self.write_on(channel, count, stamp_ns, message)?;
        self.extra[index].count += 1;
        Ok(())
    }

    fn mcap_path(&self) -> PathBuf {
        self.staging.join(&self.file_name)
    }

    fn invalid_frame(&self, stamp_ns: u64, message: impl Into<String>) -> RecordingError {
        RecordingError::InvalidFrame {
            path: self.dir.clone(),
            stamp_ns,
            message: message.into(),
        }
    }

    fn write_message<T: Serialize>(
        &mut self,
        slot: usize,
        stamp_ns: u64,
        message: &T,
    ) -> Result<(), RecordingError> {
        self.write_on(self.channels[slot], self.counts[slot], stamp_ns, message)?;
        self.counts[slot] += 1;
        Ok(())
    }

    /// Write `message` as message `sequence` of `channel` at `stamp_ns`.
    fn write_on<T: Serialize>(
        &mut self,
        channel: u16,
        sequence: u64,
        stamp_ns: u64,
        message: &T,
    ) -> Result<(), RecordingError> {
        let data = encode(message).map_err(|e| self.invalid_frame(stamp_ns, e.to_string()))?;
        let header = MessageHeader {
            channel_id: channel,
            sequence: u32::try_from(sequence).unwrap_or(u32::MAX),
            log_time: stamp_ns,
            publish_time: stamp_ns,
        };
        let path = self.mcap_path();
        let Some(mcap) = self.mcap.as_mut() else {
            return Err(self.invalid_frame(stamp_ns, "the writer is finished"));
        };
        mcap.write_to_known_channel(&header, &data)
            .map_err(|source| RecordingError::Mcap { path, source })?;
        self.first_ns = Some(self.first_ns.map_or(stamp_ns, |t| t.min(stamp_ns)));
        self.last_ns = Some(self.last_ns.map_or(stamp_ns, |t| t.max(stamp_ns)));
        Ok(())
    }

    /// Record `observation` as the frame at `stamp_ns` (nanoseconds since the epoch; every
    /// message of the frame gets this header stamp and MCAP log/publish time). Stamps must
    /// increase from frame to frame. A `RotatedClockwise` observation is written turned back to
    /// the sensor's layout (see the crate documentation).
    pub fn write_frame(&mut self, stamp_ns: u64, observation: &Observation) -> Result<(), RecordingError> {
        if let Some(&last) = self.frames.last()
            && stamp_ns <= last
        {
            return Err(self.invalid_frame(
                stamp_ns,
                format!("stamps must increase; the last frame was at {last} ns"),
            ));
        }
        let stamp = Time::from_nanos(stamp_ns)
            .ok_or_else(|| self.invalid_frame(stamp_ns, "the stamp is past 2038 (ROS Time's i32 seconds)"))?;
        let m = frame_messages(stamp, observation).map_err(|e| self.invalid_frame(stamp_ns, e))?;
        // The colour image last: a reader following the file in order has the rest of the
        // frame when the image that defines it arrives.
        self.write_message(INFO, stamp_ns, &m.camera_info)?;
        self.write_message(TRANSFORMS, stamp_ns, &m.tf)?;
        self.write_message(JOINTS, stamp_ns, &m.joint_states)?;
        self.write_message(DEPTH, stamp_ns, &m.depth)?;
        self.write_message(COLOR, stamp_ns, &m.color)?;
        self.frames.push(stamp_ns);
        Ok(())
    }

    /// Mark the frame written at `stamp_ns` as a keyframe. Marks must name written frames, in
    /// increasing order.
    pub fn mark_keyframe(&mut self, stamp_ns: u64) -> Result<(), RecordingError> {
        let invalid = |message: String| RecordingError::InvalidMark {
            path: self.dir.clone(),
            stamp_ns,
            message,
        };
        if self.frames.binary_search(&stamp_ns).is_err() {
            return Err(invalid("no frame was written at this stamp".into()));
        }
        if let Some(&last) = self.marks.last()
            && stamp_ns <= last
        {
            return Err(invalid(format!(
                "marks must increase; the last one was at {last} ns"
            )));
        }
        let header = Header {
            stamp: Time::from_nanos(stamp_ns).ok_or_else(|| invalid("the stamp is past 2038".into()))?,
            frame_id: format!("key_frame_{}", self.marks.len()),
        };
        self.write_message(MARKS, stamp_ns, &header)?;
        self.marks.push(stamp_ns);
        Ok(())
    }

    /// Give the recording up: its staging folder is removed and nothing appears under its
    /// name (an episode that never saw a frame).
    pub fn abandon(mut self) -> Result<(), RecordingError> {
        drop(self.mcap.take());
        fs::remove_dir_all(&self.staging).map_err(io_error(&self.staging))
    }

    /// Complete the MCAP file, write `metadata.yaml` and move the recording to its name.
    pub fn finish(self) -> Result<RecordingSummary, RecordingError> {
        self.finish_with(&[])
    }

    /// [`finish`](Self::finish), with `files` (name, bytes) written into the recording's
    /// folder before it moves to its name, so that they arrive together (its labels).
    pub fn finish_with(mut self, files: &[(&str, &[u8])]) -> Result<RecordingSummary, RecordingError> {
        for (name, bytes) in files {
            let path = self.staging.join(name);
            write_atomically(&path, bytes).map_err(io_error(&path))?;
        }
        let path = self.mcap_path();
        let mcap_error = |source| RecordingError::Mcap {
            path: path.clone(),
            source,
        };
        let Some(mut mcap) = self.mcap.take() else {
            return Err(self.invalid_frame(0, "the writer is finished"));
        };
        mcap.finish().map_err(mcap_error)?;
        let file = mcap.into_inner().into_inner().map_err(|e| RecordingError::Io {
            path: path.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(io_error(&path))?;

        let (first, last) = (self.first_ns.unwrap_or(0), self.last_ns.unwrap_or(0));
        let topics: Vec<TopicCount<'_>> = TOPICS
            .iter()
            .zip(self.counts)
            .map(|(&(name, type_name), message_count)| TopicCount {
                name,
                type_name,
                message_count,
            })
            .chain(self.extra.iter().map(|t| TopicCount {
                name: &t.name,
                type_name: t.type_name,
                message_count: t.count,
            }))
            .collect();
        let yaml = metadata::render(&self.file_name, &topics, first, last.saturating_sub(first));
        let yaml_path = self.staging.join("metadata.yaml");
        write_atomically(&yaml_path, yaml.as_bytes()).map_err(io_error(&yaml_path))?;

        if fs::symlink_metadata(&self.dir).is_ok() {
            return Err(RecordingError::Exists(self.dir.clone()));
        }
        fs::rename(&self.staging, &self.dir).map_err(io_error(&self.dir))?;
        if let Some(parent) = self.dir.parent().filter(|p| !p.as_os_str().is_empty()) {
            File::open(parent)
                .and_then(|f| f.sync_all())
                .map_err(io_error(parent))?;
        }
        let mut topics: Vec<TopicSummary> = TOPICS
            .iter()
            .zip(self.counts)
            .map(|(&(name, type_name), message_count)| TopicSummary {
                name: name.to_owned(),
                type_name: type_name.to_owned(),
                message_count,
            })
            .chain(self.extra.iter().map(|t| TopicSummary {
                name: t.name.clone(),
                type_name: t.type_name.to_owned(),
                message_count: t.count,
            }))
            .collect();
        topics.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(RecordingSummary {
            dir: self.dir.clone(),
            topics,
            frame_count: self.counts[COLOR],
            first_ns: self.first_ns,
            last_ns: self.last_ns,
            keyframe_marks: self.marks.clone(),
        })
    }
}
