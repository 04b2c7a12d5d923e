//! Reading a recording back into observations.

use mcap::sans_io::LinearReaderOptions;
use saner_shared::camera::{ImageOrientation, Intrinsics};
use saner_shared::demo::Observation;
use saner_shared::ros::builtin_interfaces::Time;
use saner_shared::ros::sensor_msgs::{CameraInfo, CompressedImage, Image, JointState};
use saner_shared::ros::std_msgs::Header;
use saner_shared::ros::tf2_msgs::TFMessage;
use saner_shared::ros::{RosMessage, decode};
use serde::de::DeserializeOwned;
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::store::recording::compressed;
use crate::store::recording::error::{RecordingError, io_error};
use crate::store::recording::metadata;
use crate::store::recording::summary::read_summary;
use crate::store::recording::tf::{TfBuffer, frame_name, pose_from_transform};
use crate::store::recording::topics::{
    BASE_FRAME, CAMERA_FRAME, CAMERA_INFO, COLOR_COMPRESSED, COLOR_IMAGE, DEPTH_COMPRESSED, DEPTH_IMAGE,
    END_EFFECTOR_FRAME, GRIPPER_JOINT, JOINT_STATES, KEYFRAME, TF, TF_STATIC,
};
use saner_shared::ros::image::{ImageError, depth_units, rgb_pixels};

/// A colour image and the depth image paired with it may be this far apart.
pub const DEPTH_PAIRING_TOLERANCE_NS: u64 = 1_000_000;

/// No record (or decompressed chunk) may be larger than this; a corrupt length cannot make
/// the reader allocate more.
pub(crate) const RECORD_LIMIT: usize = 256 << 20;

/// One assembled frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedFrame {
    /// The colour image's header stamp, in nanoseconds since the epoch.
    pub stamp_ns: u64,
    /// Always in [`ImageOrientation::Sensor`] layout.
    pub observation: Observation,
}

/// A recording read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    pub dir: PathBuf,
    /// In stamp order.
    pub frames: Vec<RecordedFrame>,
    /// The stamps of the frames marked as keyframes, in order.
    pub keyframe_marks: Vec<u64>,
}

/// The storage files `dir/metadata.yaml` lists.
pub(crate) fn bag_files(dir: &Path) -> Result<Vec<PathBuf>, RecordingError> {
    let path = dir.join("metadata.yaml");
    let yaml = std::fs::read_to_string(&path).map_err(io_error(&path))?;
    let meta = metadata::parse(&yaml).map_err(|message| RecordingError::Metadata {
        path: path.clone(),
        message,
    })?;
    Ok(meta.files.iter().map(|f| dir.join(f)).collect())
}

/// Open an MCAP file, checking its magic; returns it at offset 0 with its length.
pub(crate) fn open_mcap(path: &Path) -> Result<(File, u64), RecordingError> {
    let mut file = File::open(path).map_err(io_error(path))?;
    let len = file.metadata().map_err(io_error(path))?.len();
    let mut magic = [0u8; 8];
    let mut got = 0;
    while got < magic.len() {
        match file.read(&mut magic[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(io_error(path)(e)),
        }
    }
    if got < magic.len() || magic != mcap::MAGIC {
        let message = if len == 0 {
            "the file is empty".to_owned()
        } else {
            "it does not start with the MCAP magic".to_owned()
        };
        return Err(RecordingError::NotMcap {
            path: path.to_owned(),
            message,
        });
    }
    let file = File::open(path).map_err(io_error(path))?;
    Ok((file, len))
}

/// A linear reader that checks everything the file lets it check: chunk CRCs (before any
/// message of the chunk is used), the data and summary section CRCs, and the end magic with
/// nothing after it.
pub(crate) fn strict_message_reader(file: File) -> mcap::io::MessageReader<BufReader<File>> {
    let options = LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_check_finishes_after_end_magic(true)
        .with_record_length_limit(RECORD_LIMIT);
    mcap::io::MessageReader::new_with_options(BufReader::with_capacity(1 << 20, file), options)
}

/// What a topic is to the reader.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    Color,
    Depth,
    ColorCompressed,
    DepthCompressed,
    Info,
    Joints,
    Tf,
    TfStatic,
    Keyframe,
    Other,
}

impl Kind {
    pub fn of(topic: &str) -> Self {
        match topic {
            COLOR_IMAGE => Self::Color,
            DEPTH_IMAGE => Self::Depth,
            COLOR_COMPRESSED => Self::ColorCompressed,
            DEPTH_COMPRESSED => Self::DepthCompressed,
            CAMERA_INFO => Self::Info,
            JOINT_STATES => Self::Joints,
            TF => Self::Tf,
            TF_STATIC => Self::TfStatic,
            KEYFRAME => Self::Keyframe,
            _ => Self::Other,
        }
    }

    fn type_name(self) -> &'static str {
        match self {
            Self::Color | Self::Depth => Image::TYPE,
            Self::ColorCompressed | Self::DepthCompressed => CompressedImage::TYPE,
            Self::Info => CameraInfo::TYPE,
            Self::Joints => JointState::TYPE,
            Self::Tf | Self::TfStatic => TFMessage::TYPE,
            Self::Keyframe | Self::Other => Header::TYPE,
        }
    }
}

/// Check that a channel Saner reads carries CDR of the expected type; `Kind::Other` channels
/// are not looked at.
pub(crate) fn check_channel(path: &Path, channel: &mcap::Channel<'_>) -> Result<Kind, RecordingError> {
    let kind = Kind::of(&channel.topic);
    if kind == Kind::Other {
        return Ok(kind);
    }
    if channel.message_encoding != "cdr" {
        return Err(RecordingError::UnsupportedEncoding {
            path: path.to_owned(),
            topic: channel.topic.clone(),
            encoding: channel.message_encoding.clone(),
        });
    }
    let expected = kind.type_name();
    let (found, encoding) = channel
        .schema
        .as_ref()
        .map(|s| (s.name.clone(), s.encoding.clone()))
        .unwrap_or_default();
    // `pkg/msg/Type`, or `pkg/Type` as some tools write it.
    let short = expected.replacen("/msg/", "/", 1);
    if !(found == expected || found == short) || !(encoding == "ros2msg" || encoding == "ros2idl") {
        return Err(RecordingError::UnsupportedSchema {
            path: path.to_owned(),
            topic: channel.topic.clone(),
            expected,
            found,
            encoding,
        });
    }
    Ok(kind)
}

pub(crate) fn decode_message<T: RosMessage + DeserializeOwned>(
    path: &Path,
    message: &mcap::Message<'_>,
) -> Result<T, RecordingError> {
    decode(&message.data).map_err(|source| RecordingError::Decode {
        path: path.to_owned(),
        topic: message.channel.topic.clone(),
        log_time_ns: message.log_time,
        source,
    })
}

pub(crate) fn stamp_of(
    path: &Path,
    topic: &str,
    log_time_ns: u64,
    stamp: &Time,
) -> Result<u64, RecordingError> {
    stamp.to_nanos().ok_or_else(|| RecordingError::BadMessage {
        path: path.to_owned(),
        topic: topic.to_owned(),
        stamp_ns: log_time_ns,
        message: format!(
            "header stamp {}.{:09} s is not a time since the epoch",
            stamp.sec, stamp.nanosec
        ),
    })
}

#[derive(Debug)]
struct Stamped<T> {
    stamp: u64,
    file: usize,
    value: T,
}

#[derive(Debug, Default)]
struct Collected {
    colors: Vec<Stamped<Image>>,
    depths: Vec<Stamped<Image>>,
    /// Decoded from the compressed topics; used only when the raw topic has no image.
    compressed_colors: Vec<Stamped<Image>>,
    compressed_depths: Vec<Stamped<Image>>,
    infos: Vec<Stamped<(Intrinsics, u32, u32)>>,
    joints: Vec<Stamped<Vec<(String, f32)>>>,
    tf: TfBuffer,
    marks: Vec<Stamped<()>>,
    seen: [bool; 4],
    seen_tf: bool,
}

/// Which of the four required topics a channel of `kind` stands for: a compressed image
/// stands for its raw topic.
fn seen_slot(kind: Kind) -> Option<usize> {
    match kind {
        Kind::Color | Kind::ColorCompressed => Some(0),
        Kind::Depth | Kind::DepthCompressed => Some(1),
        Kind::Info => Some(2),
        Kind::Joints => Some(3),
        _ => None,
    }
}

fn collect_file(path: &Path, file_index: usize, c: &mut Collected) -> Result<(), RecordingError> {
    let (mut file, len) = open_mcap(path)?;
    let mut kinds: HashMap<u16, Kind> = HashMap::new();
    // The summary lists every channel, also those without messages.
    if let Some(summary) = read_summary(path, &mut file, len)? {
        for channel in summary.channels.values() {
            kinds.insert(channel.id, check_channel(path, channel)?);
        }
    }
    file.seek(SeekFrom::Start(0)).map_err(io_error(path))?;
    let mut checked: Option<(u16, Kind)> = None;
    for message in strict_message_reader(file) {
        let message = message.map_err(|source| RecordingError::Mcap {
            path: path.to_owned(),
            source,
        })?;
        let channel: &Arc<mcap::Channel<'_>> = &message.channel;
        let kind = match checked {
            Some((id, kind)) if id == channel.id => kind,
            _ => {
                let kind = match kinds.get(&channel.id) {
                    Some(&kind) => kind,
                    None => {
                        let kind = check_channel(path, channel)?;
                        kinds.insert(channel.id, kind);
                        kind
                    }
                };
                checked = Some((channel.id, kind));
                kind
            }
        };
        let topic = channel.topic.as_str();
        let log_time = message.log_time;
        match kind {
            Kind::Other => {}
            Kind::Color | Kind::Depth => {
                let image: Image = decode_message(path, &message)?;
                let stamp = stamp_of(path, topic, log_time, &image.header.stamp)?;
                let entry = Stamped {
                    stamp,
                    file: file_index,
                    value: image,
                };
                if kind == Kind::Color {
                    c.colors.push(entry);
                } else {
                    c.depths.push(entry);
                }
            }
            Kind::ColorCompressed | Kind::DepthCompressed => {
                let compressed: CompressedImage = decode_message(path, &message)?;
                let stamp = stamp_of(path, topic, log_time, &compressed.header.stamp)?;
                let decoded = if kind == Kind::ColorCompressed {
                    compressed::decode_color(&compressed)
                } else {
                    compressed::decode_depth(&compressed)
                };
                let image = decoded.map_err(|message| RecordingError::BadMessage {
                    path: path.to_owned(),
                    topic: topic.to_owned(),
                    stamp_ns: stamp,
                    message,
                })?;
                let entry = Stamped {
                    stamp,
                    file: file_index,
                    value: image,
                };
                if kind == Kind::ColorCompressed {
                    c.compressed_colors.push(entry);
                } else {
                    c.compressed_depths.push(entry);
                }
            }
            Kind::Info => {
                let info: CameraInfo = decode_message(path, &message)?;
                let stamp = stamp_of(path, topic, log_time, &info.header.stamp)?;
                let bad = |message: String| RecordingError::BadMessage {
                    path: path.to_owned(),
                    topic: topic.to_owned(),
                    stamp_ns: stamp,
                    message,
                };
                if !info.k.iter().all(|v| v.is_finite()) {
                    return Err(RecordingError::NotFinite {
                        path: path.to_owned(),
                        topic: topic.to_owned(),
                        stamp_ns: stamp,
                        what: "the camera matrix K".to_owned(),
                    });
                }
                let k = info
                    .intrinsics()
                    .map_err(|e| bad(format!("camera matrix K: {e}")))?;
                c.infos.push(Stamped {
                    stamp,
                    file: file_index,
                    value: (k, info.width, info.height),
                });
            }
            Kind::Joints => {
                let state: JointState = decode_message(path, &message)?;
                let stamp = stamp_of(path, topic, log_time, &state.header.stamp)?;
                if state.name.len() != state.position.len() {
                    return Err(RecordingError::BadMessage {
                        path: path.to_owned(),
                        topic: topic.to_owned(),
                        stamp_ns: stamp,
                        message: format!(
                            "{} joint names but {} positions",
                            state.name.len(),
                            state.position.len()
                        ),
                    });
                }
                let joints = state
                    .name
                    .into_iter()
                    .zip(state.position)
                    .map(|(n, p)| (n, p as f32))
                    .collect();
                c.joints.push(Stamped {
                    stamp,
                    file: file_index,
                    value: joints,
                });
            }
            Kind::Tf | Kind::TfStatic => {
                let tf: TFMessage = decode_message(path, &message)?;
                for t in &tf.transforms {
                    let stamp = stamp_of(path, topic, log_time, &t.header.stamp)?;
                    let pose = pose_from_transform(&t.transform).map_err(|problem| {
                        let what = format!("the transform {} <- {}", t.header.frame_id, t.child_frame_id);
                        if problem == "not finite" {
                            RecordingError::NotFinite {
                                path: path.to_owned(),
                                topic: topic.to_owned(),
                                stamp_ns: stamp,
                                what,
                            }
                        } else {
                            RecordingError::BadMessage {
                                path: path.to_owned(),
                                topic: topic.to_owned(),
                                stamp_ns: stamp,
                                message: format!("{what}: {problem}"),
                            }
                        }
                    })?;
                    if kind == Kind::TfStatic {
                        c.tf.insert_static(&t.header.frame_id, &t.child_frame_id, pose);
                    } else {
                        c.tf.insert(stamp, &t.header.frame_id, &t.child_frame_id, pose);
                    }
                }
            }
            Kind::Keyframe => {
                let header: Header = decode_message(path, &message)?;
                let stamp = stamp_of(path, topic, log_time, &header.stamp)?;
                c.marks.push(Stamped {
                    stamp,
                    file: file_index,
                    value: (),
                });
            }
        }
        if let Some(i) = seen_slot(kind) {
            c.seen[i] = true;
        }
    }
    // Channels without messages count as present too.
    for kind in kinds.values() {
        c.seen_tf |= matches!(kind, Kind::Tf | Kind::TfStatic);
        if let Some(i) = seen_slot(*kind) {
            c.seen[i] = true;
        }
    }
    Ok(())
}

/// Read the recording `dir` (a rosbag2 folder of MCAP files) back into frames.
///
/// Frames are assembled by the colour image's header stamp:
/// * the depth image with the nearest stamp, at most [`DEPTH_PAIRING_TOLERANCE_NS`] away;
/// * the latest camera info and joint state stamped at or before it;
/// * `base_from_camera` (the colour image's `frame_id`) and `base_from_ee`
///   (`link_grasp_center`) composed up to `base_link` from the latest `/tf` transform of each
///   frame at or before it, or the `/tf_static` one;
/// * `gripper` is `joint_gripper_finger_left`'s position.
///
/// Colour images before the first moment all of these exist (a recording started between a
/// driver's messages) are dropped; after that, a frame that lacks one is an error, and so is a
/// keyframe mark that names no frame. Observations come back in the sensor layout
/// ([`ImageOrientation::Sensor`]), depth in 0.1 mm units. Nothing is written.
pub fn read_recording(dir: &Path) -> Result<Recording, RecordingError> {
    let files = bag_files(dir)?;
    let mut c = Collected::default();
    for (i, path) in files.iter().enumerate() {
        crate::store::recording::error::guard_mcap(path, || collect_file(path, i, &mut c))?;
    }
    // The file to name when an error is about the recording as a whole.
    let whole = match files.as_slice() {
        [one] => one.clone(),
        _ => dir.to_owned(),
    };
    for (seen, topic) in c
        .seen
        .iter()
        .zip([COLOR_IMAGE, DEPTH_IMAGE, CAMERA_INFO, JOINT_STATES])
    {
        if !seen {
            return Err(RecordingError::MissingTopic { path: whole, topic });
        }
    }
    if !c.colors.is_empty() && !c.seen_tf {
        return Err(RecordingError::MissingTopic {
            path: whole,
            topic: TF,
        });
    }
    // A bag with both keeps the raw images; the compressed ones stand in only for none.
    if c.colors.is_empty() {
        c.colors = std::mem::take(&mut c.compressed_colors);
    }
    if c.depths.is_empty() {
        c.depths = std::mem::take(&mut c.compressed_depths);
    }
    c.colors.sort_by_key(|s| s.stamp);
    c.depths.sort_by_key(|s| s.stamp);
    c.infos.sort_by_key(|s| s.stamp);
    c.joints.sort_by_key(|s| s.stamp);
    c.marks.sort_by_key(|s| s.stamp);
    c.marks.dedup_by_key(|s| s.stamp);
    c.tf.seal();

    let mut frames: Vec<RecordedFrame> = Vec::with_capacity(c.colors.len());
    let mut first_gap: Option<RecordingError> = None;
    let colors = std::mem::take(&mut c.colors);
    for color in colors {
        match assemble(&files, color, &c) {
            Ok(frame) => frames.push(frame),
            Err(Problem::Gap(e)) if frames.is_empty() => {
                first_gap.get_or_insert(*e);
            }
            Err(Problem::Gap(e) | Problem::Bad(e)) => return Err(*e),
        }
    }
    if frames.is_empty()
        && let Some(e) = first_gap
    {
        return Err(e);
    }
    let mut keyframe_marks = Vec::with_capacity(c.marks.len());
    for mark in &c.marks {
        if frames.binary_search_by_key(&mark.stamp, |f| f.stamp_ns).is_err() {
            return Err(RecordingError::KeyframeWithoutFrame {
                path: files[mark.file].clone(),
                stamp_ns: mark.stamp,
            });
        }
        keyframe_marks.push(mark.stamp);
    }
    Ok(Recording {
        dir: dir.to_owned(),
        frames,
        keyframe_marks,
    })
}

/// Why a colour image did not become a frame.
enum Problem {
    /// Something it needs is not there (yet).
    Gap(Box<RecordingError>),
    /// Something it has is wrong.
    Bad(Box<RecordingError>),
}

/// The latest entry stamped at or before `at`.
fn latest<T>(list: &[Stamped<T>], at: u64) -> Option<&Stamped<T>> {
    let n = list.partition_point(|s| s.stamp <= at);
    n.checked_sub(1).and_then(|i| list.get(i))
}

fn assemble(files: &[PathBuf], color: Stamped<Image>, c: &Collected) -> Result<RecordedFrame, Problem> {
    // Entries remember the file they came from, for errors that name it.
    let path_of = |index: usize| files.get(index).cloned().unwrap_or_default();
    let path = &path_of(color.file);
    let stamp = color.stamp;
    let gap = |message: String| {
        Problem::Gap(Box::new(RecordingError::IncompleteFrame {
            path: path.to_owned(),
            stamp_ns: stamp,
            message,
        }))
    };
    let image = color.value;
    let (width, height) = (image.width, image.height);

    // The nearest depth image within the tolerance.
    let n = c.depths.partition_point(|s| s.stamp < stamp);
    let depth = [n.checked_sub(1), Some(n)]
        .into_iter()
        .flatten()
        .filter_map(|i| c.depths.get(i))
        .min_by_key(|d| d.stamp.abs_diff(stamp))
        .filter(|d| d.stamp.abs_diff(stamp) <= DEPTH_PAIRING_TOLERANCE_NS)
        .ok_or_else(|| {
            gap(format!(
                "no {DEPTH_IMAGE} image within {} ms",
                DEPTH_PAIRING_TOLERANCE_NS / 1_000_000
            ))
        })?;
    let info = latest(&c.infos, stamp).ok_or_else(|| gap(format!("no {CAMERA_INFO} at or before it")))?;
    let joints = latest(&c.joints, stamp).ok_or_else(|| gap(format!("no {JOINT_STATES} at or before it")))?;
    let camera_frame = match frame_name(&image.header.frame_id) {
        "" => CAMERA_FRAME,
        name => name,
    };
    let base_from_camera =
        c.tf.resolve(BASE_FRAME, camera_frame, stamp)
            .map_err(|e| gap(format!("base_from_camera: {e}")))?;
    let base_from_ee =
        c.tf.resolve(BASE_FRAME, END_EFFECTOR_FRAME, stamp)
            .map_err(|e| gap(format!("base_from_ee: {e}")))?;

    let depth_path = &path_of(depth.file);
    let (k, info_w, info_h) = info.value;
    if (info_w, info_h) != (0, 0) && (info_w, info_h) != (width, height) {
        return Err(Problem::Bad(Box::new(RecordingError::BadMessage {
            path: path_of(info.file),
            topic: CAMERA_INFO.to_owned(),
            stamp_ns: info.stamp,
            message: format!(
                "it describes a {info_w} x {info_h} image, the colour image at {stamp} ns is {width} x {height}"
            ),
        })));
    }
    let rgb = color_pixels(path, stamp, image).map_err(|e| Problem::Bad(Box::new(e)))?;
    if (depth.value.width, depth.value.height) != (width, height) {
        return Err(Problem::Bad(Box::new(RecordingError::BadMessage {
            path: depth_path.clone(),
            topic: DEPTH_IMAGE.to_owned(),
            stamp_ns: depth.stamp,
            message: format!(
                "the depth image is {} x {}, the colour image at {stamp} ns is {width} x {height}",
                depth.value.width, depth.value.height
            ),
        })));
    }
    let depth_units =
        depth_pixels(depth_path, depth.stamp, &depth.value).map_err(|e| Problem::Bad(Box::new(e)))?;
    let gripper = joints
        .value
        .iter()
        .find(|(name, _)| name == GRIPPER_JOINT)
        .map(|(_, p)| *p)
        .ok_or_else(|| {
            Problem::Bad(Box::new(RecordingError::BadMessage {
                path: path_of(joints.file),
                topic: JOINT_STATES.to_owned(),
                stamp_ns: joints.stamp,
                message: format!("no {GRIPPER_JOINT} joint (the gripper)"),
            }))
        })?;
    Ok(RecordedFrame {
        stamp_ns: stamp,
        observation: Observation {
            width: width as usize,
            height: height as usize,
            orientation: ImageOrientation::Sensor,
            rgb,
            depth: depth_units,
            intrinsics: k,
            base_from_camera: base_from_camera.cast::<f32>(),
            joints: joints.value.clone(),
            base_from_ee: base_from_ee.cast::<f32>(),
            gripper,
        },
    })
}

/// The recording's error for an image `saner_shared::ros::image` refused.
fn image_error(path: &Path, topic: &str, stamp: u64, e: ImageError) -> RecordingError {
    match e {
        ImageError::Encoding { encoding, .. } => RecordingError::ImageEncoding {
            path: path.to_owned(),
            topic: topic.to_owned(),
            stamp_ns: stamp,
            encoding,
        },
        ImageError::Size {
            layout,
            expected,
            actual,
        } => RecordingError::ImageSize {
            path: path.to_owned(),
            topic: topic.to_owned(),
            stamp_ns: stamp,
            layout,
            expected,
            actual,
        },
    }
}

fn color_pixels(path: &Path, stamp: u64, image: Image) -> Result<Vec<u8>, RecordingError> {
    rgb_pixels(&image).map_err(|e| image_error(path, COLOR_IMAGE, stamp, e))
}

fn depth_pixels(path: &Path, stamp: u64, image: &Image) -> Result<Vec<u16>, RecordingError> {
    depth_units(image).map_err(|e| image_error(path, DEPTH_IMAGE, stamp, e))
}
