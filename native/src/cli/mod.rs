//! The command line: one file per subcommand, each owning its flags and a `run` that turns
//! them into the plain settings types of the subsystems beneath (`flags` holds the flag groups
//! several commands share). Nothing outside `cli` imports it.

mod act;
mod bench;
mod cloud;
mod config;
mod demos;
mod experiment;
mod flags;
mod metrics;
mod robot;
mod serve;
mod sim;
mod train;
mod train_policy;
mod users;

pub use config::{Parsed, parse};

use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

/// Saner teaches a Hello Robot Stretch kitchen skills from two keyframe demonstrations each,
/// one after another and without a task id, and keeps every earlier skill (SANER: an ensemble
/// of ABIP point-cloud policies, each scored by its own critic).
#[derive(Debug, Parser)]
#[command(name = "saner", version, propagate_version = true)]
pub struct Cli {
    /// Log filter (tracing's env-filter syntax); RUST_LOG overrides it.
    #[arg(long, global = true, default_value = "info")]
    pub log: String,

    /// The deployment's settings file: the robot's DDS domain, interfaces, namespace and
    /// remappings, the URDF, IK tolerances and safety bounds, the library, the device, the
    /// page's address and users file (`saner config show` prints them). A flag on the command
    /// line wins over the file. Default: saner.toml in the current folder, if there is one.
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Option<PathBuf>,

    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the RGB-D to point-cloud pipeline on a scene and report what each stage kept:
    /// crop, grid pooling, the end-effector prism of both ABIP streams, and A-PointNet's
    /// sampling.
    Cloud(cloud::CloudArgs),
    /// Run an ABIP policy on one step of a scene: print the action it takes, its Most
    /// Relevant Point, and where each stream's attention goes. The policy is the one in
    /// --policy, or freshly initialised from --seed (untrained: its action is meaningless,
    /// but the run shows the whole path from frames to action).
    Act(act::ActArgs),
    /// Teach a skill library its tasks one after another (SANER or CLEAR), from one folder of
    /// demonstrations per task, with no task id. A generation is saved every --save-every
    /// updates, and --resume continues a run exactly where its newest generation stands.
    Train(train::TrainArgs),
    /// Train one ABIP policy on one task's demonstrations (single-task, the paper's Table 1
    /// setting): Adam, batch 4, the single-task loss weights. Checkpoints go to --out and a run
    /// continues with --resume; `saner act --policy` runs the result.
    TrainPolicy(train_policy::TrainArgs),
    /// Demonstrations on disk: import the original system's HDF5 demos, list, show, label and
    /// export recordings.
    #[command(subcommand)]
    Demos(demos::DemosCommand),
    /// The simulated Stretch kitchen (MuJoCo): list the tasks' settings, write the scripted
    /// expert's demonstrations, evaluate a policy with the paper's rubric.
    #[command(subcommand)]
    Sim(sim::SimCommand),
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
    Robot(robot::RobotArgs),
    /// Who may sign in to the supervisor page, and as what: viewer, labeler or operator.
    /// Needed when the page is served beyond loopback (`saner serve --http 0.0.0.0:8443`).
    Users(users::UsersArgs),
    /// Recompute the five continual-learning metrics from a file of R values and print the
    /// paper-style table.
    Metrics(metrics::MetricsArgs),
    /// The deployment's settings file (saner.toml, or --config FILE): `config show` prints
    /// the settings in effect and where each came from.
    #[command(subcommand)]
    Config(config::ConfigCommand),
    /// Time the learning core on this machine's CPU or GPU (ABIP training step and inference,
    /// SANER and CLEAR updates) on synthetic kitchens of chosen sizes; the last line is JSON.
    Bench(bench::BenchArgs),
}

/// Where the frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Scene {
    /// An analytically ray-cast kitchen counter (sink, bottle, toaster oven, distractors, the
    /// gripper) seen by the Stretch head camera with its real intrinsics.
    SyntheticKitchen,
}

pub fn run(parsed: &Parsed) -> anyhow::Result<()> {
    match &parsed.cli.command {
        Command::Cloud(args) => cloud::run(args),
        Command::Act(args) => act::run(args),
        Command::Train(args) => train::run(args),
        Command::TrainPolicy(args) => train_policy::run(args),
        Command::Demos(command) => demos::run(command),
        Command::Sim(command) => sim::run(command),
        Command::Experiment(command) => experiment::run(command),
        Command::Metrics(args) => metrics::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Robot(args) => robot::run(args),
        Command::Users(args) => users::run(args),
        Command::Config(command) => config::run(command, parsed),
        Command::Bench(args) => bench::run(args),
    }
}
