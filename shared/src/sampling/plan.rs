use super::Neighbourhoods;
use std::ops::Range;

/// Which messages a set abstraction sums, for a whole batch, on the host: every real centre's
/// real neighbours (the radius query's hits, never its padding), as compressed rows.
///
/// Rows are global: sample `b`'s input rows are `b * rows_per_sample ..`, its centre rows
/// `b * centres_per_sample ..`, as in the padded tensors the layers see. Padded centres have
/// no messages. A sample's messages are contiguous, in centre order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NeighbourhoodPlan {
    batch: usize,
    rows_per_sample: usize,
    centres_per_sample: usize,
    /// `batch * centres_per_sample + 1` offsets into `neighbours`.
    offsets: Vec<u32>,
    /// Each message's neighbour, as a global input row.
    neighbours: Vec<u32>,
}

/// Why a plan could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlanError {
    #[error("sample {sample} has {centres} centres, more than the {limit} the batch pads to")]
    TooManyCentres {
        sample: usize,
        centres: usize,
        limit: usize,
    },
    #[error("sample {sample}'s neighbour {index} is outside its {rows} rows")]
    OutOfRange { sample: usize, index: u32, rows: usize },
    #[error("the batch has more messages than 32-bit offsets can hold")]
    TooLarge,
}

impl NeighbourhoodPlan {
    /// The plan for samples whose neighbourhoods are `samples` (one per sample, indices into
    /// the sample's own rows), padded to `rows_per_sample` input rows and `centres_per_sample`
    /// centres.
    pub fn new(
        samples: &[&Neighbourhoods],
        rows_per_sample: usize,
        centres_per_sample: usize,
    ) -> Result<Self, PlanError> {
        let total: usize = samples
            .iter()
            .map(|n| n.hits.iter().map(|&h| h as usize).sum::<usize>())
            .sum();
        if total > u32::MAX as usize || samples.len() * rows_per_sample > u32::MAX as usize {
            return Err(PlanError::TooLarge);
        }
        let mut offsets = Vec::with_capacity(samples.len() * centres_per_sample + 1);
        let mut neighbours = Vec::with_capacity(total);
        offsets.push(0);
        for (sample, n) in samples.iter().enumerate() {
            if n.len() > centres_per_sample {
                return Err(PlanError::TooManyCentres {
                    sample,
                    centres: n.len(),
                    limit: centres_per_sample,
                });
            }
            let base = (sample * rows_per_sample) as u32;
            for c in 0..n.len() {
                let hits = &n.row(c)[..n.hits[c] as usize];
                if let Some(&index) = hits.iter().find(|&&i| i as usize >= rows_per_sample) {
                    return Err(PlanError::OutOfRange {
                        sample,
                        index,
                        rows: rows_per_sample,
                    });
                }
                neighbours.extend(hits.iter().map(|&i| base + i));
                offsets.push(neighbours.len() as u32);
            }
            for _ in n.len()..centres_per_sample {
                offsets.push(neighbours.len() as u32);
            }
        }
        Ok(Self {
            batch: samples.len(),
            rows_per_sample,
            centres_per_sample,
            offsets,
            neighbours,
        })
    }

    pub fn batch(&self) -> usize {
        self.batch
    }

    pub fn rows_per_sample(&self) -> usize {
        self.rows_per_sample
    }

    pub fn centres_per_sample(&self) -> usize {
        self.centres_per_sample
    }

    /// Input rows of the whole batch.
    pub fn input_rows(&self) -> usize {
        self.batch * self.rows_per_sample
    }

    /// Centre rows of the whole batch, padding included.
    pub fn centre_rows(&self) -> usize {
        self.batch * self.centres_per_sample
    }

    /// Messages of the whole batch.
    pub fn messages(&self) -> usize {
        self.neighbours.len()
    }

    /// Centre row `row`'s messages.
    #[inline(always)]
    pub fn centre_messages(&self, row: usize) -> Range<usize> {
        self.offsets[row] as usize..self.offsets[row + 1] as usize
    }

    /// Sample `b`'s messages.
    pub fn sample_messages(&self, b: usize) -> Range<usize> {
        let first = b * self.centres_per_sample;
        self.offsets[first] as usize..self.offsets[first + self.centres_per_sample] as usize
    }

    /// Message `m`'s neighbour, a global input row.
    #[inline(always)]
    pub fn neighbour(&self, m: usize) -> usize {
        self.neighbours[m] as usize
    }

    /// Real neighbours per centre row (0 for padded centres).
    pub fn hits(&self) -> Vec<f32> {
        self.offsets.windows(2).map(|w| (w[1] - w[0]) as f32).collect()
    }

    /// The padded form the composed path gathers with: `k` input rows per centre row (the
    /// real hits, then the centre's first hit again, or the sample's first row for a padded
    /// centre) and a 1 / 0 mask of which are real.
    pub fn padded(&self, k: usize) -> (Vec<i64>, Vec<f32>) {
        let mut indices = Vec::with_capacity(self.centre_rows() * k);
        let mut mask = Vec::with_capacity(self.centre_rows() * k);
        for row in 0..self.centre_rows() {
            let messages = self.centre_messages(row);
            let sample_first = (row / self.centres_per_sample.max(1) * self.rows_per_sample) as i64;
            let fill = self
                .neighbours
                .get(messages.start)
                .filter(|_| !messages.is_empty())
                .map_or(sample_first, |&n| i64::from(n));
            let real = messages.len().min(k);
            indices.extend(
                self.neighbours[messages.start..messages.start + real]
                    .iter()
                    .map(|&n| i64::from(n)),
            );
            indices.extend(std::iter::repeat_n(fill, k - real));
            mask.extend(std::iter::repeat_n(1.0f32, real));
            mask.extend(std::iter::repeat_n(0.0f32, k - real));
        }
        (indices, mask)
    }
}
