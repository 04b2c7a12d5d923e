//! The sizes of a run: the quick profile the main job uses and the paper's, with every
//! learner's configuration derived from them.

use super::MethodChoice;
use crate::robot::kinematics::IkOptions;
use crate::sim::SimConfig;
use clap::ValueEnum;
use saner_shared::cloud::EndEffectorPrism;
use saner_shared::learn::{
    ClearConfig, CreationReset, EwcConfig, FrozenDrift, InactiveCritics, LearnerConfig, LearnerSettings,
    Networks, SanerConfig,
};
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{AbipLossWeights, AbipVariant};
use saner_shared::pipeline::{Augmentation, CloudPipeline, ColourJitter, PrismPose, TargetShift};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The paper's timesteps per task (T).
const PAPER_TASK_TIMESTEPS: u64 = 10_000;

/// The networks' sizes: the paper's, or smaller ones that learn in seconds on a CPU (the
/// supervisor page's live demo).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NetworkSize {
    Paper,
    Small,
}

impl NetworkSize {
    /// A learner's networks of this size, seeded.
    pub fn networks(self, variant: AbipVariant, seed: u64) -> Networks {
        match self {
            Self::Paper => Networks::paper(variant, seed),
            Self::Small => Networks::small(variant, seed),
        }
    }
}

/// The sizes a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProfileName {
    /// The main job's: SANER and CLEAR on the four tasks in about 9 minutes on two CPU cores
    /// (the budget is 20): 600 timesteps per task, 3 cm / 6 cm voxels (a bottle is a few
    /// dozen points, the oven handle a row; at 6 cm the bottle is a handful), 320 px frames, 3
    /// trials per setting, activations every 40 timesteps. It leaves half the budget for
    /// slower machines: the single-task runs that learned more needed far more updates than
    /// the budget holds (RESULTS.md: 1,500 updates of the plain trainer for 0.2 out of
    /// distribution on bottle to sink).
    Quick,
    /// The paper's: 10,000 timesteps per task, 1 cm / 2.5 cm voxels, 640 px, 3 trials.
    Paper,
}

/// Every size of a run, as recorded in its results.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    pub name: ProfileName,
    pub steps_per_task: u64,
    pub trials: usize,
    pub current_voxel: f32,
    pub context_voxel: f32,
    /// Spacing of the end-effector lattice the action stream inserts, m: no finer than the
    /// cloud around it, or the gripper outweighs the scene.
    pub lattice_spacing: f32,
    pub width: usize,
    pub policy_learning_rate: f64,
    pub critic_learning_rate: f64,
    /// The MRP stream's locality cost for every learner, in place of the paper's per-method
    /// value (100 single-task and EWC, 200 CLEAR, 1,200 SANER); `None` keeps the paper's.
    /// Absent in results written before it existed, which kept the paper's.
    #[serde(default)]
    pub mrp_locality: Option<f32>,
    /// Where the end-effector box is cut from the context frame. Absent in results written
    /// before it was a choice, which cut it at the current pose.
    #[serde(default)]
    pub prism_pose: PrismPose,
    /// Every learner's training samples with the scene near the target moved against the
    /// rest (`TargetShift`). Absent in results written before it was a choice, which had
    /// none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_shift: Option<TargetShift>,
    /// Every learner's training samples recoloured (`ColourJitter`). Absent in results
    /// written before it was a choice, which had none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour_jitter: Option<ColourJitter>,
    /// Every learner's training samples with the current gripper pose moved (half-ranges,
    /// m; `Augmentation::gripper_shift`). Absent in results written before it was a choice,
    /// which had none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper_shift: Option<[f32; 3]>,
    /// SANER's consecutive drift checks to create a module
    /// (`SanerConfig::drift_checks_to_create`). Absent in results written before it was a
    /// choice, which made modules on one.
    #[serde(default = "saner_shared::learn::paper_drift_checks")]
    pub drift_checks: usize,
    /// What SANER does on drift of a frozen module (`SanerConfig::frozen_drift`). Absent in
    /// results written before it was a choice, which copied it.
    #[serde(default)]
    pub frozen_drift: FrozenDrift,
    /// Whether SANER's inactive critics learn (`SanerConfig::inactive_critics`). Absent in
    /// results written before it was a choice, whose critics learned only while active.
    #[serde(default)]
    pub inactive_critics: InactiveCritics,
    /// Which state SANER's creation freezes its source at (`SanerConfig::creation_reset`).
    /// Absent in results written before it was a choice, which froze the anchor's.
    #[serde(default)]
    pub creation_reset: CreationReset,
    /// CLEAR's policy acts with a running average of its weights, this its decay
    /// (`ClearConfig::weight_average`). Absent in results written before it was a choice,
    /// which acted with the trained weights.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_average: Option<f32>,
}

impl Profile {
    /// The profile `name` without overrides.
    pub fn named(name: ProfileName) -> Self {
        match name {
            ProfileName::Quick => Self {
                name: ProfileName::Quick,
                steps_per_task: 600,
                trials: 3,
                current_voxel: 0.03,
                context_voxel: 0.06,
                lattice_spacing: 0.04,
                width: 320,
                // A hundred updates per task instead of 2,500: the paper's rate would barely
                // move the policy.
                policy_learning_rate: 1e-3,
                // Ten times the paper's, with the policy's. At the paper's 1e-4 and two checks
                // to create, SANER made no module inside a task at 2,400 timesteps a task,
                // where 1e-3 made four in the first; but at this profile's 600 the slow critic
                // picked modules worse (a frozen one active on later tasks, so no policy
                // learning) and SANER's R_final fell from 0.27 ± 0.11 to 0.08 ± 0.11 over
                // the main job's three seeds (RESULTS.md, "The drift check").
                critic_learning_rate: 1e-3,
                // The paper's per-learner values. An MRP locality of 1e4 makes the MRP follow a
                // moved bottle after 1,500 updates (RESULTS.md, "The MRP follows the object
                // when its locality is 100 times the paper's"), but at this profile's 150 it
                // measured no better (one seed of the main job, Table 1's bottle to sink
                // worse); `--mrp-locality-cost` sets it.
                mrp_locality: None,
                // At the current pose: the context kept by cutting each frame's box at its
                // own pose generalised better alone but did not help SANER (RESULTS.md);
                // `--prism-pose` sets it.
                prism_pose: PrismPose::Current,
                target_shift: None,
                colour_jitter: None,
                gripper_shift: None,
                // One, as the paper's rule reads. Two put every module 80 timesteps after a
                // switch and none inside a task, but left switches unseen and scored R_final
                // 0.20 ± 0.13 against 0.27 ± 0.11 over the main job's three seeds, within
                // their spread (RESULTS.md, "The drift check"); `--drift-checks` sets it.
                drift_checks: 1,
                // No copy of a frozen module: over the main job's three seeds SANER's R_final
                // was 0.26 ± 0.04 against 0.27 ± 0.11 with the copies, its modules 5, 4, 4
                // against 6, 4, 5 and none made from a frozen one (two were); at 2,400
                // timesteps a task the copies were four to six of each seed's six or seven
                // modules created, each restarting the second task, and scores were the same
                // within their spread (RESULTS.md, "A frozen module's drift").
                frozen_drift: FrozenDrift::Reselect,
                // The paper's rule. With every critic learning, over the main job's three
                // seeds the frozen first module won 3 to 7 of the 60 activations against 11
                // to 29 and the final evaluations ran each task's own modules, but SANER's
                // R_final fell on every seed, 0.14 ± 0.02 against 0.26 ± 0.04: the close-oven
                // modules close the unseen ovens less well than the first module's motion
                // does (RESULTS.md, "Critics that learn while inactive").
                inactive_critics: InactiveCritics::Idle,
                // The paper's rule. Freezing at the last passed check instead lowered SANER's
                // R_final over the main job's three seeds, 0.18 ± 0.02 against 0.26 ± 0.04
                // (RESULTS.md, "The state a creation freezes").
                creation_reset: CreationReset::Anchor,
                // The trained weights act, as in the paper; `--weight-average` sets it.
                weight_average: None,
            },
            ProfileName::Paper => Self {
                name: ProfileName::Paper,
                steps_per_task: 10_000,
                trials: 3,
                current_voxel: 0.01,
                context_voxel: 0.025,
                lattice_spacing: 0.02,
                width: 640,
                policy_learning_rate: 3e-4,
                critic_learning_rate: 1e-4,
                mrp_locality: None,
                prism_pose: PrismPose::Current,
                target_shift: None,
                colour_jitter: None,
                gripper_shift: None,
                // Two: at the paper's critic rate and 2,400 timesteps a task, one check made
                // two modules inside the first task and two checks none (RESULTS.md, "The
                // drift check"); the paper's 10,000 hold four times the checks.
                drift_checks: 2,
                // As the quick profile, for the reason that weighs more the longer a task is:
                // each copy of a frozen module restarts the task it drifted on from the old
                // skill and takes a place in the ensemble.
                frozen_drift: FrozenDrift::Reselect,
                // The paper's rule, as the quick profile (which measured the other).
                inactive_critics: InactiveCritics::Idle,
                // The paper's rule; at 2,400 timesteps a task the other was level with it.
                creation_reset: CreationReset::Anchor,
                weight_average: None,
            },
        }
    }

    /// The training augmentation beyond the paper's noise and dropout, as a results table's
    /// header names it: empty when there is none.
    pub fn augmentation_described(&self) -> String {
        let shift = self.target_shift.map(|shift| format!(", {}", shift.described()));
        let jitter = self
            .colour_jitter
            .map(|jitter| format!(", {}", jitter.described()));
        let gripper = self
            .gripper_shift
            .map(|half| format!(", the gripper's pose moved by up to {} m", half[0]));
        let average = self
            .weight_average
            .map(|decay| format!(", CLEAR acting with its weights averaged (decay {decay})"));
        [shift, jitter, gripper, average].into_iter().flatten().collect()
    }

    /// This run's timesteps per task over the paper's.
    fn compression(&self) -> f64 {
        self.steps_per_task as f64 / PAPER_TASK_TIMESTEPS as f64
    }

    pub fn learner_settings(&self) -> LearnerSettings {
        LearnerSettings {
            pipeline: CloudPipeline {
                current_voxel: self.current_voxel,
                context_voxel: self.context_voxel,
                augmentation: Augmentation {
                    target_shift: self.target_shift,
                    colour_jitter: self.colour_jitter,
                    gripper_shift: self.gripper_shift,
                    ..Augmentation::training()
                },
                prism: EndEffectorPrism {
                    insertion_spacing: self.lattice_spacing,
                    ..EndEffectorPrism::default()
                },
                prism_pose: self.prism_pose,
                ..CloudPipeline::default()
            },
            plan: SamplingPlan::default(),
        }
    }

    /// SANER with this profile's learning rates and its clocks set for a shorter task (the
    /// paper's are 10,000 timesteps):
    /// - activations (each with a drift check) every 1.5 % of a task (150 timesteps in the
    ///   paper), but never more often than every 40 timesteps (10 updates), justified per
    ///   update: a drift check compares a critic with its anchor, and a few updates apart that
    ///   difference is noise;
    /// - the factors decay by the paper's amount per activation period (γ^150): they act only
    ///   at activations and drift checks, and exist to give the critic's uncertainty time to
    ///   converge, so what must be kept is how many activations a new module's bonus lasts
    ///   (3: 100 × 0.99^150 a period falls below 1 after 460 timesteps) and how many drift
    ///   checks a source's upper-bound protection lasts (k_s,ub = 100 × 0.995^150 a period:
    ///   6). Where the period is 1.5 % of the task this is also the paper's share of a task;
    ///   where the 40-timestep floor holds, the factors last longer in share of a task than in
    ///   the paper. A per-timestep scaling kept the share instead and measured worse: at 880
    ///   timesteps a task a source's protection lasted two checks, and SANER created six
    ///   modules within the first task (`events.jsonl`, 2026-12-20);
    /// - the chance of a sample exchange per activation raised by as much as activations are
    ///   fewer, so a task sees the paper's expected 6.7 exchanges (0.1 of 66.7 activations).
    pub fn saner_config(&self) -> SanerConfig {
        let c = self.compression().min(1.0);
        let paper = SanerConfig::default();
        let activation_every = ((paper.activation_every as f64 * c).round() as u64).max(40);
        let paper_activations = PAPER_TASK_TIMESTEPS as f64 / paper.activation_every as f64;
        let activations = self.steps_per_task as f64 / activation_every as f64;
        let exchange_probability = (f64::from(paper.exchange_probability) * paper_activations / activations)
            .clamp(f64::from(paper.exchange_probability), 1.0) as f32;
        let per_period = paper.activation_every as f64 / activation_every as f64;
        let per_timestep = |gamma: f32| (f64::from(gamma).powf(per_period)) as f32;
        SanerConfig {
            policy_weights: self.loss_weights(paper.policy_weights),
            policy_learning_rate: self.policy_learning_rate,
            critic_learning_rate: self.critic_learning_rate,
            activation_every,
            activation_decay: per_timestep(paper.activation_decay),
            upper_bound_decay: per_timestep(paper.upper_bound_decay),
            exchange_probability,
            drift_checks_to_create: self.drift_checks,
            frozen_drift: self.frozen_drift,
            inactive_critics: self.inactive_critics,
            creation_reset: self.creation_reset,
            ..paper
        }
    }

    pub fn clear_config(&self) -> ClearConfig {
        let paper = ClearConfig::default();
        ClearConfig {
            learning_rate: self.policy_learning_rate,
            weights: self.loss_weights(paper.weights),
            weight_average: self.weight_average,
            ..paper
        }
    }

    /// The learner `method` names with this profile's configuration for it (`lambda` is EWC's).
    pub fn learner_config(&self, method: MethodChoice, lambda: f32) -> LearnerConfig {
        match method {
            MethodChoice::Saner => LearnerConfig::Saner(self.saner_config()),
            MethodChoice::Clear => LearnerConfig::Clear(self.clear_config()),
            MethodChoice::Ewc => LearnerConfig::Ewc(self.ewc_config(lambda)),
        }
    }

    /// A learner's loss weights (the paper's column for it) with this profile's MRP locality.
    pub fn loss_weights(&self, paper: AbipLossWeights) -> AbipLossWeights {
        AbipLossWeights {
            mrp_locality: self.mrp_locality.unwrap_or(paper.mrp_locality),
            ..paper
        }
    }

    /// EWC with this profile's learning rate; its frames per task (4,000) and before the
    /// penalty (2,000) keep their share of a shorter task, and the quick profile averages 20
    /// batches into the Fisher instead of 100.
    pub fn ewc_config(&self, lambda: f32) -> EwcConfig {
        let c = self.compression().min(1.0);
        let paper = EwcConfig::default();
        EwcConfig {
            learning_rate: self.policy_learning_rate,
            weights: self.loss_weights(paper.weights),
            lambda,
            task_frames: ((paper.task_frames as f64 * c) as usize).max(16),
            min_frames: ((paper.min_frames as f64 * c) as u64).max(4),
            fisher_batches: if self.name == ProfileName::Quick { 20 } else { 100 },
            ..paper
        }
    }

    /// The simulator as the experiments run it. The IK accepts a target it meets within 3 cm
    /// and 0.5 rad (the expert's demonstrations use 1 cm): a learned target a little off the
    /// 5-degree-of-freedom arm's reach is carried out as nearly as the arm can, as the
    /// original system's optimising IK did, instead of ending the episode.
    pub fn sim_config(&self, urdf: Option<PathBuf>) -> SimConfig {
        SimConfig {
            urdf,
            depth_dropout: 0.0,
            width: self.width,
            ik: IkOptions {
                position_tolerance: 0.03,
                angle_tolerance: 0.5,
                ..IkOptions::default()
            },
            safety: crate::robot::safety::SafetyBounds::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `profile` as a results file written before `field` existed reads: saved, the field
    /// taken out, read.
    fn read_without(profile: Profile, field: &str) -> Profile {
        let mut saved = serde_json::to_value(profile).unwrap();
        saved.as_object_mut().unwrap().remove(field);
        serde_json::from_value(saved).unwrap()
    }

    /// Timesteps until `factor`, decaying by `gamma` a timestep, falls below 1.
    fn until_below_one(factor: f64, gamma: f32) -> f64 {
        factor.ln() / -f64::from(gamma).ln()
    }

    /// A SANER rule of the profile: `in_profiles` in both profiles; set to `other`, it reaches
    /// SANER's config; and a results file written before `field` existed reads `older`, in
    /// the profile and in SANER's config.
    fn check_saner_rule<T: PartialEq + std::fmt::Debug + Copy>(
        field: &str,
        [in_profiles, other, older]: [T; 3],
        of_profile: fn(&mut Profile) -> &mut T,
        of_config: fn(&SanerConfig) -> T,
    ) {
        for name in [ProfileName::Quick, ProfileName::Paper] {
            assert_eq!(
                of_config(&Profile::named(name).saner_config()),
                in_profiles,
                "{field}"
            );
        }
        let mut set = Profile::named(ProfileName::Quick);
        *of_profile(&mut set) = other;
        assert_eq!(of_config(&set.saner_config()), other, "{field}");
        let mut read = read_without(set, field);
        assert_eq!(*of_profile(&mut read), older, "{field}");
        assert_eq!(of_config(&read.saner_config()), older, "{field}");
    }

    /// The inactive-critics rule reaches SANER; both profiles train the active critic alone,
    /// and results written before the setting read the same.
    #[test]
    fn the_inactive_critics_rule_reaches_saner_and_older_results_read_the_papers() {
        use InactiveCritics::{Idle, Learn};
        check_saner_rule(
            "inactive_critics",
            [Idle, Learn, Idle],
            |p| &mut p.inactive_critics,
            |c| c.inactive_critics,
        );
    }

    /// The creation-reset rule reaches SANER; both profiles keep the paper's, and results
    /// written before the setting read the same.
    #[test]
    fn the_creation_reset_rule_reaches_saner_and_older_results_read_the_papers() {
        use CreationReset::{Anchor, LastPassedCheck};
        check_saner_rule(
            "creation_reset",
            [Anchor, LastPassedCheck, Anchor],
            |p| &mut p.creation_reset,
            |c| c.creation_reset,
        );
    }

    /// The frozen-drift rule reaches SANER; both profiles reselect, and results written
    /// before the setting read as the paper's rule, which copied frozen modules.
    #[test]
    fn the_frozen_drift_rule_reaches_saner_and_older_results_read_the_papers() {
        use FrozenDrift::{Create, Reselect};
        check_saner_rule(
            "frozen_drift",
            [Reselect, Create, Create],
            |p| &mut p.frozen_drift,
            |c| c.frozen_drift,
        );
    }

    /// A weight average reaches CLEAR, which acts with it, and its results table names it;
    /// both profiles act with the trained weights, as do results written before the setting.
    #[test]
    fn a_weight_average_reaches_clear_and_older_results_read_none() {
        for name in [ProfileName::Quick, ProfileName::Paper] {
            let profile = Profile::named(name);
            assert_eq!(profile.clear_config().weight_average, None);
            assert!(!profile.augmentation_described().contains("averaged"));
        }
        let set = Profile {
            weight_average: Some(0.99),
            ..Profile::named(ProfileName::Quick)
        };
        assert_eq!(set.clear_config().weight_average, Some(0.99));
        let LearnerConfig::Clear(config) = set.learner_config(MethodChoice::Clear, 0.0) else {
            panic!("CLEAR's config")
        };
        assert_eq!(config.weight_average, Some(0.99));
        assert!(
            set.augmentation_described()
                .contains("CLEAR acting with its weights averaged (decay 0.99)"),
            "{}",
            set.augmentation_described()
        );
        assert_eq!(read_without(set, "weight_average").weight_average, None);
    }

    /// `--drift-checks` reaches SANER; the quick profile keeps the paper's one check, the
    /// paper profile two, and results written before the setting read as one.
    #[test]
    fn the_drift_checks_reach_saner_and_older_results_read_one() {
        assert_eq!(
            Profile::named(ProfileName::Quick)
                .saner_config()
                .drift_checks_to_create,
            1
        );
        assert_eq!(
            Profile::named(ProfileName::Paper)
                .saner_config()
                .drift_checks_to_create,
            2
        );
        let set = Profile {
            drift_checks: 3,
            ..Profile::named(ProfileName::Quick)
        };
        assert_eq!(set.saner_config().drift_checks_to_create, 3);
        let read = read_without(Profile::named(ProfileName::Paper), "drift_checks");
        assert_eq!(read.drift_checks, 1);
    }

    /// `--mrp-locality-cost` gives every learner one MRP locality and keeps the rest of each
    /// learner's column; without it both profiles keep the paper's columns whole.
    #[test]
    fn an_mrp_locality_override_reaches_every_learner_and_nothing_else() {
        for name in [ProfileName::Quick, ProfileName::Paper] {
            let paper = Profile::named(name);
            assert_eq!(paper.clear_config().weights, AbipLossWeights::CLEAR);
            assert_eq!(paper.saner_config().policy_weights, AbipLossWeights::SANER);
            assert_eq!(paper.ewc_config(1e4).weights, AbipLossWeights::EWC);
            let set = Profile {
                mrp_locality: Some(1e4),
                ..paper
            };
            for (weights, column) in [
                (set.clear_config().weights, AbipLossWeights::CLEAR),
                (set.saner_config().policy_weights, AbipLossWeights::SANER),
                (set.ewc_config(1e4).weights, AbipLossWeights::EWC),
                (
                    set.loss_weights(AbipLossWeights::SINGLE_TASK),
                    AbipLossWeights::SINGLE_TASK,
                ),
            ] {
                assert_eq!(weights.mrp_locality, 1e4);
                assert_eq!(
                    (weights.actor, weights.action_locality, weights.offset),
                    (column.actor, column.action_locality, column.offset)
                );
            }
        }
    }

    /// `--prism-pose` reaches every learner's pipeline; both profiles cut the box at the
    /// current pose unless told.
    #[test]
    fn a_prism_pose_override_reaches_every_learners_pipeline() {
        for name in [ProfileName::Quick, ProfileName::Paper] {
            let profile = Profile::named(name);
            assert_eq!(profile.learner_settings().pipeline.prism_pose, PrismPose::Current);
            let set = Profile {
                prism_pose: PrismPose::EachFrame,
                ..profile
            };
            assert_eq!(set.learner_settings().pipeline.prism_pose, PrismPose::EachFrame);
        }
    }

    /// A profile's target shift, colour jitter and gripper shift reach every learner's training pipeline
    /// beside the training noise and dropout, and neither profile sets one unless told.
    #[test]
    fn the_profiles_augmentations_reach_every_learners_training_pipeline() {
        for name in [ProfileName::Quick, ProfileName::Paper] {
            let profile = Profile::named(name);
            assert_eq!(
                profile.learner_settings().pipeline.augmentation,
                Augmentation::training()
            );
            let shift = TargetShift::up_to(0.06, 0.15);
            let jitter = ColourJitter::up_to(0.5);
            let set = Profile {
                target_shift: Some(shift),
                colour_jitter: Some(jitter),
                gripper_shift: Some([0.02; 3]),
                ..profile
            };
            let augmentation = set.learner_settings().pipeline.augmentation;
            assert_eq!(augmentation.target_shift, Some(shift));
            assert_eq!(augmentation.colour_jitter, Some(jitter));
            assert_eq!(augmentation.gripper_shift, Some([0.02; 3]));
            assert_eq!(
                Augmentation {
                    target_shift: None,
                    colour_jitter: None,
                    gripper_shift: None,
                    ..augmentation
                },
                Augmentation::training()
            );
            let described = set.augmentation_described();
            assert!(
                described.contains("moved with it")
                    && described.contains("colours jittered")
                    && described.contains("gripper's pose moved"),
                "{described}"
            );
        }
    }

    /// A shorter run keeps the paper's clocks per activation: a new module's activation bonus
    /// and a source's upper-bound factor fade over as many activation periods as in the
    /// paper (at 600 timesteps a task, where the 40-timestep floor holds, and at 4,000, where
    /// the period is the paper's 1.5 % of a task and so is the share), and a task sees as
    /// many sample exchanges.
    #[test]
    fn a_compressed_run_keeps_the_papers_clocks_per_activation() {
        let paper = SanerConfig::default();
        let mut profile = Profile::named(ProfileName::Quick);
        let periods = |config: &SanerConfig, factor: f64, decay: fn(&SanerConfig) -> f32| {
            until_below_one(factor, decay(config)) / config.activation_every as f64
        };
        for steps in [600, 4_000] {
            profile.steps_per_task = steps;
            let config = profile.saner_config();
            for (what, factor, decay) in [
                (
                    "f_act",
                    100.0,
                    (|c: &SanerConfig| c.activation_decay) as fn(&SanerConfig) -> f32,
                ),
                ("f_ub", 100.0, |c: &SanerConfig| c.upper_bound_decay),
            ] {
                let (theirs, ours) = (periods(&paper, factor, decay), periods(&config, factor, decay));
                assert!(
                    (ours / theirs - 1.0).abs() < 1e-3,
                    "{what} at {steps} timesteps a task: {ours} periods against {theirs}"
                );
            }
        }
        profile.steps_per_task = 4_000;
        let config = profile.saner_config();
        assert_eq!(config.activation_every, 60, "1.5 % of 4,000 timesteps");
        profile.steps_per_task = 600;
        let config = profile.saner_config();
        let exchanges = |config: &SanerConfig, steps: u64| {
            f64::from(config.exchange_probability) * steps as f64 / config.activation_every as f64
        };
        let (theirs, ours) = (exchanges(&paper, 10_000), exchanges(&config, 600));
        assert!(
            (ours - theirs).abs() < 0.05,
            "{ours} exchanges a task against {theirs}"
        );
        assert!(
            config.activation_every >= 40,
            "a drift check every {} timesteps",
            config.activation_every
        );
        // The paper's own length keeps the paper's values.
        profile.steps_per_task = 10_000;
        let full = profile.saner_config();
        assert_eq!(
            (
                full.activation_decay,
                full.upper_bound_decay,
                full.activation_every,
                full.exchange_probability
            ),
            (
                paper.activation_decay,
                paper.upper_bound_decay,
                paper.activation_every,
                paper.exchange_probability
            )
        );
    }
}
