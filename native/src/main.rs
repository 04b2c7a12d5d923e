//! `saner`: the Saner agent's command line.

use clap::Parser;
use saner_native::cli;

fn main() -> anyhow::Result<()> {
    let args = cli::Cli::parse();
    init_logging(&args.log);
    cli::run(args)
}

fn init_logging(filter: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(filter));
    // RustDDS warns about every datagram over 32 kB and every reader it has no locator for
    // yet, dozens a second with a camera; its errors still show.
    let filter = match "rustdds=error".parse() {
        Ok(quiet) if !filter.to_string().contains("rustdds") => filter.add_directive(quiet),
        _ => filter,
    };
    // Colour codes only for a person at a terminal, not in logs that CI or a file keeps.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_writer(std::io::stderr)
        .init();
}
