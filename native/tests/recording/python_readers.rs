//! Two independent readers open a recording: the `mcap` Python package with `mcap_ros2`'s
//! decoder (which parses the stored ros2msg schemas), and rosbags' AnyReader (through
//! metadata.yaml). The test fails, not skips, when Python or the packages are missing.
#![allow(clippy::unwrap_used)]

use crate::common::{as_read_back, frames, python_checker, tempdir, write};
use saner_native::store::recording::topics;
use serde_json::{Value, json};
use std::path::Path;

fn run_checker(dir: &Path) -> Value {
    python_checker("check_recording.py", dir, "mcap, mcap-ros2-support or rosbags")
}

#[test]
fn mcap_and_rosbags_read_what_was_written() {
    let root = tempdir();
    let dir = root.join("checked");
    let frames = frames();
    let marks = [frames[1].0, frames[2].0];
    write(&dir, &frames, &marks);
    let report = run_checker(&dir);

    // What the first frame must look like to any ROS tool.
    let first = as_read_back(&frames[0].1);
    let (camera_t, _) = saner_shared::geometry::pose_to_translation_quaternion(&first.base_from_camera);
    let (ee_t, _) = saner_shared::geometry::pose_to_translation_quaternion(&first.base_from_ee);
    let f64s = |v: [f32; 3]| v.map(f64::from).to_vec();
    let expected_topics = json!({
        topics::COLOR_IMAGE: {"type": "sensor_msgs/msg/Image", "count": 3},
        topics::DEPTH_IMAGE: {"type": "sensor_msgs/msg/Image", "count": 3},
        topics::CAMERA_INFO: {"type": "sensor_msgs/msg/CameraInfo", "count": 3},
        topics::JOINT_STATES: {"type": "sensor_msgs/msg/JointState", "count": 3},
        topics::TF: {"type": "tf2_msgs/msg/TFMessage", "count": 3},
        topics::KEYFRAME: {"type": "std_msgs/msg/Header", "count": 2},
    });
    for reader in ["mcap", "rosbags"] {
        let r = &report[reader];
        assert_eq!(r["topics"], expected_topics, "{reader}: {r:#}");
        assert_eq!(
            r["first_image"],
            json!({"width": 8, "height": 6, "encoding": "rgb8", "data_head": first.rgb[..12]}),
            "{reader}"
        );
        let names: Vec<&str> = first.joints.iter().map(|(n, _)| n.as_str()).collect();
        let positions: Vec<f64> = first.joints.iter().map(|(_, p)| f64::from(*p)).collect();
        assert_eq!(
            r["first_joint_state"],
            json!({"names": names, "positions": positions}),
            "{reader}"
        );
        assert_eq!(
            r["tf"],
            json!([
                {"parent": "base_link", "child": topics::CAMERA_FRAME, "translation": f64s(camera_t)},
                {"parent": "base_link", "child": topics::END_EFFECTOR_FRAME, "translation": f64s(ee_t)},
            ]),
            "{reader}"
        );
        assert_eq!(r["keyframe_stamps"], json!(marks), "{reader}");
    }
    std::fs::remove_dir_all(&root).unwrap();
}

/// A bag written by rosbags' own rosbag2 writer (an independent MCAP writer, metadata
/// version 8), with raw images or (`compressed`) image_transport's compressed ones, reads
/// back with the TF chain composed and the same pixels.
fn check_rosbags_bag(mode: &str) {
    use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
    let root = tempdir();
    let dir = root.join(format!("from-rosbags-{mode}"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/recording/rosbags_bag.py");
    crate::common::run_python(&script, &[dir.as_os_str(), std::ffi::OsStr::new(mode)], "rosbags");
    let before = crate::common::snapshot(&dir);
    let recording = saner_native::store::recording::read_recording(&dir).unwrap();
    assert_eq!(crate::common::snapshot(&dir), before);
    let base = 1_700_000_000_000_000_000u64;
    let stamps: Vec<u64> = recording.frames.iter().map(|f| f.stamp_ns).collect();
    assert_eq!(stamps, [base + 100_000_000, base + 200_000_000]);
    assert_eq!(recording.keyframe_marks, [base + 200_000_000]);
    let optical = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.1),
        UnitQuaternion::from_quaternion(Quaternion::new(-0.5, 0.5, -0.5, 0.5)),
    );
    for (i, frame) in recording.frames.iter().enumerate() {
        let o = &frame.observation;
        let i8 = i as u8;
        assert_eq!(o.rgb, (0..36u8).map(|v| v + 10 * i8).collect::<Vec<_>>());
        assert_eq!(
            o.depth,
            [
                0,
                10,
                10_000,
                65_535,
                0,
                0,
                120,
                130,
                140,
                150,
                160,
                170 + 10 * i as u16
            ]
        );
        assert_eq!(o.gripper, 0.2 * (i as f32 + 1.0));
        assert_eq!(o.joints[0], ("joint_lift".to_owned(), 0.5 + i as f32));
        let camera = Isometry3::translation(0.1 * (i as f64 + 1.0), 0.02, 1.3) * optical;
        let d = o.base_from_camera.cast::<f64>().inverse() * camera;
        assert!(
            d.translation.vector.norm() < 1e-6 && d.rotation.angle() < 1e-6,
            "{d:?}"
        );
        let ee = o.base_from_ee.translation.vector;
        assert!((ee - nalgebra::Vector3::new(-0.02, -0.3 - i as f32, 0.7)).norm() < 1e-6);
    }
    let summary = saner_native::store::recording::summarize(&dir).unwrap();
    assert_eq!((summary.frame_count, summary.keyframe_marks.len()), (2, 1));
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_bag_written_by_rosbags_reads_back() {
    check_rosbags_bag("raw");
}

#[test]
fn a_bag_of_compressed_images_written_by_rosbags_reads_back_the_same_frames() {
    check_rosbags_bag("compressed");
}
