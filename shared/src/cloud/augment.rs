use super::{CloudError, PointCloud};
use crate::rng::Rng;

/// Smooth additive noise on the organised image of points, after the original system's
/// `add_additive_noise_to_xyz` (home-robot `utils/point_cloud_torch.py`): a coarse grid of
/// Gaussian offsets, `N(0, sigma)` per cell and axis with `sigma ~ U(0, sigma_max)`, on a grid
/// `factor` times coarser than the image (`factor ~ U(factor_range)`), upsampled bicubically to
/// the image and added to each pixel's point. Neighbouring pixels move together, like the
/// low-frequency warping of a real depth sensor, rather than as independent jitter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothNoise {
    /// Largest standard deviation of an offset, in metres (the original: 0.002).
    pub sigma_max: f32,
    /// Range of the image-to-grid size factor (the original: 12 to 20).
    pub factor_range: (f32, f32),
}

impl Default for SmoothNoise {
    fn default() -> Self {
        Self {
            sigma_max: 0.002,
            factor_range: (12.0, 20.0),
        }
    }
}

/// One draw of [`SmoothNoise`] for an image, evaluated at any pixel.
///
/// The upsampling is separable: the coarse rows are upsampled along the columns once, at
/// draw time, and each pixel then needs only its four row taps.
#[derive(Debug, Clone)]
pub struct SmoothNoiseField {
    width: usize,
    /// Coarse rows upsampled to the full width: `coarse_rows x width x 3`.
    rows: Vec<[f32; 3]>,
    /// For each image row, the four coarse rows and their bicubic weights.
    row_taps: Vec<([u32; 4], [f32; 4])>,
}

impl SmoothNoise {
    /// A noise field for an image of `width x height` pixels.
    pub fn field(&self, width: usize, height: usize, rng: &mut Rng) -> SmoothNoiseField {
        let (lo, hi) = self.factor_range;
        let factor = rng.uniform_f32(lo.max(1.0), hi.max(lo.max(1.0) + f32::EPSILON));
        let coarse_w = ((width as f32 / factor) as usize).max(1);
        let coarse_h = ((height as f32 / factor) as usize).max(1);
        let sigma = rng.uniform_f32(0.0, self.sigma_max.max(0.0));
        let coarse: Vec<[f32; 3]> = (0..coarse_w * coarse_h)
            .map(|_| std::array::from_fn(|_| sigma * rng.standard_normal()))
            .collect();
        let col_taps = bicubic_taps(coarse_w, width);
        let mut rows = Vec::with_capacity(coarse_h * width);
        for r in 0..coarse_h {
            let line = &coarse[r * coarse_w..(r + 1) * coarse_w];
            for (idx, w) in &col_taps {
                let mut acc = [0.0f32; 3];
                for t in 0..4 {
                    let v = line[idx[t] as usize];
                    for a in 0..3 {
                        acc[a] += w[t] * v[a];
                    }
                }
                rows.push(acc);
            }
        }
        SmoothNoiseField {
            width,
            rows,
            row_taps: bicubic_taps(coarse_h, height),
        }
    }
}

impl SmoothNoiseField {
    /// The offset at stored pixel `index` (row-major).
    #[inline]
    pub fn offset(&self, index: usize) -> [f32; 3] {
        let (row, col) = (index / self.width, index % self.width);
        let (idx, w) = &self.row_taps[row];
        let mut acc = [0.0f32; 3];
        for t in 0..4 {
            let v = self.rows[idx[t] as usize * self.width + col];
            for a in 0..3 {
                acc[a] += w[t] * v[a];
            }
        }
        acc
    }
}

/// For each of `output` samples, the four input taps and weights of bicubic interpolation with
/// half-pixel centres and clamped borders (`align_corners = False`, cubic coefficient -0.75,
/// as PyTorch's bicubic upsampling that the original used).
fn bicubic_taps(input: usize, output: usize) -> Vec<([u32; 4], [f32; 4])> {
    const A: f32 = -0.75;
    let scale = input as f32 / output as f32;
    let last = input as i64 - 1;
    (0..output)
        .map(|o| {
            let src = (o as f32 + 0.5) * scale - 0.5;
            let base = src.floor();
            let t = src - base;
            let base = base as i64;
            let idx = std::array::from_fn(|k| (base - 1 + k as i64).clamp(0, last) as u32);
            let w0 = ((A * (t + 1.0) - 5.0 * A) * (t + 1.0) + 8.0 * A) * (t + 1.0) - 4.0 * A;
            let w1 = ((A + 2.0) * t - (A + 3.0)) * t * t + 1.0;
            let s = 1.0 - t;
            let w2 = ((A + 2.0) * s - (A + 3.0)) * s * s + 1.0;
            (idx, [w0, w1, w2, 1.0 - w0 - w1 - w2])
        })
        .collect()
}

/// Drop each point independently with probability `p`.
pub fn drop_points(cloud: &PointCloud, p: f32, rng: &mut Rng) -> Result<PointCloud, CloudError> {
    if !(0.0..1.0).contains(&p) {
        return Err(CloudError::BadProbability(p));
    }
    let kept: Vec<u32> = (0..cloud.len() as u32).filter(|_| !rng.bernoulli(p)).collect();
    Ok(cloud.select(&kept))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::PointKind;

    #[test]
    fn bicubic_weights_sum_to_one_and_interpolate_constants() {
        for (i, o) in [(1, 5), (3, 40), (32, 480), (40, 640)] {
            for (_, w) in bicubic_taps(i, o) {
                assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            }
        }
        // At scale one every output sample is its input sample.
        for (o, (idx, w)) in bicubic_taps(8, 8).iter().enumerate() {
            assert_eq!(idx[1] as usize, o);
            assert!((w[1] - 1.0).abs() < 1e-6 && w[0].abs() < 1e-6 && w[2].abs() < 1e-6);
        }
        // Halfway between two samples the inner taps weigh 0.59375 and the outer -0.09375
        // (Keys' kernel with a = -0.75, PyTorch's).
        let (_, w) = bicubic_taps(2, 1)[0];
        assert!(
            (w[1] - 0.59375).abs() < 1e-5 && (w[0] + 0.09375).abs() < 1e-5,
            "{w:?}"
        );
    }

    #[test]
    fn noise_is_small_smooth_and_seeded() {
        let noise = SmoothNoise::default();
        let (w, h) = (480, 640);
        let field = noise.field(w, h, &mut Rng::seed_from_u64(11));
        let again = noise.field(w, h, &mut Rng::seed_from_u64(11));
        let mut max_abs = 0.0f32;
        let mut max_step = 0.0f32;
        let mut sum_sq = 0.0f64;
        for i in 0..w * h {
            let o = field.offset(i);
            assert_eq!(o, again.offset(i));
            max_abs = max_abs.max(o.iter().fold(0.0, |m, v| m.max(v.abs())));
            sum_sq += o.iter().map(|v| f64::from(v * v)).sum::<f64>();
            if i % w + 1 < w {
                let n = field.offset(i + 1);
                max_step = max_step.max((0..3).fold(0.0, |m, a| m.max((n[a] - o[a]).abs())));
            }
        }
        assert!(sum_sq > 0.0, "the field must not be all zero");
        // sigma <= 2 mm: offsets beyond 5 sigma_max would mean a scaling bug.
        assert!(max_abs < 0.01, "largest offset {max_abs}");
        // Smooth: neighbouring pixels differ by a small fraction of the offset size.
        assert!(max_step < 0.25 * max_abs, "step {max_step} vs size {max_abs}");
    }

    #[test]
    fn dropout_keeps_about_the_rest() {
        let cloud =
            PointCloud::of_kind(vec![[0.0; 3]; 10_000], vec![[0; 3]; 10_000], PointKind::Current).unwrap();
        let kept = drop_points(&cloud, 0.3, &mut Rng::seed_from_u64(2)).unwrap();
        assert!((6_700..7_300).contains(&kept.len()), "{}", kept.len());
        assert_eq!(
            drop_points(&cloud, 0.0, &mut Rng::seed_from_u64(2))
                .unwrap()
                .len(),
            10_000
        );
        assert_eq!(
            drop_points(&cloud, 1.0, &mut Rng::seed_from_u64(2)),
            Err(CloudError::BadProbability(1.0))
        );
    }
}
