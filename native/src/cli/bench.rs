//! `saner bench`: what this machine's CPU or GPU does with the learning core, on synthetic
//! kitchens of chosen sizes.

use crate::device::{DeviceChoice, select};
use anyhow::Context;
use clap::Args;
use saner_shared::learn::{Clear, ClearConfig, ContinualLearner, Networks, Saner, SanerConfig, TaskStream};
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{AbipConfig, AbipVariant, PolicyTrainer};
use saner_shared::rng::Rng;
use saner_shared::workload::{kitchen_streams, learner_workload, prepared_frames, training_batch};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Time the learning core on this machine: an ABIP training step and an inference at batch B
/// (the host's sampling inside: FPS, radius queries, padding), and one update of SANER and of
/// CLEAR at the paper's settings (B new frames, 6 replayed per new frame), each at every
/// --points size. Prints a table and, as its last line, the medians as one JSON object.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Where the networks run.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,

    /// Current-frame points per cloud (the context adds an eighth as many, as the paper's 1 cm
    /// and 2.5 cm voxels do); repeat for several sizes. The paper's size is about 6,000.
    #[arg(long = "points", default_values_t = [1500, 6000])]
    pub points: Vec<usize>,

    /// Clouds per ABIP step, and new frames per learner update (the paper: 4).
    #[arg(long, default_value_t = 4)]
    pub batch: usize,

    /// Seconds to spend on each measure (after one warm-up run): at least 5 and at most 30
    /// repetitions are timed, as many as fit.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,

    /// Leave out the SANER and CLEAR updates (the ABIP step alone takes a fraction of the
    /// time).
    #[arg(long)]
    pub no_learners: bool,

    /// Also run this many SANER updates in a row as training runs them (activations every 150
    /// timesteps included) at each size, and report their total time.
    #[arg(long, default_value_t = 0)]
    pub saner_updates: usize,
}

/// Repetitions a measure gets: as many as fit in the budget at the warm-up's pace, 5 to 30.
fn repetitions(first: Duration, budget: f64) -> usize {
    let each = first.as_secs_f64().max(1e-6);
    ((budget / each).floor() as usize).clamp(5, 30)
}

/// Timings of one measure, in milliseconds.
#[derive(Debug, Clone)]
struct Timing {
    samples: Vec<f64>,
}

impl Timing {
    fn median(&self) -> f64 {
        let mut s = self.samples.clone();
        s.sort_by(f64::total_cmp);
        let n = s.len();
        if n == 0 {
            f64::NAN
        } else if n % 2 == 1 {
            s[n / 2]
        } else {
            (s[n / 2 - 1] + s[n / 2]) / 2.0
        }
    }

    fn range(&self) -> (f64, f64) {
        let lo = self.samples.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = self.samples.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    }
}

/// Run `f` once to warm up (kernels compile, buffers grow), then time it repeatedly.
fn measure(budget: f64, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<Timing> {
    let start = Instant::now();
    f()?;
    let reps = repetitions(start.elapsed(), budget);
    let mut samples = Vec::with_capacity(reps);
    for _ in 0..reps {
        let start = Instant::now();
        f()?;
        samples.push(start.elapsed().as_secs_f64() * 1e3);
    }
    Ok(Timing { samples })
}

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    if args.points.iter().any(|&n| n < 64) {
        anyhow::bail!("--points must be at least 64 (a cloud that small says nothing about speed)");
    }
    if args.batch == 0 {
        anyhow::bail!("--batch must be at least 1");
    }
    let selected = select(args.device)?;
    let device = selected.device.clone();
    println!(
        "saner bench on {} ({} thread(s)), batch {}, {} s per measure",
        selected.description,
        rayon::current_num_threads(),
        args.batch,
        args.seconds
    );
    let plan = SamplingPlan::default();
    let mut results: BTreeMap<&'static str, BTreeMap<usize, Timing>> = BTreeMap::new();
    let mut runs: BTreeMap<usize, f64> = BTreeMap::new();
    for &points in &args.points {
        let context = points.div_ceil(8);
        let frames = prepared_frames(
            kitchen_streams(points, context, args.batch, 7)
                .context("building the synthetic kitchen's clouds")?,
        );
        let mut seed = 0u64;

        let inference = device.clone().inner();
        inference.seed(1);
        let policy = AbipConfig::new().init(AbipVariant::Full, &inference);
        let timing = measure(args.seconds, || {
            seed += 1;
            let batch = training_batch(&frames, &plan, seed, &inference)?;
            policy.forward(&batch.input).action().into_data();
            Ok(())
        })?;
        report(&mut results, "abip_infer_ms", points, timing);

        let training = device.clone().inner().autodiff();
        training.seed(1);
        // The single-task trainer's own step, as `saner train-policy` runs it: loss, backward,
        // clipping, Adam, and the losses read back once after the backward is queued.
        let mut trainer = PolicyTrainer::single_task(AbipConfig::new().init(AbipVariant::Full, &training));
        let timing = measure(args.seconds, || {
            seed += 1;
            let batch = training_batch(&frames, &plan, seed, &training)?;
            let total = trainer.step(&batch).total;
            anyhow::ensure!(total.is_finite(), "the loss became {total}");
            Ok(())
        })?;
        report(&mut results, "abip_train_ms", points, timing);

        // One set of synthetic demonstrations for every learner measure at this size.
        let learners = (!args.no_learners || args.saner_updates > 0)
            .then(|| learner_workload(points, 4).context("building the synthetic demonstrations"))
            .transpose()?;
        if let (false, Some((store, ids, settings))) = (args.no_learners, &learners) {
            let settings = *settings;
            let networks = Networks::paper(AbipVariant::Full, 3);
            let mut stream = TaskStream::new(ids.clone(), 1);
            let mut rng = Rng::seed_from_u64(2);
            // No activation inside the timed updates: at the paper's cadence (every 150
            // timesteps) it adds a few per cent, and it would make one sample in 37 an outlier.
            let saner_config = SanerConfig {
                batch: args.batch,
                activation_every: u64::MAX / 2,
                ..SanerConfig::default()
            };
            let mut saner = Saner::new(saner_config, settings, networks.clone(), &training);
            let timing = measure(args.seconds, || {
                let frames = stream.next_batch(store, args.batch)?;
                saner.train(store, &frames, &mut rng)?;
                Ok(())
            })?;
            report(&mut results, "saner_update_ms", points, timing);

            let clear_config = ClearConfig {
                batch: args.batch,
                ..ClearConfig::default()
            };
            let mut clear = Clear::new(clear_config, settings, networks, &training);
            let timing = measure(args.seconds, || {
                let frames = stream.next_batch(store, args.batch)?;
                clear.train(store, &frames, &mut rng)?;
                Ok(())
            })?;
            report(&mut results, "clear_update_ms", points, timing);
        }
        if let (true, Some((store, ids, settings))) = (args.saner_updates > 0, &learners) {
            let settings = *settings;
            let mut stream = TaskStream::new(ids.clone(), 4);
            let mut rng = Rng::seed_from_u64(5);
            let config = SanerConfig {
                batch: args.batch,
                ..SanerConfig::default()
            };
            let mut saner = Saner::new(config, settings, Networks::paper(AbipVariant::Full, 3), &training);
            let start = Instant::now();
            for _ in 0..args.saner_updates {
                let frames = stream.next_batch(store, args.batch)?;
                saner.train(store, &frames, &mut rng)?;
            }
            let seconds = start.elapsed().as_secs_f64();
            println!(
                "{:<16} {points:>7} points  {} updates in {seconds:.1} s ({:.1} ms each, {} module(s))",
                "saner_run",
                args.saner_updates,
                seconds * 1e3 / args.saner_updates as f64,
                saner.module_count()
            );
            runs.insert(points, seconds);
        }
    }
    println!();
    println!(
        "| median, ms | {} |",
        args.points
            .iter()
            .map(|n| format!("{n} points"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    println!("| --- |{}", " --- |".repeat(args.points.len()));
    for (name, per_size) in &results {
        let cells: Vec<String> = args
            .points
            .iter()
            .map(|n| {
                per_size
                    .get(n)
                    .map_or("-".to_owned(), |t| format!("{:.1}", t.median()))
            })
            .collect();
        println!("| {name} | {} |", cells.join(" | "));
    }
    let mut json = serde_json::Map::new();
    json.insert("device".into(), selected.description.clone().into());
    json.insert("batch".into(), args.batch.into());
    for (name, per_size) in &results {
        let medians: serde_json::Map<String, serde_json::Value> = per_size
            .iter()
            .map(|(points, t)| (points.to_string(), ((t.median() * 100.0).round() / 100.0).into()))
            .collect();
        json.insert((*name).into(), medians.into());
    }
    if !runs.is_empty() {
        let per_size: serde_json::Map<String, serde_json::Value> = runs
            .iter()
            .map(|(points, seconds)| {
                (
                    points.to_string(),
                    serde_json::json!({"updates": args.saner_updates, "seconds": (seconds * 100.0).round() / 100.0}),
                )
            })
            .collect();
        json.insert("saner_run".into(), per_size.into());
    }
    println!("{}", serde_json::Value::Object(json));
    Ok(())
}

fn report(
    results: &mut BTreeMap<&'static str, BTreeMap<usize, Timing>>,
    name: &'static str,
    points: usize,
    timing: Timing,
) {
    let (lo, hi) = timing.range();
    println!(
        "{name:<16} {points:>7} points  median {:>10.1} ms  (min {lo:.1}, max {hi:.1}, {} runs)",
        timing.median(),
        timing.samples.len()
    );
    results.entry(name).or_default().insert(points, timing);
}
