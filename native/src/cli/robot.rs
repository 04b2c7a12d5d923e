//! `saner robot`: the agent on a Stretch over ROS 2, and the check of what a robot publishes.

use super::flags::BridgeFlags;
use super::serve::ServeArgs;
use crate::agent::Backend;
use clap::Args;

#[derive(Debug, Args)]
#[command(group = clap::ArgGroup::new("mode").required(true).args(["ros2", "check"]))]
pub struct RobotArgs {
    /// Run the agent on the robot: episodes with --library, the page at --http, Stop on the
    /// page or Ctrl-C cancels the motion in progress.
    #[arg(long)]
    pub ros2: bool,

    /// Listen for --seconds and list the robot's topics, their rates, and what is missing or
    /// malformed; exit status 1 when the agent could not run.
    #[arg(long)]
    pub check: bool,

    /// How long --check listens.
    #[arg(long, default_value_t = 3.0, requires = "check")]
    pub seconds: f64,

    #[command(flatten)]
    pub bridge: BridgeFlags,

    #[command(flatten)]
    pub agent: ServeArgs,
}

pub fn run(args: &RobotArgs) -> anyhow::Result<()> {
    if args.check {
        let (report, _listener) = crate::ros2::check::check(&args.agent.dds.config()?, args.seconds)?;
        print!("{}", report.render());
        use std::io::Write;
        let _ = std::io::stdout().flush();
        // Exits with the listener still joined (see `check`).
        std::process::exit(if report.ready() { 0 } else { 1 });
    }
    let mut agent = args.agent.config()?;
    let dds = args.agent.dds.config()?;
    // Connected over ROS 2, the agent always shows its state there.
    agent.ros2_state = Some(dds.clone());
    crate::agent::run(
        &agent,
        &Backend::Ros2 {
            dds,
            bridge: args.bridge.options(),
        },
    )
}
