//! `saner metrics`: the five continual-learning metrics recomputed from results files.

use crate::experiment::results::read_results;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Clone, Args)]
pub struct MetricsArgs {
    /// A results.json (from `saner experiment sequential`, or written by hand: `tasks` and, per
    /// method, `name` and the lists `single` (R_i), `untrained` (R_{i,∅}), `before`
    /// (R_{i,i-1}), `after` (R_{i,i}) and `last` (R_{i,N}), null where not measured). Repeat
    /// the option for several runs (seeds): each table, then the averages' mean ± spread.
    #[arg(long, value_name = "FILE", required = true)]
    pub from: Vec<PathBuf>,
}

pub fn run(args: &MetricsArgs) -> anyhow::Result<()> {
    let mut runs = Vec::new();
    for path in &args.from {
        let results = read_results(path)?;
        if args.from.len() > 1 {
            println!("{}\n", path.display());
        }
        print!("{}", results.table());
        let scores = results.method_scores();
        if scores
            .iter()
            .any(|(name, _)| saner_shared::metrics::paper::rows(name).is_some())
        {
            print!(
                "\n{}",
                saner_shared::metrics::comparison_table(&results.tasks, &scores)
            );
        }
        runs.push(scores);
        println!();
    }
    if runs.len() > 1 {
        print!("{}", saner_shared::metrics::seeds_table(&runs));
    }
    Ok(())
}
