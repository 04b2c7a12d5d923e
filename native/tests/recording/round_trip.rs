//! Writing recordings and reading them back.
#![allow(clippy::unwrap_used)]

use crate::common::{T0, as_read_back, assert_observation, frames, tempdir};
use saner_native::store::recording::topics;
use saner_native::store::recording::{RecordingError, RecordingWriter, read_recording, summarize};
use saner_shared::camera::ImageOrientation;
use std::fs;

#[test]
fn frames_and_marks_round_trip() {
    let root = tempdir();
    let dir = root.join("demo-001");
    let frames = frames();
    let marks = [frames[0].0, frames[2].0];
    let mut writer = RecordingWriter::create(&dir).unwrap();
    assert!(root.join(".demo-001.partial").is_dir() && !dir.exists());
    for (stamp, obs) in &frames {
        writer.write_frame(*stamp, obs).unwrap();
    }
    for &m in &marks {
        writer.mark_keyframe(m).unwrap();
    }
    let written = writer.finish().unwrap();

    // Only the finished recording is left, with the rosbag2 layout.
    let names: Vec<String> = fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["demo-001"]);
    let mut files: Vec<String> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(files, ["demo-001_0.mcap", "metadata.yaml"]);
    let yaml = fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    assert!(
        yaml.contains("  version: 5\n  storage_identifier: mcap\n"),
        "{yaml}"
    );
    assert!(
        yaml.contains(&format!("    nanoseconds_since_epoch: {T0}\n")),
        "{yaml}"
    );
    assert!(yaml.contains("    nanoseconds: 66666667\n"), "{yaml}");
    assert!(yaml.contains("  message_count: 17\n"), "{yaml}");

    let recording = read_recording(&dir).unwrap();
    assert_eq!(recording.keyframe_marks, marks);
    assert_eq!(recording.frames.len(), 3);
    for (frame, (stamp, obs)) in recording.frames.iter().zip(&frames) {
        assert_eq!(frame.stamp_ns, *stamp);
        assert_eq!(frame.observation.orientation, ImageOrientation::Sensor);
        assert_observation(&frame.observation, &as_read_back(obs));
    }
    // The portrait frame comes back landscape: 8 x 6 again.
    assert_eq!(
        (
            recording.frames[1].observation.width,
            recording.frames[1].observation.height
        ),
        (8, 6)
    );

    let summary = summarize(&dir).unwrap();
    assert_eq!(summary, written);
    assert_eq!(summary.frame_count, 3);
    assert_eq!(summary.keyframe_marks, marks);
    assert_eq!(
        (summary.first_ns, summary.last_ns),
        (Some(T0), Some(T0 + 66_666_667))
    );
    let counts: Vec<(&str, &str, u64)> = summary
        .topics
        .iter()
        .map(|t| (t.name.as_str(), t.type_name.as_str(), t.message_count))
        .collect();
    assert_eq!(
        counts,
        [
            (topics::DEPTH_IMAGE, "sensor_msgs/msg/Image", 3),
            (topics::CAMERA_INFO, "sensor_msgs/msg/CameraInfo", 3),
            (topics::COLOR_IMAGE, "sensor_msgs/msg/Image", 3),
            (topics::KEYFRAME, "std_msgs/msg/Header", 2),
            (topics::JOINT_STATES, "sensor_msgs/msg/JointState", 3),
            (topics::TF, "tf2_msgs/msg/TFMessage", 3),
        ]
    );
    fs::remove_dir_all(&root).unwrap();
}

#[test]
fn an_empty_recording_reads_as_no_frames() {
    let root = tempdir();
    let dir = root.join("empty");
    let summary = RecordingWriter::create(&dir).unwrap().finish().unwrap();
    assert_eq!((summary.frame_count, summary.first_ns), (0, None));
    let recording = read_recording(&dir).unwrap();
    assert!(recording.frames.is_empty() && recording.keyframe_marks.is_empty());
    assert_eq!(summarize(&dir).unwrap(), summary);
    fs::remove_dir_all(&root).unwrap();
}

#[test]
fn the_writer_refuses_what_it_cannot_record() {
    let root = tempdir();
    let frames = frames();
    let dir = root.join("taken");
    fs::create_dir(&dir).unwrap();
    assert!(matches!(
        RecordingWriter::create(&dir),
        Err(RecordingError::Exists(_))
    ));

    let dir = root.join("r");
    let mut writer = RecordingWriter::create(&dir).unwrap();
    // A second writer of the same name finds the staging folder.
    assert!(matches!(
        RecordingWriter::create(&dir),
        Err(RecordingError::PartialExists(_))
    ));
    writer.write_frame(frames[1].0, &frames[1].1).unwrap();
    let err = writer.write_frame(frames[0].0, &frames[0].1).unwrap_err();
    assert!(err.to_string().contains("stamps must increase"), "{err}");
    let mut broken = frames[0].1.clone();
    broken.rgb.pop();
    let err = writer.write_frame(frames[2].0, &broken).unwrap_err();
    assert!(matches!(err, RecordingError::InvalidFrame { .. }), "{err}");
    let mut broken = frames[0].1.clone();
    broken.base_from_ee.translation.vector.x = f32::NAN;
    assert!(writer.write_frame(frames[2].0, &broken).is_err());
    assert!(writer.write_frame(u64::MAX, &frames[2].1).is_err(), "past 2038");
    let err = writer.mark_keyframe(frames[0].0).unwrap_err();
    assert!(err.to_string().contains("no frame was written"), "{err}");
    writer.mark_keyframe(frames[1].0).unwrap();
    assert!(writer.mark_keyframe(frames[1].0).is_err(), "marked twice");
    // Dropped without finish: no recording under the real name, the partial folder stays.
    drop(writer);
    assert!(!dir.exists());
    assert!(root.join(".r.partial").join("r_0.mcap").is_file());
    assert!(
        read_recording(&root.join(".r.partial")).is_err(),
        "no metadata.yaml"
    );
    fs::remove_dir_all(&root).unwrap();
}
