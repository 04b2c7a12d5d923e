use super::masked_instance_norm::masked_instance_norm;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

/// Configuration of a [`SharedMlp`].
#[derive(Config, Debug)]
pub struct SharedMlpConfig {
    /// Input width, then each layer's output width.
    pub channels: Vec<usize>,
    /// Instance-normalise every hidden layer (A-PointNet's set-abstraction MLPs); without it
    /// the MLP is plain linear and ReLU (the attention network and the heads).
    #[config(default = true)]
    pub normalise: bool,
}

impl SharedMlpConfig {
    pub fn init(&self, device: &Device) -> SharedMlp {
        let layers = self
            .channels
            .windows(2)
            .map(|w| LinearConfig::new(w[0], w[1]).init(device))
            .collect();
        SharedMlp {
            layers,
            normalise: self.normalise,
        }
    }
}

/// A point-wise MLP: each hidden layer is linear, then (optionally) masked instance norm, then
/// ReLU; the last layer is plain linear (PyG's `MLP(plain_last=True)`, which the original used).
#[derive(Module, Debug)]
pub struct SharedMlp {
    layers: Vec<Linear>,
    normalise: bool,
}

impl SharedMlp {
    /// The linear layers, first to last.
    pub(crate) fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// Whether the hidden layers are instance-normalised.
    pub(crate) fn normalises(&self) -> bool {
        self.normalise
    }

    /// # Shapes
    /// - `x`: `[batch, entries, channels[0]]`
    /// - `mask`: `[batch, entries, 1]` (1 real, 0 padding), used by the norm; `None` when
    ///   every entry is real
    /// - output: `[batch, entries, channels[last]]`
    pub fn forward(&self, x: Tensor<3>, mask: Option<&Tensor<3>>) -> Tensor<3> {
        let last = self.layers.len().saturating_sub(1);
        let mut x = x;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                if self.normalise {
                    let mask = match mask {
                        Some(m) => m.clone(),
                        None => {
                            let [b, n, _] = x.dims();
                            Tensor::ones([b, n, 1], &x.device())
                        }
                    };
                    x = masked_instance_norm(x, mask);
                }
                x = relu(x);
            }
        }
        x
    }

    /// The MLP on one vector per sample (the heads), where no entry is padding.
    ///
    /// # Shapes
    /// - `x`: `[batch, channels[0]]`
    /// - output: `[batch, channels[last]]`
    pub fn forward_rows(&self, x: Tensor<2>) -> Tensor<2> {
        let [batch, width] = x.dims();
        let out = self.forward(x.reshape([batch, 1, width]), None);
        let out_width = out.dims()[2];
        out.reshape([batch, out_width])
    }
}
