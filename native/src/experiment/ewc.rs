//! The appendix figure: EWC's error on the demonstrations over training, for each λ.

use super::fit::fit_report;
use super::plots::{self, Series};
use super::*;
use crate::device::select;
use crate::sim::task::Task;
use burn::prelude::*;
use saner_shared::demo::Demonstration;
use saner_shared::learn::{BATCH, ContinualLearner, Ewc, Networks, TaskStream};
use saner_shared::model::AbipVariant;
use saner_shared::rng::Rng;

pub fn run(args: &EwcSettings) -> anyhow::Result<()> {
    let profile = args.common.profile;
    let urdf = crate::sim::load_urdf(args.common.urdf.as_deref())?;
    let sim = profile.sim_config(args.common.urdf.clone());
    let selected = select(args.common.device)?;
    let out = out_dir(&args.common, "ewc")?;
    let device = selected.device.clone().autodiff();
    let inference = selected.device.clone();
    let tasks = Task::ALL.to_vec();
    let (store, ids) = prepare_demos(&urdf, &sim, &tasks)?;
    // Each task's demonstrations once, for the error measured again and again below.
    let task_demos: Vec<Vec<Demonstration>> = ids
        .iter()
        .map(|task| {
            task.iter()
                .filter_map(|&d| store.demonstrations().get(d as usize).cloned())
                .collect()
        })
        .collect();
    // Mean position error (cm) of the EWC policy over every transition of task j's
    // demonstrations, without augmentation.
    let demo_error = |ewc: &Ewc, j: usize| -> anyhow::Result<f64> {
        let fit = fit_report(
            &ewc.trainer.model.valid(),
            &task_demos[j],
            &ewc.settings.pipeline,
            1,
            args.common.seed,
            &inference,
        )?;
        Ok(f64::from(fit.mean_error) * 100.0)
    };
    let mut curves: Vec<serde_json::Value> = Vec::new();
    for &lambda in &args.lambdas {
        let networks = Networks::paper(AbipVariant::Full, args.common.seed);
        let mut ewc = Ewc::new(
            profile.ewc_config(lambda),
            profile.learner_settings(),
            networks,
            &device,
        );
        let mut series: Vec<Series> = tasks
            .iter()
            .map(|t| Series {
                name: format!("error on {}", t.name()),
                points: Vec::new(),
            })
            .collect();
        let mut log = TrainLog::new(
            &out.join(format!("losses-lambda-{lambda:e}.csv")),
            &format!("EWC lambda {lambda:e}"),
        )?;
        let bar = progress(
            profile.steps_per_task * tasks.len() as u64,
            &format!("EWC λ {lambda:e}"),
        );
        let mut rng = Rng::seed_from_u64(args.common.seed);
        for (i, _) in tasks.iter().enumerate() {
            // Its own loop, not `learn::train_task`: the error is measured on the concrete EWC
            // between updates.
            let mut stream = TaskStream::for_task(ids[i].clone(), args.common.seed, i);
            let mut done = 0;
            while done < profile.steps_per_task {
                if ewc.timesteps.is_multiple_of(args.eval_every.max(4)) {
                    for (j, s) in series.iter_mut().enumerate() {
                        let e = demo_error(&ewc, j)?;
                        s.points.push((ewc.timesteps as f64, e));
                    }
                }
                let frames = stream.next_batch(&store, BATCH)?;
                let report = ewc.train(&store, &frames, &mut rng)?;
                log.record(i, &report)?;
                done += frames.len() as u64;
                bar.inc(frames.len() as u64);
            }
            let events = ewc.end_task(&store, &mut rng)?;
            log.log_events(i, &events)?;
        }
        log.flush()?;
        bar.finish_and_clear();
        for (j, s) in series.iter_mut().enumerate() {
            let e = demo_error(&ewc, j)?;
            s.points.push((ewc.timesteps as f64, e));
        }
        plots::line_chart(
            &out.join(format!("ewc-lambda-{lambda:e}.svg")),
            &format!("EWC, λ = {lambda:e}: error on the demonstrations"),
            "timestep",
            "mean position error (cm)",
            &series,
            &regions(&tasks, profile.steps_per_task),
            false,
        )?;
        println!(
            "EWC λ {lambda:e}: final error per task (cm): {}",
            series
                .iter()
                .map(|s| format!("{:.1}", s.points.last().map_or(f64::NAN, |p| p.1)))
                .collect::<Vec<_>>()
                .join(", ")
        );
        curves.push(serde_json::json!({
            "lambda": lambda,
            "series": series.iter().map(|s| serde_json::json!({"name": s.name, "points": s.points})).collect::<Vec<_>>(),
        }));
    }
    write_json(
        &out.join("results.json"),
        &serde_json::json!({"format": "saner-ewc-results", "version": 1, "profile": profile, "curves": curves}),
    )?;
    println!("results: {}", out.display());
    Ok(())
}
