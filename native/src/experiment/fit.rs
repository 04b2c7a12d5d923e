//! How closely a policy reproduces demonstrations: the yardstick of `saner train-policy`'s
//! reports and of the EWC experiment.

use anyhow::Context;
use burn::prelude::*;
use saner_shared::demo::{Demonstration, all_transitions};
use saner_shared::model::batch::SamplingPlan;
use saner_shared::model::{Abip, act};
use saner_shared::pipeline::{Augmentation, CloudPipeline};
use saner_shared::rng::Rng;

/// How closely a policy reproduces its demonstrations' end-effector positions, in metres.
/// Each transition is scored over `draws` samplings of its clouds (grid pooling keeps a random
/// point per voxel, FPS starts anywhere), so a systematic miss (bias) can be told from the
/// scatter that sampling alone causes (spread): a coarse cloud's spread is a floor that more
/// training cannot lower.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitReport {
    pub transitions: usize,
    pub draws: usize,
    /// Mean distance of a single prediction from its target.
    pub mean_error: f32,
    /// The largest single-prediction distance.
    pub worst_error: f32,
    /// Mean distance of a transition's mean prediction from its target.
    pub mean_bias: f32,
    /// Mean RMS distance of a transition's predictions from their own mean.
    pub mean_spread: f32,
    /// Mean distance of the Most Relevant Point from the target position: how much of the
    /// action the offset has to carry. An MRP that follows the object keeps this small
    /// wherever the object is.
    pub mean_mrp_miss: f32,
}

impl FitReport {
    /// One `holdout.csv` row.
    pub fn csv_line(&self, step: u64) -> String {
        format!(
            "{step},{},{:.5},{:.5},{:.5},{:.5},{:.5}\n",
            self.transitions,
            self.mean_error,
            self.worst_error,
            self.mean_bias,
            self.mean_spread,
            self.mean_mrp_miss
        )
    }
}

pub fn fit_report(
    policy: &Abip,
    demos: &[Demonstration],
    pipeline: &CloudPipeline,
    draws: usize,
    seed: u64,
    device: &Device,
) -> anyhow::Result<FitReport> {
    let plain = CloudPipeline {
        augmentation: Augmentation::default(),
        ..*pipeline
    };
    let draws = draws.max(1);
    let mut rng = Rng::seed_from_u64(seed);
    let distance = |p: [f32; 3], q: [f32; 3]| {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let (mut errors, mut biases, mut spreads, mut mrp_misses) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for t in all_transitions(demos) {
        let mut predictions = Vec::with_capacity(draws);
        for _ in 0..draws {
            let decision = act(
                policy,
                &plain,
                &SamplingPlan::default(),
                t.context,
                t.current,
                &mut rng,
                device,
            )
            .with_context(|| format!("evaluating demonstration {} step {}", t.demo, t.step))?;
            predictions.push(decision.action.position);
            mrp_misses.push(distance(decision.mrp, t.target.position));
            if tracing::enabled!(tracing::Level::TRACE) {
                let mut top = decision.mrp_attention.clone();
                top.sort_by(|a, b| b.1.total_cmp(&a.1));
                let effective = 1.0
                    / decision
                        .mrp_attention
                        .iter()
                        .map(|(_, a)| a * a)
                        .sum::<f32>()
                        .max(1e-12);
                tracing::trace!(
                    demo = t.demo,
                    step = t.step,
                    mrp = ?decision.mrp,
                    centres = decision.mrp_attention.len(),
                    effective_centres = effective,
                    top = ?&top[..top.len().min(4)],
                    "MRP attention"
                );
            }
        }
        let k = draws as f32;
        let mean: [f32; 3] = std::array::from_fn(|a| predictions.iter().map(|p| p[a]).sum::<f32>() / k);
        let recent = &mrp_misses[mrp_misses.len() - draws..];
        tracing::debug!(
            demo = t.demo,
            step = t.step,
            target = ?t.target.position,
            prediction = ?mean,
            miss = distance(mean, t.target.position),
            mrp_miss = recent.iter().sum::<f32>() / k,
            "fit"
        );
        errors.extend(predictions.iter().map(|&p| distance(p, t.target.position)));
        biases.push(distance(mean, t.target.position));
        spreads.push(
            (predictions
                .iter()
                .map(|&p| distance(p, mean).powi(2))
                .sum::<f32>()
                / k)
                .sqrt(),
        );
    }
    let average = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    Ok(FitReport {
        transitions: biases.len(),
        draws,
        mean_error: average(&errors),
        worst_error: errors.iter().copied().fold(0.0, f32::max),
        mean_bias: average(&biases),
        mean_spread: average(&spreads),
        mean_mrp_miss: average(&mrp_misses),
    })
}
