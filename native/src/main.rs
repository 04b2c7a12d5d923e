//! `saner`: the Saner agent's command line.

use saner_native::cli;

fn main() -> anyhow::Result<()> {
    saner_native::allocator::keep_freed_memory();
    let parsed = cli::parse(std::env::args_os().collect())?;
    init_logging(&parsed.cli.log);
    if let Some(file) = &parsed.file {
        let keys: Vec<String> = parsed.applied.iter().map(|k| k.dotted()).collect();
        tracing::info!(
            "settings from {}: {}",
            file.path.display(),
            if keys.is_empty() {
                "none for this command".to_owned()
            } else {
                keys.join(", ")
            }
        );
    }
    cli::run(&parsed)
}

fn init_logging(filter: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(filter));
    // RustDDS warns about every datagram over 32 kB and every reader it has no locator for
    // yet, dozens a second with a camera, and ros2-client tells of every topic it creates;
    // their errors (and ros2-client's warnings) still show. A filter naming them wins.
    let named = filter.to_string();
    let filter = ["rustdds=error", "ros2_client=warn"]
        .into_iter()
        .filter(|d| !named.contains(d.split('=').next().unwrap_or(d)))
        .filter_map(|d| d.parse().ok())
        .fold(filter, |f, d| f.add_directive(d));
    // Colour codes only for a person at a terminal, not in logs that CI or a file keeps.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_writer(std::io::stderr)
        .init();
}
