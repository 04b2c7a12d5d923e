//! An exponential moving average of a policy's weights, the copy that acts.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::prelude::*;
use std::collections::HashMap;

/// A running average of a trained module's weights (Polyak averaging): after each update
/// `average = d · average + (1 − d) · trained`, where `d` is `decay` once the average has seen
/// enough updates and less before ([`WeightAverage::decay_at`]).
///
/// Why: a policy trained with Adam at a constant learning rate on batches of four ends wherever
/// its last few hundred noisy steps left it, and that point differs from the one before by
/// more than the precision a grasp needs. In `saner train-policy` on open oven (two
/// demonstrations, 3 cm clouds, learning rate 1e-3) the mean position error over the training
/// transitions themselves went 1.2, 1.1, then 2.1 cm at updates 500, 1,000 and 1,500, and the
/// same seed's policy scored 1.00 then 0.07 on one of its own demonstrations' settings at
/// 1,500 and 6,000 updates. The average of the recent weights sits in the middle of that
/// wander. It is task-agnostic (no schedule that needs a task's end), so a continual learner
/// can keep one per network. The paper names no averaging; this is Saner's, measured in
/// RESULTS.md.
#[derive(Debug, Clone)]
pub struct WeightAverage<M> {
    /// The long-run weight of the average against each new update.
    pub decay: f32,
    /// The averaged weights.
    pub model: M,
    /// Updates averaged in so far.
    pub updates: u64,
}

impl<M: Module + Clone> WeightAverage<M> {
    /// An average that starts at `model`'s weights.
    pub fn new(model: &M, decay: f32) -> Self {
        Self {
            decay,
            model: model.clone(),
            updates: 0,
        }
    }

    /// The weight of the average against the `updates + 1`-th update: `(1 + n) / (10 + n)`
    /// until that passes `decay`, so the first updates move the average most and it does not
    /// keep the untrained weights it started from for the first thousand updates.
    pub fn decay_at(&self, updates: u64) -> f32 {
        let warm_up = (1.0 + updates as f32) / (10.0 + updates as f32);
        self.decay.min(warm_up).clamp(0.0, 1.0)
    }

    /// Fold `trained`'s weights (the same module, trained on) into the average. A parameter
    /// the average does not have (another module's) is left out, and one of `trained` that is
    /// missing from the average stays as it was.
    pub fn update(&mut self, trained: &M) {
        let mut collect = Collect(HashMap::new());
        trained.visit(&mut collect);
        let decay = self.decay_at(self.updates);
        let mut blend = Blend {
            trained: collect.0,
            decay,
        };
        self.model = self.model.clone().map(&mut blend);
        self.updates += 1;
    }
}

/// Every float parameter's value, flattened, by id, without its autodiff history.
struct Collect(HashMap<ParamId, Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val().detach();
        let n = value.shape().num_elements();
        self.0.insert(param.id, value.reshape([n]));
    }
}

struct Blend {
    trained: HashMap<ParamId, Tensor<1>>,
    decay: f32,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(trained) = self.trained.remove(&param.id) else {
            return param;
        };
        let decay = self.decay;
        param.map(|average| {
            let dims = average.dims();
            let tracked = average.is_require_grad();
            let blended = (average.detach() * decay + trained.reshape(dims) * (1.0 - decay)).detach();
            // A fresh leaf that tracks gradients where the weights it replaces did: the average
            // is never differentiated, but a copy of it may train on.
            if tracked { blended.require_grad() } else { blended }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::test_device;
    use burn::nn::{Linear, LinearConfig};

    fn values(layer: &Linear) -> Vec<f32> {
        layer.weight.val().into_data().try_to_vec::<f32>().unwrap()
    }

    fn with_weights(layer: &Linear, value: f32) -> Linear {
        struct Fill(f32);
        impl ModuleMapper for Fill {
            fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
                let v = self.0;
                param.map(|t| t.zeros_like().add_scalar(v))
            }
        }
        layer.clone().map(&mut Fill(value))
    }

    #[test]
    fn the_average_follows_the_formula_and_warms_up() {
        let device = test_device();
        let start = with_weights(&LinearConfig::new(3, 2).init(&device), 0.0);
        let mut average = WeightAverage::new(&start, 0.9);
        assert_eq!(average.decay_at(0), 0.1, "the first update weighs 90 %");
        assert_eq!(average.decay_at(1000), 0.9, "then the decay given");
        let trained = with_weights(&start, 1.0);
        average.update(&trained);
        let after_one = values(&average.model);
        assert!(after_one.iter().all(|&v| (v - 0.9).abs() < 1e-6), "{after_one:?}");
        average.update(&trained);
        // d = 2/11: 0.9 · 2/11 + 1 · 9/11.
        let expected = 0.9 * 2.0 / 11.0 + 9.0 / 11.0;
        let after_two = values(&average.model);
        assert!(
            after_two.iter().all(|&v| (v - expected).abs() < 1e-6),
            "{after_two:?}"
        );
        assert_eq!(average.updates, 2);
        assert_eq!(values(&trained), vec![1.0; 6], "the trained module is left alone");
    }

    #[test]
    fn an_average_of_weights_that_wander_sits_between_them() {
        let device = test_device();
        let start = with_weights(&LinearConfig::new(2, 2).init(&device), 0.0);
        let mut average = WeightAverage::new(&start, 0.99);
        // Weights that swing between 1 and 3 around 2, as a noisy optimiser's last steps do.
        for step in 0..2000 {
            let value = if step % 2 == 0 { 1.0 } else { 3.0 };
            average.update(&with_weights(&start, value));
        }
        let v = values(&average.model);
        assert!(v.iter().all(|&x| (x - 2.0).abs() < 0.05), "{v:?}");
    }
}
