//! `saner train-policy`: single-task ABIP training from demonstrations, with checkpoints that
//! survive a crash and a run that can be resumed.
//!
//! The output folder's layout and crash safety are [`crate::store::training`]'s.

use super::flags::{ColourJitterFlags, GripperShiftFlags, TargetShiftFlags};
use crate::device::{DeviceChoice, select};
use crate::experiment::fit::{FitReport, fit_report};
use crate::store::checkpoint::{load_module, load_optimiser};
use crate::store::demonstrations::read_for_training;
use crate::store::training::{
    BURN_ADAM_EPSILON, STATE_FILE, STATE_FORMAT, STATE_VERSION, TrainingState, Variant, checkpoint,
};
use anyhow::{Context, bail};
use burn::prelude::*;
use clap::Args;
use saner_shared::camera::ImageOrientation;
use saner_shared::demo::{DemoReplay, Demonstration, Transition};
use saner_shared::learn::{DemoStore, FrameRef};
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{
    Abip, AbipConfig, AbipLossWeights, AbipVariant, LocalityRamp, PolicyTrainer, StepLosses, TrainingBatch,
    WeightAverage,
};
use saner_shared::pipeline::PrismPose;
use saner_shared::rng::Rng;
use saner_shared::synthetic::SyntheticKitchen;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Samplings per transition in the end-of-training fit report: enough to tell bias from spread
/// at a few seconds' cost.
const FIT_DRAWS: usize = 4;

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// A folder of demonstrations (recordings with their labels, as `saner sim demos` and
    /// `saner demos import` write them, or keyframe folders). Without it, training uses --synthetic reach demonstrations generated in
    /// memory.
    #[arg(long, value_name = "DIR")]
    pub demos: Option<PathBuf>,

    /// How many synthetic bottle-reach demonstrations to generate when --demos is not given
    /// (each with the bottle elsewhere on the counter).
    #[arg(long, default_value_t = 4, conflicts_with = "demos")]
    pub synthetic: usize,

    /// Training steps in total, counting those of a resumed run.
    #[arg(long, default_value_t = 1000)]
    pub steps: u64,

    /// Transitions per step (the paper: 4).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub batch: u32,

    /// Adam's learning rate (the paper: 3e-4).
    #[arg(long, default_value_t = 3e-4)]
    pub learning_rate: f64,

    #[arg(long, value_enum, default_value_t = Variant::Full)]
    pub variant: Variant,

    #[arg(long, value_enum, default_value_t = DeviceChoice::Auto)]
    pub device: DeviceChoice,

    /// Seed for the weights, the demonstrations drawn, augmentation and sampling.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,

    /// Output folder for checkpoints and the loss log. It must be empty or absent, unless
    /// --resume is given.
    #[arg(long, value_name = "DIR", default_value = "saner-policy")]
    pub out: PathBuf,

    /// Continue the run in --out from its last checkpoint, up to --steps.
    #[arg(long)]
    pub resume: bool,

    /// Write a checkpoint every this many steps (and always at the end or on Ctrl-C).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,

    /// Log the losses every this many steps.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub log_every: u64,

    /// Grid pooling voxel of the current frame, in metres (the paper: 0.01; 0.025 trains
    /// about four times faster on a CPU, on about 1,500 points).
    #[arg(long, default_value_t = 0.01)]
    pub current_voxel: f32,

    /// Grid pooling voxel of the context frame, in metres (the paper: 0.025).
    #[arg(long, default_value_t = 0.025)]
    pub context_voxel: f32,

    /// Train with the whole scene (both clouds and the demonstrated position) moved by a
    /// random offset of up to this much in x and y (metres) and half of it in z: the real
    /// robot's base stops a few centimetres and degrees differently every time, which a
    /// simulator that always parks it in one place leaves out. 0 turns it off.
    #[arg(long, default_value_t = 0.0)]
    pub scene_shift: f32,

    #[command(flatten)]
    pub target_shift: TargetShiftFlags,

    #[command(flatten)]
    pub colour_jitter: ColourJitterFlags,

    #[command(flatten)]
    pub gripper_shift: GripperShiftFlags,

    /// Where the end-effector box is cut from the context frame: `current` (the current pose,
    /// from both frames, as every learner does by default) or `each-frame` (each frame's own
    /// gripper pose, so the context keeps the object being grasped; RESULTS.md measures both).
    /// A resumed run keeps the one it began with.
    #[arg(long, default_value = "current")]
    pub prism_pose: PrismPose,

    /// Act with a running average of the weights (Polyak averaging), this its long-run weight
    /// against each update: 0.99 averages about the last hundred updates. The average is what
    /// the checkpoints' `--policy` loads, what the fit report measures and what a resumed run
    /// keeps averaging; the trained weights are kept beside it. 0, the default, acts with the
    /// trained weights (RESULTS.md measures both). A resumed run keeps the decay it began with.
    #[arg(long, value_name = "DECAY", default_value_t = 0.0)]
    pub weight_average: f32,

    /// Adam's ε. The default is PyTorch's, as the original prototype ran; burn's own default
    /// (1e-5) damps the small, clipped gradients of the attention networks.
    #[arg(long, default_value_t = saner_shared::model::ADAM_EPSILON)]
    pub adam_epsilon: f32,

    /// Weight of the MRP stream's locality loss (the paper's single-task table: 100; its
    /// continual-learning table uses 200 for CLEAR and 1,200 for SANER).
    #[arg(long, default_value_t = AbipLossWeights::SINGLE_TASK.mrp_locality)]
    pub mrp_locality_cost: f32,

    /// Raise the MRP locality's weight over the first this many updates, by the same factor
    /// each update, from --mrp-locality-ramp-start to --mrp-locality-cost, so that the
    /// imitation terms place the MRP before the locality gathers the attention where it is
    /// (RESULTS.md measures it). 0, the default, trains at --mrp-locality-cost throughout, as
    /// the paper does. A resumed run keeps the ramp it began with.
    #[arg(long, default_value_t = 0)]
    pub mrp_locality_ramp: u64,

    /// The MRP locality's weight at the first update of --mrp-locality-ramp (the paper's
    /// single-task weight by default).
    #[arg(long, default_value_t = AbipLossWeights::SINGLE_TASK.mrp_locality)]
    pub mrp_locality_ramp_start: f32,

    /// Weight of the action stream's locality loss (single task: 10).
    #[arg(long, default_value_t = AbipLossWeights::SINGLE_TASK.action_locality)]
    pub action_locality_cost: f32,

    /// Weight of the offset's length (single task: 100).
    #[arg(long, default_value_t = AbipLossWeights::SINGLE_TASK.offset)]
    pub offset_cost: f32,

    /// Demonstrations the policy never trains on, in settings it has never seen (`saner sim
    /// demos --setting unseen`): every --holdout-every steps the run measures how far its
    /// predictions land from them, which is how well it generalises, and writes that to
    /// `holdout.csv`.
    #[arg(long, value_name = "DIR")]
    pub holdout: Option<PathBuf>,

    /// Measure the --holdout fit every this many steps (and at the end).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    pub holdout_every: u64,

    /// Train without the noise and point dropout augmentation.
    #[arg(long)]
    pub no_augment: bool,
}

/// `path` opened for appending, with `header` written first when the file is new (a resumed
/// run goes on in the same file).
fn open_csv(path: &Path, header: &str) -> anyhow::Result<std::fs::File> {
    let new = !path.exists();
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    if new {
        file.write_all(format!("{header}\n").as_bytes())?;
    }
    Ok(file)
}

fn same_folder(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

/// The accepted demonstrations in `dir`, in order; `what` names them in an error.
fn read_demonstrations(dir: &Path, what: &str) -> anyhow::Result<Vec<Demonstration>> {
    Ok(read_for_training(dir)
        .with_context(|| format!("reading {what} from {}", dir.display()))?
        .into_iter()
        .map(|(_, d)| d)
        .collect())
}

fn load_demonstrations(args: &TrainArgs) -> anyhow::Result<(Vec<Demonstration>, String)> {
    match &args.demos {
        Some(dir) => {
            let demos = read_demonstrations(dir, "demonstrations")?;
            let description = format!("{} ({} demonstrations)", dir.display(), demos.len());
            Ok((demos, description))
        }
        None => {
            if args.synthetic == 0 {
                bail!("--synthetic 0 leaves nothing to learn from");
            }
            let demos = SyntheticKitchen::reach_demonstrations(
                args.seed,
                args.synthetic,
                ImageOrientation::RotatedClockwise,
            );
            Ok((
                demos,
                format!(
                    "{} synthetic bottle-reach demonstrations, seed {}",
                    args.synthetic, args.seed
                ),
            ))
        }
    }
}

fn losses_line(step: u64, l: &StepLosses, seconds: f64) -> String {
    format!(
        "{step},{},{},{},{},{},{},{},{},{seconds:.3}\n",
        l.total, l.position, l.rotation, l.gripper, l.completion, l.mrp_locality, l.action_locality, l.offset
    )
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let out = &args.out;
    let resumed = if args.resume {
        Some(TrainingState::read(out).context("--resume needs a training run in --out")?)
    } else {
        if out.join(STATE_FILE).exists() {
            bail!(
                "{} already holds a training run; pass --resume to continue it or choose another --out",
                out.display()
            );
        }
        None
    };
    for (flag, value) in [
        ("--mrp-locality-cost", args.mrp_locality_cost),
        ("--action-locality-cost", args.action_locality_cost),
        ("--offset-cost", args.offset_cost),
        ("--mrp-locality-ramp-start", args.mrp_locality_ramp_start),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            bail!("{flag} must be a finite, non-negative weight, not {value}");
        }
    }
    if !(args.scene_shift.is_finite() && (0.0..=0.5).contains(&args.scene_shift)) {
        bail!(
            "--scene-shift must be between 0 and 0.5 m, not {}",
            args.scene_shift
        );
    }
    let target_shift = args.target_shift.resolve(None)?;
    let colour_jitter = args.colour_jitter.resolve(None)?;
    let gripper_shift = args.gripper_shift.resolve(None)?;
    if !(args.adam_epsilon.is_finite() && args.adam_epsilon > 0.0) {
        bail!(
            "--adam-epsilon must be a positive number, not {}",
            args.adam_epsilon
        );
    }
    if !(args.weight_average.is_finite() && (0.0..1.0).contains(&args.weight_average)) {
        bail!(
            "--weight-average must be at least 0 and below 1, not {}",
            args.weight_average
        );
    }
    let variant = resumed.as_ref().map_or(args.variant, |s| s.variant);
    if args.resume && variant != args.variant {
        tracing::warn!(saved = ?variant, asked = ?args.variant, "resuming the saved run's variant");
    }
    let (loaded, source) = load_demonstrations(args)?;
    // Checked before the store takes them, so a demonstration too short to train on is named
    // with its task, as the replay below reports it.
    DemoReplay::new(&loaded, args.seed)?;
    // In a store, which keeps each frame's voxel index: the batches pool each frame from it
    // instead of from every pixel (`pipeline::VoxelIndex`).
    let mut store = DemoStore::new();
    for demo in loaded {
        store.add(demo).context("storing the demonstrations")?;
    }
    let demos = store.demonstrations();
    let holdout = match &args.holdout {
        Some(dir) if args.demos.as_deref().is_some_and(|d| same_folder(d, dir)) => {
            bail!(
                "--holdout {} is the training folder itself; hold out demonstrations the run never trains on",
                dir.display()
            )
        }
        Some(dir) => {
            let held = read_demonstrations(dir, "the --holdout demonstrations")?;
            tracing::info!(holdout = %dir.display(), demonstrations = held.len(), "measuring generalisation on held-out demonstrations");
            held
        }
        None => Vec::new(),
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let keyframes: usize = demos.iter().map(|d| d.keyframes.len()).sum();
    let selected = select(args.device)?;
    let device = selected.device.clone();
    device.seed(args.seed);
    let train_device = device.clone().autodiff();
    tracing::info!(device = %selected.description, %source, keyframes, "training ABIP {variant:?}");

    let abip_variant: AbipVariant = variant.abip();
    let mut trainer = PolicyTrainer::single_task(AbipConfig::new().init(abip_variant, &train_device));
    trainer.learning_rate = args.learning_rate;
    // A resumed run keeps the ε it began with; runs from before ε was recorded had burn's.
    let adam_epsilon = resumed
        .as_ref()
        .map_or(args.adam_epsilon, |s| s.adam_epsilon.unwrap_or(BURN_ADAM_EPSILON));
    trainer.optimiser = saner_shared::model::adam().with_epsilon(adam_epsilon).init();
    let mut state = match resumed {
        Some(state) => {
            trainer.model = load_module(trainer.model, &out.join(&state.policy))?;
            trainer.optimiser = load_optimiser(trainer.optimiser, &out.join(&state.optimiser))?;
            trainer.steps = state.step;
            if let (Some(decay), Some(file)) = (state.weight_average, &state.average) {
                trainer.average = Some(WeightAverage {
                    decay,
                    model: load_module(trainer.model.clone(), &out.join(file))?,
                    updates: state.step,
                });
            }
            tracing::info!(
                step = state.step,
                "resumed from {}",
                out.join(&state.policy).display()
            );
            state
        }
        None => TrainingState {
            format: STATE_FORMAT.to_owned(),
            version: STATE_VERSION,
            variant,
            step: 0,
            learning_rate: args.learning_rate,
            batch: args.batch,
            seed: args.seed,
            current_voxel: args.current_voxel,
            context_voxel: args.context_voxel,
            augment: !args.no_augment,
            demos: source.clone(),
            policy: String::new(),
            optimiser: String::new(),
            weight_average: (args.weight_average > 0.0).then_some(args.weight_average),
            average: None,
            position_error: None,
            holdout_error: None,
            adam_epsilon: Some(adam_epsilon),
            scene_shift: Some(args.scene_shift),
            target_shift,
            colour_jitter,
            gripper_shift,
            prism_pose: args.prism_pose,
            loss_weights: Some(AbipLossWeights {
                mrp_locality: args.mrp_locality_cost,
                action_locality: args.action_locality_cost,
                offset: args.offset_cost,
                ..AbipLossWeights::SINGLE_TASK
            }),
            mrp_locality_ramp: (args.mrp_locality_ramp > 0).then_some(LocalityRamp {
                start: args.mrp_locality_ramp_start,
                steps: args.mrp_locality_ramp,
            }),
        },
    };
    let weights = state.loss_weights.unwrap_or(AbipLossWeights::SINGLE_TASK);
    trainer.weights = abip_variant.weights(weights);
    trainer.mrp_locality_ramp = state.mrp_locality_ramp;
    if trainer.average.is_none()
        && let Some(decay) = state.weight_average
    {
        trainer = trainer.with_weight_average(decay);
    }
    tracing::info!(?weights, ramp = ?state.mrp_locality_ramp, "loss weights");
    let pipeline = state.pipeline();
    // A resumed run draws fresh samples instead of replaying the ones it already saw.
    let mut replay = DemoReplay::new(
        demos,
        args.seed ^ trainer.steps.wrapping_mul(0x9E37_79B9_7F4A_7C15),
    )?;
    let mut rng = Rng::seed_from_u64(args.seed).fork(trainer.steps);
    let plan = SamplingPlan::default();

    let mut losses_file = open_csv(
        &out.join("losses.csv"),
        "step,total,position,rotation,gripper,completion,mrp_locality,action_locality,offset,seconds",
    )?;
    let holdout_path = out.join("holdout.csv");
    let mut holdout_file = if holdout.is_empty() {
        None
    } else {
        Some(open_csv(
            &holdout_path,
            "step,transitions,mean_error,worst_error,bias,spread,mrp_miss",
        )?)
    };
    let mut last_holdout: Option<(u64, FitReport)> = None;
    let measure_holdout = |model: &Abip, step: u64| -> anyhow::Result<FitReport> {
        fit_report(model, &holdout, &pipeline, FIT_DRAWS, args.seed ^ step, &device)
    };

    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst)) {
            tracing::warn!(error = %e, "Ctrl-C will stop without a final checkpoint");
        }
    }

    let bar = indicatif::ProgressBar::new(args.steps);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} steps, {per_sec}, eta {eta} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(trainer.steps.min(args.steps));
    let started = Instant::now();
    let first_step = trainer.steps;
    while trainer.steps < args.steps && !interrupted.load(Ordering::SeqCst) {
        let step_started = Instant::now();
        let transitions: Vec<Transition<'_>> = (0..args.batch)
            .map(|_| {
                let (demo, step) = replay.sample_index();
                store.transition(FrameRef {
                    demo: demo as u32,
                    step: step as u32,
                })
            })
            .collect::<Result<_, _>>()
            .context("drawing a training batch")?;
        let batch = TrainingBatch::new(&transitions, &pipeline, &plan, &mut rng, &train_device)
            .context("preparing a training batch")?;
        let losses = trainer.step(&batch);
        if !losses.total.is_finite() {
            bar.abandon();
            bail!(
                "the loss became {} at step {}; the last checkpoint (step {}) is intact",
                losses.total,
                trainer.steps,
                state.step
            );
        }
        let seconds = step_started.elapsed().as_secs_f64();
        losses_file.write_all(losses_line(trainer.steps, &losses, seconds).as_bytes())?;
        bar.set_position(trainer.steps);
        bar.set_message(format!("position loss {:.2e}", losses.position));
        if trainer.steps.is_multiple_of(args.log_every) {
            bar.suspend(|| {
                tracing::info!(
                    step = trainer.steps,
                    total = losses.total,
                    position = losses.position,
                    rotation = losses.rotation,
                    gripper = losses.gripper,
                    completion = losses.completion,
                    mrp_locality = losses.mrp_locality,
                    action_locality = losses.action_locality,
                    offset = losses.offset,
                    seconds,
                    "step"
                )
            });
        }
        if let Some(file) = holdout_file.as_mut()
            && trainer.steps.is_multiple_of(args.holdout_every)
        {
            let fit = measure_holdout(&trainer.acting().valid(), trainer.steps)?;
            file.write_all(fit.csv_line(trainer.steps).as_bytes())?;
            last_holdout = Some((trainer.steps, fit));
            bar.suspend(|| {
                tracing::info!(
                    step = trainer.steps,
                    error = fit.mean_error,
                    bias = fit.mean_bias,
                    mrp_miss = fit.mean_mrp_miss,
                    "held-out fit"
                )
            });
        }
        if trainer.steps.is_multiple_of(args.checkpoint_every) {
            checkpoint(out, &trainer, &mut state)?;
        }
    }
    bar.finish_and_clear();
    if interrupted.load(Ordering::SeqCst) {
        tracing::info!(step = trainer.steps, "interrupted; writing a checkpoint");
    }
    losses_file.flush()?;
    let trained = trainer.steps - first_step;
    let elapsed = started.elapsed().as_secs_f64();
    let fit = fit_report(
        &trainer.acting().valid(),
        demos,
        &pipeline,
        FIT_DRAWS,
        args.seed,
        &device,
    )?;
    state.position_error = Some(fit.mean_error);
    let held_out = match (holdout_file.as_mut(), last_holdout) {
        (None, _) => None,
        // The loop's last measure was of this very model.
        (Some(_), Some((step, fit))) if step == trainer.steps => Some(fit),
        (Some(file), _) => {
            let fit = measure_holdout(&trainer.acting().valid(), trainer.steps)?;
            // A resumed run that trained nothing at a measuring step has that row already.
            if !trainer.steps.is_multiple_of(args.holdout_every) {
                file.write_all(fit.csv_line(trainer.steps).as_bytes())?;
            }
            Some(fit)
        }
    };
    if let Some(file) = holdout_file.as_mut() {
        file.flush()?;
    }
    if let Some(fit) = &held_out {
        state.holdout_error = Some(fit.mean_error);
    }
    checkpoint(out, &trainer, &mut state)?;
    println!(
        "trained {trained} steps in {elapsed:.0} s ({:.2} s per step) on {}; now at step {}",
        elapsed / trained.max(1) as f64,
        selected.description,
        trainer.steps
    );
    println!(
        "position error over the {} demonstrated transitions ({} samplings each): mean {:.1} cm, worst {:.1} cm; \
         the mean prediction misses by {:.1} cm (bias), samplings scatter {:.1} cm around it (spread)",
        fit.transitions,
        fit.draws,
        fit.mean_error * 100.0,
        fit.worst_error * 100.0,
        fit.mean_bias * 100.0,
        fit.mean_spread * 100.0
    );
    println!(
        "the Most Relevant Point lies {:.1} cm from the demonstrated position on average",
        fit.mean_mrp_miss * 100.0
    );
    if let Some(h) = held_out {
        println!(
            "held out (never trained on): position error over {} transitions: mean {:.1} cm, worst {:.1} cm, \
             bias {:.1} cm, spread {:.1} cm; the MRP lies {:.1} cm from the target ({})",
            h.transitions,
            h.mean_error * 100.0,
            h.worst_error * 100.0,
            h.mean_bias * 100.0,
            h.mean_spread * 100.0,
            h.mean_mrp_miss * 100.0,
            holdout_path.display()
        );
    }
    println!("policy: {}", out.join(&state.policy).display());
    Ok(())
}
