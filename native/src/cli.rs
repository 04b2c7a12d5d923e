//! Command-line definitions and dispatch.

use crate::device::DeviceChoice;
use crate::{
    act_report, bench_cmd, cloud_report, demos_cmd, experiment, library_train, robot_cmd, serve, sim_cmd,
    train, users_cmd,
};
use clap::{Args, Parser, Subcommand, ValueEnum};
use saner_shared::model::AbipVariant;

/// Saner teaches a Hello Robot Stretch kitchen skills from two keyframe demonstrations each,
/// one after another and without a task id, and keeps every earlier skill (SANER: an ensemble
/// of ABIP point-cloud policies, each scored by its own critic).
#[derive(Debug, Parser)]
#[command(name = "saner", version, propagate_version = true)]
pub struct Cli {
    /// Log filter (tracing's env-filter syntax); RUST_LOG overrides it.
    #[arg(long, global = true, default_value = "info")]
    pub log: String,

    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the RGB-D to point-cloud pipeline on a scene and report what each stage kept:
    /// crop, grid pooling, the end-effector prism of both ABIP streams, and A-PointNet's
    /// sampling.
    Cloud(CloudArgs),
    /// Run an ABIP policy on one step of a scene: print the action it takes, its Most
    /// Relevant Point, and where each stream's attention goes. The policy is the one in
    /// --policy, or freshly initialised from --seed (untrained: its action is meaningless,
    /// but the run shows the whole path from frames to action).
    Act(ActArgs),
    /// Teach a skill library its tasks one after another (SANER or CLEAR), from one folder of
    /// demonstrations per task, with no task id. A generation is saved every --save-every
    /// updates, and --resume continues a run exactly where its newest generation stands.
    Train(library_train::TrainArgs),
    /// Train one ABIP policy on one task's demonstrations (single-task, the paper's Table 1
    /// setting): Adam, batch 4, the single-task loss weights. Checkpoints go to --out and a run
    /// continues with --resume; `saner act --policy` runs the result.
    TrainPolicy(train::TrainArgs),
    /// Demonstrations on disk: import the original system's HDF5 demos, list, show, label and
    /// export recordings.
    #[command(subcommand)]
    Demos(demos_cmd::DemosCommand),
    /// The simulated Stretch kitchen (MuJoCo): list the tasks' settings, write the scripted
    /// expert's demonstrations, evaluate a policy with the paper's rubric.
    #[command(subcommand)]
    Sim(sim_cmd::SimCommand),
    /// The paper's experiments in the simulated kitchen (single task, ablations, sequential
    /// tasks with CLEAR, SANER and EWC, EWC's error per λ), each writing a results folder.
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
    /// Run the agent with its supervisor page: the simulated kitchen acts with a skill library
    /// (or first trains a fresh SANER on the expert's demonstrations, live), while the page at
    /// --http shows the cloud, both streams' attention, the modules, training and the episode,
    /// and labels recordings. Prints the URL to open.
    Serve(serve::ServeArgs),
    /// The agent on a Stretch over ROS 2 (the stretch_ros2 driver, or `saner sim serve`):
    /// `--ros2` acts with a skill library, with the supervisor page, as `saner serve` does in
    /// the simulator; `--check` lists the robot's topics, their rates and what is missing.
    Robot(robot_cmd::RobotArgs),
    /// Who may sign in to the supervisor page, and as what: viewer, labeler or operator.
    /// Needed when the page is served beyond loopback (`saner serve --http 0.0.0.0:8443`).
    Users(users_cmd::UsersArgs),
    /// Recompute the five continual-learning metrics from a file of R values and print the
    /// paper-style table.
    Metrics(experiment::MetricsArgs),
    /// Time the learning core on this machine's CPU or GPU (ABIP training step and inference,
    /// SANER and CLEAR updates) on synthetic kitchens of chosen sizes; the last line is JSON.
    Bench(bench_cmd::BenchArgs),
}

/// Where the frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Scene {
    /// An analytically ray-cast kitchen counter (sink, bottle, toaster oven, distractors, the
    /// gripper) seen by the Stretch head camera with its real intrinsics.
    SyntheticKitchen,
}

/// How the stored images are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Orientation {
    /// As the sensor delivers them (640 x 480 landscape).
    Sensor,
    /// Rotated 90 degrees clockwise to upright (480 x 640), as the original system stores
    /// them; the intrinsics stay those of the sensor.
    Portrait,
}

#[derive(Debug, Args)]
pub struct CloudArgs {
    #[arg(long, value_enum, default_value_t = Scene::SyntheticKitchen)]
    pub scene: Scene,

    /// Seed for depth dropout, grid pooling, sampling and augmentation.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,

    #[arg(long, value_enum, default_value_t = Orientation::Portrait)]
    pub orientation: Orientation,

    /// Keep points up to this depth along the optical axis, in metres (the paper: 1).
    #[arg(long, default_value_t = 1.0)]
    pub max_depth: f32,

    /// Grid pooling voxel of the current frame, in metres (the paper: 0.01).
    #[arg(long, default_value_t = 0.01)]
    pub current_voxel: f32,

    /// Grid pooling voxel of the context frame, in metres (the paper: 0.025).
    #[arg(long, default_value_t = 0.025)]
    pub context_voxel: f32,

    /// Apply the training augmentation: smooth additive noise and point dropout.
    #[arg(long)]
    pub augment: bool,

    /// Point dropout probability used with --augment.
    #[arg(long, default_value_t = 0.1, requires = "augment")]
    pub dropout: f32,
}

/// The ABIP variants of the paper's Table 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    Full,
    NoMrpLocality,
    NoOffsetLocality,
    SingleStream,
    NoMrp,
}

pub fn variant_of(variant: Variant) -> AbipVariant {
    match variant {
        Variant::Full => AbipVariant::Full,
        Variant::NoMrpLocality => AbipVariant::NoMrpLocality,
        Variant::NoOffsetLocality => AbipVariant::NoOffsetLocality,
        Variant::SingleStream => AbipVariant::SingleStream,
        Variant::NoMrp => AbipVariant::NoMrp,
    }
}

#[derive(Debug, Args)]
pub struct ActArgs {
    #[arg(long, value_enum, default_value_t = Scene::SyntheticKitchen)]
    pub scene: Scene,

    /// Seed for the scene, the sampling and a fresh policy's weights.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,

    /// Load the policy from this burnpack file (as --save-policy writes it), or from a
    /// `saner train-policy` output folder (its newest checkpoint, with its variant).
    #[arg(long, value_name = "FILE|DIR")]
    pub policy: Option<std::path::PathBuf>,

    /// Write the policy's weights to this file after acting (atomically: the old file stays
    /// whole until the new one is complete).
    #[arg(long, value_name = "FILE")]
    pub save_policy: Option<std::path::PathBuf>,

    /// Which ABIP variant the policy is; it must match the one a --policy file was saved
    /// from (a training folder says which it is).
    #[arg(long, value_enum, default_value_t = Variant::Full)]
    pub variant: Variant,

    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,

    /// How many of each stream's most attended points to list.
    #[arg(long, default_value_t = 5)]
    pub top: usize,
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Cloud(args) => cloud_report::run(&args),
        Command::Act(args) => act_report::run(&args),
        Command::Train(args) => library_train::run(&args),
        Command::TrainPolicy(args) => train::run(&args),
        Command::Demos(command) => demos_cmd::run(&command),
        Command::Sim(command) => sim_cmd::run(&command),
        Command::Experiment(command) => experiment::run(&command),
        Command::Metrics(args) => experiment::metrics(&args),
        Command::Serve(args) => serve::run(&args),
        Command::Robot(args) => robot_cmd::run(&args),
        Command::Users(args) => users_cmd::run(&args),
        Command::Bench(args) => bench_cmd::run(&args),
    }
}
