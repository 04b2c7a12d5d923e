//! The original system's demonstrations: home-robot's HDF5 keyframe files
//! (`demo_<time>_key_frames.h5`), one group per trial with PNG images, the joint vector in
//! `HelloStretchIdx` order, the camera's pose and its calibration per keyframe
//! (`../shared/reference/method-details.md` §3a).
//!
//! The images are stored upright (the sensor image turned 90 degrees clockwise) while K stays
//! the sensor's, so a decoded observation is [`ImageOrientation::RotatedClockwise`] and
//! unprojects with the landscape K. Depth is a 16-bit PNG in 0.1 mm units, Saner's own unit.
//! The end effector's pose is not stored: it is computed from `q` with the robot's kinematics,
//! as the original computed it, for `link_grasp_center`.

use crate::robot::kinematics::{ArmJoints, StretchKinematics};
use saner_shared::camera::{ImageOrientation, Intrinsics};
use saner_shared::demo::{Demonstration, Keyframe, Observation};
use saner_shared::geometry::pose_from_matrix_row_major;
use saner_shared::hdf5::{Hdf5Error, Hdf5File};
use std::path::{Path, PathBuf};

/// `HelloStretchIdx`: the columns of `q`.
pub const Q_NAMES: [&str; 11] = [
    "base_x",
    "base_y",
    "base_theta",
    "joint_lift",
    "wrist_extension",
    "joint_gripper_finger_left",
    "joint_wrist_roll",
    "joint_wrist_pitch",
    "joint_wrist_yaw",
    "joint_head_pan",
    "joint_head_tilt",
];

/// Why an original demonstration file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum OriginalDemoError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    Hdf5 { path: PathBuf, source: Hdf5Error },
    #[error("{path}: trial {trial}: {message}")]
    Trial {
        path: PathBuf,
        trial: String,
        message: String,
    },
    #[error("{path} holds no trials (no groups named 0, 1, ...)")]
    NoTrials { path: PathBuf },
}

/// One trial of a file: its keyframes as observations, and what the file says of it.
#[derive(Debug, Clone)]
pub struct OriginalTrial {
    /// The trial's group name ("0", "1", ...).
    pub name: String,
    /// `task_name` when the file has it.
    pub task: Option<String>,
    pub keyframes: Vec<Keyframe>,
    /// The joint vector of each keyframe, in [`Q_NAMES`] order, as stored.
    pub q: Vec<[f64; 11]>,
    /// `camera_pose` of each keyframe, row-major, as stored.
    pub camera_pose: Vec<[[f64; 4]; 4]>,
    /// The colour camera's K of each keyframe, row-major, as stored.
    pub color_k: Vec<[f64; 9]>,
}

impl OriginalTrial {
    pub fn demonstration(&self, task: &str) -> Demonstration {
        Demonstration {
            task: task.to_owned(),
            keyframes: self.keyframes.clone(),
        }
    }
}

/// Every trial of the file at `path`, decoded. `kinematics` gives each keyframe's end effector.
pub fn read_original_demos(
    path: &Path,
    kinematics: &StretchKinematics,
) -> Result<Vec<OriginalTrial>, OriginalDemoError> {
    let bytes = std::fs::read(path).map_err(|source| OriginalDemoError::Read {
        path: path.to_owned(),
        source,
    })?;
    let hdf5 = |source| OriginalDemoError::Hdf5 {
        path: path.to_owned(),
        source,
    };
    let file = Hdf5File::parse(&bytes).map_err(hdf5)?;
    let mut trials: Vec<(u64, String)> = file
        .members("/")
        .map_err(hdf5)?
        .into_iter()
        .filter_map(|name| name.parse::<u64>().ok().map(|n| (n, name)))
        .collect();
    trials.sort();
    if trials.is_empty() {
        return Err(OriginalDemoError::NoTrials {
            path: path.to_owned(),
        });
    }
    trials
        .into_iter()
        .map(|(_, name)| {
            read_trial(&file, &name, kinematics).map_err(|message| OriginalDemoError::Trial {
                path: path.to_owned(),
                trial: name.clone(),
                message,
            })
        })
        .collect()
}

/// `rows` values per keyframe from a dataset of shape (T, ...) or, stored once for the whole
/// trial, (...): either way one row per keyframe.
fn per_keyframe<const N: usize>(
    file: &Hdf5File<'_>,
    path: &str,
    frames: usize,
) -> Result<Vec<[f64; N]>, String> {
    let dataset = file.dataset(path).map_err(|e| e.to_string())?;
    let values = dataset.read_f64().map_err(|e| e.to_string())?;
    let rows: Vec<[f64; N]> = values
        .chunks_exact(N)
        .map(|c| {
            let mut row = [0.0; N];
            row.copy_from_slice(c);
            row
        })
        .collect();
    if values.len() % N != 0 || rows.is_empty() {
        return Err(format!("{path} has {} values, not rows of {N}", values.len()));
    }
    match rows.len() {
        1 => Ok(vec![rows[0]; frames]),
        n if n == frames => Ok(rows),
        n => Err(format!("{path} has {n} rows for {frames} keyframes")),
    }
}

fn read_trial(
    file: &Hdf5File<'_>,
    trial: &str,
    kinematics: &StretchKinematics,
) -> Result<OriginalTrial, String> {
    let mut images: Vec<(u64, String)> = file
        .members(&format!("/{trial}/rgb"))
        .map_err(|e| e.to_string())?
        .into_iter()
        .filter_map(|n| n.parse::<u64>().ok().map(|i| (i, n)))
        .collect();
    images.sort();
    if images.iter().enumerate().any(|(i, (n, _))| *n != i as u64) {
        return Err("rgb/ is not numbered 0, 1, 2, ... without gaps".to_owned());
    }
    let frames = images.len();
    if frames == 0 {
        return Err("no keyframes in rgb/".to_owned());
    }
    let q: Vec<[f64; 11]> = per_keyframe(file, &format!("/{trial}/q"), frames)?;
    let poses: Vec<[f64; 16]> = per_keyframe(file, &format!("/{trial}/camera_pose"), frames)?;
    let ks: Vec<[f64; 9]> = per_keyframe(file, &format!("/{trial}/color_camera_info/K"), frames)?;
    let task = file
        .dataset(&format!("/{trial}/task_name"))
        .ok()
        .and_then(|d| d.read_strings().ok())
        .and_then(|s| s.into_iter().next())
        .filter(|s| !s.trim().is_empty());
    let stamps = keyframe_stamps(file, trial, frames);

    let mut keyframes = Vec::with_capacity(frames);
    let mut camera_pose = Vec::with_capacity(frames);
    for i in 0..frames {
        let blob = |kind: &str| {
            file.dataset(&format!("/{trial}/{kind}/{i}"))
                .and_then(|d| d.read_bytes())
                .map_err(|e| e.to_string())
        };
        let rgb = decode_png(&blob("rgb")?, PngKind::Rgb).map_err(|e| format!("rgb/{i}: {e}"))?;
        let depth = decode_png(&blob("depth")?, PngKind::Depth).map_err(|e| format!("depth/{i}: {e}"))?;
        if (rgb.width, rgb.height) != (depth.width, depth.height) {
            return Err(format!(
                "keyframe {i}: colour is {}x{} but depth {}x{}",
                rgb.width, rgb.height, depth.width, depth.height
            ));
        }
        let k = ks[i];
        let intrinsics = Intrinsics::new(k[0] as f32, k[4] as f32, k[2] as f32, k[5] as f32)
            .map_err(|e| format!("color_camera_info/K of keyframe {i}: {e}"))?;
        let m = poses[i];
        let matrix = [
            [m[0], m[1], m[2], m[3]],
            [m[4], m[5], m[6], m[7]],
            [m[8], m[9], m[10], m[11]],
            [m[12], m[13], m[14], m[15]],
        ];
        let base_from_camera =
            pose_from_matrix_row_major(&matrix).map_err(|e| format!("camera_pose of keyframe {i}: {e}"))?;
        let row = q[i];
        if row.iter().any(|v| !v.is_finite()) {
            return Err(format!("q of keyframe {i} is not finite: {row:?}"));
        }
        let arm = ArmJoints {
            lift: row[3],
            arm: row[4],
            wrist_yaw: row[8],
            wrist_pitch: row[7],
            wrist_roll: row[6],
        };
        let base_from_ee = nalgebra::convert(kinematics.grasp_pose(&arm));
        let mut joints: Vec<(String, f32)> = Q_NAMES
            .iter()
            .zip(row)
            .map(|(n, v)| ((*n).to_owned(), v as f32))
            .collect();
        let segment = (row[4] / 4.0) as f32;
        joints.extend(
            crate::robot::kinematics::ARM_SEGMENTS
                .iter()
                .map(|n| ((*n).to_owned(), segment)),
        );
        keyframes.push(Keyframe {
            stamp_ns: stamps[i],
            observation: Observation {
                width: rgb.width,
                height: rgb.height,
                orientation: ImageOrientation::RotatedClockwise,
                rgb: rgb.samples_u8,
                depth: depth.samples_u16,
                intrinsics,
                base_from_camera,
                joints,
                base_from_ee,
                gripper: row[5] as f32,
            },
        });
        camera_pose.push(matrix);
    }
    Ok(OriginalTrial {
        name: trial.to_owned(),
        task,
        keyframes,
        q,
        camera_pose,
        color_k: ks,
    })
}

/// Each keyframe's time: the later recorder's `base_pose` carries the capture's Unix time in
/// its fourth column; where that is missing or not increasing, keyframes are a second apart.
fn keyframe_stamps(file: &Hdf5File<'_>, trial: &str, frames: usize) -> Vec<u64> {
    let spaced = (0..frames as u64).map(|i| i * 1_000_000_000).collect();
    let Ok(rows) = per_keyframe::<4>(file, &format!("/{trial}/base_pose"), frames) else {
        return spaced;
    };
    let ns: Vec<f64> = rows.iter().map(|r| r[3] * 1e9).collect();
    let plausible = ns.iter().all(|t| t.is_finite() && *t > 0.0 && *t < 2.1e18);
    let increasing = frames == 1 || ns.windows(2).all(|w| w[1] > w[0]);
    if plausible && increasing {
        ns.iter().map(|t| *t as u64).collect()
    } else {
        spaced
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PngKind {
    Rgb,
    Depth,
}

struct DecodedPng {
    width: usize,
    height: usize,
    samples_u8: Vec<u8>,
    samples_u16: Vec<u16>,
}

/// An 8-bit RGB (or RGBA, alpha dropped) colour image, or a 16-bit grey depth image.
fn decode_png(bytes: &[u8], kind: PngKind) -> Result<DecodedPng, String> {
    let png = super::keyframe_folder::decode_png_bytes(bytes)?;
    let (width, height, buffer) = (png.width, png.height, png.bytes);
    match (kind, png.color, png.depth) {
        (PngKind::Rgb, png::ColorType::Rgb, png::BitDepth::Eight) => Ok(DecodedPng {
            width,
            height,
            samples_u8: buffer,
            samples_u16: Vec::new(),
        }),
        (PngKind::Rgb, png::ColorType::Rgba, png::BitDepth::Eight) => Ok(DecodedPng {
            width,
            height,
            samples_u8: buffer.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
            samples_u16: Vec::new(),
        }),
        (PngKind::Depth, png::ColorType::Grayscale, png::BitDepth::Sixteen) => Ok(DecodedPng {
            width,
            height,
            samples_u8: Vec::new(),
            samples_u16: buffer
                .chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]]))
                .collect(),
        }),
        (kind, colour, depth) => Err(format!(
            "a {colour:?} image of {depth:?} bits; {} is expected",
            match kind {
                PngKind::Rgb => "8-bit RGB",
                PngKind::Depth => "16-bit grey (depth in 0.1 mm)",
            }
        )),
    }
}
