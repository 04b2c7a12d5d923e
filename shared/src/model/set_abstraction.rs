use super::message_sum::{NeighbourhoodPlan, message_sum};
use super::shared_mlp::{SharedMlp, SharedMlpConfig};
use burn::prelude::*;
use std::sync::Arc;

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
            reference: false,
        }
    }
}

/// One PointNet++ set abstraction: each centre's real neighbours j (the radius query's hits,
/// at most its neighbour count) send `mlp([features_j, p_j - p_centre])`, and the centre sums
/// them (the paper's additive aggregation, where PyG's `PointNetConv` default is max). The
/// MLP's instance norms take their statistics over every real message of a sample, as the
/// original's PyG `InstanceNorm` did over the messages' batch vector.
#[derive(Module, Debug)]
pub struct SetAbstraction {
    mlp: SharedMlp,
    /// Run [`SetAbstraction::forward_reference`] in place of the optimised forward (tests and
    /// benchmarks compare the two).
    #[module(skip)]
    reference: bool,
}

/// Where the centres and their neighbours are, for a batch. Built on the host (see
/// [`super::batch`]).
#[derive(Debug, Clone)]
pub struct SetAbstractionIndices {
    /// `[batch * centres]` flat indices into the batch's `[batch * points]` input rows.
    pub centres: Tensor<1, Int>,
    /// `[batch, centres, 1]`: 1 for a real centre, 0 for padding.
    pub centre_mask: Tensor<3>,
    /// `[batch * centres, 1]`: each centre's real neighbours (0 for padding).
    pub hits: Tensor<2>,
    /// The neighbourhoods themselves, on the host.
    pub plan: Arc<NeighbourhoodPlan>,
    pub centres_per_sample: usize,
    pub neighbours_per_centre: usize,
}

impl SetAbstractionIndices {
    /// The same indices without autodiff.
    pub fn inner(&self) -> Self {
        Self {
            centres: self.centres.clone().inner(),
            centre_mask: self.centre_mask.clone().inner(),
            hits: self.hits.clone().inner(),
            ..self.clone()
        }
    }
}

impl SetAbstraction {
    /// This layer computing the plain way ([`Self::forward_reference`]) from now on.
    pub fn into_reference(mut self) -> Self {
        self.reference = true;
        self
    }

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
        self.forward_split(positions, features, indices, None)
    }

    /// [`Self::forward`], with the message stage forced onto the composed path when
    /// `composed` names how it reads rows.
    pub(crate) fn forward_split(
        &self,
        positions: Tensor<3>,
        features: Tensor<3>,
        indices: &SetAbstractionIndices,
        composed: Option<super::message_sum::RowGather>,
    ) -> (Tensor<3>, Tensor<3>) {
        let layers = self.mlp.layers();
        if self.reference || !(self.mlp.normalises() && layers.len() == 3) {
            return self.forward_reference(positions, features, indices);
        }
        let [batch, points, channels] = features.dims();
        let s = indices.centres_per_sample;
        let flat_positions = positions.reshape([batch * points, 3]);
        let flat_features = features.reshape([batch * points, channels]);
        let centres = flat_positions.clone().select(0, indices.centres.clone());
        // The first layer, split into its per-point and per-centre halves (the relative
        // position's rows of W1 are the last three).
        let w1 = layers[0].weight.val();
        let point_terms = Tensor::cat(vec![flat_features, flat_positions], 1).matmul(w1.clone());
        let centre_terms = centres.clone().matmul(w1.narrow(0, channels, 3));
        let summed = match composed {
            None => message_sum(point_terms, centre_terms, layers[1].weight.val(), &indices.plan),
            Some(rows) => super::message_sum::composed_with(
                point_terms,
                centre_terms,
                layers[1].weight.val(),
                &indices.plan,
                rows,
            ),
        };
        // The last layer, after the sum: each of a centre's hits brings one bias.
        let last = &layers[2];
        let mut out = summed.matmul(last.weight.val());
        if let Some(bias) = &last.bias {
            let width = bias.dims()[0];
            out = out + indices.hits.clone() * bias.val().reshape([1, width]);
        }
        let width = out.dims()[1];
        (centres.reshape([batch, s, 3]), out.reshape([batch, s, width]))
    }

    /// The same function computed the plain way, for tests and benchmarks: every message's
    /// `[features_j, p_j - p_centre]` built, the whole MLP (biases included) run on it, the
    /// padding masked out of the norms and the sum. Also what a set abstraction whose MLP is
    /// not three normalised layers runs.
    ///
    /// # Shapes
    /// As [`Self::forward`].
    pub fn forward_reference(
        &self,
        positions: Tensor<3>,
        features: Tensor<3>,
        indices: &SetAbstractionIndices,
    ) -> (Tensor<3>, Tensor<3>) {
        let [batch, points, channels] = features.dims();
        let device = features.device();
        let (s, k) = (indices.centres_per_sample, indices.neighbours_per_centre);
        let (neighbours, mask) = indices.plan.padded(k);
        let neighbours = Tensor::<1, Int>::from_data(TensorData::new(neighbours, [batch * s * k]), &device);
        let message_mask = Tensor::<3>::from_data(TensorData::new(mask, [batch, s * k, 1]), &device);
        let flat_positions = positions.reshape([batch * points, 3]);
        let flat_features = features.reshape([batch * points, channels]);
        let centres = flat_positions
            .clone()
            .select(0, indices.centres.clone())
            .reshape([batch, s, 3]);
        let grouped_positions = flat_positions
            .select(0, neighbours.clone())
            .reshape([batch, s, k, 3]);
        let relative = grouped_positions - centres.clone().unsqueeze_dim::<4>(2);
        let grouped_features = flat_features
            .select(0, neighbours)
            .reshape([batch, s, k, channels]);
        let messages = Tensor::cat(vec![grouped_features, relative], 3).reshape([batch, s * k, channels + 3]);
        let encoded = self.mlp.forward(messages, Some(&message_mask)) * message_mask;
        let out = encoded.dims()[2];
        let summed = encoded
            .reshape([batch, s, k, out])
            .sum_dim(2)
            .reshape([batch, s, out]);
        (centres, summed * indices.centre_mask.clone())
    }
}
