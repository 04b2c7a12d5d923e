//! A warm-up for the MRP stream's locality loss.

use serde::{Deserialize, Serialize};

/// The MRP stream's locality weight rising from `start` to the trainer's configured weight
/// over a policy's first `steps` updates, by the same factor each update, then held.
///
/// Why: an untrained attention is nearly uniform, so its weighted mean p̄ sits near the
/// cloud's middle, and the locality loss gathers the attention around p̄ wherever p̄ is (p̄ is
/// detached in it). Once gathered, the softmax passes little gradient towards any other
/// centre. In RESULTS.md a constant MRP locality of 1e4 gathered the attention within a few
/// hundred updates onto a centre 37 to 38 cm from the target on two seeds of three, and the
/// offset head made up the difference; on the third it gathered on the bottle and the MRP
/// followed the bottle into every unseen setting. Starting at the paper's weight lets the
/// imitation terms move p̄ to the region the actions are about before the locality gathers
/// the attention there. The paper gives constant weights over 10,000 timesteps and says
/// nothing of a schedule; this one is Saner's, measured in RESULTS.md.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LocalityRamp {
    /// The weight at the first update.
    pub start: f32,
    /// Updates until the configured weight is reached.
    pub steps: u64,
}

impl LocalityRamp {
    /// The weight at update `step` (counted from 0) of a ramp towards `end`. A ramp that would
    /// fall (`end <= start`), or one with no length or no positive start, is no ramp: `end`
    /// throughout.
    pub fn weight(&self, end: f32, step: u64) -> f32 {
        if self.steps == 0
            || step >= self.steps
            || self.start.is_nan()
            || self.start <= 0.0
            || end <= self.start
        {
            return end;
        }
        let progress = step as f32 / self.steps as f32;
        self.start * (end / self.start).powf(progress)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rises_geometrically_from_start_to_end_then_holds() {
        let ramp = LocalityRamp {
            start: 100.0,
            steps: 1000,
        };
        assert_eq!(ramp.weight(1e4, 0), 100.0);
        assert!(
            (ramp.weight(1e4, 500) - 1000.0).abs() < 1.0,
            "halfway is the geometric mean"
        );
        assert!(ramp.weight(1e4, 999) < 1e4);
        assert_eq!(ramp.weight(1e4, 1000), 1e4);
        assert_eq!(ramp.weight(1e4, 50_000), 1e4);
        let mut last = 0.0;
        for step in 0..1000 {
            let w = ramp.weight(1e4, step);
            assert!(w > last, "step {step}: {w} after {last}");
            last = w;
        }
    }

    #[test]
    fn a_ramp_never_lowers_the_weight_and_a_degenerate_one_is_none() {
        let falling = LocalityRamp {
            start: 1e4,
            steps: 100,
        };
        assert_eq!(falling.weight(100.0, 0), 100.0);
        for ramp in [
            LocalityRamp {
                start: 0.0,
                steps: 100,
            },
            LocalityRamp {
                start: f32::NAN,
                steps: 100,
            },
            LocalityRamp {
                start: 100.0,
                steps: 0,
            },
        ] {
            assert_eq!(ramp.weight(1e4, 0), 1e4, "{ramp:?}");
        }
    }
}
