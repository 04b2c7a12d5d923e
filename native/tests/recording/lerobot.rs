//! `saner demos export --format lerobot`, read by an independent reader: pyarrow opens every
//! parquet file and `scripts/check_lerobot.py` checks them against what LeRobot's loader relies
//! on. The test fails, not skips, when Python or pyarrow is missing.

use crate::common::{observation, python_checker, snapshot, tempdir};
use saner_native::store::demonstrations::{read_for_training, write_recorded};
use saner_native::store::keyframe_folder::write_demonstration;
use saner_shared::camera::{ImageOrientation, rotate_clockwise};
use saner_shared::demo::{Demonstration, Keyframe, transition};
use saner_shared::geometry::pose_to_translation_quaternion;
use saner_shared::labels::Verdict;
use saner_shared::synthetic::SyntheticKitchen;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn saner(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .unwrap()
}

fn check(dataset: &Path) -> Value {
    python_checker("check_lerobot.py", dataset, "pyarrow")
}

fn floats(value: &Value) -> Vec<f32> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect()
}

#[test]
fn demonstrations_export_as_a_lerobot_dataset_that_pyarrow_reads_as_lerobot_expects() {
    let root = tempdir();
    let demos = root.join("demos");
    // Two tasks, and a rejected demonstration that must be left out, as training leaves it.
    let reach = SyntheticKitchen::reach_demonstrations(3, 3, ImageOrientation::RotatedClockwise);
    for (i, (task, verdict)) in [
        ("bottle_reach", Verdict::Accepted),
        ("bottle_reach_again", Verdict::Pending),
        ("bottle_reach", Verdict::Rejected),
    ]
    .into_iter()
    .enumerate()
    {
        let demo = Demonstration {
            task: task.to_owned(),
            ..reach[i].clone()
        };
        write_recorded(
            &demos.join(format!("demo-{i}")),
            &demo,
            verdict,
            "made by the test",
        )
        .unwrap();
    }
    // A keyframe folder first: its depth is in 0.1 mm, which the export rounds to mm.
    let folder = root.join("keyframes");
    let kept = SyntheticKitchen::reach_demonstrations(11, 1, ImageOrientation::Sensor).remove(0);
    write_demonstration(
        &folder,
        &Demonstration {
            task: "from_a_folder".into(),
            ..kept
        },
    )
    .unwrap();
    let out = root.join("dataset");
    let export = saner(&[
        "demos",
        "export",
        "--format",
        "lerobot",
        folder.to_str().unwrap(),
        demos.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--fps",
        "2",
    ]);
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    let report = check(&out);

    // What Saner itself reads from the same folders is what the dataset holds.
    let read: Vec<Demonstration> = [&folder, &demos]
        .into_iter()
        .flat_map(|source| read_for_training(source).unwrap())
        .map(|(_, d)| d)
        .collect();
    assert_eq!(read.len(), 3);
    let frames: usize = read.iter().map(|d| d.keyframes.len()).sum();
    assert_eq!(report["episodes"], 3);
    assert_eq!(report["frames"].as_u64(), Some(frames as u64));
    assert_eq!(
        report["tasks"],
        serde_json::json!(["from_a_folder", "bottle_reach", "bottle_reach_again"])
    );
    assert_eq!(report["robot_type"], "stretch");
    let (states, actions) = (
        report["state"].as_array().unwrap(),
        report["action"].as_array().unwrap(),
    );
    let mut row = 0;
    for (e, demo) in read.iter().enumerate() {
        for (k, keyframe) in demo.keyframes.iter().enumerate() {
            assert_eq!(report["episode_of_frame"][row], e);
            let (p, q) = pose_to_translation_quaternion(&keyframe.observation.base_from_ee);
            let state = [
                p[0],
                p[1],
                p[2],
                q[0],
                q[1],
                q[2],
                q[3],
                keyframe.observation.gripper,
            ];
            assert_eq!(floats(&states[row]), state, "state of episode {e} frame {k}");
            let action = floats(&actions[row]);
            match transition(std::slice::from_ref(demo), 0, k) {
                Some(t) => {
                    assert_eq!(action[..3], t.target.position);
                    assert_eq!(action[3..7], t.target.quaternion);
                    assert_eq!(action[7..], [t.target.gripper, t.target.completion]);
                }
                // The last keyframe holds its pose, the task done.
                None => assert_eq!(action, [&state[..], &[1.0]].concat()),
            }
            row += 1;
        }
    }

    // The images are upright (the folder keeps the sensor's sideways layout) and the depth is
    // rounded to millimetres, as the feature's depth_unit says.
    let first: &Keyframe = &read[0].keyframes[0];
    let o = &first.observation;
    assert_eq!(o.orientation, ImageOrientation::Sensor);
    assert!(o.depth.iter().any(|d| d % 10 >= 5), "some depth rounds up");
    let upright_rgb = rotate_clockwise(&o.rgb, o.width, o.height, 3);
    let upright_depth: Vec<u64> = rotate_clockwise(&o.depth, o.width, o.height, 1)
        .into_iter()
        .map(|d| (u64::from(d) + 5) / 10)
        .collect();
    let color = &report["images"]["observation.images.color"];
    assert_eq!(color["shape"], serde_json::json!([o.width, o.height, 3]));
    let decoded: Vec<u8> = color["first_frame"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as u8)
        .collect();
    assert!(
        decoded == upright_rgb,
        "the colour image is not the upright frame"
    );
    let depth = &report["images"]["observation.images.depth"];
    assert_eq!(depth["info"]["depth_unit"], "mm");
    let decoded: Vec<u64> = depth["first_frame"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert!(
        decoded == upright_depth,
        "the depth image is not the upright frame in mm"
    );
    assert!(upright_depth.iter().any(|&d| d > 0));

    // Never written over: a second export is refused and leaves the first as it was.
    let before = snapshot(&out);
    let again = saner(&[
        "demos",
        "export",
        "--format",
        "lerobot",
        demos.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists"));
    assert_eq!(snapshot(&out), before);
}

#[test]
fn an_export_that_cannot_be_made_leaves_nothing_behind() {
    let root = tempdir();
    let reach = SyntheticKitchen::reach_demonstrations(5, 1, ImageOrientation::RotatedClockwise);
    write_recorded(
        &root.join("reach"),
        &reach[0],
        Verdict::Accepted,
        "made by the test",
    )
    .unwrap();
    // A demonstration from a camera of another size cannot share the dataset's image shape.
    let small = Demonstration {
        task: "tiny".into(),
        keyframes: (0..2)
            .map(|i| Keyframe {
                stamp_ns: i * 1_000_000,
                observation: observation(i as u8 + 1, 8, 6, ImageOrientation::Sensor),
            })
            .collect(),
    };
    write_recorded(&root.join("small"), &small, Verdict::Accepted, "made by the test").unwrap();
    let out = root.join("dataset");
    let failed = saner(&[
        "demos",
        "export",
        "--format",
        "lerobot",
        root.join("reach").to_str().unwrap(),
        root.join("small").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(failed.status.code(), Some(1));
    let text = String::from_utf8_lossy(&failed.stderr);
    assert!(
        text.contains("small") && text.contains("one camera size"),
        "{text}"
    );
    assert!(!out.exists());
    let leftovers: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(leftovers.len(), 2, "{leftovers:?}");

    // A keyframe folder holds one demonstration.
    let two = saner(&[
        "demos",
        "export",
        root.join("reach").to_str().unwrap(),
        root.join("small").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(two.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&two.stderr).contains("--format lerobot"));
    assert!(!out.exists());
}
