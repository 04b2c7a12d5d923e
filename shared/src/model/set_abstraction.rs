use super::shared_mlp::{SharedMlp, SharedMlpConfig};
use burn::prelude::*;

/// Configuration of a [`SetAbstraction`] layer. Sampling ratio, radius and neighbour count
/// belong to the host-side index builder ([`super::batch::SamplingPlan`]); this holds the
/// network.
#[derive(Config, Debug)]
pub struct SetAbstractionConfig {
    /// Feature width of the input points (the relative position's 3 are added to it).
    pub input_features: usize,
    /// Hidden widths, then the output width, of the message MLP.
    pub mlp: Vec<usize>,
}

impl SetAbstractionConfig {
    pub fn init(&self, device: &Device) -> SetAbstraction {
        let mut channels = vec![self.input_features + 3];
        channels.extend_from_slice(&self.mlp);
        SetAbstraction {
            mlp: SharedMlpConfig::new(channels).init(device),
        }
    }
}

/// One PointNet++ set abstraction: each centre's neighbours send
/// `mlp([features_j, p_j - p_centre])`, and the centre sums them (the paper's additive
/// aggregation, where PyG's `PointNetConv` default is max).
#[derive(Module, Debug)]
pub struct SetAbstraction {
    mlp: SharedMlp,
}

/// Where the centres and their neighbours are, as flat indices into the batch's
/// `[batch * points]` rows. Built on the host (see [`super::batch`]).
#[derive(Debug, Clone)]
pub struct SetAbstractionIndices {
    /// `[batch * centres]`.
    pub centres: Tensor<1, Int>,
    /// `[batch * centres * neighbours]`.
    pub neighbours: Tensor<1, Int>,
    /// `[batch, centres, 1]`: 1 for a real centre, 0 for padding.
    pub centre_mask: Tensor<3>,
    pub centres_per_sample: usize,
    pub neighbours_per_centre: usize,
}

impl SetAbstraction {
    /// # Shapes
    /// - `positions`: `[batch, points, 3]`
    /// - `features`: `[batch, points, input_features]`
    /// - output: centre positions `[batch, centres, 3]` and features `[batch, centres, out]`,
    ///   zero at padded centres
    pub fn forward(
        &self,
        positions: Tensor<3>,
        features: Tensor<3>,
        indices: &SetAbstractionIndices,
    ) -> (Tensor<3>, Tensor<3>) {
        let [batch, points, channels] = features.dims();
        let (s, k) = (indices.centres_per_sample, indices.neighbours_per_centre);
        let flat_positions = positions.reshape([batch * points, 3]);
        let flat_features = features.reshape([batch * points, channels]);
        let centres = flat_positions
            .clone()
            .select(0, indices.centres.clone())
            .reshape([batch, s, 3]);
        let grouped_positions = flat_positions
            .select(0, indices.neighbours.clone())
            .reshape([batch, s, k, 3]);
        let relative = grouped_positions - centres.clone().unsqueeze_dim::<4>(2);
        let grouped_features = flat_features
            .select(0, indices.neighbours.clone())
            .reshape([batch, s, k, channels]);
        let messages = Tensor::cat(vec![grouped_features, relative], 3).reshape([batch, s * k, channels + 3]);
        // The norm's statistics run over every (centre, neighbour) message of a sample, as in
        // the original, where PyG's InstanceNorm got the messages' batch vector.
        let message_mask = indices
            .centre_mask
            .clone()
            .unsqueeze_dim::<4>(2)
            .repeat_dim(2, k)
            .reshape([batch, s * k, 1]);
        let encoded = self.mlp.forward(messages, Some(&message_mask));
        let out = encoded.dims()[2];
        let summed = encoded
            .reshape([batch, s, k, out])
            .sum_dim(2)
            .reshape([batch, s, out]);
        (centres, summed * indices.centre_mask.clone())
    }
}
