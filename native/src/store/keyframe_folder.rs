//! Demonstrations as folders of keyframes: a `demo.json` and one colour PNG and one 16-bit
//! depth PNG per keyframe, in the original system's layout (its HDF5 files hold the same
//! PNGs, joints and camera pose per keyframe). A person can open every file, and any tool that
//! reads PNG and JSON can write one.
//!
//! ```text
//! DEMOS/
//!   bottle_reach-000/
//!     demo.json
//!     000-rgb.png  000-depth.png
//!     001-rgb.png  001-depth.png ...
//! ```
//!
//! A demonstration folder is written whole under a temporary name and renamed into place, so
//! a crash never leaves a half-written demonstration that training would read.

use saner_shared::camera::{ImageOrientation, Intrinsics};
use saner_shared::demo::{Demonstration, Keyframe, Observation};
use saner_shared::geometry::{Pose, pose_from_translation_quaternion, pose_to_translation_quaternion};
use serde::{Deserialize, Serialize};
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// The `format` value of every `demo.json`.
pub const FORMAT: &str = "saner-keyframe-demo";
/// The manifest file of a keyframe folder.
pub const MANIFEST: &str = "demo.json";
/// The newest `version` this build reads and the one it writes.
pub const VERSION: u32 = 1;

/// Why a demonstration could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum KeyframeFolderError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("{path}: not a valid demo.json: {message}")]
    Manifest { path: PathBuf, message: String },
    #[error(
        "{path}: format {found:?}, version {version}; this build reads {FORMAT:?} up to version {VERSION}"
    )]
    Version {
        path: PathBuf,
        found: String,
        version: u32,
    },
    #[error("{path}: {message}")]
    Image { path: PathBuf, message: String },
    #[error("{path}: keyframe {index}: {message}")]
    Keyframe {
        path: PathBuf,
        index: usize,
        message: String,
    },
    #[error("{0}: no demonstration folders (each holds a demo.json)")]
    Empty(PathBuf),
    #[error("{0} already exists; choose another name or remove it first")]
    Exists(PathBuf),
}

fn io_error(path: &Path) -> impl FnOnce(io::Error) -> KeyframeFolderError + '_ {
    move |source| KeyframeFolderError::Io {
        path: path.to_owned(),
        source,
    }
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    format: String,
    version: u32,
    task: String,
    keyframes: Vec<KeyframeEntry>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct KeyframeEntry {
    stamp_ns: u64,
    rgb: String,
    /// Depth along the optical axis, u16 in 0.1 mm units, 0 where there is no reading.
    depth: String,
    orientation: OrientationEntry,
    intrinsics: IntrinsicsEntry,
    base_from_camera: PoseEntry,
    base_from_ee: PoseEntry,
    gripper: f32,
    #[serde(default)]
    joints: Vec<(String, f32)>,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum OrientationEntry {
    Sensor,
    RotatedClockwise,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct IntrinsicsEntry {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseEntry {
    translation: [f32; 3],
    /// `(x, y, z, w)`.
    quaternion: [f32; 4],
}

impl From<&Pose> for PoseEntry {
    fn from(pose: &Pose) -> Self {
        let (translation, quaternion) = pose_to_translation_quaternion(pose);
        Self {
            translation,
            quaternion,
        }
    }
}

/// Write `demo` as the folder `folder` (which must not exist yet).
pub fn write_demonstration(folder: &Path, demo: &Demonstration) -> Result<(), KeyframeFolderError> {
    if folder.exists() {
        return Err(KeyframeFolderError::Exists(folder.to_owned()));
    }
    let parent = match folder.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    };
    fs::create_dir_all(&parent).map_err(io_error(&parent))?;
    let name = folder
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let staging = parent.join(format!(".{name}.{}.partial", std::process::id()));
    let written = write_into(&staging, demo).and_then(|()| {
        fs::rename(&staging, folder).map_err(io_error(folder))?;
        fs::File::open(&parent)
            .and_then(|f| f.sync_all())
            .map_err(io_error(&parent))
    });
    if written.is_err() {
        // Best effort: the staging folder is ours and incomplete.
        let _ = fs::remove_dir_all(&staging);
    }
    written
}

fn write_into(staging: &Path, demo: &Demonstration) -> Result<(), KeyframeFolderError> {
    fs::create_dir(staging).map_err(io_error(staging))?;
    let mut keyframes = Vec::with_capacity(demo.keyframes.len());
    for (i, keyframe) in demo.keyframes.iter().enumerate() {
        let o = &keyframe.observation;
        let rgb = format!("{i:03}-rgb.png");
        let depth = format!("{i:03}-depth.png");
        write_png(
            &staging.join(&rgb),
            o.width,
            o.height,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &o.rgb,
        )?;
        // PNG stores 16-bit samples big-endian.
        let depth_bytes: Vec<u8> = o.depth.iter().flat_map(|d| d.to_be_bytes()).collect();
        write_png(
            &staging.join(&depth),
            o.width,
            o.height,
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            &depth_bytes,
        )?;
        keyframes.push(KeyframeEntry {
            stamp_ns: keyframe.stamp_ns,
            rgb,
            depth,
            orientation: match o.orientation {
                ImageOrientation::Sensor => OrientationEntry::Sensor,
                ImageOrientation::RotatedClockwise => OrientationEntry::RotatedClockwise,
            },
            intrinsics: IntrinsicsEntry {
                fx: o.intrinsics.fx,
                fy: o.intrinsics.fy,
                cx: o.intrinsics.cx,
                cy: o.intrinsics.cy,
            },
            base_from_camera: (&o.base_from_camera).into(),
            base_from_ee: (&o.base_from_ee).into(),
            gripper: o.gripper,
            joints: o.joints.clone(),
        });
    }
    let manifest = Manifest {
        format: FORMAT.to_owned(),
        version: VERSION,
        task: demo.task.clone(),
        keyframes,
    };
    let path = staging.join(MANIFEST);
    let json = serde_json::to_vec_pretty(&manifest).map_err(|e| KeyframeFolderError::Manifest {
        path: path.clone(),
        message: e.to_string(),
    })?;
    write_synced(&path, &json)?;
    // The files' names must be durable before the folder is renamed into place.
    fs::File::open(staging)
        .and_then(|f| f.sync_all())
        .map_err(io_error(staging))
}

/// Write a file inside the staging folder: no temporary name of its own, since the whole
/// folder only appears under its real name once complete.
fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), KeyframeFolderError> {
    (|| {
        let mut file = fs::File::create(path)?;
        io::Write::write_all(&mut file, bytes)?;
        file.sync_all()
    })()
    .map_err(io_error(path))
}

fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    samples: &[u8],
) -> Result<(), KeyframeFolderError> {
    let bytes = encode_png(width, height, color, depth, samples).map_err(|e| KeyframeFolderError::Image {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    write_synced(path, &bytes)
}

pub(crate) fn encode_png(
    width: usize,
    height: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    bytes: &[u8],
) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    let (w, h) = (
        u32::try_from(width).unwrap_or(u32::MAX),
        u32::try_from(height).unwrap_or(u32::MAX),
    );
    let mut encoder = png::Encoder::new(&mut out, w, h);
    encoder.set_color(color);
    encoder.set_depth(depth);
    // Depth images compress well and are written once; speed matters more than size.
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(bytes)?;
    writer.finish()?;
    Ok(out)
}

/// A decoded PNG: size, colour type, bit depth and the raw samples.
pub(crate) struct Decoded {
    pub width: usize,
    pub height: usize,
    pub color: png::ColorType,
    pub depth: png::BitDepth,
    pub bytes: Vec<u8>,
}

/// Far beyond any camera's frame (the D435i's largest is 1920 x 1080).
const MAX_PIXELS: u64 = 8192 * 8192;

/// Decode a PNG from memory. The header's size is the file's word, so it is checked before
/// the buffer for it is allocated.
pub(crate) fn decode_png_bytes(bytes: &[u8]) -> Result<Decoded, String> {
    let decoder = png::Decoder::new(io::Cursor::new(bytes));
    let mut reader = decoder.read_info().map_err(|e| format!("not a PNG image: {e}"))?;
    let (w, h) = (reader.info().width, reader.info().height);
    if u64::from(w) * u64::from(h) > MAX_PIXELS {
        return Err(format!(
            "the PNG image claims {w}x{h} pixels; at most {MAX_PIXELS} are accepted"
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| "the PNG image is too large".to_owned())?;
    let mut out = vec![0; size];
    let info = reader
        .next_frame(&mut out)
        .map_err(|e| format!("damaged PNG image: {e}"))?;
    out.truncate(info.buffer_size());
    Ok(Decoded {
        width: info.width as usize,
        height: info.height as usize,
        color: info.color_type,
        depth: info.bit_depth,
        bytes: out,
    })
}

fn decode_png(path: &Path) -> Result<Decoded, KeyframeFolderError> {
    let bytes = fs::read(path).map_err(io_error(path))?;
    decode_png_bytes(&bytes).map_err(|message| KeyframeFolderError::Image {
        path: path.to_owned(),
        message,
    })
}

/// Read the demonstration in `folder`.
pub fn read_demonstration(folder: &Path) -> Result<Demonstration, KeyframeFolderError> {
    let path = folder.join(MANIFEST);
    let text = fs::read(&path).map_err(io_error(&path))?;
    let manifest_error = |message: String| KeyframeFolderError::Manifest {
        path: path.clone(),
        message,
    };
    // Check the format and version before the fields, so a newer file says so instead of
    // failing on a field this build does not know.
    #[derive(Deserialize)]
    struct Header {
        format: String,
        version: u32,
    }
    let header: Header = serde_json::from_slice(&text).map_err(|e| manifest_error(e.to_string()))?;
    if header.format != FORMAT || header.version > VERSION {
        return Err(KeyframeFolderError::Version {
            path,
            found: header.format,
            version: header.version,
        });
    }
    let manifest: Manifest = serde_json::from_slice(&text).map_err(|e| manifest_error(e.to_string()))?;
    let keyframes = manifest
        .keyframes
        .into_iter()
        .enumerate()
        .map(|(index, entry)| read_keyframe(folder, index, entry))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Demonstration {
        task: manifest.task,
        keyframes,
    })
}

fn read_keyframe(folder: &Path, index: usize, entry: KeyframeEntry) -> Result<Keyframe, KeyframeFolderError> {
    let keyframe_error = |message: String| KeyframeFolderError::Keyframe {
        path: folder.join(MANIFEST),
        index,
        message,
    };
    // The file names come from the manifest: refuse anything that leaves the folder.
    let inside = |name: &str| {
        let relative = Path::new(name);
        if relative.components().count() == 1 && relative.file_name().is_some() {
            Ok(folder.join(relative))
        } else {
            Err(keyframe_error(format!(
                "{name:?} is not a file name in the demonstration's folder"
            )))
        }
    };
    let rgb = decode_png(&inside(&entry.rgb)?)?;
    let depth = decode_png(&inside(&entry.depth)?)?;
    if (rgb.color, rgb.depth) != (png::ColorType::Rgb, png::BitDepth::Eight) {
        return Err(keyframe_error(format!(
            "{}: colour must be 8-bit RGB, found {:?} {:?}",
            entry.rgb, rgb.color, rgb.depth
        )));
    }
    if (depth.color, depth.depth) != (png::ColorType::Grayscale, png::BitDepth::Sixteen) {
        return Err(keyframe_error(format!(
            "{}: depth must be 16-bit greyscale, found {:?} {:?}",
            entry.depth, depth.color, depth.depth
        )));
    }
    if (rgb.width, rgb.height) != (depth.width, depth.height) {
        return Err(keyframe_error(format!(
            "colour is {}x{} but depth is {}x{}; depth must be aligned to colour",
            rgb.width, rgb.height, depth.width, depth.height
        )));
    }
    let k = &entry.intrinsics;
    let intrinsics = Intrinsics::new(k.fx, k.fy, k.cx, k.cy).map_err(|e| keyframe_error(e.to_string()))?;
    let pose = |p: &PoseEntry, what: &str| {
        pose_from_translation_quaternion(p.translation, p.quaternion)
            .map_err(|e| keyframe_error(format!("{what}: {e}")))
    };
    if !entry.gripper.is_finite() {
        return Err(keyframe_error("the gripper value is not finite".to_owned()));
    }
    let observation = Observation {
        width: rgb.width,
        height: rgb.height,
        orientation: match entry.orientation {
            OrientationEntry::Sensor => ImageOrientation::Sensor,
            OrientationEntry::RotatedClockwise => ImageOrientation::RotatedClockwise,
        },
        rgb: rgb.bytes,
        depth: depth
            .bytes
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect(),
        intrinsics,
        base_from_camera: pose(&entry.base_from_camera, "base_from_camera")?,
        joints: entry.joints,
        base_from_ee: pose(&entry.base_from_ee, "base_from_ee")?,
        gripper: entry.gripper,
    };
    observation.image().map_err(|e| keyframe_error(e.to_string()))?;
    Ok(Keyframe {
        stamp_ns: entry.stamp_ns,
        observation,
    })
}

/// Every demonstration under `root` (its subfolders holding a `demo.json`), in name order,
/// with each one's folder. Folders being written (their names start with a dot) are skipped.
pub fn read_demonstrations(root: &Path) -> Result<Vec<(PathBuf, Demonstration)>, KeyframeFolderError> {
    let mut folders = Vec::new();
    for entry in fs::read_dir(root).map_err(io_error(root))? {
        let entry = entry.map_err(io_error(root))?;
        let path = entry.path();
        let hidden = entry.file_name().to_string_lossy().starts_with('.');
        if !hidden && path.is_dir() && path.join(MANIFEST).is_file() {
            folders.push(path);
        }
    }
    if folders.is_empty() {
        return Err(KeyframeFolderError::Empty(root.to_owned()));
    }
    folders.sort();
    folders
        .into_iter()
        .map(|folder| read_demonstration(&folder).map(|demo| (folder, demo)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use saner_shared::synthetic::SyntheticKitchen;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("saner-keyframes-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_demonstration_survives_the_round_trip_exactly() {
        let root = scratch("round-trip");
        let demos = SyntheticKitchen::reach_demonstrations(3, 2, ImageOrientation::RotatedClockwise);
        for (i, demo) in demos.iter().enumerate() {
            write_demonstration(&root.join(format!("reach-{i}")), demo).unwrap();
        }
        let read = read_demonstrations(&root).unwrap();
        assert_eq!(read.len(), 2);
        for (i, ((folder, demo), original)) in read.iter().zip(&demos).enumerate() {
            assert!(folder.ends_with(format!("reach-{i}")));
            assert_eq!(demo.task, original.task);
            for (a, b) in demo.keyframes.iter().zip(&original.keyframes) {
                let (a, b) = (&a.observation, &b.observation);
                assert_eq!(
                    (a.width, a.height, a.orientation),
                    (b.width, b.height, b.orientation)
                );
                assert_eq!(a.rgb, b.rgb);
                assert_eq!(a.depth, b.depth);
                assert_eq!(a.intrinsics, b.intrinsics);
                assert!(
                    (a.base_from_ee.translation.vector - b.base_from_ee.translation.vector).norm() < 1e-6
                );
                assert!(a.base_from_camera.rotation.angle_to(&b.base_from_camera.rotation) < 1e-5);
            }
        }
        let again = write_demonstration(&root.join("reach-0"), &demos[0]).unwrap_err();
        assert!(matches!(again, KeyframeFolderError::Exists(_)), "{again}");
        fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn damaged_demonstrations_are_refused_with_the_reason() {
        let root = scratch("damaged");
        let demo = &SyntheticKitchen::reach_demonstrations(1, 1, ImageOrientation::Sensor)[0];
        let folder = root.join("reach");
        write_demonstration(&folder, demo).unwrap();
        let manifest = fs::read_to_string(folder.join(MANIFEST)).unwrap();

        // A truncated depth PNG.
        let depth = folder.join("001-depth.png");
        let bytes = fs::read(&depth).unwrap();
        fs::write(&depth, &bytes[..bytes.len() / 2]).unwrap();
        let err = read_demonstration(&folder).unwrap_err().to_string();
        assert!(err.contains("001-depth.png"), "{err}");
        fs::write(&depth, &bytes).unwrap();

        // A newer format version.
        fs::write(
            folder.join(MANIFEST),
            manifest.replace("\"version\": 1", "\"version\": 2"),
        )
        .unwrap();
        let err = read_demonstration(&folder).unwrap_err();
        assert!(
            matches!(err, KeyframeFolderError::Version { version: 2, .. }),
            "{err}"
        );

        // A file name that leaves the folder.
        fs::write(
            folder.join(MANIFEST),
            manifest.replace("000-rgb.png", "../000-rgb.png"),
        )
        .unwrap();
        let err = read_demonstration(&folder).unwrap_err().to_string();
        assert!(err.contains("not a file name"), "{err}");

        // Bad intrinsics.
        let bad = manifest.replacen("\"fx\": 605.2", "\"fx\": -605.2", 1);
        assert_ne!(bad, manifest);
        fs::write(folder.join(MANIFEST), bad).unwrap();
        let err = read_demonstration(&folder).unwrap_err().to_string();
        assert!(err.contains("keyframe 0"), "{err}");

        // Not JSON at all.
        fs::write(folder.join(MANIFEST), "{ not json").unwrap();
        assert!(matches!(
            read_demonstration(&folder).unwrap_err(),
            KeyframeFolderError::Manifest { .. }
        ));

        let empty = scratch("empty");
        assert!(matches!(
            read_demonstrations(&empty).unwrap_err(),
            KeyframeFolderError::Empty(_)
        ));
        fs::remove_dir_all(&root).unwrap();
        fs::remove_dir_all(&empty).unwrap();
    }
}
