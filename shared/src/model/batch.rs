//! Batches of clouds of different sizes, padded, with the set-abstraction indices computed on
//! the host.
//!
//! Each sample keeps its own points, centres and neighbours; shorter samples are padded to the
//! longest. Padded points are never any real centre's neighbour, padded centres point at the
//! sample's first point and are masked out of every norm, sum and softmax, so a sample's output
//! does not depend on what it is batched with.

use super::a_pointnet::APointNetIndices;
use super::set_abstraction::SetAbstractionIndices;
use crate::cloud::PointCloud;
use crate::features::{POINT_FEATURES, point_features};
use crate::sampling::{
    FpsStart, NeighbourhoodPlan, Neighbourhoods, SamplingError, furthest_point_sampling, radius_query,
    sample_count,
};
use burn::prelude::*;
use rayon::prelude::*;
use std::sync::Arc;

/// One set abstraction's sampling: the paper's SA1 is `(0.5, 0.05, 32)`, SA2 `(0.25, 0.2, 32)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayerSampling {
    pub ratio: f32,
    pub radius: f32,
    pub neighbours: usize,
}

/// The host-side sampling of both set abstractions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplingPlan {
    pub layers: [LayerSampling; 2],
}

impl Default for SamplingPlan {
    fn default() -> Self {
        Self {
            layers: [
                LayerSampling {
                    ratio: 0.5,
                    radius: 0.05,
                    neighbours: 32,
                },
                LayerSampling {
                    ratio: 0.25,
                    radius: 0.2,
                    neighbours: 32,
                },
            ],
        }
    }
}

/// One layer's indices for one sample: centres (indices into the layer's input points) and
/// their neighbourhoods.
#[derive(Debug, Clone)]
struct SampleLayer {
    centres: Vec<u32>,
    neighbours: Neighbourhoods,
}

/// A batch ready for A-PointNet.
///
/// # Shapes
/// - `positions`: `[batch, max points, 3]`
/// - `features`: `[batch, max points, POINT_FEATURES]`
#[derive(Debug, Clone)]
pub struct CloudBatch {
    pub positions: Tensor<3>,
    pub features: Tensor<3>,
    pub indices: APointNetIndices,
    /// Real points and final (SA2) centres of each sample.
    pub points: Vec<usize>,
    pub centres: Vec<usize>,
}

impl CloudBatch {
    /// The same batch without autodiff.
    pub fn inner(&self) -> Self {
        Self {
            positions: self.positions.clone().inner(),
            features: self.features.clone().inner(),
            indices: APointNetIndices {
                sa1: self.indices.sa1.inner(),
                sa2: self.indices.sa2.inner(),
            },
            points: self.points.clone(),
            centres: self.centres.clone(),
        }
    }

    /// Sample and pad `clouds`. FPS starts at a point drawn from `seed` per sample and layer
    /// (`FpsStart::Seeded`), so the same seed gives the same batch.
    pub fn new(
        clouds: &[&PointCloud],
        plan: &SamplingPlan,
        seed: u64,
        device: &Device,
    ) -> Result<Self, SamplingError> {
        if clouds.is_empty() || clouds.iter().any(|c| c.is_empty()) {
            return Err(SamplingError::Empty);
        }
        let batch = clouds.len();
        // Samples are independent: their sampling runs in parallel, each from its own seed.
        let per_sample: Vec<Vec<SampleLayer>> = clouds
            .par_iter()
            .enumerate()
            .map(|(b, cloud)| {
                // Each layer samples the previous layer's centres.
                let mut points: Vec<[f32; 3]> = cloud.positions().to_vec();
                let mut layers = Vec::with_capacity(plan.layers.len());
                for (l, layer) in plan.layers.iter().enumerate() {
                    let count = sample_count(points.len(), layer.ratio)?;
                    let start = FpsStart::Seeded(seed ^ ((b as u64) << 8) ^ l as u64);
                    let centres = furthest_point_sampling(&points, count, start)?;
                    let centre_points: Vec<[f32; 3]> = centres.iter().map(|&i| points[i as usize]).collect();
                    let neighbours = radius_query(&points, &centre_points, layer.radius, layer.neighbours)?;
                    layers.push(SampleLayer { centres, neighbours });
                    points = centre_points;
                }
                Ok(layers)
            })
            .collect::<Result<_, SamplingError>>()?;

        let max_points = clouds.iter().map(|c| c.len()).max().unwrap_or(0);
        let mut positions = vec![0.0f32; batch * max_points * 3];
        let mut features = vec![0.0f32; batch * max_points * POINT_FEATURES];
        for (b, cloud) in clouds.iter().enumerate() {
            let base = b * max_points;
            for (i, p) in cloud.positions().iter().enumerate() {
                positions[(base + i) * 3..(base + i) * 3 + 3].copy_from_slice(p);
            }
            let f = point_features(cloud);
            features[base * POINT_FEATURES..base * POINT_FEATURES + f.len()].copy_from_slice(&f);
        }

        // Each layer indexes the rows of its input: the points for SA1, SA1's centres for SA2.
        let mut input_rows = max_points;
        let mut layers = Vec::with_capacity(2);
        for (l, layer) in plan.layers.iter().enumerate() {
            let s = per_sample.iter().map(|p| p[l].centres.len()).max().unwrap_or(0);
            let mut centres = Vec::with_capacity(batch * s);
            let mut mask = Vec::with_capacity(batch * s);
            for (b, sample) in per_sample.iter().enumerate() {
                let base = (b * input_rows) as i64;
                let own = &sample[l];
                centres.extend(own.centres.iter().map(|&i| base + i64::from(i)));
                let pad = s - own.centres.len();
                centres.extend(std::iter::repeat_n(base, pad));
                mask.extend(std::iter::repeat_n(1.0f32, own.centres.len()));
                mask.extend(std::iter::repeat_n(0.0f32, pad));
            }
            let neighbourhoods: Vec<&Neighbourhoods> = per_sample.iter().map(|p| &p[l].neighbours).collect();
            let layer_plan = NeighbourhoodPlan::new(&neighbourhoods, input_rows, s)?;
            let hits = layer_plan.hits();
            layers.push(SetAbstractionIndices {
                centres: Tensor::<1, Int>::from_data(TensorData::new(centres, [batch * s]), device),
                centre_mask: Tensor::<3>::from_data(TensorData::new(mask, [batch, s, 1]), device),
                hits: Tensor::<2>::from_data(TensorData::new(hits, [batch * s, 1]), device),
                plan: Arc::new(layer_plan),
                centres_per_sample: s,
                neighbours_per_centre: layer.neighbours,
            });
            input_rows = s;
        }
        let sa2 = layers.pop().ok_or(SamplingError::Empty)?;
        let sa1 = layers.pop().ok_or(SamplingError::Empty)?;
        Ok(Self {
            positions: Tensor::<3>::from_data(TensorData::new(positions, [batch, max_points, 3]), device),
            features: Tensor::<3>::from_data(
                TensorData::new(features, [batch, max_points, POINT_FEATURES]),
                device,
            ),
            indices: APointNetIndices { sa1, sa2 },
            points: clouds.iter().map(|c| c.len()).collect(),
            centres: per_sample.iter().map(|p| p[1].centres.len()).collect(),
        })
    }
}
