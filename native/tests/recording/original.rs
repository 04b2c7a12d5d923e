//! The golden real frame: the original system's HDF5 demo of a real Stretch, decoded here and
//! checked against numbers an independent Python script (h5py + numpy, its own PNG decoder and
//! unprojection) computes from the same file; then imported into a recording and labels.

use crate::common::tempdir;
use saner_native::robot::kinematics::StretchKinematics;
use saner_native::robot::urdf::Urdf;
use saner_native::store::demonstrations;
use saner_native::store::original_demos::{OriginalDemoError, Q_NAMES, read_original_demos};
use saner_shared::camera::{DepthRange, ImageOrientation, to_base_frame, unproject};
use saner_shared::labels::Verdict;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn real_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/03-06_13-19-05.h5.small")
}

fn kinematics() -> StretchKinematics {
    let path = saner_native::sim::urdf_path(None);
    StretchKinematics::from_urdf(&Urdf::from_file(&path).unwrap()).unwrap()
}

fn python_numbers(file: &Path) -> Value {
    crate::common::python_checker("golden_frame_stats.py", file, "h5py and numpy")
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn close(a: f64, b: f64, tolerance: f64, what: &str) {
    assert!((a - b).abs() <= tolerance, "{what}: {a} against Python's {b}");
}

#[test]
fn the_real_stretch_frame_decodes_and_unprojects_as_python_computes_it() {
    let file = real_file();
    let expected = python_numbers(&file);
    let trials = read_original_demos(&file, &kinematics()).unwrap();
    assert_eq!(trials.len(), 1);
    let trial = &trials[0];
    assert_eq!(trial.task.as_deref(), Some("test"));
    assert_eq!(trial.keyframes.len(), 1);
    let o = &trial.keyframes[0].observation;

    // The stored layout: upright 480 x 640, with the sensor's landscape K.
    assert_eq!(
        (o.width, o.height, o.orientation),
        (480, 640, ImageOrientation::RotatedClockwise)
    );
    assert_eq!(expected["rgb_shape"], serde_json::json!([640, 480, 3]));
    let k = floats(&expected["k"]);
    close(f64::from(o.intrinsics.fx), k[0], 1e-3, "fx");
    close(f64::from(o.intrinsics.cx), k[2], 1e-3, "cx");
    close(f64::from(o.intrinsics.fy), k[4], 1e-3, "fy");
    close(f64::from(o.intrinsics.cy), k[5], 1e-3, "cy");
    assert_eq!(
        &o.rgb[..6],
        floats(&expected["first_rgb"])
            .iter()
            .map(|&v| v as u8)
            .collect::<Vec<_>>()
    );

    // The joint vector, by HelloStretchIdx name.
    let q = floats(&expected["q"]);
    for (name, value) in Q_NAMES.iter().zip(&q) {
        let (_, got) = o.joints.iter().find(|(n, _)| n == name).unwrap();
        close(f64::from(*got), *value, 1e-6, name);
    }
    close(f64::from(o.gripper), q[5], 1e-6, "gripper");

    // The camera pose.
    let pose = floats(&expected["camera_pose"]);
    let m = o.base_from_camera.to_homogeneous();
    for r in 0..4 {
        for c in 0..4 {
            close(
                f64::from(m[(r, c)]),
                pose[r * 4 + c],
                1e-5,
                &format!("camera_pose[{r}][{c}]"),
            );
        }
    }

    // The foundation's unprojection of the portrait image with the landscape K.
    let image = o.image().unwrap();
    let everything = DepthRange {
        min_m: 0.0,
        max_m: 7.0,
    };
    let pixels = unproject(&image, &o.intrinsics, everything);
    let valid = expected["valid"].as_u64().unwrap() as usize;
    assert_eq!(pixels.camera_points.len(), valid, "valid pixels");
    let fraction = valid as f64 / expected["pixels"].as_f64().unwrap();
    assert!(
        (0.6..0.7).contains(&fraction),
        "two thirds of the frame has depth: {fraction}"
    );
    let mut z: Vec<f32> = pixels.camera_points.iter().map(|p| p[2]).collect();
    z.sort_by(f32::total_cmp);
    // numpy's median of an even count is the mean of the two middle values.
    let median = (f64::from(z[(z.len() - 1) / 2]) + f64::from(z[z.len() / 2])) / 2.0;
    close(
        median,
        expected["median_depth"].as_f64().unwrap(),
        1e-4,
        "median depth",
    );
    let extent = |points: &[[f32; 3]]| {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in points {
            for i in 0..3 {
                lo[i] = lo[i].min(f64::from(p[i]));
                hi[i] = hi[i].max(f64::from(p[i]));
            }
        }
        (lo, hi)
    };
    let (lo, hi) = extent(&pixels.camera_points);
    for i in 0..3 {
        close(
            lo[i],
            floats(&expected["camera_min"])[i],
            1e-4,
            "camera-frame minimum",
        );
        close(
            hi[i],
            floats(&expected["camera_max"])[i],
            1e-4,
            "camera-frame maximum",
        );
    }
    let mut base = pixels.camera_points.clone();
    to_base_frame(&mut base, &o.base_from_camera);
    let (lo, hi) = extent(&base);
    for i in 0..3 {
        close(
            lo[i],
            floats(&expected["base_min"])[i],
            1e-3,
            "base-frame minimum",
        );
        close(
            hi[i],
            floats(&expected["base_max"])[i],
            1e-3,
            "base-frame maximum",
        );
    }

    // Imported as a recording and labels, it reads back as the same frame in the sensor's
    // layout, depth to the recording's millimetre.
    let root = tempdir();
    let out = root.join("imported");
    demonstrations::write_recorded(&out, &trial.demonstration("test"), Verdict::Pending, "imported").unwrap();
    let (back, labels) = demonstrations::read(&out).unwrap();
    let labels = labels.unwrap();
    assert_eq!(
        (labels.task.as_deref(), labels.verdict),
        (Some("test"), Verdict::Pending)
    );
    let b = &back.keyframes[0].observation;
    assert_eq!(
        (b.width, b.height, b.orientation),
        (640, 480, ImageOrientation::Sensor)
    );
    let again = unproject(&b.image().unwrap(), &b.intrinsics, everything);
    assert_eq!(
        again.camera_points.len(),
        valid,
        "no reading lost in the millimetre depth"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_damaged_hdf5_demo_is_refused_naming_the_file_and_writes_nothing() {
    let root = tempdir();
    let bytes = std::fs::read(real_file()).unwrap();
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("empty.h5", Vec::new()),
        ("truncated.h5", bytes[..bytes.len() / 3].to_vec()),
        ("magic.h5", {
            let mut b = bytes.clone();
            b[1] ^= 0xff;
            b
        }),
        ("flipped.h5", {
            // Inside a PNG's compressed data: the HDF5 structure is intact, the image is not,
            // and the chunk's CRC says so.
            let mut b = bytes.clone();
            let idat = bytes.windows(4).position(|w| w == b"IDAT").unwrap();
            b[idat + 200] ^= 0x10;
            b
        }),
    ];
    let kinematics = kinematics();
    for (name, content) in cases {
        let path = root.join(name);
        std::fs::write(&path, &content).unwrap();
        let e = read_original_demos(&path, &kinematics).unwrap_err();
        let text = e.to_string();
        assert!(text.contains(name), "{name}: the error names the file: {text}");
        match name {
            "empty.h5" | "magic.h5" => assert!(matches!(e, OriginalDemoError::Hdf5 { .. }), "{name}: {e}"),
            "flipped.h5" => assert!(text.contains("PNG"), "{name}: the image is named: {text}"),
            _ => {}
        }
    }
    // Through the command line: nothing is written into the output folder.
    let out = root.join("out");
    let status = Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(["demos", "import"])
        .arg(root.join("truncated.h5"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!status.status.success());
    assert!(String::from_utf8_lossy(&status.stderr).contains("truncated.h5"));
    assert_eq!(
        std::fs::read_dir(&out).unwrap().count(),
        0,
        "no recording written"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

fn saner(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(args)
        .env("SANER_USER", "tester")
        .output()
        .unwrap()
}

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `saner demos import | list | label | show | export` on the real frame, and a damaged labels
/// file refused while the recording beside it stays as it was.
#[test]
fn demos_commands_import_label_and_export_the_real_frame() {
    let root = tempdir();
    let out = root.join("demos");
    let file = real_file();
    let o = saner(&[
        "demos".as_ref(),
        "import".as_ref(),
        file.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let demo = out.join("03-06_13-19-05.h5-trial0");
    assert!(demo.join("metadata.yaml").is_file(), "{}", text(&o));

    let o = saner(&["demos".as_ref(), "list".as_ref(), out.as_os_str()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("task test, 1 keyframes of 1 frames, pending"),
        "{}",
        text(&o)
    );

    let o = saner(&[
        "demos".as_ref(),
        "label".as_ref(),
        demo.as_os_str(),
        "--task".as_ref(),
        "bottle-to-sink".as_ref(),
        "--accept".as_ref(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = saner(&["demos".as_ref(), "show".as_ref(), demo.as_os_str()]);
    let shown = text(&o);
    assert!(
        shown.contains("task: bottle-to-sink") && shown.contains("tester: task bottle-to-sink, accepted"),
        "{shown}"
    );
    assert!(
        shown.contains("/camera/color/image_raw [sensor_msgs/msg/Image]: 1 messages"),
        "{shown}"
    );

    // A keyframe must name a frame of the recording.
    let o = saner(&[
        "demos".as_ref(),
        "label".as_ref(),
        demo.as_os_str(),
        "--keyframe".as_ref(),
        "5".as_ref(),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("no frame has the stamp 5 ns"),
        "{}",
        text(&o)
    );

    let exported = root.join("exported");
    let o = saner(&[
        "demos".as_ref(),
        "export".as_ref(),
        demo.as_os_str(),
        "--out".as_ref(),
        exported.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let (back, _) = demonstrations::read(&exported).unwrap();
    assert_eq!((back.task.as_str(), back.keyframes.len()), ("bottle-to-sink", 1));

    // Damaged labels: a clear error naming labels.json; the recording is untouched.
    let mcap = demo.join("03-06_13-19-05.h5-trial0_0.mcap");
    let before = std::fs::read(&mcap).unwrap();
    let labels = demo.join("labels.json");
    let good = std::fs::read(&labels).unwrap();
    for damaged in [&b""[..], &good[..good.len() / 2], b"PK\x03\x04 not json"] {
        std::fs::write(&labels, damaged).unwrap();
        let o = saner(&["demos".as_ref(), "list".as_ref(), out.as_os_str()]);
        assert!(!o.status.success(), "damaged labels are refused");
        assert!(
            text(&o).contains("labels.json") && text(&o).contains("not a labels file"),
            "{}",
            text(&o)
        );
        assert_eq!(
            std::fs::read(&mcap).unwrap(),
            before,
            "the recording is never touched"
        );
    }
    std::fs::remove_dir_all(&root).unwrap();
}
