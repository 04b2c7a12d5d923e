use super::Networks;
use super::{
    ContinualLearner, DemoStore, FrameRef, LearnError, LearnEvent, LearnerDecision, LearnerSettings, Method,
    StepReport, finite, single_network_decision, training_batch,
};
use crate::demo::Observation;
use crate::model::{Abip, AbipLossWeights, PolicyTrainer};
use crate::rng::Rng;
use burn::module::{ModuleVisitor, Param, ParamId};
use burn::prelude::*;
use burn::tensor::Gradients;
use std::collections::{HashMap, VecDeque};

/// EWC's settings: the paper's continual-learning table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EwcConfig {
    pub weights: AbipLossWeights,
    pub learning_rate: f64,
    pub batch: usize,
    /// λ (the paper tried 1e3, 1e4 and 1e5; none worked well).
    pub lambda: f32,
    /// Frames of the current task kept for its Fisher estimate (the paper: 4,000; first in,
    /// first out, as the original EWC buffer).
    pub task_frames: usize,
    /// The penalty starts once the current task has seen this many frames (the paper: 2,000).
    pub min_frames: u64,
    /// Batches averaged into the Fisher diagonal (the original: 100).
    pub fisher_batches: usize,
}

impl Default for EwcConfig {
    fn default() -> Self {
        Self {
            weights: AbipLossWeights::EWC,
            learning_rate: 3e-4,
            batch: 4,
            lambda: 1e4,
            task_frames: 4000,
            min_frames: 2000,
            fisher_batches: 100,
        }
    }
}

/// One float parameter, flattened.
#[derive(Debug, Clone)]
pub struct ParamVector {
    pub id: ParamId,
    pub value: Tensor<1>,
}

/// A finished task: the weights at its end (θ*) and the Fisher diagonal there, per parameter.
#[derive(Debug, Clone)]
pub struct EwcTask {
    pub optimum: Vec<ParamVector>,
    pub fisher: Vec<ParamVector>,
}

struct Collect<'a> {
    grads: Option<&'a Gradients>,
    out: Vec<ParamVector>,
}

impl ModuleVisitor for Collect<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val();
        let n = value.shape().num_elements();
        let value = match self.grads {
            None => Some(value),
            Some(grads) => value.grad(grads),
        };
        if let Some(value) = value {
            self.out.push(ParamVector {
                id: param.id,
                value: value.reshape([n]),
            });
        }
    }
}

/// Every float parameter of `model`, flattened, in the module's order; the values keep their
/// autodiff links, so a loss built from them trains the model.
pub fn parameter_vectors(model: &Abip) -> Vec<ParamVector> {
    let mut c = Collect {
        grads: None,
        out: Vec::new(),
    };
    model.visit(&mut c);
    c.out
}

fn gradient_vectors(model: &Abip, grads: &Gradients) -> Vec<ParamVector> {
    let mut c = Collect {
        grads: Some(grads),
        out: Vec::new(),
    };
    model.visit(&mut c);
    c.out
}

fn penalty(tasks: &[EwcTask], config: &EwcConfig, task_timesteps: u64, model: &Abip) -> Option<Tensor<1>> {
    if tasks.is_empty() || task_timesteps < config.min_frames {
        return None;
    }
    let current: HashMap<ParamId, Tensor<1>> = parameter_vectors(model)
        .into_iter()
        .map(|p| (p.id, p.value))
        .collect();
    let mut total: Option<Tensor<1>> = None;
    for task in tasks {
        for (optimum, fisher) in task.optimum.iter().zip(&task.fisher) {
            let Some(theta) = current.get(&optimum.id) else {
                continue;
            };
            let d = theta.clone() - optimum.value.clone();
            let term = (d.clone() * d * fisher.value.clone()).sum();
            total = Some(match total {
                Some(t) => t + term,
                None => term,
            });
        }
    }
    total.map(|t| t * (config.lambda / 2.0 / tasks.len() as f32))
}

/// EWC adapted to imitation: one ABIP and, after each task, a quadratic pull towards that
/// task's weights scaled by the Fisher diagonal:
/// `λ/2 · Σ_tasks Σ_params F (θ - θ*)² / tasks`, applied once the current task has seen
/// [`EwcConfig::min_frames`] frames.
///
/// The Fisher diagonal is the mean squared gradient, over batches of the task's buffer, of the
/// imitation loss as the policy trains on it, actor cost (1e5) included (position, rotation,
/// gripper and completion, without the locality terms): the paper applies its actor cost to
/// the loss EWC estimates its Fisher from, and λ in 1e3..1e5 was tried against that scale.
/// Without it the penalty is 1e10 times smaller and negligible at every λ the paper tried.
#[derive(Debug)]
pub struct Ewc {
    pub config: EwcConfig,
    pub settings: LearnerSettings,
    pub networks: Networks,
    pub trainer: PolicyTrainer,
    pub tasks: Vec<EwcTask>,
    pub buffer: VecDeque<FrameRef>,
    pub task_timesteps: u64,
    pub timesteps: u64,
    device: Device,
}

impl Ewc {
    pub fn new(config: EwcConfig, settings: LearnerSettings, networks: Networks, device: &Device) -> Self {
        let policy = networks.policy(device);
        let weights = policy.variant().weights(config.weights);
        Self {
            trainer: PolicyTrainer {
                model: policy,
                optimiser: crate::model::adam().init(),
                learning_rate: config.learning_rate,
                weights,
                mrp_locality_ramp: None,
                steps: 0,
                average: None,
            },
            tasks: Vec::new(),
            buffer: VecDeque::with_capacity(config.task_frames.min(1 << 16)),
            config,
            settings,
            networks,
            task_timesteps: 0,
            timesteps: 0,
            device: device.clone(),
        }
    }

    /// The penalty for `model` now, `None` while it does not apply (no finished task yet, or
    /// too few frames of the current one).
    pub fn penalty(&self, model: &Abip) -> Option<Tensor<1>> {
        penalty(&self.tasks, &self.config, self.task_timesteps, model)
    }

    /// θ* and the Fisher diagonal from the current task's buffer.
    fn consolidate(&mut self, store: &DemoStore, rng: &mut Rng) -> Result<EwcTask, LearnError> {
        let frames: Vec<FrameRef> = self.buffer.iter().copied().collect();
        // Keyed by parameter: a batch that leaves a parameter without a gradient must not
        // shift the others.
        let mut sums: HashMap<ParamId, Tensor<1>> = HashMap::new();
        let mut order: Vec<ParamId> = Vec::new();
        let batches = self.config.fisher_batches.max(1);
        for _ in 0..batches {
            let picks: Vec<FrameRef> = (0..self.config.batch)
                .filter_map(|_| {
                    frames
                        .get(rng.below(frames.len().max(1) as u64) as usize)
                        .copied()
                })
                .collect();
            if picks.is_empty() {
                break;
            }
            let batch = training_batch(store, &picks, &self.settings, rng, &self.device)?;
            let loss = self.trainer.model.forward(&batch.input).loss(
                &batch.target,
                AbipLossWeights {
                    actor: self.config.weights.actor,
                    mrp_locality: 0.0,
                    action_locality: 0.0,
                    offset: 0.0,
                },
            );
            let grads = loss.total.backward();
            for g in gradient_vectors(&self.trainer.model, &grads) {
                let squared = g.value.clone() * g.value;
                match sums.remove(&g.id) {
                    Some(sum) => {
                        sums.insert(g.id, sum + squared);
                    }
                    None => {
                        order.push(g.id);
                        sums.insert(g.id, squared);
                    }
                }
            }
        }
        let fisher: Vec<ParamVector> = order
            .into_iter()
            .filter_map(|id| {
                sums.remove(&id).map(|s| ParamVector {
                    id,
                    value: (s / batches as f32).detach().autodiff(),
                })
            })
            .collect();
        let optimum: HashMap<ParamId, Tensor<1>> = parameter_vectors(&self.trainer.model)
            .into_iter()
            .map(|p| (p.id, p.value.detach()))
            .collect();
        // Keep the two lists aligned parameter by parameter.
        let (optimum, fisher): (Vec<_>, Vec<_>) = fisher
            .into_iter()
            .filter_map(|f| {
                optimum.get(&f.id).map(|o| {
                    (
                        ParamVector {
                            id: f.id,
                            value: o.clone(),
                        },
                        f,
                    )
                })
            })
            .unzip();
        Ok(EwcTask { optimum, fisher })
    }
}

impl ContinualLearner for Ewc {
    fn method(&self) -> Method {
        Method::Ewc
    }

    fn state(&self) -> super::LearnerRef<'_> {
        super::LearnerRef::Ewc(self)
    }

    fn timesteps(&self) -> u64 {
        self.timesteps
    }

    fn module_count(&self) -> usize {
        1
    }

    fn modules(&self) -> Vec<super::ModuleView> {
        vec![super::ModuleView {
            frozen: false,
            source: None,
            created_at: 0,
            replay: Vec::new(),
        }]
    }

    fn train(
        &mut self,
        store: &DemoStore,
        new: &[FrameRef],
        rng: &mut Rng,
    ) -> Result<StepReport, LearnError> {
        if new.is_empty() {
            return Err(LearnError::NoFrames);
        }
        let batch = training_batch(store, new, &self.settings, rng, &self.device)?;
        let (tasks, config, task_timesteps) = (&self.tasks, &self.config, self.task_timesteps);
        let losses = self
            .trainer
            .step_with_penalty(&batch, |model| penalty(tasks, config, task_timesteps, model));
        self.timesteps += new.len() as u64;
        self.task_timesteps += new.len() as u64;
        finite("EWC policy", losses.total, self.timesteps)?;
        for &frame in new {
            if self.buffer.len() == self.config.task_frames {
                self.buffer.pop_front();
            }
            if self.config.task_frames > 0 {
                self.buffer.push_back(frame);
            }
        }
        Ok(StepReport {
            timesteps: self.timesteps,
            module: 0,
            policy: Some(losses),
            critic: None,
            events: Vec::new(),
        })
    }

    fn act(
        &self,
        context: &Observation,
        current: &Observation,
        rng: &mut Rng,
    ) -> Result<LearnerDecision, LearnError> {
        single_network_decision(
            self.trainer.acting(),
            &self.settings,
            context,
            current,
            rng,
            &self.device,
        )
    }

    fn end_task(&mut self, store: &DemoStore, rng: &mut Rng) -> Result<Vec<LearnEvent>, LearnError> {
        if self.buffer.is_empty() {
            return Ok(Vec::new());
        }
        let task = self.consolidate(store, rng)?;
        self.tasks.push(task);
        self.buffer.clear();
        self.task_timesteps = 0;
        Ok(vec![LearnEvent::TaskConsolidated {
            timestep: self.timesteps,
            task: self.tasks.len() - 1,
        }])
    }
}
