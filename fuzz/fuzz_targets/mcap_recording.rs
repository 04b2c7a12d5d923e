//! The recording reader on MCAP bytes: `read_recording` (every message decoded, frames
//! assembled) and `summarize` (summary section, chunk index, keyframe marks).
//!
//! Both read a rosbag2 folder, and the summary reader works on a `std::fs::File`, so the input
//! is written as the one MCAP file of a fixed folder (in `SANER_FUZZ_TMP`, a tmpfs where
//! `scripts/fuzz` runs it, else the system's temporary folder) whose `metadata.yaml` names it.
//!
//! With `SANER_FUZZ_MAKE_SEEDS=DIR` the target instead writes a few small recordings with
//! Saner's own `RecordingWriter` and puts their MCAP files in DIR (how the seeds in
//! `fuzz/corpus/mcap_recording` were made), then exits.
#![no_main]

use libfuzzer_sys::fuzz_target;
use saner_native::store::recording::{RecordingWriter, read_recording, summarize};
use std::path::PathBuf;
use std::sync::OnceLock;

saner_fuzz::limit_allocations!();

const MCAP_NAME: &str = "rec_0.mcap";
const METADATA: &str = "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  relative_file_paths:\n    - rec_0.mcap\n";

static BAG: OnceLock<PathBuf> = OnceLock::new();

fn bag() -> &'static PathBuf {
    BAG.get_or_init(|| {
        let base = std::env::var_os("SANER_FUZZ_TMP").map_or_else(std::env::temp_dir, PathBuf::from);
        let dir = base
            .join(format!("saner-fuzz-mcap-{}", std::process::id()))
            .join("rec");
        std::fs::create_dir_all(&dir).expect("creating the fuzz recording folder");
        std::fs::write(dir.join("metadata.yaml"), METADATA).expect("writing metadata.yaml");
        dir
    })
}

fuzz_target!(
    init: {
        if let Some(out) = std::env::var_os("SANER_FUZZ_MAKE_SEEDS") {
            make_seeds(&PathBuf::from(out));
            std::process::exit(0);
        }
        bag();
    },
    |data: &[u8]| {
        let dir = bag();
        std::fs::write(dir.join(MCAP_NAME), data).expect("writing the input");
        let _ = read_recording(dir);
        let _ = summarize(dir);
    }
);

fn make_seeds(out: &std::path::Path) {
    use saner_shared::camera::{ImageOrientation, Intrinsics};
    use saner_shared::demo::Observation;
    use saner_shared::geometry::pose_from_translation_quaternion;

    let observation = |seed: u8, w: usize, h: usize, orientation| Observation {
        width: w,
        height: h,
        orientation,
        rgb: (0..w * h * 3)
            .map(|i| (i as u8).wrapping_mul(7).wrapping_add(seed))
            .collect(),
        depth: (0..w * h).map(|i| [0, u16::MAX, 12_345, 800][i % 4]).collect(),
        intrinsics: Intrinsics::new(6.0 + f32::from(seed), 6.1, 1.5, 1.0).expect("intrinsics"),
        base_from_camera: pose_from_translation_quaternion([0.05, -0.003, 1.32], [0.5, -0.5, 0.5, -0.5])
            .expect("pose"),
        joints: vec![("joint_lift".into(), 0.5), ("wrist_extension".into(), 0.1)],
        base_from_ee: pose_from_translation_quaternion([-0.02, -0.35, 0.03], [0.0, 0.0, 0.3, 0.9])
            .expect("pose"),
        gripper: 0.25 * f32::from(seed),
    };
    const T0: u64 = 1_700_000_000_000_000_000;
    // (name, frames as (stamp offset, observation), marked frame indices)
    let seeds: Vec<(&str, Vec<(u64, Observation)>, Vec<usize>)> = vec![
        (
            "two-frames-one-mark",
            vec![
                (0, observation(1, 4, 3, ImageOrientation::Sensor)),
                (100_000_000, observation(2, 4, 3, ImageOrientation::Sensor)),
            ],
            vec![1],
        ),
        (
            "rotated",
            vec![(0, observation(3, 2, 3, ImageOrientation::RotatedClockwise))],
            vec![],
        ),
        (
            "three-frames-two-marks",
            vec![
                (0, observation(4, 2, 2, ImageOrientation::Sensor)),
                (1, observation(5, 2, 2, ImageOrientation::Sensor)),
                (2_000_000_000, observation(6, 2, 2, ImageOrientation::Sensor)),
            ],
            vec![0, 2],
        ),
        ("empty", vec![], vec![]),
    ];
    let scratch = std::env::temp_dir().join(format!("saner-fuzz-seeds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(out).expect("creating the seed folder");
    for (name, frames, marks) in seeds {
        let dir = scratch.join(name);
        let mut writer = RecordingWriter::create(&dir).expect("creating a recording");
        for (offset, obs) in &frames {
            writer.write_frame(T0 + offset, obs).expect("writing a frame");
        }
        for i in marks {
            writer
                .mark_keyframe(T0 + frames[i].0)
                .expect("marking a keyframe");
        }
        writer.finish().expect("finishing a recording");
        // The checked-in seed must read back (the empty one says which topics it lacks).
        let read = read_recording(&dir);
        eprintln!("{name}: {:?}", read.as_ref().map(|r| r.frames.len()));
        let mcap = dir.join(format!("{name}_0.mcap"));
        std::fs::copy(&mcap, out.join(format!("{name}.mcap"))).expect("copying a seed");
    }
    let _ = std::fs::remove_dir_all(&scratch);
}
