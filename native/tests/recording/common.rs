//! Helpers shared by the recording tests.
#![allow(clippy::unwrap_used, dead_code)]

use saner_native::store::recording::RecordingWriter;
use saner_native::store::recording::convert::rotate_counterclockwise;
use saner_native::store::recording::topics::GRIPPER_JOINT;
use saner_shared::camera::{ImageOrientation, Intrinsics};
use saner_shared::demo::Observation;
use saner_shared::geometry::{Pose, pose_from_translation_quaternion};
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

/// A fresh folder under the system's temporary folder.
pub fn tempdir() -> PathBuf {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "saner-recording-test-{}-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos()),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// Every file under `dir` with its bytes.
pub fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.insert(path.clone(), fs::read(&path).unwrap());
            }
        }
    }
    out
}

pub fn pose(t: [f32; 3], q: [f32; 4]) -> Pose {
    pose_from_translation_quaternion(t, q).unwrap()
}

/// A `w x h` observation stored in `orientation`, with depth zeros, the deepest value and
/// values that round to the millimetre in both directions.
pub fn observation(seed: u8, w: usize, h: usize, orientation: ImageOrientation) -> Observation {
    let rgb: Vec<u8> = (0..w * h * 3)
        .map(|i| (i as u8).wrapping_mul(7).wrapping_add(seed))
        .collect();
    let depth: Vec<u16> = (0..w * h)
        .map(|i| match i % 7 {
            0 => 0,
            1 => u16::MAX,
            2 => 12_344,
            3 => 12_345,
            _ => (i as u16 * 311 + u16::from(seed)) % 20_000,
        })
        .collect();
    Observation {
        width: w,
        height: h,
        orientation,
        rgb,
        depth,
        intrinsics: Intrinsics::new(6.05 + f32::from(seed), 6.1, 3.5, 2.25).unwrap(),
        base_from_camera: pose(
            [0.0454, -0.0029 * f32::from(seed), 1.3222],
            [0.5, -0.5, 0.5, -0.5 + 0.1 * f32::from(seed)],
        ),
        joints: vec![
            ("joint_lift".into(), 0.5 + f32::from(seed) / 10.0),
            ("wrist_extension".into(), 0.1),
            ("joint_head_pan".into(), -1.5),
        ],
        base_from_ee: pose(
            [-0.021, -0.35 - f32::from(seed) / 100.0, 0.026],
            [0.0, 0.0, 0.3, 0.9],
        ),
        gripper: 0.25 * f32::from(seed),
    }
}

/// What reading gives back for `obs`: the sensor layout, depth rounded to millimetres, the
/// gripper joint added when it was missing.
pub fn as_read_back(obs: &Observation) -> Observation {
    let mut out = obs.clone();
    if obs.orientation == ImageOrientation::RotatedClockwise {
        out.rgb = rotate_counterclockwise(&obs.rgb, obs.width, obs.height, 3).unwrap();
        out.depth = rotate_counterclockwise(&obs.depth, obs.width, obs.height, 1).unwrap();
        out.width = obs.height;
        out.height = obs.width;
        out.orientation = ImageOrientation::Sensor;
    }
    out.depth = out
        .depth
        .iter()
        .map(|&d| {
            let mm = (u32::from(d) + 5) / 10;
            if mm > 6554 {
                0
            } else {
                (mm * 10).min(65_535) as u16
            }
        })
        .collect();
    if !out.joints.iter().any(|(n, _)| n == GRIPPER_JOINT) {
        out.joints.push((GRIPPER_JOINT.to_owned(), obs.gripper));
    }
    match out.joints.iter().find(|(n, _)| n == GRIPPER_JOINT) {
        Some((_, p)) => out.gripper = *p,
        None => unreachable!(),
    }
    out
}

pub fn assert_pose_near(a: &Pose, b: &Pose, what: &str) {
    let (d_t, d_r) = (
        (a.translation.vector - b.translation.vector).norm(),
        a.rotation.angle_to(&b.rotation),
    );
    assert!(d_t < 1e-6 && d_r < 1e-5, "{what}: {a:?} vs {b:?}");
}

/// `actual` equals `expected` exactly, poses to float rounding.
pub fn assert_observation(actual: &Observation, expected: &Observation) {
    let mut a = actual.clone();
    assert_pose_near(
        &a.base_from_camera,
        &expected.base_from_camera,
        "base_from_camera",
    );
    assert_pose_near(&a.base_from_ee, &expected.base_from_ee, "base_from_ee");
    a.base_from_camera = expected.base_from_camera;
    a.base_from_ee = expected.base_from_ee;
    assert_eq!(&a, expected);
}

pub const T0: u64 = 1_765_000_000_000_000_000;

/// Three frames: landscape without the gripper joint, portrait with it, landscape again.
pub fn frames() -> Vec<(u64, Observation)> {
    let a = observation(1, 8, 6, ImageOrientation::Sensor);
    let mut b = observation(2, 6, 8, ImageOrientation::RotatedClockwise);
    b.joints.push((GRIPPER_JOINT.to_owned(), b.gripper));
    let c = observation(3, 8, 6, ImageOrientation::Sensor);
    vec![(T0, a), (T0 + 33_333_333, b), (T0 + 66_666_667, c)]
}

pub fn write(dir: &Path, frames: &[(u64, Observation)], marks: &[u64]) {
    let mut writer = RecordingWriter::create(dir).unwrap();
    for (stamp, obs) in frames {
        writer.write_frame(*stamp, obs).unwrap();
    }
    for &m in marks {
        writer.mark_keyframe(m).unwrap();
    }
    writer.finish().unwrap();
}

/// Runs the Python script at `path` on `args` with the set-up's Python tools and returns what
/// it printed; fails, never skips, when it cannot run (`needs` says what scripts/setup brings).
pub fn run_python(path: &Path, args: &[&std::ffi::OsStr], needs: &str) -> Vec<u8> {
    let pythonpath = std::env::var("SANER_PYTHONPATH")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../.deps/pytools").to_owned());
    let output = std::process::Command::new("python3")
        .arg(path)
        .args(args)
        .env("PYTHONPATH", &pythonpath)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); install it and run scripts/setup for {needs}"));
    assert!(
        output.status.success(),
        "{} failed (PYTHONPATH={pythonpath}; run scripts/setup if {needs} is missing):\n{}",
        path.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    output.stdout
}

/// Runs the independent Python checker `script` (under scripts/) on `arg` and returns the
/// JSON it prints.
pub fn python_checker(script: &str, arg: &Path, needs: &str) -> serde_json::Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scripts")
        .join(script);
    serde_json::from_slice(&run_python(&path, &[arg.as_os_str()], needs)).unwrap()
}
