//! Table 2: the ABIP variants on bottle to sink, out of distribution.

use super::*;
use crate::device::select;
use crate::sim::task::Task;
use crate::store::training::Variant;
use crate::store::write_atomically;
use clap::ValueEnum;

pub fn run(args: &ExperimentSettings) -> anyhow::Result<()> {
    let profile = args.profile;
    let urdf = crate::sim::load_urdf(args.urdf.as_deref())?;
    let device = select(args.device)?.device.autodiff();
    let out = out_dir(args, "ablations")?;
    let mut results = SingleResults {
        format: "saner-ablation-results".to_owned(),
        version: 1,
        profile,
        tasks: Vec::new(),
    };
    for variant in [
        Variant::Full,
        Variant::NoMrpLocality,
        Variant::NoOffsetLocality,
        Variant::SingleStream,
        Variant::NoMrp,
    ] {
        let run = SingleRun {
            profile: &profile,
            common: args,
            urdf: &urdf,
            device: &device,
            out: &out,
            seed: args.seed,
        };
        results.tasks.push(run.run(Task::BottleToSink, variant, true)?);
        write_json(&out.join("results.json"), &results)?;
    }
    let mut md = String::from(
        "# ABIP ablations (the paper's Table 2): bottle to sink, out of distribution\n\n| variant | score |\n| --- | --- |\n",
    );
    for r in &results.tasks {
        let name = r
            .variant
            .to_possible_value()
            .map_or(String::new(), |v| v.get_name().to_owned());
        md.push_str(&format!("| {name} | {} |\n", cell(&r.ood)));
    }
    write_atomically(&out.join("table.md"), md.as_bytes())?;
    println!("\n{md}\nresults: {}", out.display());
    Ok(())
}
