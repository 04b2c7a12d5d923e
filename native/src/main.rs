//! `saner`: the Saner agent's command line.

mod cli;
mod cloud_report;
#[allow(dead_code)] // Used by `saner train` and the learners; tested here until then.
mod store;

use clap::Parser;

fn main() -> anyhow::Result<()> {
    let args = cli::Cli::parse();
    init_logging(&args.log);
    cli::run(args)
}

fn init_logging(filter: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(filter));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}
