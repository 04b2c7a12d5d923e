//! `saner demos`: demonstrations on disk, each a recording (a ROS 2 bag with its labels beside
//! it) or a keyframe folder.

use crate::robot::kinematics::StretchKinematics;
use crate::robot::urdf::Urdf;
use crate::store::demonstrations::{self, DemoKind};
use crate::store::keyframe_folder::write_demonstration;
use crate::store::label_edit::{LabelEdit, apply_label};
use crate::store::labels::{current_user, read_labels};
use crate::store::original_demos::read_original_demos;
use crate::store::recording::summarize;
use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use saner_shared::camera::ImageOrientation;
use saner_shared::labels::{Labels, Verdict};
use saner_shared::synthetic::SyntheticKitchen;
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum DemosCommand {
    /// Write synthetic bottle-reach demonstrations (three keyframes each, the bottle elsewhere
    /// on the counter in each) as recordings under DIR.
    Synth(SynthArgs),
    /// List the demonstrations under DIR: kind, task, keyframes, verdict, who labelled them.
    List {
        #[arg(value_name = "DIR")]
        dir: PathBuf,
    },
    /// Show one demonstration: its topics and frames, its keyframes and its labels' history.
    Show {
        #[arg(value_name = "DEMO")]
        demo: PathBuf,
    },
    /// Import demonstrations into recordings under --out: the original system's HDF5 keyframe
    /// files (`*key_frames*.h5`, found recursively in a folder; one recording per trial), or
    /// keyframe folders.
    Import(ImportArgs),
    /// Export demonstrations: one as a keyframe folder (PNG images and demo.json), or any
    /// number as a LeRobotDataset v3.0 folder (`--format lerobot`: one episode per
    /// demonstration, one frame per keyframe, that LeRobot's loader reads).
    Export(ExportArgs),
    /// Label a recording: name its task, mark or unmark keyframes, accept or reject it. The
    /// labels file is replaced whole; the recording is never touched.
    Label(LabelArgs),
}

#[derive(Debug, Args)]
pub struct SynthArgs {
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,

    #[arg(long, default_value_t = 4)]
    pub count: usize,

    /// Seed for the bottle's places and the sensor noise.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// HDF5 files, folders to search for `*key_frames*.h5`, or keyframe folders.
    #[arg(value_name = "SOURCE", required = true)]
    pub sources: Vec<PathBuf>,

    /// The folder the recordings go into (created if absent).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,

    /// The task's name; without it, the file's `task_name`, else the folder naming convention
    /// `<task_name>/<collection>/demo_*.h5`.
    #[arg(long)]
    pub task: Option<String>,

    /// The robot's URDF, for the end effector's pose from the joints. Default:
    /// $SANER_STRETCH_URDF.
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
}

/// What `saner demos export` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// A keyframe folder: PNG images and demo.json, one demonstration.
    Keyframes,
    /// A LeRobotDataset v3.0 folder: meta/info.json, meta/tasks.parquet, meta/episodes/,
    /// meta/stats.json and data/ with the frames. Per frame: `observation.state` (the end
    /// effector's pose in base_link, x y z qx qy qz qw, and the gripper), `action` (the next
    /// keyframe's pose and gripper and the task's completion then: what Saner trains
    /// toward), `observation.images.color` (upright RGB PNG) and `observation.images.depth`
    /// (16-bit PNG, millimetres).
    Lerobot,
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The demonstrations: recordings, keyframe folders, or folders holding them (their
    /// rejected demonstrations are left out, as training leaves them out).
    #[arg(value_name = "DEMO_OR_FOLDER", required = true)]
    pub demos: Vec<PathBuf>,

    /// The folder to write; it must not exist.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,

    #[arg(long, value_enum, default_value_t = ExportFormat::Keyframes)]
    pub format: ExportFormat,

    /// `lerobot`: the frame rate the timestamps are spaced by (frame_index / fps).
    /// Keyframes are steps, not evenly timed frames, so this is nominal: one step a second by
    /// default.
    #[arg(long, default_value_t = 1)]
    pub fps: u32,

    /// `lerobot`: the dataset's robot_type.
    #[arg(long, default_value = "stretch")]
    pub robot_type: String,
}

#[derive(Debug, Args)]
pub struct LabelArgs {
    #[arg(value_name = "DEMO")]
    pub demo: PathBuf,

    /// Name the task.
    #[arg(long)]
    pub task: Option<String>,

    /// Mark the frame with this stamp (ns, as `saner demos show` lists them) as a keyframe.
    #[arg(long = "keyframe", value_name = "NS")]
    pub keyframes: Vec<u64>,

    /// Unmark the keyframe with this stamp.
    #[arg(long = "unmark", value_name = "NS")]
    pub unmark: Vec<u64>,

    #[arg(long, conflicts_with = "reject")]
    pub accept: bool,

    #[arg(long)]
    pub reject: bool,

    /// Who is labelling. Default: $SANER_USER, else the login name.
    #[arg(long)]
    pub by: Option<String>,
}

pub fn run(command: &DemosCommand) -> anyhow::Result<()> {
    match command {
        DemosCommand::Synth(args) => synth(args),
        DemosCommand::List { dir } => list(dir),
        DemosCommand::Show { demo } => show(demo),
        DemosCommand::Import(args) => import(args),
        DemosCommand::Export(args) => export(args),
        DemosCommand::Label(args) => label(args),
    }
}

fn export(args: &ExportArgs) -> anyhow::Result<()> {
    let out = &args.out;
    match args.format {
        ExportFormat::Keyframes => {
            let [demo] = args.demos.as_slice() else {
                bail!(
                    "a keyframe folder holds one demonstration, and {} were given; use --format lerobot for several",
                    args.demos.len()
                );
            };
            let (d, _) = demonstrations::read(demo)?;
            write_demonstration(out, &d).with_context(|| format!("writing {}", out.display()))?;
            println!(
                "{}: {} keyframes of {:?}",
                out.display(),
                d.keyframes.len(),
                d.task
            );
        }
        ExportFormat::Lerobot => {
            let mut demos = Vec::new();
            for source in &args.demos {
                demos.extend(demonstrations::read_for_training(source)?);
            }
            let exported = crate::store::lerobot::export(&demos, out, args.fps, &args.robot_type)?;
            println!(
                "{}: LeRobot dataset {}, {} episodes, {} frames, images {} x {} (height x width), tasks {}",
                out.display(),
                crate::store::lerobot::CODEBASE_VERSION,
                exported.episodes,
                exported.frames,
                exported.image_size.0,
                exported.image_size.1,
                exported.tasks.join(", ")
            );
        }
    }
    Ok(())
}

fn synth(args: &SynthArgs) -> anyhow::Result<()> {
    let demos =
        SyntheticKitchen::reach_demonstrations(args.seed, args.count, ImageOrientation::RotatedClockwise);
    std::fs::create_dir_all(&args.dir).with_context(|| format!("creating {}", args.dir.display()))?;
    for (i, demo) in demos.iter().enumerate() {
        let folder = args.dir.join(format!("{}-{i:03}", demo.task));
        demonstrations::write_recorded(
            &folder,
            demo,
            Verdict::Accepted,
            "synthesised by saner demos synth",
        )
        .with_context(|| format!("writing {}", folder.display()))?;
        println!("{}: {} keyframes", folder.display(), demo.keyframes.len());
    }
    Ok(())
}

fn describe(labels: Option<&Labels>) -> String {
    match labels {
        None => "unlabelled".to_owned(),
        Some(l) => {
            let verdict = match l.verdict {
                Verdict::Pending => "pending",
                Verdict::Accepted => "accepted",
                Verdict::Rejected => "rejected",
            };
            match l.last_change() {
                Some(c) => format!("{verdict} (last: {} by {} at {})", c.what, c.by, c.at),
                None => verdict.to_owned(),
            }
        }
    }
}

fn list(dir: &Path) -> anyhow::Result<()> {
    let found = demonstrations::find(dir)?;
    for (path, kind) in &found {
        match kind {
            DemoKind::Recording => {
                let labels = read_labels(path)?;
                let summary = summarize(path)?;
                let keyframes = labels
                    .as_ref()
                    .filter(|l| !l.keyframes.is_empty())
                    .map_or(summary.keyframe_marks.len(), |l| l.keyframes.len());
                let task = labels
                    .as_ref()
                    .and_then(|l| l.task.clone())
                    .unwrap_or_else(|| "-".to_owned());
                println!(
                    "{}: recording, task {task}, {keyframes} keyframes of {} frames, {}",
                    path.display(),
                    summary.frame_count,
                    describe(labels.as_ref())
                );
            }
            DemoKind::KeyframeFolder => {
                let (demo, _) = demonstrations::read(path)?;
                println!(
                    "{}: keyframe folder, task {}, {} keyframes",
                    path.display(),
                    demo.task,
                    demo.keyframes.len()
                );
            }
        }
    }
    println!("{} demonstrations", found.len());
    Ok(())
}

fn show(demo: &Path) -> anyhow::Result<()> {
    match demonstrations::kind_of(demo) {
        Some(DemoKind::Recording) => {
            let summary = summarize(demo)?;
            println!("{}: a recording (ROS 2 bag, MCAP)", demo.display());
            for t in &summary.topics {
                println!("  {} [{}]: {} messages", t.name, t.type_name, t.message_count);
            }
            if let (Some(first), Some(last)) = (summary.first_ns, summary.last_ns) {
                println!(
                    "  {} frames over {:.2} s, from {first} ns",
                    summary.frame_count,
                    last.saturating_sub(first) as f64 * 1e-9
                );
            }
            println!("  keyframes marked while recording: {:?}", summary.keyframe_marks);
            match read_labels(demo)? {
                None => println!("  no labels"),
                Some(l) => {
                    println!("  task: {}", l.task.as_deref().unwrap_or("-"));
                    println!("  keyframes: {:?}", l.keyframes);
                    println!("  verdict: {}", describe(Some(&l)));
                    for c in &l.history {
                        println!("    {} {}: {}", c.at, c.by, c.what);
                    }
                }
            }
        }
        Some(DemoKind::KeyframeFolder) => {
            let (d, _) = demonstrations::read(demo)?;
            println!("{}: a keyframe folder, task {}", demo.display(), d.task);
            for k in &d.keyframes {
                let o = &k.observation;
                println!(
                    "  {} ns: {}x{}, gripper {:.3}",
                    k.stamp_ns, o.width, o.height, o.gripper
                );
            }
        }
        None => bail!("{} is not a demonstration", demo.display()),
    }
    Ok(())
}

fn label(args: &LabelArgs) -> anyhow::Result<()> {
    let by = args.by.clone().unwrap_or_else(current_user);
    let verdict = match (args.accept, args.reject) {
        (true, _) => Some(Verdict::Accepted),
        (_, true) => Some(Verdict::Rejected),
        _ => None,
    };
    let edit = LabelEdit {
        task: args.task.clone(),
        mark: args.keyframes.clone(),
        unmark: args.unmark.clone(),
        verdict,
    };
    let labels = apply_label(&args.demo, &edit, &by)?;
    println!("{}: {}", args.demo.display(), describe(Some(&labels)));
    Ok(())
}

/// The `*key_frames*.h5` files under `path` (or `path` itself), as the original loader picks
/// them: the name contains "key_frames", ends in .h5, and is not an "aggregated" file.
fn keyframe_files(path: &Path, out: &mut Vec<PathBuf>) -> anyhow::Result<()> {
    if path.is_file() {
        out.push(path.to_owned());
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(path)
        .with_context(|| format!("listing {}", path.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for p in entries {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if p.is_dir() {
            keyframe_files(&p, out)?;
        } else if name.contains("key_frames") && name.ends_with(".h5") && !name.contains("aggregated") {
            out.push(p);
        }
    }
    Ok(())
}

/// The task a file's folders name: `<task_name>/<collection>/file.h5`.
fn task_from_path(file: &Path) -> Option<String> {
    let collection = file.parent()?;
    let task = collection
        .parent()?
        .file_name()?
        .to_string_lossy()
        .replace('_', "-");
    collection
        .file_name()?
        .to_string_lossy()
        .bytes()
        .all(|b| b.is_ascii_digit())
        .then_some(task)
}

fn import(args: &ImportArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut written = 0;
    for source in &args.sources {
        if demonstrations::kind_of(source) == Some(DemoKind::KeyframeFolder) {
            let (mut demo, _) = demonstrations::read(source)?;
            if let Some(task) = &args.task {
                demo.task = task.clone();
            }
            let name = source.file_name().context("a keyframe folder has a name")?;
            let target = args.out.join(name);
            let what = format!("imported from {}", source.display());
            demonstrations::write_recorded(&target, &demo, Verdict::Pending, &what)
                .with_context(|| format!("writing {}", target.display()))?;
            println!("{}: {} keyframes", target.display(), demo.keyframes.len());
            written += 1;
            continue;
        }
        let mut files = Vec::new();
        keyframe_files(source, &mut files)?;
        if files.is_empty() {
            bail!("{} holds no *key_frames*.h5 file", source.display());
        }
        let urdf_path = crate::sim::urdf_path(args.urdf.as_deref());
        let urdf = Urdf::from_file(&urdf_path).with_context(|| {
            format!(
                "the end effector's pose comes from the robot's URDF; pass --urdf (tried {})",
                urdf_path.display()
            )
        })?;
        let kinematics = StretchKinematics::from_urdf(&urdf)?;
        for file in files {
            let trials = read_original_demos(&file, &kinematics)?;
            let stem = file
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "demo".to_owned());
            for trial in trials {
                let task = args
                    .task
                    .clone()
                    .or_else(|| trial.task.clone())
                    .or_else(|| task_from_path(&file))
                    .unwrap_or_default();
                let target = args.out.join(format!("{stem}-trial{}", trial.name));
                let what = format!("imported from {} trial {}", file.display(), trial.name);
                demonstrations::write_recorded(&target, &trial.demonstration(&task), Verdict::Pending, &what)
                    .with_context(|| format!("writing {}", target.display()))?;
                println!(
                    "{}: {} keyframes, task {}",
                    target.display(),
                    trial.keyframes.len(),
                    if task.is_empty() { "unnamed" } else { &task }
                );
                written += 1;
            }
        }
    }
    println!("{written} recordings written to {}", args.out.display());
    Ok(())
}
