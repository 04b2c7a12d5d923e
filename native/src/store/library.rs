//! A skill library on disk: a learner's whole state, so that a trained Saner can be stopped and
//! started again, or moved to the robot's computer.
//!
//! ```text
//! DIR/
//!   library.json        method, settings, schedule state, per module: factors, flags,
//!                       replay references (demonstration index, keyframe) with their keys
//!   module-<i>/policy.bpk, critic.bpk, anchor-policy.bpk, anchor-critic.bpk,
//!             policy-optimiser.bpk, critic-optimiser.bpk          (SANER)
//!   policy.bpk, policy-optimiser.bpk                             (CLEAR)
//! ```
//!
//! The folder is written whole under a temporary name and renamed into place, so a crash
//! leaves no half library under `DIR`. The replay buffers hold references into the
//! demonstrations the learner was trained on (`demonstrations` in the manifest says which);
//! loading needs those demonstrations in the same order to go on training, not to act. Of the
//! cloud pipeline only the voxel sizes, the lattice spacing and whether augmentation is on are
//! stored: the sampling plan, depth crop, prism boxes and augmentation strengths are the
//! defaults every Saner command uses, and a library from other settings loads with these. EWC's
//! consolidated tasks (θ* and the Fisher diagonal) are not saved yet: saving an EWC learner is
//! refused with a clear error.

use crate::store::checkpoint::{load_module, load_optimiser, save_module, save_optimiser};
use crate::store::write_atomically;
use anyhow::{Context, bail};
use burn::optim::AdamConfig;
use burn::prelude::*;
use saner_shared::learn::{
    Anchor, Clear, ClearConfig, ContinualLearner, FrameRef, LearnerRef, LearnerSettings, Networks, Reservoir,
    Saner, SanerConfig, SanerModule, SanerState, UncertaintyFactors,
};
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{AbipConfig, AbipVariant, CriticConfig, CriticTrainer, PolicyTrainer};
use saner_shared::pipeline::{Augmentation, CloudPipeline};
use serde::{Deserialize, Serialize};
use std::path::Path;

const FORMAT: &str = "saner-skill-library";
const VERSION: u32 = 1;

#[derive(Debug, Serialize, Deserialize)]
struct PipelineSettings {
    current_voxel: f32,
    context_voxel: f32,
    lattice_spacing: f32,
    augment: bool,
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
        augment: s.pipeline.augmentation != Augmentation::default(),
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
            augmentation: if p.augment {
                Augmentation::training()
            } else {
                Augmentation::default()
            },
            ..CloudPipeline::default()
        },
        plan: SamplingPlan::default(),
    }
}

/// Save `learner` as the library `dir`, which must not exist yet.
pub fn save(learner: &dyn ContinualLearner, dir: &Path) -> anyhow::Result<()> {
    if dir.exists() {
        bail!(
            "{} already exists; a library is never written over",
            dir.display()
        );
    }
    let name = dir
        .file_name()
        .context("a library folder has a name")?
        .to_string_lossy()
        .into_owned();
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let partial = parent.join(format!(".{name}.partial"));
    if partial.exists() {
        std::fs::remove_dir_all(&partial).with_context(|| format!("removing {}", partial.display()))?;
    }
    std::fs::create_dir_all(&partial).with_context(|| format!("creating {}", partial.display()))?;
    let manifest = match learner.state() {
        LearnerRef::Saner(s) => {
            let mut modules = Vec::new();
            for (i, m) in s.modules.iter().enumerate() {
                let d = partial.join(format!("module-{i}"));
                std::fs::create_dir_all(&d)?;
                save_module(m.policy.model.clone(), &d.join("policy.bpk"))?;
                save_module(m.critic.model.clone(), &d.join("critic.bpk"))?;
                save_module(m.anchor.policy.clone(), &d.join("anchor-policy.bpk"))?;
                save_module(m.anchor.critic.clone(), &d.join("anchor-critic.bpk"))?;
                save_optimiser(&m.policy.optimiser, &d.join("policy-optimiser.bpk"))?;
                save_optimiser(&m.critic.optimiser, &d.join("critic-optimiser.bpk"))?;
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
            }
        }
        LearnerRef::Clear(c) => {
            save_module(c.trainer.model.clone(), &partial.join("policy.bpk"))?;
            save_optimiser(&c.trainer.optimiser, &partial.join("policy-optimiser.bpk"))?;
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
            }
        }
        LearnerRef::Ewc(_) => {
            bail!("saving an EWC learner is not supported yet (its consolidated tasks are not stored)")
        }
    };
    write_atomically(
        &partial.join("library.json"),
        &serde_json::to_vec_pretty(&manifest)?,
    )?;
    std::fs::rename(&partial, dir).with_context(|| format!("moving the library into {}", dir.display()))?;
    Ok(())
}

/// A loaded library: the learner, on `device` (autodiff).
pub fn load(dir: &Path, device: &Device) -> anyhow::Result<Box<dyn ContinualLearner>> {
    let path = dir.join("library.json");
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let m: Manifest = serde_json::from_slice(&bytes)
        .with_context(|| format!("{} is not a skill library manifest", path.display()))?;
    if m.format != FORMAT || m.version > VERSION {
        bail!(
            "{}: format {:?} version {}; this build reads {FORMAT:?} up to version {VERSION}",
            path.display(),
            m.format,
            m.version
        );
    }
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
    match (m.method.as_str(), m.saner, m.clear) {
        ("SANER", Some((config, state, modules)), _) => {
            let mut loaded = Vec::new();
            for (i, s) in modules.into_iter().enumerate() {
                let d = dir.join(format!("module-{i}"));
                let policy = load_module(networks.policy(device), &d.join("policy.bpk"))?;
                let critic = load_module(networks.critic(device), &d.join("critic.bpk"))?;
                let anchor = Anchor {
                    policy: load_module(networks.policy(device), &d.join("anchor-policy.bpk"))?,
                    critic: load_module(networks.critic(device), &d.join("anchor-critic.bpk"))?,
                    timestep: s.anchor_timestep,
                };
                let weights = variant.weights(config.policy_weights);
                loaded.push(SanerModule {
                    policy: PolicyTrainer {
                        model: policy,
                        optimiser: load_optimiser(AdamConfig::new().init(), &d.join("policy-optimiser.bpk"))?,
                        learning_rate: s.policy_learning_rate,
                        weights,
                        steps: s.policy_steps,
                    },
                    critic: CriticTrainer {
                        model: critic,
                        optimiser: load_optimiser(AdamConfig::new().init(), &d.join("critic-optimiser.bpk"))?,
                        learning_rate: s.critic_learning_rate,
                        weights: config.critic_weights,
                        steps: s.critic_steps,
                    },
                    anchor,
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
            Ok(Box::new(saner))
        }
        ("CLEAR", _, Some((config, steps, learning_rate, replay))) => {
            let policy = load_module(networks.policy(device), &dir.join("policy.bpk"))?;
            let trainer = PolicyTrainer {
                weights: variant.weights(config.weights),
                model: policy,
                optimiser: load_optimiser(AdamConfig::new().init(), &dir.join("policy-optimiser.bpk"))?,
                learning_rate,
                steps,
            };
            Ok(Box::new(Clear::from_parts(
                config,
                settings,
                networks,
                trainer,
                replay.restore(),
                m.timesteps,
                device,
            )))
        }
        (other, _, _) => bail!("{}: no state for method {other:?}", path.display()),
    }
}
