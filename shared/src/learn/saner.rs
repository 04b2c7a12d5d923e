// Kept whole: SANER's one procedure (activation, drift check, creation, freezing, sample
// exchange) reads as the appendix gives it.

use super::{
    ContinualLearner, CreationRefusal, DemoStore, FrameRef, LearnError, LearnEvent, LearnerDecision,
    LearnerSettings, Method, ModuleScore, Networks, Reservoir, StepReport, act_with, finite,
};
use crate::demo::Observation;
use crate::model::batch::CloudBatch;
use crate::model::{
    Abip, AbipLossWeights, Critic, CriticLossWeights, CriticStepLosses, CriticTrainer, PolicyTrainer,
    PreparedFrames, target_score,
};
use crate::rng::Rng;
use burn::prelude::*;
use rayon::prelude::*;

/// How much a drift event adds to a module's uncertainty factors.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FactorBump {
    pub activation: f32,
    pub upper_bound: f32,
}

/// SANER's settings. Defaults are the paper's continual-learning table; the fields marked
/// "chosen" are where the paper is silent.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SanerConfig {
    pub policy_weights: AbipLossWeights,
    pub critic_weights: CriticLossWeights,
    pub policy_learning_rate: f64,
    pub critic_learning_rate: f64,
    /// New frames per step (4).
    pub batch: usize,
    /// Replay frames per new frame in the critic's batch (6).
    pub replay_ratio: usize,
    /// Reservoir frames per module (625).
    pub replay_frames: usize,
    /// Timesteps between activations (150).
    pub activation_every: u64,
    /// Forward passes each critic computation is averaged over (5).
    pub critic_passes: usize,
    /// k_act (1.0), the lower bound's scale (1.0) and the upper bound's (2.0).
    pub activation_scale: f32,
    pub lower_bound_scale: f32,
    pub upper_bound_scale: f32,
    /// k_s (act 0, ub 100) and k_n (act 100, ub 5).
    pub source_bump: FactorBump,
    pub new_bump: FactorBump,
    /// γ_act (0.99) and γ_ub (0.995), per timestep of activation.
    pub activation_decay: f32,
    pub upper_bound_decay: f32,
    /// The chance per activation that the active module exchanges samples (0.1).
    pub exchange_probability: f32,
    /// Chosen: frames swapped with each other module per exchange. The paper says "a few"; one
    /// batch's worth (4) is 0.6 % of a 625-frame buffer, enough for a critic to meet another
    /// task's frames without diluting its own.
    pub exchange_samples: usize,
    /// Chosen: the most modules the ensemble grows to. The paper creates four for four tasks
    /// and does not say; the original SANE allowed 16 and merged beyond. Eight leaves room for
    /// twice the paper's tasks; beyond it drift is logged and no module is created (SANER's
    /// paper names no merging).
    pub max_modules: usize,
    /// Chosen: a new module starts with a copy of its source's replay frames (the original
    /// SANE's `create_adds_replay`), so its critic learns from the start that its policy does
    /// badly on the earlier tasks.
    pub copy_replay_on_create: bool,
    /// Chosen: the first module starts with a new module's factors (k_n: f_act 100, f_ub 5).
    /// The paper bumps the factors of a module made by drift; the first one is as new, and
    /// without f_ub nothing keeps its upper bound wide while its critic, starting from
    /// nothing, lags its quickly learning policy — the lag the factor exists for.
    #[serde(default)]
    pub first_module_is_new: bool,
    /// Consecutive drift checks of the active module, each on its own step's new frames,
    /// that must find drift before a module is created. 1 is the paper's rule as it reads;
    /// more is chosen where the critic's readings are noisy: one check's two critics disagree
    /// by more than the critic's predicted uncertainty every few checks within one task at
    /// some rates, since the live critic's output moves by a few tenths between checks while
    /// it trains and the anchor's frozen one does not, and the uncertainty on some frames is
    /// a few hundredths. A task switch keeps the anchor above the bound on the checks after
    /// it, so each further check costs one activation period of delay and nothing of the old
    /// skill: creation puts the source back to its anchor. Measured (RESULTS.md, "The drift
    /// check"): at the paper's critic rate and 2,400 timesteps a task, one check made two
    /// modules inside the first task and two checks none; at the main job's 600 two checks
    /// scored lower. The paper profile asks for two, the quick profile one.
    #[serde(default = "paper_drift_checks")]
    pub drift_checks_to_create: usize,
    /// What drift on a frozen module does. The paper's creation rule names no exception
    /// ([`FrozenDrift::Create`], what a config written before this existed read); see
    /// [`FrozenDrift::Reselect`] for why it is a choice.
    #[serde(default)]
    pub frozen_drift: FrozenDrift,
    /// Whether the critics of the modules not active learn too. The paper trains the active
    /// module's critic alone ([`InactiveCritics::Idle`], what a config written before this
    /// existed read); see [`InactiveCritics::Learn`] for why it is a choice.
    #[serde(default)]
    pub inactive_critics: InactiveCritics,
    /// Which state a creation puts its source back to before freezing it. The paper's is its
    /// anchor's ([`CreationReset::Anchor`], what a config written before this existed read);
    /// see [`CreationReset::LastPassedCheck`] for why it is a choice.
    #[serde(default)]
    pub creation_reset: CreationReset,
}

/// The state a creation puts its source module back to, policy and critic, before freezing
/// its policy.
///
/// The paper resets to "their states at the last time the anchor was updated, which is
/// effectively our last known good state". The anchor moves only when the live critic beats
/// the anchor's score by more than the critic's uncertainty, which late in a task, once the
/// critic has caught up with its policy, is rare: over the committed runs the state a
/// creation froze was 40 to 1,400 timesteps older than the creation (a median of a third of
/// a task at the main job's length), and on one seed at 2,400 timesteps a task it threw away
/// everything the module learned of bottle to sink after timestep 1,120, 0.44 out of
/// distribution at the task's end and 0.00 frozen (RESULTS.md, "Four times the updates").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CreationReset {
    /// The paper's rule: the source goes back to its anchor.
    #[default]
    Anchor,
    /// Chosen: the source goes back to its state at its last drift check that found no
    /// drift (the check's anchor score inside the band, or below it, moving the anchor),
    /// or to its anchor where no check of it has passed since it was made. That is the
    /// latest state the same test that creates modules called good: a creation needs
    /// [`SanerConfig::drift_checks_to_create`] failed checks in a row, so the state kept is
    /// one activation period before the first of them, and the drift it missed is at most
    /// that period's training. Each passing check keeps one copy of the module's policy and
    /// critic, which the skill library stores. Measured (RESULTS.md, "The state a creation
    /// freezes"): the state kept was 40 to 360 timesteps older than the creation (40 at 8 of
    /// the main job's 10) where the anchor's was 40 to 1,400, mostly the state at a task
    /// switch or one period after it; SANER's R_final fell at the main job's length (0.18 ±
    /// 0.02 against 0.26 ± 0.04: the anchor's older states generalised better on two seeds)
    /// and hardly moved at 2,400 timesteps a task (0.16 ± 0.03 against 0.14 ± 0.06), where
    /// seed 9 lost bottle to sink (0.44 to 0.00) from the state 40 timesteps after the switch
    /// as it did from the anchor's: one period of the next task's training is enough to lose
    /// it.
    LastPassedCheck,
}

crate::named_choice::named_choice!(CreationReset, "creation-reset rule", {
    Anchor => "anchor",
    LastPassedCheck => "last-passed-check",
});

/// Replay frames per new frame in an inactive critic's batch (chosen; see
/// [`InactiveCritics::Learn`]).
pub const INACTIVE_CRITIC_REPLAY_RATIO: usize = 1;

/// Whether the critics of inactive modules train.
///
/// A module's critic is what the ensemble asks, at every activation and every evaluation
/// episode, how well that module will do on the frames in front of the robot. Trained only
/// while its module is active, a critic meets only the frames of the tasks it was active on,
/// and on those its policy did well, so it predicts a high score on any frame: on a later
/// task the first module, frozen, outbid the module learning that task at 11 to 29 of the
/// main job's 60 activations (in which no policy trains), and at the end the modules of the
/// first task ran 99 of the 108 final evaluation episodes over its three seeds, on every task
/// (RESULTS.md, "Critics that learn while inactive").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InactiveCritics {
    /// The paper's rule: only the active module's critic trains.
    #[default]
    Idle,
    /// Chosen: every step, each inactive module's critic also trains, on the step's new
    /// frames and [`INACTIVE_CRITIC_REPLAY_RATIO`] of its own replay frames each, towards
    /// its own policy's target score. Its policy does not train: an inactive policy is fixed,
    /// so its critic's targets are too, and the critic only has to learn the new frames
    /// without forgetting its own (half of each batch); one replay frame per new frame
    /// rather than the active critic's six keeps the cost per inactive module about a third
    /// of the active critic's step. The demonstrations are labelled, so the true score of
    /// every module on them is known at no cost but the forward pass.
    Learn,
}

crate::named_choice::named_choice!(InactiveCritics, "inactive-critics rule", {
    Idle => "idle",
    Learn => "learn",
});

/// What a drift check that finds drift on a frozen module does.
///
/// A frozen module's policy no longer trains; its critic trains only while the module is
/// active. So on a later task its critic, which has met that task's frames only through the
/// few exchanged samples it never trains on while inactive, still expects its skill to work
/// there, and once the learning module's activation bonus has faded the frozen module wins
/// activations; while active its critic learns the truth and its score falls under its
/// anchor's. The paper's rule then copies it: the copy starts the task again from the old
/// skill and the module that was learning the task is passed over (RESULTS.md, "A frozen
/// module's drift": at 2,400 timesteps a task four to six of each seed's six or seven
/// modules created came from frozen ones, each restarting the second task).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrozenDrift {
    /// The paper's rule as it reads: drift on any active module creates a copy of it.
    #[default]
    Create,
    /// Chosen: drift on a frozen module creates nothing (logged as a refused creation) and
    /// the activation on the same step picks again among all modules, the frozen one with
    /// the critic it trained while active.
    /// Creation exists so that a learning policy's skill is kept before the new task
    /// overwrites it; a frozen policy cannot be overwritten, so a copy of it keeps nothing the
    /// ensemble does not have. A new task still makes a module, from the module that learns
    /// it, as soon as that one is active and its own check finds the drift.
    Reselect,
}

crate::named_choice::named_choice!(FrozenDrift, "frozen-drift rule", {
    Create => "create",
    Reselect => "reselect",
});

/// The paper's rule: one drift check creates a module. What a config, library or results
/// file written before [`SanerConfig::drift_checks_to_create`] existed ran.
pub fn paper_drift_checks() -> usize {
    1
}

impl Default for SanerConfig {
    fn default() -> Self {
        Self {
            policy_weights: AbipLossWeights::SANER,
            critic_weights: CriticLossWeights::SANER,
            policy_learning_rate: 3e-4,
            critic_learning_rate: 1e-4,
            batch: 4,
            replay_ratio: 6,
            replay_frames: 625,
            activation_every: 150,
            critic_passes: 5,
            activation_scale: 1.0,
            lower_bound_scale: 1.0,
            upper_bound_scale: 2.0,
            source_bump: FactorBump {
                activation: 0.0,
                upper_bound: 100.0,
            },
            new_bump: FactorBump {
                activation: 100.0,
                upper_bound: 5.0,
            },
            activation_decay: 0.99,
            upper_bound_decay: 0.995,
            exchange_probability: 0.1,
            exchange_samples: 4,
            max_modules: 8,
            copy_replay_on_create: true,
            first_module_is_new: true,
            drift_checks_to_create: paper_drift_checks(),
            frozen_drift: FrozenDrift::Create,
            inactive_critics: InactiveCritics::Idle,
            creation_reset: CreationReset::Anchor,
        }
    }
}

/// The multiplicative uncertainty factors `f` of `u' = (1 + f) u`.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct UncertaintyFactors {
    pub activation: f32,
    pub upper_bound: f32,
}

/// A module's policy and critic as they were at one timestep: its anchor (the state at the
/// anchor's last update) or its last passed drift check ([`CreationReset::LastPassedCheck`]).
#[derive(Debug, Clone)]
pub struct KeptState {
    pub policy: Abip,
    pub critic: Critic,
    /// The timestep of that state.
    pub timestep: u64,
}

/// One skill module: an ABIP policy, its critic, its anchor and its replay.
#[derive(Debug)]
pub struct SanerModule {
    pub policy: PolicyTrainer,
    pub critic: CriticTrainer,
    pub anchor: KeptState,
    /// Its state at its last drift check that found no drift, kept only under
    /// [`CreationReset::LastPassedCheck`].
    pub last_passed: Option<KeptState>,
    /// A frozen policy no longer trains; its critic still does while it is active.
    pub frozen: bool,
    pub factors: UncertaintyFactors,
    pub replay: Reservoir<FrameRef>,
    pub created_at: u64,
    /// The module it was copied from.
    pub source: Option<usize>,
    /// Timesteps trained while active.
    pub active_timesteps: u64,
}

impl SanerModule {
    fn fresh(config: &SanerConfig, policy: Abip, critic: Critic) -> Self {
        let anchor = KeptState {
            policy: policy.clone(),
            critic: critic.clone(),
            timestep: 0,
        };
        let weights = policy.variant().weights(config.policy_weights);
        Self {
            policy: PolicyTrainer {
                model: policy,
                optimiser: crate::model::adam().init(),
                learning_rate: config.policy_learning_rate,
                weights,
                mrp_locality_ramp: None,
                steps: 0,
                average: None,
            },
            critic: CriticTrainer {
                model: critic,
                optimiser: crate::model::adam().init(),
                learning_rate: config.critic_learning_rate,
                weights: config.critic_weights,
                steps: 0,
            },
            anchor,
            last_passed: None,
            frozen: false,
            factors: UncertaintyFactors::default(),
            replay: Reservoir::new(config.replay_frames),
            created_at: 0,
            source: None,
            active_timesteps: 0,
        }
    }

    /// Its policy and critic as they are now, kept as the state at `timestep`.
    fn state_now(&self, timestep: u64) -> KeptState {
        KeptState {
            policy: self.policy.model.clone(),
            critic: self.critic.model.clone(),
            timestep,
        }
    }

    /// A copy that goes on learning: the current weights and optimiser states, an anchor at
    /// those current weights (as SANE's `duplicate` sets `new.prototype := src`), and (if asked)
    /// the replay frames.
    fn duplicate(&self, config: &SanerConfig, source: usize, timestep: u64) -> Self {
        Self {
            policy: PolicyTrainer {
                model: self.policy.model.clone(),
                optimiser: self.policy.optimiser.clone(),
                learning_rate: self.policy.learning_rate,
                weights: self.policy.weights,
                mrp_locality_ramp: self.policy.mrp_locality_ramp,
                steps: self.policy.steps,
                average: self.policy.average.clone(),
            },
            critic: CriticTrainer {
                model: self.critic.model.clone(),
                optimiser: self.critic.optimiser.clone(),
                learning_rate: self.critic.learning_rate,
                weights: self.critic.weights,
                steps: self.critic.steps,
            },
            anchor: self.state_now(timestep),
            last_passed: None,
            frozen: false,
            factors: UncertaintyFactors::default(),
            replay: if config.copy_replay_on_create {
                self.replay.clone()
            } else {
                Reservoir::new(config.replay_frames)
            },
            created_at: timestep,
            source: Some(source),
            active_timesteps: 0,
        }
    }
}

/// Where the schedule stands.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct SanerState {
    pub timesteps: u64,
    /// The module being trained, once the first step has run.
    pub active: Option<usize>,
    /// Timestep at which the next activation happens.
    pub next_activation: u64,
    /// Timesteps the active module has trained in this activation period.
    pub period_timesteps: u64,
    /// The module chosen for the current evaluation episode.
    pub episode_module: Option<usize>,
    /// Consecutive drift checks of the active module that found drift, with no creation yet.
    #[serde(default)]
    pub drift_streak: usize,
}

/// SANER (the paper's section 3): an ensemble of ABIP modules that picks, anchors, creates and
/// freezes modules by itself.
///
/// Every [`SanerConfig::activation_every`] timesteps:
/// 1. the active module's factors decay by γ^n for the n timesteps it trained;
/// 2. drift check on it, on the step's new frames: v and |u| from its critic, v_anchor from
///    its anchor's critic, each averaged over 5 passes of every frame (chosen: the paper
///    averages 5 passes of one observation, and one observation's critic output decides
///    between creating a module and not; the batch's 4 make that decision on 20 clouds).
///    v_anchor < v - |u|: the anchor moves to the
///    module's current state. v_anchor > v + 2 (1 + f_ub) |u| (the anchor expected better
///    than the module now manages even allowing for its uncertainty) on
///    [`SanerConfig::drift_checks_to_create`] consecutive checks of it: a copy of the module
///    goes on learning as a new module (f_act += 100, f_ub += 5) and the module itself goes
///    back to its anchor, policy and critic, with its policy frozen (f_ub += 100, so it does
///    not fire again at once); with [`CreationReset::LastPassedCheck`] back to its state at
///    its last check that found no drift instead ([`SanerConfig::creation_reset`]).
///    Inferred: the paper says the clone's source is reset and frozen only implicitly
///    ("once a module is cloned, we reset both ... Furthermore, we freeze the policy");
///    resetting the source keeps the old skill as it was last known to work, while
///    the copy adapts to the new one.
///    Drift on a frozen module does the same, or with [`FrozenDrift::Reselect`] nothing but
///    end the period ([`SanerConfig::frozen_drift`]).
/// 3. activation, on the same frames (fresh clouds of them): every module's critic, averaged
///    over 5 passes of each, gives `v + k_act (1 + f_act) |u|`; the highest wins.
/// 4. with probability 0.1, the winner swaps a few replay frames with each other module.
///
/// Each step trains the active module: its policy (unless frozen) on the new frames only,
/// with SANER's loss weights; its critic on the new frames plus 6 replay frames each, towards
/// the target score of the (just updated) policy's predictions. With
/// [`InactiveCritics::Learn`] every other module's critic then takes a step too, on the new
/// frames and its own replay. The new frames then enter the active module's reservoir.
#[derive(Debug)]
pub struct Saner {
    pub config: SanerConfig,
    pub settings: LearnerSettings,
    pub modules: Vec<SanerModule>,
    pub state: SanerState,
    pub networks: Networks,
    device: Device,
}

/// What a drift check decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum DriftDecision {
    /// The module did better than its anchor expected: the anchor moves to it.
    MoveAnchor,
    /// Drift, on enough consecutive checks: a module is created.
    Create,
    /// Neither, or drift not yet on enough checks.
    Keep,
}

/// The drift check's rule on the anchor's score against the band `[lower, upper]`: below it
/// the anchor moves, above it on `checks_to_create` consecutive checks (`streak` before this
/// one) a module is created. Returns the decision and this check's streak (0 where it found
/// no drift).
pub(crate) fn drift_decision(
    anchor_score: f32,
    lower: f32,
    upper: f32,
    streak: usize,
    checks_to_create: usize,
) -> (DriftDecision, usize) {
    if anchor_score < lower {
        (DriftDecision::MoveAnchor, 0)
    } else if anchor_score > upper {
        let streak = streak + 1;
        if streak >= checks_to_create.max(1) {
            (DriftDecision::Create, streak)
        } else {
            (DriftDecision::Keep, streak)
        }
    } else {
        (DriftDecision::Keep, 0)
    }
}

/// One step of `module`'s critic on every frame of `prepared`, towards the target score of
/// its policy's predictions as the policy is now.
fn critic_step(
    module: &mut SanerModule,
    prepared: &PreparedFrames,
    settings: &LearnerSettings,
    seed: u64,
    device: &Device,
) -> Result<CriticStepLosses, LearnError> {
    let batch = prepared.batch(0..prepared.len(), &settings.plan, seed, device)?;
    let inference = batch.inner();
    let prediction = module.policy.model.valid().forward(&inference.input);
    let target = target_score(&prediction, &inference.target).autodiff();
    Ok(module
        .critic
        .step(&batch.input.action, batch.input.gripper.clone(), target))
}

/// The mean score and mean |uncertainty| over a batch of passes.
fn mean_score(critic: &Critic, cloud: &CloudBatch, gripper: &Tensor<2>) -> Result<(f32, f32), LearnError> {
    let out = critic.forward(cloud, gripper.clone());
    let read = |t: Tensor<2>| -> Result<f32, LearnError> {
        let v: Vec<f32> = t
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .map_err(|e| crate::model::BatchError::Readback(format!("{e:?}")))?;
        Ok(v.iter().sum::<f32>() / v.len().max(1) as f32)
    };
    Ok((read(out.score)?, read(out.uncertainty.abs())?))
}

impl Saner {
    /// A learner with no module yet; the first training step creates one from `make_policy` and
    /// `make_critic` (on `device`, an autodiff device).
    pub fn new(config: SanerConfig, settings: LearnerSettings, networks: Networks, device: &Device) -> Self {
        Self {
            config,
            settings,
            modules: Vec::new(),
            state: SanerState::default(),
            networks,
            device: device.clone(),
        }
    }

    /// A learner restored from its parts (the skill library's load).
    pub fn from_parts(
        config: SanerConfig,
        settings: LearnerSettings,
        modules: Vec<SanerModule>,
        state: SanerState,
        networks: Networks,
        device: &Device,
    ) -> Self {
        Self {
            config,
            settings,
            modules,
            state,
            networks,
            device: device.clone(),
        }
    }

    /// A fresh module as the first training step makes it (also the template a load fills).
    pub fn fresh_module(&self) -> SanerModule {
        SanerModule::fresh(
            &self.config,
            self.networks.policy(&self.device),
            self.networks.critic(&self.device),
        )
    }

    /// The critic's input for [`SanerConfig::critic_passes`] independent clouds of each of
    /// `observations` (context, current): each cloud with its own grid-pool picks,
    /// augmentation draws and FPS start, on the inference device.
    fn passes(
        &self,
        observations: &[(&Observation, &Observation)],
        rng: &mut Rng,
    ) -> Result<(CloudBatch, Tensor<2>), LearnError> {
        let passes = self.config.critic_passes.max(1);
        let jobs: Vec<(&Observation, &Observation)> = observations
            .iter()
            .flat_map(|&o| std::iter::repeat_n(o, passes))
            .collect();
        if jobs.is_empty() {
            return Err(LearnError::NoFrames);
        }
        // One seed per cloud, drawn in order, so the clouds pipeline in parallel and still
        // come out the same on every run.
        let seeds: Vec<u64> = jobs.iter().map(|_| rng.next_u64()).collect();
        let clouds = jobs
            .par_iter()
            .zip(seeds)
            .map(|(&(context, current), seed)| {
                self.settings
                    .pipeline
                    .observation_clouds(context, current, &mut Rng::seed_from_u64(seed))
                    .map_err(crate::model::BatchError::from)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let action: Vec<_> = clouds.iter().map(|c| &c.action).collect();
        let device = self.device.clone().inner();
        let cloud = CloudBatch::new(&action, &self.settings.plan, rng.next_u64(), &device)
            .map_err(crate::model::BatchError::from)?;
        let grippers: Vec<f32> = jobs.iter().map(|(_, current)| current.gripper).collect();
        let gripper = Tensor::<2>::from_data(TensorData::new(grippers, [jobs.len(), 1]), &device);
        Ok((cloud, gripper))
    }

    /// Every module's activation score on one observation.
    pub fn scores(
        &self,
        context: &Observation,
        current: &Observation,
        rng: &mut Rng,
    ) -> Result<Vec<ModuleScore>, LearnError> {
        self.scores_over(&[(context, current)], rng)
    }

    /// Every module's activation score averaged over `observations` (context, current).
    pub fn scores_over(
        &self,
        observations: &[(&Observation, &Observation)],
        rng: &mut Rng,
    ) -> Result<Vec<ModuleScore>, LearnError> {
        let (cloud, gripper) = self.passes(observations, rng)?;
        self.modules
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let (score, uncertainty) = mean_score(&m.critic.model.valid(), &cloud, &gripper)?;
                let factors = self.decayed_factors(i);
                Ok(ModuleScore {
                    module: i,
                    score,
                    uncertainty,
                    activation: score
                        + self.config.activation_scale * (1.0 + factors.activation) * uncertainty,
                    factors,
                })
            })
            .collect()
    }

    /// Module `i`'s factors with the decay it is owed for the activation period in progress
    /// (applied for good when the period ends): a module created in a task's last period must
    /// not carry its whole new-module bonus into the next evaluation.
    pub fn decayed_factors(&self, i: usize) -> UncertaintyFactors {
        let Some(m) = self.modules.get(i) else {
            return UncertaintyFactors::default();
        };
        if self.state.active != Some(i) {
            return m.factors;
        }
        let n = self.state.period_timesteps as f32;
        UncertaintyFactors {
            activation: m.factors.activation * self.config.activation_decay.powf(n),
            upper_bound: m.factors.upper_bound * self.config.upper_bound_decay.powf(n),
        }
    }

    /// Check a restored state against its modules (a library file is outside data).
    pub fn validate(&self) -> Result<(), LearnError> {
        let n = self.modules.len();
        for (what, index) in [
            ("active", self.state.active),
            ("episode", self.state.episode_module),
        ] {
            if let Some(i) = index
                && i >= n
            {
                return Err(LearnError::BadState(format!("the {what} module is {i} of {n}")));
            }
        }
        for (i, m) in self.modules.iter().enumerate() {
            if m.source.is_some_and(|s| s >= n) {
                return Err(LearnError::BadState(format!(
                    "module {i}'s source is past the {n} modules"
                )));
            }
            let f = m.factors;
            if !(f.activation.is_finite() && f.upper_bound.is_finite()) {
                return Err(LearnError::BadState(format!(
                    "module {i}'s factors are not finite"
                )));
            }
        }
        Ok(())
    }

    /// The module an episode runs: the highest predicted score v (see
    /// [`ContinualLearner::begin_episode`] for why not the activation).
    pub fn episode_choice(scores: &[ModuleScore]) -> usize {
        scores
            .iter()
            .max_by(|a, b| a.score.total_cmp(&b.score))
            .map_or(0, |s| s.module)
    }

    /// The module training activates: the highest `v + k_act (1 + f_act) |u|`.
    pub fn activation_choice(scores: &[ModuleScore]) -> usize {
        scores
            .iter()
            .max_by(|a, b| a.activation.total_cmp(&b.activation))
            .map_or(0, |s| s.module)
    }

    /// End of an activation period for `active`: decay its factors, then check for drift on
    /// `frames` (the step's new frames, every one in the critic's passes). Returns the check
    /// and, when it moved the anchor or created a module, that event.
    fn end_period(
        &mut self,
        active: usize,
        store: &DemoStore,
        frames: &[FrameRef],
        rng: &mut Rng,
    ) -> Result<Vec<LearnEvent>, LearnError> {
        let timestep = self.state.timesteps;
        self.modules[active].factors = self.decayed_factors(active);
        self.state.period_timesteps = 0;
        let transitions = store.transitions(frames)?;
        let observations: Vec<_> = transitions.iter().map(|t| (t.context, t.current)).collect();
        let (cloud, gripper) = self.passes(&observations, rng)?;
        let module = &self.modules[active];
        let (v, u) = mean_score(&module.critic.model.valid(), &cloud, &gripper)?;
        let (v_anchor, _) = mean_score(&module.anchor.critic.valid(), &cloud, &gripper)?;
        let lower = v - self.config.lower_bound_scale * u;
        let upper = v + self.config.upper_bound_scale * (1.0 + module.factors.upper_bound) * u;
        let (decision, streak) = drift_decision(
            v_anchor,
            lower,
            upper,
            self.state.drift_streak,
            self.config.drift_checks_to_create,
        );
        self.state.drift_streak = if decision == DriftDecision::Create {
            0
        } else {
            streak
        };
        let mut events = vec![LearnEvent::DriftChecked {
            timestep,
            module: active,
            frames: frames.len(),
            score: v,
            uncertainty: u,
            anchor_score: v_anchor,
            lower,
            upper,
            upper_bound_factor: module.factors.upper_bound,
            drift_streak: streak,
        }];
        let frozen = module.frozen;
        if streak == 0 && self.config.creation_reset == CreationReset::LastPassedCheck {
            let m = &mut self.modules[active];
            m.last_passed = Some(m.state_now(timestep));
        }
        if decision == DriftDecision::MoveAnchor {
            let m = &mut self.modules[active];
            m.anchor = m.state_now(timestep);
            events.push(LearnEvent::AnchorUpdated {
                timestep,
                module: active,
                score: v,
                anchor_score: v_anchor,
            });
        } else if decision == DriftDecision::Create {
            let refusal = if frozen && self.config.frozen_drift == FrozenDrift::Reselect {
                Some(CreationRefusal::FrozenModule)
            } else if self.modules.len() >= self.config.max_modules {
                Some(CreationRefusal::EnsembleFull)
            } else {
                None
            };
            if let Some(reason) = refusal {
                events.push(LearnEvent::CreationRefused {
                    timestep,
                    module: active,
                    reason,
                });
                return Ok(events);
            }
            let mut new = self.modules[active].duplicate(&self.config, active, timestep);
            new.factors.activation += self.config.new_bump.activation;
            new.factors.upper_bound += self.config.new_bump.upper_bound;
            // The source's Adam moments are kept: its policy is frozen and never steps again,
            // and its critic's moments re-adapt within a few steps of its next activation.
            let source = &mut self.modules[active];
            let kept = match (self.config.creation_reset, source.last_passed.take()) {
                (CreationReset::LastPassedCheck, Some(passed)) => passed,
                _ => source.anchor.clone(),
            };
            source.policy.model = kept.policy;
            source.critic.model = kept.critic;
            source.frozen = true;
            source.factors.activation += self.config.source_bump.activation;
            source.factors.upper_bound += self.config.source_bump.upper_bound;
            self.modules.push(new);
            events.push(LearnEvent::Created {
                timestep,
                source: active,
                module: self.modules.len() - 1,
                score: v,
                anchor_score: v_anchor,
                frozen_state: Some(kept.timestep),
            });
        }
        Ok(events)
    }

    /// The activation at a period boundary, with its sample exchange.
    fn activate(
        &mut self,
        store: &DemoStore,
        frames: &[FrameRef],
        rng: &mut Rng,
        events: &mut Vec<LearnEvent>,
    ) -> Result<usize, LearnError> {
        let transitions = store.transitions(frames)?;
        let observations: Vec<_> = transitions.iter().map(|t| (t.context, t.current)).collect();
        let scores = self.scores_over(&observations, rng)?;
        let active = Self::activation_choice(&scores);
        events.push(LearnEvent::Activated {
            timestep: self.state.timesteps,
            module: active,
            scores,
        });
        if self.modules.len() > 1 && rng.next_f32() < self.config.exchange_probability {
            let mut samples = 0;
            let (count, n) = (self.config.exchange_samples, self.modules.len());
            for other in (0..n).filter(|&o| o != active) {
                let (a, b) = if active < other {
                    let (lo, hi) = self.modules.split_at_mut(other);
                    (&mut lo[active].replay, &mut hi[0].replay)
                } else {
                    let (lo, hi) = self.modules.split_at_mut(active);
                    (&mut hi[0].replay, &mut lo[other].replay)
                };
                samples += Reservoir::exchange(a, b, count, rng);
            }
            events.push(LearnEvent::Exchanged {
                timestep: self.state.timesteps,
                module: active,
                samples,
            });
        }
        if self.state.active != Some(active) {
            // A streak is one module's: another module's checks start their own.
            self.state.drift_streak = 0;
        }
        self.state.active = Some(active);
        self.state.next_activation = self.state.timesteps + self.config.activation_every.max(1);
        self.state.period_timesteps = 0;
        Ok(active)
    }
}

impl ContinualLearner for Saner {
    fn method(&self) -> Method {
        Method::Saner
    }

    fn state(&self) -> super::LearnerRef<'_> {
        super::LearnerRef::Saner(self)
    }

    fn timesteps(&self) -> u64 {
        self.state.timesteps
    }

    fn module_count(&self) -> usize {
        self.modules.len()
    }

    fn modules(&self) -> Vec<super::ModuleView> {
        self.modules
            .iter()
            .map(|m| super::ModuleView {
                frozen: m.frozen,
                source: m.source,
                created_at: m.created_at,
                replay: m.replay.items().copied().collect(),
            })
            .collect()
    }

    fn active_module(&self) -> Option<usize> {
        self.state.active
    }

    fn train(
        &mut self,
        store: &DemoStore,
        new: &[FrameRef],
        rng: &mut Rng,
    ) -> Result<StepReport, LearnError> {
        if new.is_empty() {
            return Err(LearnError::NoFrames);
        }
        let mut events = Vec::new();
        if self.modules.is_empty() {
            let mut module = self.fresh_module();
            if self.config.first_module_is_new {
                module.factors = UncertaintyFactors {
                    activation: self.config.new_bump.activation,
                    upper_bound: self.config.new_bump.upper_bound,
                };
            }
            self.modules.push(module);
        }
        if self.state.active.is_none() || self.state.timesteps >= self.state.next_activation {
            if let Some(active) = self.state.active {
                events.extend(self.end_period(active, store, new, rng)?);
            }
            self.activate(store, new, rng, &mut events)?;
        }
        let active = self.state.active.unwrap_or(0);
        let module = &mut self.modules[active];

        let mut frames = new.to_vec();
        frames.extend(module.replay.sample(new.len() * self.config.replay_ratio, rng));
        let transitions = store.transitions(&frames)?;
        let prepared = PreparedFrames::new(&transitions, &self.settings.pipeline, rng)?;
        let seed = rng.next_u64();
        let policy = if module.frozen {
            None
        } else {
            let batch = prepared.batch(0..new.len(), &self.settings.plan, seed, &self.device)?;
            let losses = module.policy.step(&batch);
            finite("SANER policy", losses.total, self.state.timesteps)?;
            Some(losses)
        };
        let critic = critic_step(module, &prepared, &self.settings, seed ^ 2, &self.device)?;
        finite("SANER critic", critic.total, self.state.timesteps)?;
        if self.config.inactive_critics == InactiveCritics::Learn {
            // Each draws from its own reservoir; the policies stay as they are, so each
            // critic's targets are what its module would score if it acted now.
            for i in (0..self.modules.len()).filter(|&i| i != active) {
                let module = &mut self.modules[i];
                let mut frames = new.to_vec();
                frames.extend(
                    module
                        .replay
                        .sample(new.len() * INACTIVE_CRITIC_REPLAY_RATIO, rng),
                );
                let transitions = store.transitions(&frames)?;
                let prepared = PreparedFrames::new(&transitions, &self.settings.pipeline, rng)?;
                let seed = rng.next_u64();
                let losses = critic_step(module, &prepared, &self.settings, seed, &self.device)?;
                finite("SANER inactive critic", losses.total, self.state.timesteps)?;
            }
        }
        let module = &mut self.modules[active];
        for &frame in new {
            module.replay.offer(frame, rng);
        }
        module.active_timesteps += new.len() as u64;
        self.state.timesteps += new.len() as u64;
        self.state.period_timesteps += new.len() as u64;
        Ok(StepReport {
            timesteps: self.state.timesteps,
            module: active,
            policy,
            critic: Some(critic),
            events,
        })
    }

    /// Every critic once on the episode's first observation. The 5 passes vary the pooling
    /// picks, FPS starts and augmentation as in training: the averaging exists for exactly
    /// that noise, and the critics learned their scores under it.
    ///
    /// The module with the highest predicted score v acts. Chosen: the paper says only that
    /// every critic runs for each episode. Training's activation adds `k_act (1 + f_act) |u|`
    /// so that an uncertain, newly created module gets trained; an episode is not training,
    /// and with that bonus a module created moments before would act on every task because it
    /// is new, not because its critic expects it to do well.
    fn begin_episode(
        &mut self,
        context: &Observation,
        rng: &mut Rng,
    ) -> Result<(usize, Vec<ModuleScore>), LearnError> {
        if self.modules.is_empty() {
            return Err(LearnError::Untrained);
        }
        let scores = self.scores(context, context, rng)?;
        let module = Self::episode_choice(&scores);
        self.state.episode_module = Some(module);
        Ok((module, scores))
    }

    fn act(
        &self,
        context: &Observation,
        current: &Observation,
        rng: &mut Rng,
    ) -> Result<LearnerDecision, LearnError> {
        let module = self
            .state
            .episode_module
            .or(self.state.active)
            .ok_or(LearnError::Untrained)?;
        let policy = &self
            .modules
            .get(module)
            .ok_or(LearnError::Untrained)?
            .policy
            .model;
        let device = self.device.clone().inner();
        let decision = act_with(&policy.valid(), &self.settings, context, current, rng, &device)?;
        Ok(LearnerDecision {
            decision,
            module,
            scores: Vec::new(),
        })
    }
}
