//! Golden tests against rosbags 0.11.9, an independent CDR implementation with the ROS 2
//! Humble definitions. The expected bytes and definitions in `golden/data.rs` were generated
//! by `tests/golden_cdr.py` (see there for how to rerun it); the values below must match the
//! ones in that script.
#![allow(clippy::unwrap_used)]

#[path = "golden/data.rs"]
mod data;

use saner_shared::ros::builtin_interfaces::{Duration, Time};
use saner_shared::ros::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3};
use saner_shared::ros::sensor_msgs::{CameraInfo, Image, JointState, RegionOfInterest};
use saner_shared::ros::std_msgs::Header;
use saner_shared::ros::tf2_msgs::TFMessage;
use saner_shared::ros::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use saner_shared::ros::{CdrError, RosMessage, decode, encode};
use std::f64::consts::FRAC_1_SQRT_2;
use std::fmt::Debug;

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn header(sec: i32, nanosec: u32, frame_id: &str) -> Header {
    Header {
        stamp: Time { sec, nanosec },
        frame_id: frame_id.to_owned(),
    }
}

/// Encoding gives rosbags' bytes exactly, and decoding them gives the value back.
fn check<T: RosMessage + PartialEq + Debug>(value: &T, le: &str, be: Option<&str>) {
    let expected = hex(le);
    let encoded = encode(value).unwrap();
    assert_eq!(encoded, expected, "{}: encode differs from rosbags", T::TYPE);
    assert_eq!(&decode::<T>(&expected).unwrap(), value, "{}: decode LE", T::TYPE);
    if let Some(be) = be {
        assert_eq!(&decode::<T>(&hex(be)).unwrap(), value, "{}: decode BE", T::TYPE);
    }
    // Every strict prefix is refused, never a panic.
    for cut in 0..expected.len() {
        assert!(
            decode::<T>(&expected[..cut]).is_err(),
            "{}: prefix {cut} accepted",
            T::TYPE
        );
    }
}

fn camera_frame() -> &'static str {
    "camera_color_optical_frame"
}

#[test]
fn header_matches_rosbags() {
    check(
        &header(1_700_000_000, 123_456_789, camera_frame()),
        data::HEADER_LE,
        Some(data::HEADER_BE),
    );
}

#[test]
fn image_matches_rosbags() {
    let image = Image {
        header: header(12, 500, camera_frame()),
        height: 2,
        width: 2,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 6,
        data: (1..=12).collect(),
    };
    check(&image, data::IMAGE_LE, None);
}

#[test]
fn camera_info_matches_rosbags() {
    let info = CameraInfo {
        header: header(5, 6, camera_frame()),
        height: 480,
        width: 640,
        distortion_model: "plumb_bob".into(),
        d: vec![0.1, -0.2, 0.0, 0.0, 0.05],
        k: [605.2, 0.0, 316.63, 0.0, 605.38, 248.59, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            605.2, 0.0, 316.63, 0.0, 0.0, 605.38, 248.59, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest {
            x_offset: 1,
            y_offset: 2,
            height: 3,
            width: 4,
            do_rectify: true,
        },
    };
    check(&info, data::CAMERA_INFO_LE, Some(data::CAMERA_INFO_BE));
}

#[test]
fn joint_state_matches_rosbags() {
    let state = JointState {
        header: header(7, 8, ""),
        name: vec![
            "joint_lift".into(),
            "joint_arm_l0".into(),
            "joint_gripper_finger_left".into(),
        ],
        position: vec![0.5, 0.1, -0.25],
        velocity: vec![0.0, 0.01, 0.0],
        effort: vec![],
    };
    check(&state, data::JOINT_STATE_LE, Some(data::JOINT_STATE_BE));
}

#[test]
fn tf_message_matches_rosbags() {
    let stamped = |child: &str, t: [f64; 3], q: [f64; 4]| TransformStamped {
        header: header(9, 10, "base_link"),
        child_frame_id: child.to_owned(),
        transform: Transform {
            translation: Vector3 {
                x: t[0],
                y: t[1],
                z: t[2],
            },
            rotation: Quaternion {
                x: q[0],
                y: q[1],
                z: q[2],
                w: q[3],
            },
        },
    };
    let tf = TFMessage {
        transforms: vec![
            stamped(camera_frame(), [0.0454, -0.0029, 1.3222], [0.5, -0.5, 0.5, -0.5]),
            stamped(
                "link_grasp_center",
                [-0.021, -0.35, 0.026],
                [0.0, 0.0, FRAC_1_SQRT_2, FRAC_1_SQRT_2],
            ),
        ],
    };
    check(&tf, data::TF_MESSAGE_LE, None);
}

#[test]
fn joint_trajectory_matches_rosbags() {
    let point = |positions: Vec<f64>, velocities: Vec<f64>, sec, nanosec| JointTrajectoryPoint {
        positions,
        velocities,
        accelerations: vec![],
        effort: vec![],
        time_from_start: Duration { sec, nanosec },
    };
    let trajectory = JointTrajectory {
        header: header(0, 0, ""),
        joint_names: vec!["joint_lift".into(), "wrist_extension".into()],
        points: vec![
            point(vec![0.5, 0.1], vec![], 0, 0),
            point(vec![0.6, 0.2], vec![0.1, 0.1], 2, 500_000_000),
        ],
    };
    check(&trajectory, data::JOINT_TRAJECTORY_LE, None);
}

#[test]
fn compressed_image_and_string_match_rosbags() {
    use saner_shared::ros::sensor_msgs::CompressedImage;
    use saner_shared::ros::std_msgs::StringMessage;
    let compressed = CompressedImage {
        header: header(3, 4, camera_frame()),
        format: "jpeg".into(),
        data: vec![0xFF, 0xD8, 0xFF, 0xD9],
    };
    check(&compressed, data::COMPRESSED_IMAGE_LE, None);
    let status = StringMessage {
        data: r#"{"version":1,"module":2}"#.into(),
    };
    check(&status, data::STRING_LE, None);
}

#[test]
fn marker_array_matches_rosbags() {
    use saner_shared::ros::geometry_msgs::{Point, Pose};
    use saner_shared::ros::std_msgs::ColorRGBA;
    use saner_shared::ros::visualization_msgs::{Marker, MarkerArray};
    let colour = |r, g, b, a| ColorRGBA { r, g, b, a };
    let point = |x, y, z| Point { x, y, z };
    let marker = |id, kind, pose, scale: [f64; 3], color| Marker {
        header: header(11, 12, "base_link"),
        ns: "saner".into(),
        id,
        kind,
        action: Marker::ADD,
        pose,
        scale: Vector3 {
            x: scale[0],
            y: scale[1],
            z: scale[2],
        },
        color,
        ..Marker::default()
    };
    let markers = MarkerArray {
        markers: vec![
            marker(
                0,
                Marker::SPHERE,
                Pose {
                    position: point(0.5, -0.25, 0.75),
                    orientation: Quaternion::default(),
                },
                [0.04, 0.04, 0.04],
                colour(0.0, 1.0, 0.5, 1.0),
            ),
            Marker {
                points: vec![point(0.1, 0.2, 0.3), point(0.4, 0.5, 0.625)],
                colors: vec![colour(0.5, 0.25, 0.125, 1.0)],
                text: "gripper 0.25".into(),
                ..marker(
                    1,
                    Marker::ARROW,
                    Pose::default(),
                    [0.01, 0.02, 0.0],
                    colour(1.0, 0.0, 0.0, 0.75),
                )
            },
        ],
    };
    check(&markers, data::MARKER_ARRAY_LE, Some(data::MARKER_ARRAY_BE));
}

/// `RosMessage::definition` for a type name, for every type rosbags knows.
fn definition_of(type_name: &str) -> Option<String> {
    use saner_shared::ros::{builtin_interfaces as bi, geometry_msgs as gm, sensor_msgs as sm};
    use saner_shared::ros::{std_msgs as std, visualization_msgs as vm};
    use saner_shared::ros::{tf2_msgs as tf2, trajectory_msgs as tm};
    macro_rules! by_name {
        ($($t:ty),*) => {
            $(if <$t as RosMessage>::TYPE == type_name { return Some(<$t>::definition()); })*
        };
    }
    by_name!(
        bi::Time,
        bi::Duration,
        Header,
        sm::Image,
        sm::RegionOfInterest,
        sm::CameraInfo,
        sm::JointState,
        sm::PointField,
        sm::PointCloud2,
        gm::Vector3,
        gm::Quaternion,
        gm::Transform,
        gm::TransformStamped,
        gm::Twist,
        tf2::TFMessage,
        tm::JointTrajectoryPoint,
        tm::JointTrajectory,
        tm::MultiDOFJointTrajectoryPoint,
        tm::MultiDOFJointTrajectory,
        gm::Point,
        gm::Pose,
        std::ColorRGBA,
        std::StringMessage,
        sm::CompressedImage,
        vm::UVCoordinate,
        vm::MeshFile,
        vm::Marker,
        vm::MarkerArray
    );
    None
}

#[test]
fn definitions_match_rosbags_text() {
    assert_eq!(data::DEFINITIONS.len(), 28);
    for (type_name, expected, _md5) in data::DEFINITIONS {
        let ours = definition_of(type_name).unwrap_or_else(|| panic!("no Rust type for {type_name}"));
        assert_eq!(&ours, expected, "definition of {type_name}");
    }
}

#[test]
fn refuses_other_encapsulations_and_trailing_data() {
    let bytes = hex(data::HEADER_LE);
    // PL_CDR_LE and XCDR2 headers.
    for id in [[0x00, 0x03], [0x00, 0x07], [0x01, 0x00]] {
        let mut other = bytes.clone();
        other[..2].copy_from_slice(&id);
        assert_eq!(
            decode::<Header>(&other),
            Err(CdrError::UnsupportedEncapsulation(id))
        );
    }
    assert_eq!(decode::<Header>(&[0, 1]), Err(CdrError::MissingHeader { len: 2 }));
    // Up to 3 padding bytes are fine (RTPS pads payloads to 4); more is not this type.
    let mut padded = bytes.clone();
    padded.extend([0, 0, 0]);
    assert!(decode::<Header>(&padded).is_ok());
    padded.push(0);
    assert_eq!(
        decode::<Header>(&padded),
        Err(CdrError::TrailingBytes { extra: 4 })
    );
    // A bool that is neither 0 nor 1.
    let mut roi = encode(&RegionOfInterest::default()).unwrap();
    *roi.last_mut().unwrap() = 7;
    assert!(matches!(
        decode::<RegionOfInterest>(&roi),
        Err(CdrError::Malformed(_))
    ));
}

#[test]
fn garbage_never_panics() {
    // A small deterministic generator: every decode must return, Ok or Err.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let seeds = [
        hex(data::CAMERA_INFO_LE),
        hex(data::TF_MESSAGE_LE),
        hex(data::IMAGE_LE),
    ];
    for round in 0..3000 {
        let mut bytes = seeds[round % 3].clone();
        for _ in 0..1 + next() % 4 {
            let i = (next() as usize) % bytes.len();
            bytes[i] = next() as u8;
        }
        let _ = decode::<CameraInfo>(&bytes);
        let _ = decode::<TFMessage>(&bytes);
        let _ = decode::<Image>(&bytes);
        let _ = decode::<JointState>(&bytes);
    }
}
