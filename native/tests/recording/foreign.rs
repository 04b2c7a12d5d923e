//! Recordings made by other tools, in the real robot's style, written here by hand with the
//! mcap crate: the TF tree comes as a chain over several `/tf` messages plus `/tf_static`,
//! stamps differ between topics, colour is bgr8 with padded rows, depth is 32FC1 in metres.
#![allow(clippy::unwrap_used, clippy::large_enum_variant)]

use crate::common::{snapshot, tempdir};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use saner_native::store::recording::topics::*;
use saner_native::store::recording::{RecordingError, read_recording, summarize};
use saner_shared::camera::ImageOrientation;
use saner_shared::ros::builtin_interfaces::Time;
use saner_shared::ros::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3 as RosVector3};
use saner_shared::ros::sensor_msgs::{CameraInfo, Image, JointState};
use saner_shared::ros::std_msgs::Header;
use saner_shared::ros::tf2_msgs::TFMessage;
use saner_shared::ros::{RosMessage, encode};
use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::BufWriter;
use std::path::Path;

const T: u64 = 1_700_000_000_000_000_000;
const MS: u64 = 1_000_000;
const T1: u64 = T + 100 * MS;
const T2: u64 = T + 200 * MS;

type Pose64 = Isometry3<f64>;

fn pose(t: [f64; 3], axis: [f64; 3], angle: f64) -> Pose64 {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(Vector3::from(axis)), angle),
    )
}

fn header(stamp: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(stamp).unwrap(),
        frame_id: frame.to_owned(),
    }
}

fn stamped(stamp: u64, parent: &str, child: &str, p: &Pose64) -> TransformStamped {
    let (t, q) = (p.translation.vector, p.rotation.quaternion());
    TransformStamped {
        header: header(stamp, parent),
        child_frame_id: child.to_owned(),
        transform: Transform {
            translation: RosVector3 {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            rotation: Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        },
    }
}

/// The chain's links.
struct Links {
    pan_a: Pose64,
    pan_b: Pose64,
    tilt: Pose64,
    to_camera_link: Pose64,
    to_optical: Pose64,
    arm: Pose64,
    arm_late: Pose64,
    to_grasp: Pose64,
}

fn links() -> Links {
    Links {
        pan_a: pose([0.135, 0.0731, 1.33], [0.0, 0.0, 1.0], 0.2),
        pan_b: pose([0.135, 0.0731, 1.33], [0.0, 0.0, 1.0], -0.4),
        tilt: pose([-0.0013, 0.02776, -0.05331], [1.0, 0.0, 0.0], -0.6),
        to_camera_link: pose([0.03, -0.0122, 0.0182], [0.0, 1.0, 0.0], 0.1),
        to_optical: pose([0.0, 0.015, 0.0], [1.0, -1.0, 1.0], 2.0944),
        arm: pose([-0.2, -0.3, 0.8], [0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2),
        arm_late: pose([-0.2, -0.6, 0.9], [0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2),
        to_grasp: pose([0.0, 0.0, -0.23], [1.0, 0.0, 0.0], std::f64::consts::PI),
    }
}

#[derive(Clone)]
enum Payload {
    Image(Image),
    Info(CameraInfo),
    Joints(JointState),
    Tf(TFMessage),
    Mark(Header),
    Raw(Vec<u8>),
}

#[derive(Clone)]
struct Msg {
    topic: String,
    log_time: u64,
    payload: Payload,
}

/// 4 x 3 bgr8 with 4 bytes of padding per row.
fn bgr_image(stamp: u64, seed: u8) -> Image {
    let mut data = Vec::new();
    for row in 0..3u8 {
        for col in 0..4u8 {
            data.extend([seed + row * 4 + col, 100 + col, 200 + row]); // b, g, r
        }
        data.extend([0xEE; 4]);
    }
    Image {
        header: header(stamp, CAMERA_FRAME),
        height: 3,
        width: 4,
        encoding: "bgr8".into(),
        is_bigendian: 0,
        step: 16,
        data,
    }
}

const DEPTH_M: [f32; 12] = [
    0.0,
    f32::NAN,
    1.2345,
    7.0,
    0.5,
    0.25,
    1.0,
    2.0,
    3.0,
    -1.0,
    f32::INFINITY,
    0.00004,
];
const DEPTH_UNITS: [u16; 12] = [0, 0, 12_345, 0, 5000, 2500, 10_000, 20_000, 30_000, 0, 0, 0];

fn depth_image(stamp: u64) -> Image {
    Image {
        header: header(stamp, CAMERA_FRAME),
        height: 3,
        width: 4,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: 16,
        data: DEPTH_M.iter().flat_map(|m| m.to_le_bytes()).collect(),
    }
}

fn camera_info(stamp: u64) -> CameraInfo {
    CameraInfo {
        header: header(stamp, CAMERA_FRAME),
        height: 3,
        width: 4,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [3.1, 0.0, 1.6, 0.0, 3.2, 1.4, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [3.1, 0.0, 1.6, 0.0, 0.0, 3.2, 1.4, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..Default::default()
    }
}

const JOINT_NAMES: [&str; 8] = [
    "wrist_extension",
    "joint_lift",
    "joint_arm_l3",
    "joint_head_pan",
    "joint_head_tilt",
    "joint_wrist_yaw",
    "joint_gripper_finger_left",
    "joint_gripper_finger_right",
];

fn joints(stamp: u64, lift: f64, finger: f64) -> JointState {
    JointState {
        header: header(stamp, ""),
        name: JOINT_NAMES.iter().map(|s| (*s).to_owned()).collect(),
        position: vec![0.4, lift, 0.1, 0.2, -0.6, 0.0, finger, finger],
        velocity: vec![0.0; 8],
        effort: vec![0.0; 8],
    }
}

fn msg(topic: &str, log_time: u64, payload: Payload) -> Msg {
    Msg {
        topic: topic.to_owned(),
        log_time,
        payload,
    }
}

/// The scene: a leading colour frame before any joint state (dropped), then frames at T1
/// and T2, the chain moving in between, and a keyframe mark at T2.
fn scene() -> Vec<Msg> {
    let l = links();
    let mut m = vec![
        msg(CAMERA_INFO, T + 2 * MS, Payload::Info(camera_info(T))),
        msg(
            TF_STATIC,
            T + 2 * MS,
            Payload::Tf(TFMessage {
                transforms: vec![
                    stamped(T, "link_head_tilt", "camera_link", &l.to_camera_link),
                    stamped(T, "camera_link", CAMERA_FRAME, &l.to_optical),
                    stamped(T, "link_arm_l0", END_EFFECTOR_FRAME, &l.to_grasp),
                ],
            }),
        ),
        msg(COLOR_IMAGE, T + 3 * MS, Payload::Image(bgr_image(T, 1))),
        msg(DEPTH_IMAGE, T + 3 * MS, Payload::Image(depth_image(T))),
        msg(
            JOINT_STATES,
            T + 6 * MS,
            Payload::Joints(joints(T + 5 * MS, 0.5, 0.1)),
        ),
        msg(
            TF,
            T + 51 * MS,
            Payload::Tf(TFMessage {
                transforms: vec![
                    stamped(T + 50 * MS, "/base_link", "link_head_pan", &l.pan_a),
                    stamped(T + 50 * MS, "link_head_pan", "link_head_tilt", &l.tilt),
                ],
            }),
        ),
        msg(
            TF,
            T + 91 * MS,
            Payload::Tf(TFMessage {
                transforms: vec![stamped(T + 90 * MS, "base_link", "link_arm_l0", &l.arm)],
            }),
        ),
        msg("/odom", T + 95 * MS, Payload::Raw(b"{\"x\": 1}".to_vec())),
        msg(DEPTH_IMAGE, T1 + MS, Payload::Image(depth_image(T1 + 400_000))),
        msg(COLOR_IMAGE, T1 + 2 * MS, Payload::Image(bgr_image(T1, 2))),
        msg(
            TF,
            T + 121 * MS,
            Payload::Tf(TFMessage {
                transforms: vec![stamped(T + 120 * MS, "base_link", "link_head_pan", &l.pan_b)],
            }),
        ),
        msg(
            JOINT_STATES,
            T + 151 * MS,
            Payload::Joints(joints(T + 150 * MS, 0.7, 0.3)),
        ),
        msg(COLOR_IMAGE, T2 + MS, Payload::Image(bgr_image(T2, 3))),
        msg(DEPTH_IMAGE, T2 + MS, Payload::Image(depth_image(T2))),
        msg(KEYFRAME, T2 + 2 * MS, Payload::Mark(header(T2, "key_frame_0"))),
        msg(
            TF,
            T + 251 * MS,
            Payload::Tf(TFMessage {
                transforms: vec![stamped(T + 250 * MS, "base_link", "link_arm_l0", &l.arm_late)],
            }),
        ),
    ];
    m.sort_by_key(|m| m.log_time);
    m
}

fn type_of(p: &Payload) -> (&'static str, String) {
    match p {
        Payload::Image(_) => (Image::TYPE, Image::definition()),
        Payload::Info(_) => (CameraInfo::TYPE, CameraInfo::definition()),
        Payload::Joints(_) => (JointState::TYPE, JointState::definition()),
        Payload::Tf(_) => (TFMessage::TYPE, TFMessage::definition()),
        Payload::Mark(_) => (Header::TYPE, Header::definition()),
        Payload::Raw(_) => ("", String::new()),
    }
}

/// Write `messages` as a bag in `dir`, with a rosbags-style metadata.yaml. `channel` may
/// override a topic's (schema name, message encoding).
fn write_bag(dir: &Path, messages: &[Msg], channel: &dyn Fn(&str) -> Option<(&'static str, &'static str)>) {
    fs::create_dir_all(dir).unwrap();
    let file = File::create(dir.join("robot.mcap")).unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(BufWriter::new(file))
        .unwrap();
    let mut ids: BTreeMap<String, u16> = BTreeMap::new();
    for (sequence, m) in (1..).zip(messages) {
        let id = match ids.get(&m.topic) {
            Some(&id) => id,
            None => {
                let (type_name, definition) = type_of(&m.payload);
                let (schema_name, encoding) = channel(&m.topic).unwrap_or(match &m.payload {
                    Payload::Raw(_) => ("", "json"),
                    _ => (type_name, "cdr"),
                });
                let schema = if schema_name.is_empty() {
                    0
                } else {
                    w.add_schema(schema_name, "ros2msg", definition.as_bytes())
                        .unwrap()
                };
                let id = w
                    .add_channel(schema, &m.topic, encoding, &BTreeMap::new())
                    .unwrap();
                ids.insert(m.topic.clone(), id);
                id
            }
        };
        let data = match &m.payload {
            Payload::Image(x) => encode(x),
            Payload::Info(x) => encode(x),
            Payload::Joints(x) => encode(x),
            Payload::Tf(x) => encode(x),
            Payload::Mark(x) => encode(x),
            Payload::Raw(x) => Ok(x.clone()),
        }
        .unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence,
            log_time: m.log_time,
            publish_time: m.log_time,
        };
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    fs::write(
        dir.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n  relative_file_paths:\n  - robot.mcap\n  compression_format: ''\n  compression_mode: ''\n  ros_distro: humble\n",
    )
    .unwrap();
}

fn plain(_: &str) -> Option<(&'static str, &'static str)> {
    None
}

#[test]
fn the_chain_is_composed_at_each_frame() {
    let root = tempdir();
    let dir = root.join("robot");
    write_bag(&dir, &scene(), &plain);
    let before = snapshot(&dir);
    let recording = read_recording(&dir).unwrap();
    assert_eq!(snapshot(&dir), before, "reading changed a file");

    let l = links();
    let stamps: Vec<u64> = recording.frames.iter().map(|f| f.stamp_ns).collect();
    assert_eq!(stamps, [T1, T2], "the leading frame without joints is dropped");
    assert_eq!(recording.keyframe_marks, [T2]);
    let camera = |pan: &Pose64| pan * l.tilt * l.to_camera_link * l.to_optical;
    let expected = [(camera(&l.pan_a), 0.5, 0.1, 2u8), (camera(&l.pan_b), 0.7, 0.3, 3)];
    for (frame, (base_from_camera, lift, finger, seed)) in recording.frames.iter().zip(expected) {
        let o = &frame.observation;
        let near = |a: &Isometry3<f32>, b: &Pose64, what: &str| {
            let b = b.cast::<f32>();
            assert!(
                (a.translation.vector - b.translation.vector).norm() < 1e-6
                    && a.rotation.angle_to(&b.rotation) < 1e-6,
                "{what} at {}: {a:?} vs {b:?}",
                frame.stamp_ns
            );
        };
        near(&o.base_from_camera, &base_from_camera, "base_from_camera");
        // The arm moved after T2 only: both frames see the first arm transform.
        near(&o.base_from_ee, &(l.arm * l.to_grasp), "base_from_ee");
        assert_eq!(
            (o.width, o.height, o.orientation),
            (4, 3, ImageOrientation::Sensor)
        );
        let rgb: Vec<u8> = (0..3u8)
            .flat_map(|row| (0..4u8).flat_map(move |col| [200 + row, 100 + col, seed + row * 4 + col]))
            .collect();
        assert_eq!(o.rgb, rgb, "bgr8 swapped, row padding dropped");
        assert_eq!(o.depth, DEPTH_UNITS);
        assert_eq!(
            (o.intrinsics.fx, o.intrinsics.fy, o.intrinsics.cx, o.intrinsics.cy),
            (3.1, 3.2, 1.6, 1.4)
        );
        assert_eq!(o.gripper, finger as f32);
        assert_eq!(o.joints.len(), 8);
        assert_eq!(o.joints[1], ("joint_lift".to_owned(), lift as f32));
    }

    let summary = summarize(&dir).unwrap();
    assert_eq!(summary.frame_count, 3);
    assert_eq!(summary.keyframe_marks, [T2]);
    let topics: Vec<(&str, u64)> = summary
        .topics
        .iter()
        .map(|t| (t.name.as_str(), t.message_count))
        .collect();
    assert_eq!(
        topics,
        [
            ("/camera/aligned_depth_to_color/image_raw", 3),
            ("/camera/color/camera_info", 1),
            ("/camera/color/image_raw", 3),
            ("/odom", 1),
            ("/saner/keyframe", 1),
            ("/stretch/joint_states", 2),
            ("/tf", 4),
            ("/tf_static", 1),
        ]
    );
    fs::remove_dir_all(&root).unwrap();
}

/// Write `messages` (changed from the scene) and read them; the error text.
fn read_error(
    messages: Vec<Msg>,
    channel: &dyn Fn(&str) -> Option<(&'static str, &'static str)>,
) -> (RecordingError, String) {
    let root = tempdir();
    let dir = root.join("robot");
    write_bag(&dir, &messages, channel);
    let err = read_recording(&dir).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains(&dir.join("robot.mcap").display().to_string()),
        "names the file: {text}"
    );
    fs::remove_dir_all(&root).unwrap();
    (err, text)
}

fn edit(f: impl Fn(&mut Msg)) -> Vec<Msg> {
    let mut m = scene();
    m.iter_mut().for_each(f);
    m
}

#[test]
fn what_is_wrong_with_a_foreign_recording_is_named() {
    // Gripper joint missing.
    let (err, _) = read_error(
        edit(|m| {
            if let Payload::Joints(j) = &mut m.payload {
                j.name[6] = "joint_gripper".into();
            }
        }),
        &plain,
    );
    assert!(err.to_string().contains("no joint_gripper_finger_left"), "{err}");

    // Image data that does not fit its size.
    let (err, _) = read_error(
        edit(|m| {
            if let Payload::Image(i) = &mut m.payload
                && m.topic == COLOR_IMAGE
                && i.header.stamp.to_nanos() == Some(T1)
            {
                i.data.pop();
            }
        }),
        &plain,
    );
    assert!(
        matches!(err, RecordingError::ImageSize { actual: 47, .. }),
        "{err}"
    );

    // An encoding the reader does not take.
    let (err, _) = read_error(
        edit(|m| {
            if let Payload::Image(i) = &mut m.payload
                && m.topic == DEPTH_IMAGE
            {
                i.encoding = "mono16".into();
            }
        }),
        &plain,
    );
    assert!(matches!(err, RecordingError::ImageEncoding { .. }), "{err}");

    // NaN in a transform, infinity in K.
    let (err, _) = read_error(
        edit(|m| {
            if let Payload::Tf(tf) = &mut m.payload {
                tf.transforms[0].transform.rotation.y = f64::NAN;
            }
        }),
        &plain,
    );
    assert!(matches!(err, RecordingError::NotFinite { .. }), "{err}");
    let (err, _) = read_error(
        edit(|m| {
            if let Payload::Info(i) = &mut m.payload {
                i.k[2] = f64::INFINITY;
            }
        }),
        &plain,
    );
    assert!(matches!(err, RecordingError::NotFinite { .. }), "{err}");

    // A keyframe mark between frames.
    let (err, _) = read_error(
        edit(|m| {
            if let Payload::Mark(h) = &mut m.payload {
                h.stamp = Time::from_nanos(T2 - MS).unwrap();
            }
        }),
        &plain,
    );
    assert!(
        matches!(err, RecordingError::KeyframeWithoutFrame { stamp_ns, .. } if stamp_ns == T2 - MS),
        "{err}"
    );

    // A depth image missing after the first complete frame.
    let mut m = scene();
    m.retain(|m| !(m.topic == DEPTH_IMAGE && m.log_time == T2 + MS));
    let (err, _) = read_error(m, &plain);
    assert!(
        matches!(err, RecordingError::IncompleteFrame { stamp_ns, .. } if stamp_ns == T2),
        "{err}"
    );

    // No joint states at all.
    let mut m = scene();
    m.retain(|m| m.topic != JOINT_STATES);
    let (err, _) = read_error(m, &plain);
    assert!(
        matches!(
            err,
            RecordingError::MissingTopic {
                topic: JOINT_STATES,
                ..
            }
        ),
        "{err}"
    );

    // No TF at all.
    let mut m = scene();
    m.retain(|m| m.topic != TF && m.topic != TF_STATIC);
    let (err, _) = read_error(m, &plain);
    assert!(
        matches!(err, RecordingError::MissingTopic { topic: TF, .. }),
        "{err}"
    );

    // A topic Saner reads, in another encoding or of another type.
    let (err, _) = read_error(scene(), &|t| (t == COLOR_IMAGE).then_some((Image::TYPE, "ros1")));
    assert!(matches!(err, RecordingError::UnsupportedEncoding { .. }), "{err}");
    let (err, _) = read_error(scene(), &|t| {
        (t == TF).then_some(("geometry_msgs/msg/TransformStamped", "cdr"))
    });
    assert!(matches!(err, RecordingError::UnsupportedSchema { .. }), "{err}");
}
