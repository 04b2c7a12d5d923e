//! The set abstraction's message stage on the host, forward and backward, fused.
//!
//! burn runs the stage as some thirty whole-tensor operations over `[messages, channels]`
//! tensors (a gather, two masked norms of a dozen passes each, two ReLUs, a matmul, a masked
//! sum, and as many again backwards). Each is a full trip through memory of tens of megabytes
//! at the paper's sizes, so the step was bound by memory traffic, not arithmetic. Here each
//! pass visits a message once, a tile of messages stays in cache between the gather, the norm
//! and the matmul, and only one `[messages, out]` buffer lives from the forward pass to the
//! backward one: six trips through memory instead of about forty.
//!
//! Samples are independent (each has its own norm statistics and its own input rows), so they
//! run in parallel, one sample per task; inside a sample everything runs in a fixed order,
//! so the results are the same bits whatever the number of threads.
//!
//! The arithmetic runs inside macerator's runtime dispatch: every function below is
//! `#[inline(always)]`, so it is compiled into the widest vector extension the CPU has
//! (AVX2 or AVX-512 on x86, NEON on ARM) and LLVM vectorises its fixed-width loops.

use crate::sampling::NeighbourhoodPlan;
use macerator::{AutoArch, Simd, WithSimd};
use rayon::prelude::*;

/// Instance norm's epsilon, as in [`crate::model::masked_instance_norm`] and PyG's default.
const EPSILON: f64 = 1e-5;

/// Messages per tile: a tile's inputs and outputs (at most 128 x 64 floats each) stay in the
/// first two cache levels between the gather, the matmul and the statistics.
const TILE: usize = 128;

/// The channel widths the fused stage is compiled for: the paper's SA1 (32) and SA2 (64) and
/// the small networks' 16. Any other width runs the composed path.
pub(crate) fn supported(hidden: usize, output: usize) -> bool {
    matches!((hidden, output), (16, 16) | (32, 32) | (64, 64))
}

/// One sample's norm statistics: per channel, the mean and `1 / sqrt(var + eps)`.
#[derive(Debug, Clone, Default)]
pub(crate) struct SampleStats {
    mean1: Vec<f32>,
    inv1: Vec<f32>,
    mean2: Vec<f32>,
    inv2: Vec<f32>,
}

/// What the forward pass keeps for the backward one, per sample.
#[derive(Debug, Clone)]
pub(crate) struct Saved {
    /// The second layer's pre-norm output of every message of the sample, `[messages,
    /// output]`. One buffer per sample: each stays under glibc's 32 MiB mmap ceiling, so after
    /// the first step it comes from the heap instead of fresh, zero-filled pages.
    stores: Vec<Vec<f32>>,
    stats: Vec<SampleStats>,
}

/// The stage's inputs, on the host.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Inputs<'a> {
    /// The first layer's per-point terms, `[plan.input_rows(), hidden]`.
    pub a: &'a [f32],
    /// Its per-centre terms, `[plan.centre_rows(), hidden]`.
    pub bc: &'a [f32],
    /// The second layer's weight, `[hidden, output]`.
    pub w2: &'a [f32],
    pub hidden: usize,
    pub output: usize,
    pub plan: &'a NeighbourhoodPlan,
}

/// The forward pass: for every centre, `Σ_j relu(norm2(relu(norm1(a[j] - bc[c])) · w2))` over
/// its real neighbours j, each norm's statistics over all messages of the centre's sample.
///
/// The result is `[plan.centre_rows(), output]`, zero at padded centres. With `keep`, also
/// what [`backward`] needs.
///
/// # Panics
/// If the widths are not [`supported`] or a slice's length disagrees with the plan.
pub(crate) fn forward(inputs: Inputs<'_>, keep: bool) -> (Vec<f32>, Option<Saved>) {
    let Inputs {
        a,
        bc,
        w2,
        hidden,
        output,
        plan,
    } = inputs;
    assert_eq!(a.len(), plan.input_rows() * hidden, "point terms");
    assert_eq!(bc.len(), plan.centre_rows() * hidden, "centre terms");
    assert_eq!(w2.len(), hidden * output, "weight");
    let mut y = vec![0.0f32; plan.centre_rows() * output];
    let (stores, stats): (Vec<Vec<f32>>, Vec<SampleStats>) = {
        let jobs: Vec<_> = y
            .chunks_mut(plan.centres_per_sample() * output)
            .enumerate()
            .collect();
        jobs.into_par_iter()
            .map(|(b, y)| {
                let mut store = vec![0.0f32; plan.sample_messages(b).len() * output];
                let job = SampleJob {
                    a,
                    bc,
                    w2,
                    plan,
                    sample: b,
                };
                let stats = {
                    let store = &mut store[..];
                    match (hidden, output) {
                        (16, 16) => AutoArch::new().dispatch(Forward::<16, 16> { job, y, store }),
                        (32, 32) => AutoArch::new().dispatch(Forward::<32, 32> { job, y, store }),
                        (64, 64) => AutoArch::new().dispatch(Forward::<64, 64> { job, y, store }),
                        _ => panic!("message sum widths {hidden} x {output} are not compiled"),
                    }
                };
                (store, stats)
            })
            .unzip()
    };
    let saved = keep.then_some(Saved { stores, stats });
    (y, saved)
}

/// Gradients of [`forward`]'s inputs given the output's gradient `dy`: `(da, dbc, dw2)`.
pub(crate) fn backward(inputs: Inputs<'_>, saved: Saved, dy: &[f32]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let Inputs {
        a,
        bc,
        w2,
        hidden,
        output,
        plan,
    } = inputs;
    assert_eq!(dy.len(), plan.centre_rows() * output, "output gradient");
    let Saved { mut stores, stats } = saved;
    let mut w2t = vec![0.0f32; hidden * output];
    for k in 0..hidden {
        for j in 0..output {
            w2t[j * hidden + k] = w2[k * output + j];
        }
    }
    let mut da = vec![0.0f32; plan.input_rows() * hidden];
    let mut dbc = vec![0.0f32; plan.centre_rows() * hidden];
    let partial_dw2: Vec<Vec<f64>> = {
        let da_parts = da.chunks_mut(plan.rows_per_sample() * hidden);
        let dbc_parts = dbc.chunks_mut(plan.centres_per_sample() * hidden);
        let jobs: Vec<_> = da_parts
            .zip(dbc_parts)
            .zip(stores.iter_mut().map(|s| &mut s[..]))
            .zip(stats)
            .enumerate()
            .collect();
        let w2t = &w2t;
        jobs.into_par_iter()
            .map(|(b, (((da, dbc), store), stats))| {
                let job = SampleJob {
                    a,
                    bc,
                    w2,
                    plan,
                    sample: b,
                };
                macro_rules! run {
                    ($i:literal, $o:literal) => {
                        AutoArch::new().dispatch(Backward::<$i, $o> {
                            job,
                            w2t,
                            dy,
                            store,
                            stats,
                            da,
                            dbc,
                        })
                    };
                }
                match (hidden, output) {
                    (16, 16) => run!(16, 16),
                    (32, 32) => run!(32, 32),
                    (64, 64) => run!(64, 64),
                    _ => panic!("message sum widths {hidden} x {output} are not compiled"),
                }
            })
            .collect()
    };
    let mut dw2 = vec![0.0f64; hidden * output];
    for partial in &partial_dw2 {
        for (total, v) in dw2.iter_mut().zip(partial) {
            *total += v;
        }
    }
    (da, dbc, dw2.into_iter().map(|v| v as f32).collect())
}

/// What every per-sample pass reads.
#[derive(Clone, Copy)]
struct SampleJob<'a> {
    a: &'a [f32],
    bc: &'a [f32],
    w2: &'a [f32],
    plan: &'a NeighbourhoodPlan,
    sample: usize,
}

impl SampleJob<'_> {
    /// The sample's centres as `(centre row, its messages' global range)`.
    #[inline(always)]
    fn centres(&self) -> impl Iterator<Item = (usize, std::ops::Range<usize>)> + '_ {
        let first = self.sample * self.plan.centres_per_sample();
        (first..first + self.plan.centres_per_sample()).map(|row| (row, self.plan.centre_messages(row)))
    }

    #[inline(always)]
    fn row<const N: usize>(values: &[f32], row: usize) -> &[f32; N] {
        let start = row * N;
        values[start..start + N]
            .try_into()
            .unwrap_or_else(|_| unreachable!("rows are N wide"))
    }

    /// Message `m`'s first-layer pre-activation, `a[neighbour] - bc[centre]`.
    #[inline(always)]
    fn pre_activation<const I: usize>(&self, centre: &[f32; I], m: usize) -> [f32; I] {
        let a = Self::row::<I>(self.a, self.plan.neighbour(m));
        let mut x = [0.0f32; I];
        for c in 0..I {
            x[c] = a[c] - centre[c];
        }
        x
    }
}

// `std::array::from_fn` and closures are not inlined for certain, and what is not inlined
// runs without the dispatched vector extension (and once ran at a tenth of the speed): the
// hot loops below use these instead.

#[inline(always)]
fn array<const N: usize>(values: &[f32]) -> [f32; N] {
    let mut out = [0.0f32; N];
    out.copy_from_slice(&values[..N]);
    out
}

/// `relu((x - mean) * inv)`.
#[inline(always)]
fn normalise_relu<const N: usize>(x: &[f32; N], mean: &[f32; N], inv: &[f32; N]) -> [f32; N] {
    let mut out = [0.0f32; N];
    for c in 0..N {
        out[c] = ((x[c] - mean[c]) * inv[c]).max(0.0);
    }
    out
}

/// Per-channel `sum / n` as f32.
#[inline(always)]
fn means<const N: usize>(sum: &[f64; N], n: f64) -> [f32; N] {
    let mut out = [0.0f32; N];
    for c in 0..N {
        out[c] = (sum[c] / n) as f32;
    }
    out
}

/// One tile of the forward pass's second step: the tile's rectified messages times `w2`,
/// written to the store, and their moments.
#[inline(always)]
fn forward_tile<const I: usize, const O: usize>(
    tile: &[[f32; I]],
    w2: &[[f32; O]],
    out: &mut [[f32; O]],
    moments: &mut Moments<O>,
    first: bool,
) {
    rows_times::<I, O>(tile, w2, out);
    if first {
        moments.shift = out[0];
    }
    let (mut sum, mut squares) = ([0.0f32; O], [0.0f32; O]);
    for r in out.iter() {
        for c in 0..O {
            let d = r[c] - moments.shift[c];
            sum[c] += d;
            squares[c] += d * d;
        }
    }
    moments.add_partial(&sum, &squares, tile.len());
}

/// Per-channel sums in f64 of values shifted by the first one seen, so that the variance
/// `E[(x - s)^2] - E[x - s]^2` loses nothing to cancellation when the mean is large.
#[derive(Clone, Copy)]
struct Moments<const N: usize> {
    shift: [f32; N],
    sum: [f64; N],
    squares: [f64; N],
    count: usize,
}

impl<const N: usize> Moments<N> {
    #[inline(always)]
    fn new() -> Self {
        Self {
            shift: [0.0; N],
            sum: [0.0; N],
            squares: [0.0; N],
            count: 0,
        }
    }

    /// Add rows whose per-channel partial sums (of `x - shift` and its square) were taken
    /// in f32 over a short run.
    #[inline(always)]
    fn add_partial(&mut self, sum: &[f32; N], squares: &[f32; N], rows: usize) {
        for c in 0..N {
            self.sum[c] += f64::from(sum[c]);
            self.squares[c] += f64::from(squares[c]);
        }
        self.count += rows;
    }

    /// `(mean, 1 / sqrt(var + eps))` per channel.
    #[inline(always)]
    fn finish(&self) -> (Vec<f32>, Vec<f32>) {
        let n = self.count.max(1) as f64;
        let mut mean = vec![0.0; N];
        let mut inv = vec![0.0; N];
        for c in 0..N {
            let m = self.sum[c] / n;
            let var = (self.squares[c] / n - m * m).max(0.0);
            mean[c] = (f64::from(self.shift[c]) + m) as f32;
            inv[c] = (1.0 / (var + EPSILON).sqrt()) as f32;
        }
        (mean, inv)
    }
}

/// `out[t] = x[t] · w` for each row t: `x` `[rows, I]`, `w` `[I, O]`, `out` `[rows, O]`.
#[inline(always)]
fn rows_times<const I: usize, const O: usize>(x: &[[f32; I]], w: &[[f32; O]], out: &mut [[f32; O]]) {
    for (xr, or) in x.iter().zip(out.iter_mut()) {
        let mut acc = [0.0f32; O];
        for (k, wr) in w.iter().enumerate().take(I) {
            let v = xr[k];
            for j in 0..O {
                acc[j] += v * wr[j];
            }
        }
        *or = acc;
    }
}

/// `acc += xᵀ · y`: `x` `[rows, I]`, `y` `[rows, O]`, `acc` `[I, O]`.
#[inline(always)]
fn add_transposed_product<const I: usize, const O: usize>(
    x: &[[f32; I]],
    y: &[[f32; O]],
    acc: &mut [[f32; O]; I],
) {
    for (k, acc_row) in acc.iter_mut().enumerate() {
        let mut row = *acc_row;
        for (xr, yr) in x.iter().zip(y) {
            let v = xr[k];
            for j in 0..O {
                row[j] += v * yr[j];
            }
        }
        *acc_row = row;
    }
}

struct Forward<'a, const I: usize, const O: usize> {
    job: SampleJob<'a>,
    y: &'a mut [f32],
    store: &'a mut [f32],
}

impl<const I: usize, const O: usize> WithSimd for Forward<'_, I, O> {
    type Output = SampleStats;

    #[inline(always)]
    fn with_simd<S: Simd>(self) -> SampleStats {
        self.run()
    }
}

impl<const I: usize, const O: usize> Forward<'_, I, O> {
    #[inline(always)]
    fn run(self) -> SampleStats {
        let job = self.job;
        let base = job.plan.sample_messages(job.sample).start;
        let store: &mut [[f32; O]] = self.store.as_chunks_mut::<O>().0;
        let y: &mut [[f32; O]] = self.y.as_chunks_mut::<O>().0;
        let w2: &[[f32; O]] = job.w2.as_chunks::<O>().0;

        // Pass 1: the first norm's statistics.
        let mut moments1 = Moments::<I>::new();
        let mut shifted = false;
        for (row, messages) in job.centres() {
            let centre = SampleJob::row::<I>(job.bc, row);
            let (mut sum, mut squares) = ([0.0f32; I], [0.0f32; I]);
            for m in messages.clone() {
                let x = job.pre_activation::<I>(centre, m);
                if !shifted {
                    moments1.shift = x;
                    shifted = true;
                }
                for c in 0..I {
                    let d = x[c] - moments1.shift[c];
                    sum[c] += d;
                    squares[c] += d * d;
                }
            }
            moments1.add_partial(&sum, &squares, messages.len());
        }
        let (mean1, inv1) = moments1.finish();
        let mean1: [f32; I] = array(&mean1);
        let inv1: [f32; I] = array(&inv1);

        // Pass 2: tiles of normalised, rectified messages times w2, stored, with the second
        // norm's statistics.
        let mut moments2 = Moments::<O>::new();
        let mut tile = [[0.0f32; I]; TILE];
        let mut filled = 0;
        let mut tile_start = 0;
        for (row, messages) in job.centres() {
            let centre = SampleJob::row::<I>(job.bc, row);
            for m in messages {
                let x = job.pre_activation::<I>(centre, m);
                tile[filled] = normalise_relu(&x, &mean1, &inv1);
                filled += 1;
                if filled == TILE {
                    let out = &mut store[tile_start..tile_start + TILE];
                    forward_tile::<I, O>(&tile, w2, out, &mut moments2, tile_start == 0);
                    tile_start += TILE;
                    filled = 0;
                }
            }
        }
        if filled > 0 {
            let out = &mut store[tile_start..tile_start + filled];
            forward_tile::<I, O>(&tile[..filled], w2, out, &mut moments2, tile_start == 0);
        }
        let (mean2, inv2) = moments2.finish();
        let mean2a: [f32; O] = array(&mean2);
        let inv2a: [f32; O] = array(&inv2);

        // Pass 3: normalise, rectify and sum each centre's messages.
        let first_row = job.sample * job.plan.centres_per_sample();
        for (row, messages) in job.centres() {
            let mut acc = [0.0f32; O];
            for m in messages {
                let h = &store[m - base];
                for c in 0..O {
                    acc[c] += ((h[c] - mean2a[c]) * inv2a[c]).max(0.0);
                }
            }
            y[row - first_row] = acc;
        }
        SampleStats {
            mean1: mean1.to_vec(),
            inv1: inv1.to_vec(),
            mean2,
            inv2,
        }
    }
}

struct Backward<'a, const I: usize, const O: usize> {
    job: SampleJob<'a>,
    /// `w2` transposed, `[O, I]`.
    w2t: &'a [f32],
    dy: &'a [f32],
    store: &'a mut [f32],
    stats: SampleStats,
    da: &'a mut [f32],
    dbc: &'a mut [f32],
}

impl<const I: usize, const O: usize> WithSimd for Backward<'_, I, O> {
    type Output = Vec<f64>;

    #[inline(always)]
    fn with_simd<S: Simd>(self) -> Vec<f64> {
        self.run()
    }
}

impl<const I: usize, const O: usize> Backward<'_, I, O> {
    #[inline(always)]
    fn run(self) -> Vec<f64> {
        let job = self.job;
        let base = job.plan.sample_messages(job.sample).start;
        let messages_in_sample = job.plan.sample_messages(job.sample).len().max(1) as f64;
        let store: &mut [[f32; O]] = self.store.as_chunks_mut::<O>().0;
        let w2t: &[[f32; I]] = self.w2t.as_chunks::<I>().0;
        let da: &mut [[f32; I]] = self.da.as_chunks_mut::<I>().0;
        let dbc: &mut [[f32; I]] = self.dbc.as_chunks_mut::<I>().0;
        let (mean1, inv1): ([f32; I], [f32; I]) = (array(&self.stats.mean1), array(&self.stats.inv1));
        let (mean2, inv2): ([f32; O], [f32; O]) = (array(&self.stats.mean2), array(&self.stats.inv2));
        let first_row = job.sample * job.plan.centres_per_sample();
        let first_input = job.sample * job.plan.rows_per_sample();

        // Pass 1: the second norm's backward needs mean(g) and mean(g · n2) over the sample,
        // g being the output gradient where the ReLU passed it.
        let (mut sum_g, mut sum_gn) = ([0.0f64; O], [0.0f64; O]);
        for (row, messages) in job.centres() {
            let dy = SampleJob::row::<O>(self.dy, row);
            let (mut g_part, mut gn_part) = ([0.0f32; O], [0.0f32; O]);
            for m in messages {
                let h = &store[m - base];
                for c in 0..O {
                    let n = (h[c] - mean2[c]) * inv2[c];
                    let g = if n > 0.0 { dy[c] } else { 0.0 };
                    g_part[c] += g;
                    gn_part[c] += g * n;
                }
            }
            for c in 0..O {
                sum_g[c] += f64::from(g_part[c]);
                sum_gn[c] += f64::from(gn_part[c]);
            }
        }
        let mean_g: [f32; O] = means(&sum_g, messages_in_sample);
        let mean_gn: [f32; O] = means(&sum_gn, messages_in_sample);

        // Pass 2: per tile, the second layer's input gradient dh2, the weight gradient
        // r1ᵀ·dh2, and dn1 = (dh2 · w2ᵀ) where the first ReLU passed, written over the
        // tile's stored rows (no longer needed); with the first norm's backward sums.
        let mut dw2 = vec![0.0f64; I * O];
        let (mut sum_d, mut sum_dn) = ([0.0f64; I], [0.0f64; I]);
        let mut r1 = [[0.0f32; I]; TILE];
        let mut dh2 = [[0.0f32; O]; TILE];
        let mut dr1 = [[0.0f32; I]; TILE];
        let mut filled = 0;
        let mut tile_start = 0;
        for (row, messages) in job.centres() {
            let centre = SampleJob::row::<I>(job.bc, row);
            let dy = SampleJob::row::<O>(self.dy, row);
            for m in messages {
                let h = &store[m - base];
                let target = &mut dh2[filled];
                for c in 0..O {
                    let n = (h[c] - mean2[c]) * inv2[c];
                    let g = if n > 0.0 { dy[c] } else { 0.0 };
                    target[c] = (g - mean_g[c] - n * mean_gn[c]) * inv2[c];
                }
                let x = job.pre_activation::<I>(centre, m);
                r1[filled] = normalise_relu(&x, &mean1, &inv1);
                filled += 1;
                if filled == TILE {
                    let tile = BackwardTile {
                        r1: &r1,
                        dh2: &dh2,
                        dr1: &mut dr1,
                        w2t,
                        out: &mut store[tile_start..tile_start + TILE],
                    };
                    tile.run(&mut dw2, &mut sum_d, &mut sum_dn);
                    tile_start += TILE;
                    filled = 0;
                }
            }
        }
        if filled > 0 {
            let tile = BackwardTile {
                r1: &r1[..filled],
                dh2: &dh2[..filled],
                dr1: &mut dr1[..filled],
                w2t,
                out: &mut store[tile_start..tile_start + filled],
            };
            tile.run(&mut dw2, &mut sum_d, &mut sum_dn);
        }
        let mean_d: [f32; I] = means(&sum_d, messages_in_sample);
        let mean_dn: [f32; I] = means(&sum_dn, messages_in_sample);

        // Pass 3: the first norm's backward gives each message's pre-activation gradient,
        // which goes to its neighbour's row of `a` and, negated, to its centre's row of `bc`.
        for (row, messages) in job.centres() {
            let centre = SampleJob::row::<I>(job.bc, row);
            let mut centre_grad = [0.0f32; I];
            for m in messages {
                let x = job.pre_activation::<I>(centre, m);
                let d = &store[m - base];
                let target = &mut da[job.plan.neighbour(m) - first_input];
                for c in 0..I {
                    let n = (x[c] - mean1[c]) * inv1[c];
                    let g = (d[c] - mean_d[c] - n * mean_dn[c]) * inv1[c];
                    target[c] += g;
                    centre_grad[c] -= g;
                }
            }
            dbc[row - first_row] = centre_grad;
        }
        dw2
    }
}

/// One tile of the backward pass's second step.
struct BackwardTile<'a, const I: usize, const O: usize> {
    r1: &'a [[f32; I]],
    dh2: &'a [[f32; O]],
    dr1: &'a mut [[f32; I]],
    w2t: &'a [[f32; I]],
    /// The tile's stored rows, which receive dn1 in their first I channels.
    out: &'a mut [[f32; O]],
}

impl<const I: usize, const O: usize> BackwardTile<'_, I, O> {
    #[inline(always)]
    fn run(self, dw2: &mut [f64], sum_d: &mut [f64; I], sum_dn: &mut [f64; I]) {
        let mut dw2_tile = [[0.0f32; O]; I];
        add_transposed_product::<I, O>(self.r1, self.dh2, &mut dw2_tile);
        for (k, row) in dw2_tile.iter().enumerate() {
            for j in 0..O {
                dw2[k * O + j] += f64::from(row[j]);
            }
        }
        rows_times::<O, I>(self.dh2, self.w2t, self.dr1);
        let (mut d_part, mut dn_part) = ([0.0f32; I], [0.0f32; I]);
        for ((g, r), out) in self.dr1.iter().zip(self.r1).zip(self.out.iter_mut()) {
            for c in 0..I {
                let d = if r[c] > 0.0 { g[c] } else { 0.0 };
                out[c] = d;
                d_part[c] += d;
                dn_part[c] += d * r[c];
            }
        }
        for c in 0..I {
            sum_d[c] += f64::from(d_part[c]);
            sum_dn[c] += f64::from(dn_part[c]);
        }
    }
}
