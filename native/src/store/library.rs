//! A skill library on disk: a learner's whole state, so that a trained Saner can be stopped and
//! started again, or moved to the robot's computer.
//!
//! Kept whole: the format, its writer and its reader, so a change to one meets the others.
//!
//! ```text
//! LIB/
//!   CURRENT                  "gen-000000000600": the newest complete generation
//!   gen-000000000600/        a generation: the learner after 600 timesteps
//!     library.json           method, settings, schedule state, per module: factors, flags,
//!                            step counters, replay references (demonstration, keyframe) with
//!                            their keys; the demonstrations they refer to; the training run's
//!                            position and generator states; a length and CRC-32 per file
//!     library.json.crc32     the CRC-32 of library.json, so a damaged manifest is caught
//!     module-<i>/policy.bpk, critic.bpk, anchor-policy.bpk, anchor-critic.bpk,
//!               policy-optimiser.bpk, critic-optimiser.bpk              (SANER)
//!               passed-policy.bpk, passed-critic.bpk  (SANER, the state at its last passed
//!                                                      drift check, where one is kept)
//!     policy.bpk, policy-optimiser.bpk                                 (CLEAR)
//!     policy-average.bpk                  (CLEAR, the averaged weights, where it keeps them)
//!   gen-000000000450/        the generation before, kept as a spare
//! ```
//!
//! A generation is written whole as `.gen-….partial` and renamed into place, and only then
//! does `CURRENT` move to it (replaced atomically); older generations than the previous one are
//! removed after that. A crash at any moment leaves `CURRENT` naming a complete generation
//! (or, before the first pointer is written, one complete generation that loading falls back
//! to). A library written before generations existed (a folder with `library.json` at its top)
//! still loads.
//!
//! The replay buffers hold references into the demonstrations the learner was trained on
//! (`demonstrations` in the manifest says which); loading needs those demonstrations in the
//! same order to go on training, not to act. Of the cloud pipeline only the voxel sizes, the
//! lattice spacing and whether augmentation is on are stored: the sampling plan, depth crop,
//! prism boxes and augmentation strengths are the defaults every Saner command uses, and a
//! library from other settings loads with these. EWC's consolidated tasks (θ* and the Fisher
//! diagonal) are not saved yet: saving an EWC learner is refused with a clear error.

use crate::store::checkpoint::{load_module_bytes, load_optimiser_bytes, save_module, save_optimiser};
use crate::store::write_atomically;
use anyhow::{Context, bail};
use burn::prelude::*;
use burn::tensor::Bytes;
use saner_shared::learn::{
    Clear, ClearConfig, ContinualLearner, FrameRef, KeptState, LearnerRef, LearnerSettings, Networks,
    Reservoir, Saner, SanerConfig, SanerModule, SanerState, UncertaintyFactors,
};
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{
    AbipConfig, AbipVariant, CriticConfig, CriticTrainer, PolicyTrainer, WeightAverage,
};
use saner_shared::pipeline::{Augmentation, CloudPipeline, ColourJitter, PrismPose, TargetShift};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const FORMAT: &str = "saner-skill-library";
/// 2 added generations, file checksums, the demonstrations and the training run.
const VERSION: u32 = 2;
pub const POINTER: &str = "CURRENT";
const MANIFEST: &str = "library.json";
const MANIFEST_CHECKSUM: &str = "library.json.crc32";
const GENERATION_PREFIX: &str = "gen-";

#[derive(Debug, Serialize, Deserialize)]
struct PipelineSettings {
    current_voxel: f32,
    context_voxel: f32,
    lattice_spacing: f32,
    augment: bool,
    /// Absent in libraries saved before it was a choice, which cut it at the current pose.
    #[serde(default)]
    prism_pose: PrismPose,
    /// Absent in libraries saved before it was a choice, and when off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    target_shift: Option<TargetShift>,
    /// Absent in libraries saved before it was a choice, and when off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    colour_jitter: Option<ColourJitter>,
    /// Absent in libraries saved before it was a choice, and when off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    gripper_shift: Option<[f32; 3]>,
}

#[derive(Debug, Serialize, Deserialize)]
struct ReplayState {
    capacity: usize,
    offered: u64,
    entries: Vec<(f32, FrameRef)>,
}

impl ReplayState {
    fn of(r: &Reservoir<FrameRef>) -> Self {
        Self {
            capacity: r.capacity(),
            offered: r.offered(),
            entries: r.entries().to_vec(),
        }
    }

    fn restore(self) -> Reservoir<FrameRef> {
        Reservoir::from_parts(self.capacity, self.entries, self.offered)
    }
}

#[derive(Debug, Serialize, Deserialize)]
struct ModuleState {
    frozen: bool,
    factors: UncertaintyFactors,
    created_at: u64,
    source: Option<usize>,
    active_timesteps: u64,
    policy_steps: u64,
    critic_steps: u64,
    policy_learning_rate: f64,
    critic_learning_rate: f64,
    anchor_timestep: u64,
    /// The timestep of the state kept at the module's last passed drift check, where one is
    /// (`CreationReset::LastPassedCheck`); absent in libraries written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    last_passed_timestep: Option<u64>,
    replay: ReplayState,
}

#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    format: String,
    version: u32,
    method: String,
    variant: String,
    policy_network: serde_json::Value,
    critic_network: serde_json::Value,
    seed: u64,
    settings: PipelineSettings,
    timesteps: u64,
    saner: Option<(SanerConfig, SanerState, Vec<ModuleState>)>,
    clear: Option<(ClearConfig, u64, f64, ReplayState)>,
    /// Every weight file of the generation: its length and CRC-32, checked on load.
    #[serde(default)]
    files: BTreeMap<String, FileSeal>,
    /// The demonstrations the replay references index, in order.
    #[serde(default)]
    demonstrations: Vec<DemoSource>,
    /// Where the training run that wrote this generation stands (the `train` command's own
    /// record; the library only carries it).
    #[serde(default)]
    run: Option<serde_json::Value>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
struct FileSeal {
    bytes: u64,
    crc32: u32,
}

/// One demonstration a library was trained on: where it was read from, its task and its
/// length, so that a resumed run can check it is given the same ones.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DemoSource {
    pub source: String,
    pub task: String,
    pub keyframes: usize,
    /// A CRC-32 of the keyframes' stamps, images and poses, so that a resumed run notices a
    /// demonstration relabelled or re-recorded since.
    #[serde(default)]
    pub crc32: Option<u32>,
}

/// The CRC-32 [`DemoSource::crc32`] holds for `demo`.
pub fn demonstration_crc32(demo: &saner_shared::demo::Demonstration) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(demo.task.as_bytes());
    for k in &demo.keyframes {
        let o = &k.observation;
        h.update(&k.stamp_ns.to_le_bytes());
        h.update(&(o.width as u64).to_le_bytes());
        h.update(&(o.height as u64).to_le_bytes());
        h.update(&o.rgb);
        for d in &o.depth {
            h.update(&d.to_le_bytes());
        }
        for pose in [&o.base_from_camera, &o.base_from_ee] {
            for v in pose.to_homogeneous().iter() {
                h.update(&v.to_le_bytes());
            }
        }
        h.update(&o.gripper.to_le_bytes());
    }
    h.finalize()
}

/// What [`write_generation`] stores beside the learner.
#[derive(Debug, Clone, Default)]
pub struct GenerationExtras {
    pub demonstrations: Vec<DemoSource>,
    pub run: Option<serde_json::Value>,
}

/// A library read back: the learner, which generation it came from, and what was stored
/// beside it.
pub struct LoadedLibrary {
    pub learner: Box<dyn ContinualLearner>,
    /// The generation's folder (the library folder itself for a library without generations).
    pub generation: PathBuf,
    pub demonstrations: Vec<DemoSource>,
    pub run: Option<serde_json::Value>,
}

fn variant_name(v: AbipVariant) -> &'static str {
    match v {
        AbipVariant::Full => "full",
        AbipVariant::NoMrpLocality => "no-mrp-locality",
        AbipVariant::NoOffsetLocality => "no-offset-locality",
        AbipVariant::SingleStream => "single-stream",
        AbipVariant::NoMrp => "no-mrp",
    }
}

fn variant_from(name: &str) -> anyhow::Result<AbipVariant> {
    Ok(match name {
        "full" => AbipVariant::Full,
        "no-mrp-locality" => AbipVariant::NoMrpLocality,
        "no-offset-locality" => AbipVariant::NoOffsetLocality,
        "single-stream" => AbipVariant::SingleStream,
        "no-mrp" => AbipVariant::NoMrp,
        other => bail!("unknown ABIP variant {other:?}"),
    })
}

fn pipeline_settings(s: &LearnerSettings) -> PipelineSettings {
    PipelineSettings {
        current_voxel: s.pipeline.current_voxel,
        context_voxel: s.pipeline.context_voxel,
        lattice_spacing: s.pipeline.prism.insertion_spacing,
        augment: Augmentation {
            target_shift: None,
            colour_jitter: None,
            gripper_shift: None,
            ..s.pipeline.augmentation
        } != Augmentation::default(),
        prism_pose: s.pipeline.prism_pose,
        target_shift: s.pipeline.augmentation.target_shift,
        colour_jitter: s.pipeline.augmentation.colour_jitter,
        gripper_shift: s.pipeline.augmentation.gripper_shift,
    }
}

fn learner_settings(p: &PipelineSettings) -> LearnerSettings {
    LearnerSettings {
        pipeline: CloudPipeline {
            current_voxel: p.current_voxel,
            context_voxel: p.context_voxel,
            prism: saner_shared::cloud::EndEffectorPrism {
                insertion_spacing: p.lattice_spacing,
                ..saner_shared::cloud::EndEffectorPrism::default()
            },
            augmentation: Augmentation {
                target_shift: p.target_shift,
                colour_jitter: p.colour_jitter,
                gripper_shift: p.gripper_shift,
                ..if p.augment {
                    Augmentation::training()
                } else {
                    Augmentation::default()
                }
            },
            prism_pose: p.prism_pose,
            ..CloudPipeline::default()
        },
        plan: SamplingPlan::default(),
    }
}

/// The library's manifest and weight files for `learner`, written into `folder` (which exists
/// and is empty); returns the manifest's bytes.
fn write_learner(
    learner: &dyn ContinualLearner,
    folder: &Path,
    extras: &GenerationExtras,
) -> anyhow::Result<Vec<u8>> {
    let mut written: Vec<String> = Vec::new();
    let mut manifest = match learner.state() {
        LearnerRef::Saner(s) => {
            let mut modules = Vec::new();
            for (i, m) in s.modules.iter().enumerate() {
                let name = format!("module-{i}");
                let d = folder.join(&name);
                std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
                save_module(m.policy.model.clone(), &d.join("policy.bpk"))?;
                save_module(m.critic.model.clone(), &d.join("critic.bpk"))?;
                save_kept_state(&m.anchor, &d, ANCHOR_FILES)?;
                save_optimiser(&m.policy.optimiser, &d.join("policy-optimiser.bpk"))?;
                save_optimiser(&m.critic.optimiser, &d.join("critic-optimiser.bpk"))?;
                written.extend(SANER_MODULE_FILES.iter().map(|f| format!("{name}/{f}")));
                if let Some(passed) = &m.last_passed {
                    save_kept_state(passed, &d, PASSED_FILES)?;
                    written.extend(PASSED_FILES.map(|f| format!("{name}/{f}")));
                }
                modules.push(ModuleState {
                    frozen: m.frozen,
                    factors: m.factors,
                    created_at: m.created_at,
                    source: m.source,
                    active_timesteps: m.active_timesteps,
                    policy_steps: m.policy.steps,
                    critic_steps: m.critic.steps,
                    policy_learning_rate: m.policy.learning_rate,
                    critic_learning_rate: m.critic.learning_rate,
                    anchor_timestep: m.anchor.timestep,
                    last_passed_timestep: m.last_passed.as_ref().map(|p| p.timestep),
                    replay: ReplayState::of(&m.replay),
                });
            }
            Manifest {
                format: FORMAT.to_owned(),
                version: VERSION,
                method: "SANER".to_owned(),
                variant: variant_name(s.networks.variant).to_owned(),
                policy_network: serde_json::to_value(&s.networks.policy)?,
                critic_network: serde_json::to_value(&s.networks.critic)?,
                seed: s.networks.seed,
                settings: pipeline_settings(&s.settings),
                timesteps: s.state.timesteps,
                saner: Some((s.config, s.state, modules)),
                clear: None,
                files: BTreeMap::new(),
                demonstrations: extras.demonstrations.clone(),
                run: extras.run.clone(),
            }
        }
        LearnerRef::Clear(c) => {
            save_module(c.trainer.model.clone(), &folder.join("policy.bpk"))?;
            save_optimiser(&c.trainer.optimiser, &folder.join("policy-optimiser.bpk"))?;
            written.extend(CLEAR_FILES.iter().map(|f| (*f).to_owned()));
            if let Some(average) = &c.trainer.average {
                save_module(average.model.clone(), &folder.join(CLEAR_AVERAGE_FILE))?;
                written.push(CLEAR_AVERAGE_FILE.to_owned());
            }
            Manifest {
                format: FORMAT.to_owned(),
                version: VERSION,
                method: "CLEAR".to_owned(),
                variant: variant_name(c.networks.variant).to_owned(),
                policy_network: serde_json::to_value(&c.networks.policy)?,
                critic_network: serde_json::to_value(&c.networks.critic)?,
                seed: c.networks.seed,
                settings: pipeline_settings(&c.settings),
                timesteps: c.timesteps,
                saner: None,
                clear: Some((
                    c.config,
                    c.trainer.steps,
                    c.trainer.learning_rate,
                    ReplayState::of(&c.replay),
                )),
                files: BTreeMap::new(),
                demonstrations: extras.demonstrations.clone(),
                run: extras.run.clone(),
            }
        }
        LearnerRef::Ewc(_) => {
            bail!("saving an EWC learner is not supported yet (its consolidated tasks are not stored)")
        }
    };
    for name in written {
        // Read back what was written: the seal is of the bytes on disk, not in memory.
        let path = folder.join(&name);
        let bytes = std::fs::read(&path).with_context(|| format!("reading back {}", path.display()))?;
        manifest.files.insert(name, FileSeal::of(&bytes));
    }
    let bytes = serde_json::to_vec_pretty(&manifest)?;
    write_file(&folder.join(MANIFEST), &bytes)?;
    write_file(
        &folder.join(MANIFEST_CHECKSUM),
        format!("{:08x}\n", crc32fast::hash(&bytes)).as_bytes(),
    )?;
    Ok(bytes)
}

const SANER_MODULE_FILES: [&str; 6] = [
    "policy.bpk",
    "critic.bpk",
    ANCHOR_FILES[0],
    ANCHOR_FILES[1],
    "policy-optimiser.bpk",
    "critic-optimiser.bpk",
];
/// A kept state's policy and critic files: the anchor's, and the last passed check's (written
/// only where a module keeps one).
const ANCHOR_FILES: [&str; 2] = ["anchor-policy.bpk", "anchor-critic.bpk"];
const PASSED_FILES: [&str; 2] = ["passed-policy.bpk", "passed-critic.bpk"];

/// `state`'s policy and critic into `folder` as `files` (policy, critic).
fn save_kept_state(state: &KeptState, folder: &Path, [policy, critic]: [&str; 2]) -> anyhow::Result<()> {
    save_module(state.policy.clone(), &folder.join(policy))?;
    save_module(state.critic.clone(), &folder.join(critic))?;
    Ok(())
}
const CLEAR_FILES: [&str; 2] = ["policy.bpk", "policy-optimiser.bpk"];
/// The running average of CLEAR's policy, which acts, where its configuration keeps one.
const CLEAR_AVERAGE_FILE: &str = "policy-average.bpk";

impl FileSeal {
    fn of(bytes: &[u8]) -> Self {
        Self {
            bytes: bytes.len() as u64,
            crc32: crc32fast::hash(bytes),
        }
    }
}

fn write_file(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    write_atomically(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// The name of the generation holding a learner after `timesteps`.
fn generation_name(timesteps: u64) -> String {
    format!("{GENERATION_PREFIX}{timesteps:012}")
}

fn is_generation_name(name: &str) -> bool {
    name.strip_prefix(GENERATION_PREFIX)
        .is_some_and(|digits| !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()))
}

/// The complete generations in `dir`, oldest first.
pub fn generations(dir: &Path) -> anyhow::Result<Vec<String>> {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        let entry = entry.with_context(|| format!("listing {}", dir.display()))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if is_generation_name(&name) && entry.path().is_dir() {
            names.push(name);
        }
    }
    names.sort();
    Ok(names)
}

/// Whether `dir` holds a library: a pointer, a generation (the pointer may not be written yet
/// if a crash came between), or a library from before generations.
pub fn holds_library(dir: &Path) -> bool {
    dir.join(POINTER).exists() || dir.join(MANIFEST).exists() || generations(dir).is_ok_and(|g| !g.is_empty())
}

/// The generation `CURRENT` names, if the pointer is there.
fn pointed_generation(dir: &Path) -> anyhow::Result<Option<String>> {
    let pointer = dir.join(POINTER);
    match std::fs::read(&pointer) {
        Ok(bytes) => {
            let name = String::from_utf8(bytes)
                .ok()
                .map(|s| s.trim().to_owned())
                .filter(|s| is_generation_name(s))
                .with_context(|| {
                    format!(
                        "{} does not name a generation (expected a line like \"gen-000000000600\")",
                        pointer.display()
                    )
                })?;
            Ok(Some(name))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", pointer.display())),
    }
}

/// Write `learner` as a new generation of the library `dir` (created if absent) and point
/// `CURRENT` at it; then remove generations older than the one before. A generation of the
/// same timesteps as the current one is not written again (the learner has not changed).
/// Returns the generation's folder.
pub fn write_generation(
    dir: &Path,
    learner: &dyn ContinualLearner,
    extras: &GenerationExtras,
) -> anyhow::Result<PathBuf> {
    if dir.join(MANIFEST).exists() {
        bail!(
            "{} is a library from before generations; save into a new folder",
            dir.display()
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    remove_leftovers(dir)?;
    let name = generation_name(learner.timesteps());
    let folder = dir.join(&name);
    let pointed = pointed_generation(dir)?;
    // The generation a load would take: the pointer's, or without one the newest folder.
    let current = match &pointed {
        Some(n) => Some(n.clone()),
        None => generations(dir)?.pop(),
    };
    if current.as_deref() == Some(name.as_str()) && folder.is_dir() {
        // The learner has not trained since that generation was written.
        if pointed.is_none() {
            write_file(&dir.join(POINTER), format!("{name}\n").as_bytes())?;
        }
        return Ok(folder);
    }
    let partial = dir.join(format!(".{name}.partial"));
    std::fs::create_dir_all(&partial).with_context(|| format!("creating {}", partial.display()))?;
    if let Err(e) = write_learner(learner, &partial, extras) {
        // Best effort: the partial generation is ours and useless now.
        let _ = std::fs::remove_dir_all(&partial);
        return Err(e);
    }
    sync_folder(&partial)?;
    if folder.exists() {
        // A complete generation of these timesteps that nothing points at: written by a run
        // that died before moving the pointer. Replace it with this one.
        std::fs::remove_dir_all(&folder).with_context(|| format!("removing {}", folder.display()))?;
    }
    std::fs::rename(&partial, &folder).with_context(|| format!("moving {} into place", folder.display()))?;
    sync_folder(dir)?;
    write_file(&dir.join(POINTER), format!("{name}\n").as_bytes())?;
    let keep = [Some(name.clone()), current];
    for old in generations(dir)? {
        if !keep.iter().flatten().any(|k| *k == old) {
            let path = dir.join(&old);
            if let Err(e) = std::fs::remove_dir_all(&path) {
                // A leftover generation wastes space but harms nothing.
                tracing::warn!(error = %e, "could not remove the old generation {}", path.display());
            }
        }
    }
    Ok(folder)
}

/// Remove what a killed writer leaves in a library folder: hidden `.….partial` generations and
/// pointer files. Nothing points at them, and only one run writes a library at a time.
fn remove_leftovers(dir: &Path) -> anyhow::Result<()> {
    for entry in std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        let path = entry
            .with_context(|| format!("listing {}", dir.display()))?
            .path();
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if name.starts_with('.') && name.ends_with(".partial") {
            let removed = if path.is_dir() {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
            removed.with_context(|| format!("removing the leftover {}", path.display()))?;
        }
    }
    Ok(())
}

fn sync_folder(folder: &Path) -> anyhow::Result<()> {
    std::fs::File::open(folder)
        .and_then(|f| f.sync_all())
        .with_context(|| format!("syncing {}", folder.display()))
}

/// Save `learner` as a new library `dir` with one generation; `dir` must not exist yet.
pub fn save(learner: &dyn ContinualLearner, dir: &Path) -> anyhow::Result<()> {
    if dir.exists() {
        bail!(
            "{} already exists; a library is never written over",
            dir.display()
        );
    }
    write_generation(dir, learner, &GenerationExtras::default())?;
    Ok(())
}

/// The folder holding the library's newest complete generation: the one `CURRENT` names; or,
/// without a pointer, the newest generation folder (a crash between the first generation's
/// rename and its pointer); or `dir` itself for a library from before generations.
pub fn current_generation(dir: &Path) -> anyhow::Result<PathBuf> {
    if !dir.is_dir() {
        bail!("{} is not a skill library folder", dir.display());
    }
    if dir.join(MANIFEST).exists() {
        return Ok(dir.to_owned());
    }
    if let Some(name) = pointed_generation(dir)? {
        let folder = dir.join(&name);
        if !folder.is_dir() {
            bail!(
                "{} names {name}, which is missing from {}",
                dir.join(POINTER).display(),
                dir.display()
            );
        }
        return Ok(folder);
    }
    let newest = generations(dir)?.pop().with_context(|| {
        format!(
            "{} holds no skill library (no {POINTER}, no generation, no {MANIFEST})",
            dir.display()
        )
    })?;
    tracing::warn!(
        "{} has no {POINTER}; loading its newest generation {newest}",
        dir.display()
    );
    Ok(dir.join(newest))
}

/// A loaded library's learner, on `device` (autodiff).
pub fn load(dir: &Path, device: &Device) -> anyhow::Result<Box<dyn ContinualLearner>> {
    Ok(load_library(dir, device)?.learner)
}

/// Load the library `dir` (its current generation), or one generation folder of it.
pub fn load_library(dir: &Path, device: &Device) -> anyhow::Result<LoadedLibrary> {
    let folder = if is_generation_name(&dir.file_name().unwrap_or_default().to_string_lossy()) {
        dir.to_owned()
    } else {
        current_generation(dir)?
    };
    load_generation(&folder, device)
}

fn read_manifest(folder: &Path) -> anyhow::Result<Manifest> {
    let path = folder.join(MANIFEST);
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let seal_path = folder.join(MANIFEST_CHECKSUM);
    let seal = match std::fs::read(&seal_path) {
        Ok(seal) => Some(seal),
        // Libraries from before version 2 have no seal.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(e).with_context(|| format!("reading {}", seal_path.display())),
    };
    manifest_from_bytes(&bytes, seal.as_deref(), &path, &seal_path)
}

/// Check a generation's manifest as loading does (its seal, its JSON, format and version)
/// from the bytes of `library.json` and of `library.json.crc32` (`None`: there is none),
/// without reading any file; for fuzzing the reader.
pub fn parse_manifest(manifest: &[u8], seal: Option<&[u8]>) -> anyhow::Result<()> {
    manifest_from_bytes(manifest, seal, Path::new(MANIFEST), Path::new(MANIFEST_CHECKSUM)).map(|_| ())
}

/// [`read_manifest`] once the files are read; `path` and `seal_path` name them in errors.
fn manifest_from_bytes(
    bytes: &[u8],
    seal: Option<&[u8]>,
    path: &Path,
    seal_path: &Path,
) -> anyhow::Result<Manifest> {
    if let Some(seal) = seal {
        let expected = std::str::from_utf8(seal)
            .ok()
            .and_then(|s| u32::from_str_radix(s.trim(), 16).ok())
            .with_context(|| format!("{} is not a CRC-32 in hex", seal_path.display()))?;
        let actual = crc32fast::hash(bytes);
        if actual != expected {
            bail!(
                "{} is damaged: its CRC-32 is {actual:08x}, {} says {expected:08x}",
                path.display(),
                seal_path.display()
            );
        }
    }
    let m: Manifest = serde_json::from_slice(bytes)
        .with_context(|| format!("{} is not a skill library manifest", path.display()))?;
    if m.format != FORMAT || m.version > VERSION {
        bail!(
            "{}: format {:?} version {}; this build reads {FORMAT:?} up to version {VERSION}",
            path.display(),
            m.format,
            m.version
        );
    }
    if m.version >= 2 && seal.is_none() {
        bail!("{} is missing: the generation is incomplete", seal_path.display());
    }
    Ok(m)
}

/// A weight file of the generation, read once and checked against the manifest's seal before
/// it is parsed.
fn check_seal(
    folder: &Path,
    name: &str,
    seals: &BTreeMap<String, FileSeal>,
    version: u32,
) -> anyhow::Result<(PathBuf, Bytes)> {
    let path = folder.join(name);
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    if version < 2 {
        return Ok((path, Bytes::from_bytes_vec(bytes)));
    }
    let expected = seals
        .get(name)
        .with_context(|| format!("{} lists no {name}", folder.join(MANIFEST).display()))?;
    let actual = FileSeal::of(&bytes);
    if actual != *expected {
        bail!(
            "{} is damaged: {} bytes with CRC-32 {:08x}, the manifest says {} bytes with {:08x}",
            path.display(),
            actual.bytes,
            actual.crc32,
            expected.bytes,
            expected.crc32
        );
    }
    Ok((path, Bytes::from_bytes_vec(bytes)))
}

/// A generation's file, read once and checked against its seal.
type SealedFile<'a> = dyn Fn(&str) -> anyhow::Result<(PathBuf, Bytes)> + 'a;

fn sealed_module<M: burn::module::Module>(module: M, file: &SealedFile<'_>, name: &str) -> anyhow::Result<M> {
    let (path, bytes) = file(name)?;
    Ok(load_module_bytes(module, bytes, &path)?)
}

fn sealed_optimiser(file: &SealedFile<'_>, name: &str) -> anyhow::Result<burn::optim::ModuleOptimizer> {
    let (path, bytes) = file(name)?;
    Ok(load_optimiser_bytes(
        saner_shared::model::adam().init(),
        bytes,
        &path,
    )?)
}

fn load_generation(folder: &Path, device: &Device) -> anyhow::Result<LoadedLibrary> {
    let path = folder.join(MANIFEST);
    let m = read_manifest(folder)?;
    let variant = variant_from(&m.variant)?;
    let settings = learner_settings(&m.settings);
    let networks = Networks {
        policy: serde_json::from_value::<AbipConfig>(m.policy_network)
            .with_context(|| format!("{}: policy_network", path.display()))?,
        variant,
        critic: serde_json::from_value::<CriticConfig>(m.critic_network)
            .with_context(|| format!("{}: critic_network", path.display()))?,
        seed: m.seed,
    };
    let seals = &m.files;
    let file = |name: &str| check_seal(folder, name, seals, m.version);
    let learner: Box<dyn ContinualLearner> = match (m.method.as_str(), m.saner, m.clear) {
        ("SANER", Some((config, state, modules)), _) => {
            let mut loaded = Vec::new();
            for (i, s) in modules.into_iter().enumerate() {
                let d = format!("module-{i}");
                let policy = sealed_module(networks.policy(device), &file, &format!("{d}/policy.bpk"))?;
                let critic = sealed_module(networks.critic(device), &file, &format!("{d}/critic.bpk"))?;
                let kept = |[policy, critic]: [&str; 2], timestep| -> anyhow::Result<KeptState> {
                    Ok(KeptState {
                        policy: sealed_module(networks.policy(device), &file, &format!("{d}/{policy}"))?,
                        critic: sealed_module(networks.critic(device), &file, &format!("{d}/{critic}"))?,
                        timestep,
                    })
                };
                let anchor = kept(ANCHOR_FILES, s.anchor_timestep)?;
                let last_passed = s
                    .last_passed_timestep
                    .map(|timestep| kept(PASSED_FILES, timestep))
                    .transpose()?;
                let weights = variant.weights(config.policy_weights);
                loaded.push(SanerModule {
                    policy: PolicyTrainer {
                        model: policy,
                        optimiser: sealed_optimiser(&file, &format!("{d}/policy-optimiser.bpk"))?,
                        learning_rate: s.policy_learning_rate,
                        weights,
                        // The continual learners train at their configured weights.
                        mrp_locality_ramp: None,
                        steps: s.policy_steps,
                        average: None,
                    },
                    critic: CriticTrainer {
                        model: critic,
                        optimiser: sealed_optimiser(&file, &format!("{d}/critic-optimiser.bpk"))?,
                        learning_rate: s.critic_learning_rate,
                        weights: config.critic_weights,
                        steps: s.critic_steps,
                    },
                    anchor,
                    last_passed,
                    frozen: s.frozen,
                    factors: s.factors,
                    replay: s.replay.restore(),
                    created_at: s.created_at,
                    source: s.source,
                    active_timesteps: s.active_timesteps,
                });
            }
            let saner = Saner::from_parts(config, settings, loaded, state, networks, device);
            saner
                .validate()
                .with_context(|| format!("{} is inconsistent", path.display()))?;
            Box::new(saner)
        }
        ("CLEAR", _, Some((config, steps, learning_rate, replay))) => {
            let policy = sealed_module(networks.policy(device), &file, "policy.bpk")?;
            let average = match config.weight_average {
                Some(decay) => Some(WeightAverage {
                    decay,
                    model: sealed_module(policy.clone(), &file, CLEAR_AVERAGE_FILE)?,
                    updates: steps,
                }),
                None => None,
            };
            let trainer = PolicyTrainer {
                weights: variant.weights(config.weights),
                model: policy,
                optimiser: sealed_optimiser(&file, "policy-optimiser.bpk")?,
                learning_rate,
                mrp_locality_ramp: None,
                steps,
                average,
            };
            Box::new(Clear::from_parts(
                config,
                settings,
                networks,
                trainer,
                replay.restore(),
                m.timesteps,
                device,
            ))
        }
        (other, _, _) => bail!("{}: no state for method {other:?}", path.display()),
    };
    if learner.timesteps() != m.timesteps {
        bail!(
            "{}: the learner is at timestep {} but the manifest says {}",
            path.display(),
            learner.timesteps(),
            m.timesteps
        );
    }
    Ok(LoadedLibrary {
        learner,
        generation: folder.to_owned(),
        demonstrations: m.demonstrations,
        run: m.run,
    })
}

impl std::fmt::Debug for LoadedLibrary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadedLibrary")
            .field("method", &self.learner.method())
            .field("timesteps", &self.learner.timesteps())
            .field("generation", &self.generation)
            .field("demonstrations", &self.demonstrations.len())
            .finish_non_exhaustive()
    }
}
