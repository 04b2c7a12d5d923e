//! Demonstrations as a LeRobotDataset v3.0 folder (`saner demos export --format lerobot`), so
//! that LeRobot's loader and the policies trained with it can use what Saner's users taught.
//!
//! The layout and every field are LeRobot's own (read from its writer and loader, `lerobot`
//! 0.6; a dataset from here was loaded with it once by hand, and the tests read every file
//! with pyarrow): `meta/info.json` (13 keys, codebase version `v3.0`, the
//! features with LeRobot's five default ones last), `meta/tasks.parquet` (with the pandas
//! metadata its reader needs to give back task strings), `meta/episodes/chunk-000/file-000.parquet`,
//! `meta/stats.json` (the keys LeRobot's normalisers read, quantiles included) and the frames
//! in `data/chunk-000/file-000.parquet`, the images inline as PNG (no videos: `video_path` is
//! null), with the `huggingface` schema metadata its streaming reader needs.
//!
//! One frame per keyframe, since keyframes are what a demonstration is (Saner never trains on
//! the frames between): `observation.state` is the end effector's pose in `base_link` and the
//! gripper; `action` is what Saner trains toward from that keyframe — the next keyframe's pose
//! and gripper and the task's completion then (the last keyframe holds its own pose, with
//! completion 1); the colour image upright, and the depth as a 16-bit PNG of millimetres
//! (`is_depth_map`, `depth_unit` "mm", as LeRobot's own writer records integer depth; 0 is
//! no reading). Keyframes are not evenly spaced in time, so the timestamps are LeRobot's
//! `frame_index / fps` with `fps` a nominal rate, as for any dataset of steps.

mod ordered;
mod stats;
mod table;

use super::keyframe_folder::encode_png;
use ordered::{Entry, Ordered};
use saner_shared::camera::{ImageOrientation, rotate_clockwise};
use saner_shared::demo::{Demonstration, Observation, transition};
use saner_shared::geometry::pose_to_translation_quaternion;
use serde_json::{Value, json};
use stats::{ImageValues, Values};
use std::path::{Path, PathBuf};
use table::{Column, Table};

/// LeRobot's dataset format version this writes.
pub const CODEBASE_VERSION: &str = "v3.0";

/// The names of `observation.state`'s values.
pub const STATE_NAMES: [&str; 8] = ["x", "y", "z", "qx", "qy", "qz", "qw", "gripper"];
/// The names of `action`'s values.
pub const ACTION_NAMES: [&str; 9] = ["x", "y", "z", "qx", "qy", "qz", "qw", "gripper", "completion"];

/// Why a dataset was not written; nothing is left at the destination then.
#[derive(Debug, thiserror::Error)]
pub enum LeRobotError {
    #[error("{} already exists; an export is never written over", .0.display())]
    Exists(PathBuf),
    #[error("no demonstrations to export")]
    Empty,
    #[error("{}: keyframe {keyframe} is {got}, but the dataset's images are {want} (the first demonstration's): export demonstrations of one camera size together", demo.display())]
    ImageSize {
        demo: PathBuf,
        keyframe: usize,
        got: String,
        want: String,
    },
    #[error("{}: keyframe {keyframe}: {message}", demo.display())]
    BadFrame {
        demo: PathBuf,
        keyframe: usize,
        message: String,
    },
    #[error("--fps must be a positive whole number of frames a second, not {0}")]
    Fps(u32),
    #[error("writing {}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Exported {
    pub episodes: usize,
    pub frames: usize,
    pub tasks: Vec<String>,
    /// Height and width of the images, upright.
    pub image_size: (usize, usize),
}

/// One frame's images, upright: RGB and depth (Saner's 0.1 mm units), `height` x `width`.
struct Upright {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
    depth: Vec<u16>,
}

fn upright(observation: &Observation) -> Result<Upright, String> {
    let pixels = observation.width * observation.height;
    if observation.rgb.len() != pixels * 3 || observation.depth.len() != pixels {
        return Err(format!(
            "its images hold {} colour and {} depth values for {} x {} pixels",
            observation.rgb.len(),
            observation.depth.len(),
            observation.width,
            observation.height
        ));
    }
    // The Stretch's head camera is mounted sideways: the sensor's image is upright once
    // turned clockwise, which is how the original system stores it.
    Ok(match observation.orientation {
        ImageOrientation::RotatedClockwise => Upright {
            width: observation.width,
            height: observation.height,
            rgb: observation.rgb.clone(),
            depth: observation.depth.clone(),
        },
        ImageOrientation::Sensor => Upright {
            width: observation.height,
            height: observation.width,
            rgb: rotate_clockwise(&observation.rgb, observation.width, observation.height, 3),
            depth: rotate_clockwise(&observation.depth, observation.width, observation.height, 1),
        },
    })
}

/// The pose and gripper of `observation`, as `observation.state`.
fn state(observation: &Observation) -> [f32; 8] {
    let (p, q) = pose_to_translation_quaternion(&observation.base_from_ee);
    [p[0], p[1], p[2], q[0], q[1], q[2], q[3], observation.gripper]
}

fn feature(dtype: &str, shape: &[usize], names: Value) -> Value {
    json!({"dtype": dtype, "shape": shape, "names": names})
}

/// Writes `demos` (each with the folder it came from, for errors) as a LeRobot dataset at
/// `out`, which must not exist: built under a hidden name beside it and renamed into place,
/// so `out` is either absent or whole.
pub fn export(
    demos: &[(PathBuf, Demonstration)],
    out: &Path,
    fps: u32,
    robot_type: &str,
) -> Result<Exported, LeRobotError> {
    if out.exists() {
        return Err(LeRobotError::Exists(out.to_owned()));
    }
    if demos.is_empty() {
        return Err(LeRobotError::Empty);
    }
    if fps == 0 {
        return Err(LeRobotError::Fps(fps));
    }
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    };
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| LeRobotError::Io { path, source }
    };
    std::fs::create_dir_all(&parent).map_err(io(&parent))?;
    let name = out
        .file_name()
        .map_or_else(|| "lerobot".into(), |n| n.to_string_lossy().into_owned());
    // This process's own staging folder: two exports to one place never touch each other's.
    let staging = parent.join(format!(".{name}.{}.partial", std::process::id()));
    let result = std::fs::create_dir(&staging)
        .map_err(io(&staging))
        .and_then(|()| write_dataset(demos, &staging, fps, robot_type))
        .and_then(|exported| {
            std::fs::rename(&staging, out).map_err(io(out))?;
            sync_folder(&parent).map_err(io(&parent))?;
            Ok(exported)
        });
    if result.is_err() {
        // Best effort: the staging folder is ours and incomplete.
        let _ = std::fs::remove_dir_all(&staging);
    }
    result
}

/// Makes a folder's entries (the names in it) durable.
fn sync_folder(path: &Path) -> std::io::Result<()> {
    std::fs::File::open(path)?.sync_all()
}

/// Writes a file inside the staging folder, synced: no temporary name of its own, since the
/// whole folder only appears under its real name once complete.
fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut file = std::fs::File::create(path)?;
    std::io::Write::write_all(&mut file, bytes)?;
    file.sync_all()
}

fn write_dataset(
    demos: &[(PathBuf, Demonstration)],
    root: &Path,
    fps: u32,
    robot_type: &str,
) -> Result<Exported, LeRobotError> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| LeRobotError::Io { path, source }
    };
    let mut tasks: Vec<String> = Vec::new();
    let (mut states, mut actions) = (Vec::new(), Vec::new());
    let (mut colours, mut depths) = (Vec::new(), Vec::new());
    let (mut timestamps, mut frame_indices, mut episode_indices, mut indices, mut task_indices) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut state_values, mut action_values) = (Values::default(), Values::default());
    let mut default_values: [Values; 5] = Default::default();
    let mut colour_values = ImageValues::new(3, 256, 255.0);
    let mut depth_values = ImageValues::new(1, 65536, 1.0);
    let mut episodes = Vec::new();
    let mut size: Option<(usize, usize)> = None;
    for (episode, (path, demo)) in demos.iter().enumerate() {
        let task = tasks.iter().position(|t| *t == demo.task).unwrap_or_else(|| {
            tasks.push(demo.task.clone());
            tasks.len() - 1
        });
        let from = indices.len();
        let one = std::slice::from_ref(demo);
        for (k, keyframe) in demo.keyframes.iter().enumerate() {
            let bad = |message: String| LeRobotError::BadFrame {
                demo: path.clone(),
                keyframe: k,
                message,
            };
            let image = upright(&keyframe.observation).map_err(bad)?;
            let want = *size.get_or_insert((image.height, image.width));
            if want != (image.height, image.width) {
                return Err(LeRobotError::ImageSize {
                    demo: path.clone(),
                    keyframe: k,
                    got: format!("{} x {} (height x width)", image.height, image.width),
                    want: format!("{} x {}", want.0, want.1),
                });
            }
            let observed = state(&keyframe.observation);
            let action: [f32; 9] = match transition(one, 0, k) {
                Some(t) => {
                    let [x, y, z] = t.target.position;
                    let [qx, qy, qz, qw] = t.target.quaternion;
                    [x, y, z, qx, qy, qz, qw, t.target.gripper, t.target.completion]
                }
                None => {
                    let [x, y, z, qx, qy, qz, qw, gripper] = observed;
                    [x, y, z, qx, qy, qz, qw, gripper, 1.0]
                }
            };
            if observed.iter().chain(&action).any(|v| !v.is_finite()) {
                return Err(bad("its pose or gripper is not a finite number".into()));
            }
            let frame_name = format!("frame-{k:06}.png");
            let colour = encode_png(
                image.width,
                image.height,
                png::ColorType::Rgb,
                png::BitDepth::Eight,
                &image.rgb,
            )
            .map_err(|e| bad(e.to_string()))?;
            // LeRobot knows depth in mm or m; Saner's 0.1 mm is finer than the D435i measures.
            let millimetres: Vec<u16> = image.depth.iter().map(|&d| d.saturating_add(5) / 10).collect();
            let depth_bytes: Vec<u8> = millimetres.iter().flat_map(|d| d.to_be_bytes()).collect();
            let depth = encode_png(
                image.width,
                image.height,
                png::ColorType::Grayscale,
                png::BitDepth::Sixteen,
                &depth_bytes,
            )
            .map_err(|e| bad(e.to_string()))?;
            colour_values.push(image.rgb.iter().map(|&v| usize::from(v)));
            depth_values.push(millimetres.iter().map(|&v| usize::from(v)));
            colours.push((colour, frame_name.clone()));
            depths.push((depth, frame_name));
            let timestamp = (k as f64 / f64::from(fps)) as f32;
            let index = indices.len() as i64;
            state_values.push(&observed.map(f64::from));
            action_values.push(&action.map(f64::from));
            for (values, v) in default_values.iter_mut().zip([
                f64::from(timestamp),
                k as f64,
                episode as f64,
                index as f64,
                task as f64,
            ]) {
                values.push(&[v]);
            }
            states.extend(observed);
            actions.extend(action);
            timestamps.push(timestamp);
            frame_indices.push(k as i64);
            episode_indices.push(episode as i64);
            indices.push(index);
            task_indices.push(task as i64);
        }
        episodes.push((episode, task, from, indices.len()));
    }
    let (height, width) = size.unwrap_or((0, 0));
    let image_names = json!(["height", "width", "channels"]);
    let mut colour_feature = feature("image", &[height, width, 3], image_names.clone());
    colour_feature["info"] = json!({"is_depth_map": false});
    let mut depth_feature = feature("image", &[height, width, 1], image_names);
    depth_feature["info"] = json!({"is_depth_map": true, "depth_unit": "mm"});
    let features = Ordered(vec![
        (
            "observation.state",
            Entry::Plain(feature("float32", &[8], json!(STATE_NAMES))),
        ),
        (
            "action",
            Entry::Plain(feature("float32", &[9], json!(ACTION_NAMES))),
        ),
        ("observation.images.color", Entry::Plain(colour_feature)),
        ("observation.images.depth", Entry::Plain(depth_feature)),
        ("timestamp", Entry::Plain(feature("float32", &[1], Value::Null))),
        ("frame_index", Entry::Plain(feature("int64", &[1], Value::Null))),
        ("episode_index", Entry::Plain(feature("int64", &[1], Value::Null))),
        ("index", Entry::Plain(feature("int64", &[1], Value::Null))),
        ("task_index", Entry::Plain(feature("int64", &[1], Value::Null))),
    ]);
    let frames = indices.len();

    // The frames, with `datasets`' own description of the columns.
    let value = |dtype: &str| json!({"dtype": dtype, "_type": "Value"});
    let vector = |len: usize| json!({"feature": value("float32"), "length": len, "_type": "List"});
    let huggingface = Ordered(vec![(
        "info",
        Entry::Object(Ordered(vec![(
            "features",
            Entry::Object(Ordered(vec![
                ("observation.state", Entry::Plain(vector(8))),
                ("action", Entry::Plain(vector(9))),
                (
                    "observation.images.color",
                    Entry::Plain(json!({"_type": "Image"})),
                ),
                (
                    "observation.images.depth",
                    Entry::Plain(json!({"_type": "Image"})),
                ),
                ("timestamp", Entry::Plain(value("float32"))),
                ("frame_index", Entry::Plain(value("int64"))),
                ("episode_index", Entry::Plain(value("int64"))),
                ("index", Entry::Plain(value("int64"))),
                ("task_index", Entry::Plain(value("int64"))),
            ])),
        )])),
    )]);
    let data = Table {
        columns: vec![
            (
                "observation.state".into(),
                Column::FloatVectors {
                    len: 8,
                    values: states,
                },
            ),
            (
                "action".into(),
                Column::FloatVectors {
                    len: 9,
                    values: actions,
                },
            ),
            ("observation.images.color".into(), Column::Images(colours)),
            ("observation.images.depth".into(), Column::Images(depths)),
            ("timestamp".into(), Column::Float32(timestamps)),
            ("frame_index".into(), Column::Int64(frame_indices)),
            ("episode_index".into(), Column::Int64(episode_indices)),
            ("index".into(), Column::Int64(indices)),
            ("task_index".into(), Column::Int64(task_indices)),
        ],
        metadata: vec![("huggingface".into(), huggingface.compact())],
    };
    let write_table = |relative: &str, table: &Table| -> Result<(), LeRobotError> {
        let path = root.join(relative);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(io(parent))?;
        }
        table::write(&path, table).map_err(io(&path))
    };
    write_table("data/chunk-000/file-000.parquet", &data)?;

    // The tasks, as pandas writes a frame indexed by the task: without the pandas metadata,
    // LeRobot's reader hands back each frame's task as a number.
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null},
        ],
        "pandas_version": "2.3.3",
    });
    write_table(
        "meta/tasks.parquet",
        &Table {
            columns: vec![
                (
                    "task_index".into(),
                    Column::Int64((0..tasks.len() as i64).collect()),
                ),
                ("task".into(), Column::Text(tasks.clone())),
            ],
            metadata: vec![("pandas".into(), pandas.to_string())],
        },
    )?;

    let zeros = vec![0i64; episodes.len()];
    write_table(
        "meta/episodes/chunk-000/file-000.parquet",
        &Table {
            columns: vec![
                (
                    "episode_index".into(),
                    Column::Int64(episodes.iter().map(|e| e.0 as i64).collect()),
                ),
                (
                    "tasks".into(),
                    Column::TextLists(episodes.iter().map(|e| vec![tasks[e.1].clone()]).collect()),
                ),
                (
                    "length".into(),
                    Column::Int64(episodes.iter().map(|e| (e.3 - e.2) as i64).collect()),
                ),
                ("data/chunk_index".into(), Column::Int64(zeros.clone())),
                ("data/file_index".into(), Column::Int64(zeros.clone())),
                (
                    "dataset_from_index".into(),
                    Column::Int64(episodes.iter().map(|e| e.2 as i64).collect()),
                ),
                (
                    "dataset_to_index".into(),
                    Column::Int64(episodes.iter().map(|e| e.3 as i64).collect()),
                ),
                ("meta/episodes/chunk_index".into(), Column::Int64(zeros.clone())),
                ("meta/episodes/file_index".into(), Column::Int64(zeros)),
            ],
            metadata: Vec::new(),
        },
    )?;

    let [timestamp, frame_index, episode_index, index, task_index] = &default_values;
    let stats = Ordered(vec![
        ("observation.state", Entry::Object(state_values.stats())),
        ("action", Entry::Object(action_values.stats())),
        ("observation.images.color", Entry::Object(colour_values.stats())),
        ("observation.images.depth", Entry::Object(depth_values.stats())),
        ("timestamp", Entry::Object(timestamp.stats())),
        ("frame_index", Entry::Object(frame_index.stats())),
        ("episode_index", Entry::Object(episode_index.stats())),
        ("index", Entry::Object(index.stats())),
        ("task_index", Entry::Object(task_index.stats())),
    ]);
    // LeRobot's own order of the keys.
    let info = Ordered(vec![
        ("codebase_version", Entry::Plain(json!(CODEBASE_VERSION))),
        ("robot_type", Entry::Plain(json!(robot_type))),
        ("total_episodes", Entry::Plain(json!(episodes.len()))),
        ("total_frames", Entry::Plain(json!(frames))),
        ("total_tasks", Entry::Plain(json!(tasks.len()))),
        ("chunks_size", Entry::Plain(json!(1000))),
        ("data_files_size_in_mb", Entry::Plain(json!(100))),
        ("video_files_size_in_mb", Entry::Plain(json!(200))),
        ("fps", Entry::Plain(json!(fps))),
        (
            "splits",
            Entry::Plain(json!({"train": format!("0:{}", episodes.len())})),
        ),
        (
            "data_path",
            Entry::Plain(json!(
                "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
            )),
        ),
        ("video_path", Entry::Plain(Value::Null)),
        ("features", Entry::Object(features)),
    ]);
    for (relative, text) in [
        ("meta/stats.json", stats.pretty(0)),
        ("meta/info.json", info.pretty(0)),
    ] {
        let path = root.join(relative);
        write_synced(&path, (text + "\n").as_bytes()).map_err(io(&path))?;
    }
    // Every folder's names durable before the whole is renamed into place.
    for folder in [
        "data/chunk-000",
        "data",
        "meta/episodes/chunk-000",
        "meta/episodes",
        "meta",
        "",
    ] {
        let path = root.join(folder);
        sync_folder(&path).map_err(io(&path))?;
    }
    Ok(Exported {
        episodes: episodes.len(),
        frames,
        tasks,
        image_size: (height, width),
    })
}
