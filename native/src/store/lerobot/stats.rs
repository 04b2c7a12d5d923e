//! LeRobot's statistics of a feature (`meta/stats.json`): what its normalisers read.

use super::ordered::{Entry, Ordered};
use serde_json::{Value, json};

/// LeRobot's quantiles, as its statistics name them.
const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// Running per-dimension values of one feature, for `stats.json`.
#[derive(Default)]
pub struct Values(Vec<Vec<f64>>);

impl Values {
    pub fn push(&mut self, row: &[f64]) {
        if self.0.is_empty() {
            self.0 = vec![Vec::new(); row.len()];
        }
        for (dimension, &v) in self.0.iter_mut().zip(row) {
            dimension.push(v);
        }
    }

    /// LeRobot's statistics: per dimension min, max, mean, population std, count and the
    /// 1, 10, 50, 90 and 99 % quantiles (numpy's linear interpolation).
    pub fn stats(&self) -> Ordered {
        let mut sorted = self.0.clone();
        for d in &mut sorted {
            d.sort_by(f64::total_cmp);
        }
        let each =
            |f: &dyn Fn(&[f64]) -> f64| -> Value { json!(sorted.iter().map(|d| f(d)).collect::<Vec<_>>()) };
        let mean = |d: &[f64]| d.iter().sum::<f64>() / d.len().max(1) as f64;
        let std = |d: &[f64]| {
            let m = mean(d);
            (d.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / d.len().max(1) as f64).sqrt()
        };
        let quantile = |q: f64| {
            move |d: &[f64]| {
                let h = (d.len().saturating_sub(1)) as f64 * q;
                let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
                d.get(lo)
                    .zip(d.get(hi))
                    .map_or(0.0, |(a, b)| a + (h - lo as f64) * (b - a))
            }
        };
        let count = sorted.first().map_or(0, Vec::len);
        let mut stats = vec![
            ("min", Entry::Plain(each(&|d| d.first().copied().unwrap_or(0.0)))),
            ("max", Entry::Plain(each(&|d| d.last().copied().unwrap_or(0.0)))),
            ("mean", Entry::Plain(each(&mean))),
            ("std", Entry::Plain(each(&std))),
            ("count", Entry::Plain(json!([count]))),
        ];
        for (name, q) in QUANTILES {
            stats.push((name, Entry::Plain(each(&quantile(q)))));
        }
        Ordered(stats)
    }
}

/// Per-channel statistics of images, LeRobot's `[C, 1, 1]` shape, from histograms of every
/// pixel (LeRobot samples and downsamples; on a few keyframes every pixel is cheap).
pub struct ImageValues {
    /// Per channel, how many pixels have each value.
    histograms: Vec<Vec<u64>>,
    images: usize,
    /// What a value is divided by: 255 for colour (LeRobot's 0–1), 1 for a depth map.
    scale: f64,
}

impl ImageValues {
    pub fn new(channels: usize, levels: usize, scale: f64) -> Self {
        Self {
            histograms: vec![vec![0; levels]; channels],
            images: 0,
            scale,
        }
    }

    pub fn push(&mut self, samples: impl Iterator<Item = usize>) {
        let channels = self.histograms.len();
        for (i, v) in samples.enumerate() {
            self.histograms[i % channels][v] += 1;
        }
        self.images += 1;
    }

    pub fn stats(&self) -> Ordered {
        let per_channel = |f: &dyn Fn(&[u64]) -> f64| -> Value {
            json!(
                self.histograms
                    .iter()
                    .map(|h| vec![vec![f(h) / self.scale]])
                    .collect::<Vec<_>>()
            )
        };
        let total = |h: &[u64]| h.iter().sum::<u64>().max(1) as f64;
        let mean = |h: &[u64]| {
            h.iter()
                .enumerate()
                .map(|(v, &n)| v as f64 * n as f64)
                .sum::<f64>()
                / total(h)
        };
        let std = |h: &[u64]| {
            let m = mean(h);
            (h.iter()
                .enumerate()
                .map(|(v, &n)| (v as f64 - m).powi(2) * n as f64)
                .sum::<f64>()
                / total(h))
            .sqrt()
        };
        // The k-th smallest pixel value, from the histogram.
        let order = |h: &[u64], k: u64| -> f64 {
            let mut seen = 0;
            for (v, &n) in h.iter().enumerate() {
                seen += n;
                if seen > k {
                    return v as f64;
                }
            }
            h.len().saturating_sub(1) as f64
        };
        let quantile = |q: f64| {
            move |h: &[u64]| {
                let position = (total(h) - 1.0).max(0.0) * q;
                let (lo, hi) = (
                    order(h, position.floor() as u64),
                    order(h, position.ceil() as u64),
                );
                lo + (position - position.floor()) * (hi - lo)
            }
        };
        let mut stats = vec![
            (
                "min",
                Entry::Plain(per_channel(&|h| {
                    h.iter().position(|&n| n > 0).unwrap_or(0) as f64
                })),
            ),
            (
                "max",
                Entry::Plain(per_channel(&|h| {
                    h.iter().rposition(|&n| n > 0).unwrap_or(0) as f64
                })),
            ),
            ("mean", Entry::Plain(per_channel(&mean))),
            ("std", Entry::Plain(per_channel(&std))),
            ("count", Entry::Plain(json!([self.images]))),
        ];
        for (name, q) in QUANTILES {
            stats.push((name, Entry::Plain(per_channel(&quantile(q)))));
        }
        Ordered(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry<'a>(stats: &'a Ordered, name: &str) -> &'a Value {
        match stats.0.iter().find(|(n, _)| *n == name) {
            Some((_, Entry::Plain(v))) => v,
            _ => panic!("no {name}"),
        }
    }

    #[test]
    fn statistics_are_lerobots_population_std_and_numpys_linear_quantiles() {
        let mut values = Values::default();
        for row in [[1.0, 10.0], [2.0, 10.0], [3.0, 10.0], [4.0, 10.0]] {
            values.push(&row);
        }
        let stats = values.stats();
        let names: Vec<&str> = stats.0.iter().map(|(n, _)| *n).collect();
        assert_eq!(
            names,
            [
                "min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"
            ]
        );
        assert_eq!(entry(&stats, "mean"), &json!([2.5, 10.0]));
        assert_eq!(entry(&stats, "count"), &json!([4]));
        let std = entry(&stats, "std")[0].as_f64().unwrap();
        assert!((std - 1.25f64.sqrt()).abs() < 1e-12);
        // numpy.quantile([1, 2, 3, 4], [0.01, 0.5, 0.9]) = 1.03, 2.5, 3.7
        for (name, want) in [("q01", 1.03), ("q50", 2.5), ("q90", 3.7)] {
            assert!(
                (entry(&stats, name)[0].as_f64().unwrap() - want).abs() < 1e-12,
                "{name}"
            );
        }
    }

    #[test]
    fn image_statistics_are_per_channel_in_lerobots_shape_and_scale() {
        let mut colour = ImageValues::new(3, 256, 255.0);
        // Two pixels: red channel 0 and 255, green 51 twice, blue 255 twice.
        colour.push([0usize, 51, 255, 255, 51, 255].into_iter());
        let stats = colour.stats();
        assert_eq!(entry(&stats, "mean"), &json!([[[0.5]], [[0.2]], [[1.0]]]));
        assert_eq!(entry(&stats, "min"), &json!([[[0.0]], [[0.2]], [[1.0]]]));
        assert_eq!(entry(&stats, "q50"), &json!([[[0.5]], [[0.2]], [[1.0]]]));
        assert_eq!(entry(&stats, "std")[0][0][0], json!(0.5));
        assert_eq!(entry(&stats, "count"), &json!([1]));
    }
}
