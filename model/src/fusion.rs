//! The Fusion Network: blend weights w_n(x) of the local fields from the absolute coordinate.
//!
//! As in the authors' code: Linear(3, H)-LayerNorm-LeakyReLU-Linear(H, H)-LayerNorm-LeakyReLU-
//! Linear(H, 5)-LayerNorm-Softmax, with ordinary weights (it sees no latent code).

use crate::config::{FusionConfig, LANDMARKS};
use crate::jet::Jet;
use crate::linear::Linear;
use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor};

/// LayerNorm's epsilon (PyTorch's default).
pub(crate) const LAYER_NORM_EPS: f64 = 1e-5;

/// A LayerNorm's gain and offset.
#[derive(Module, Debug)]
pub struct Norm {
    /// Gain `[C]`, initially ones.
    pub gamma: Param<Tensor<1>>,
    /// Offset `[C]`, initially zeros.
    pub beta: Param<Tensor<1>>,
}

impl Norm {
    fn new(channels: usize, device: &Device) -> Self {
        Self {
            gamma: Param::from_tensor(Tensor::ones([channels], device)),
            beta: Param::from_tensor(Tensor::zeros([channels], device)),
        }
    }

    fn forward(&self, x: Jet<4>) -> Jet<4> {
        x.layer_norm(self.gamma.val(), self.beta.val(), LAYER_NORM_EPS)
    }
}

/// The Fusion Network: three linear layers, each followed by a LayerNorm.
#[derive(Module, Debug)]
pub struct Fusion {
    /// Linear(3, H), Linear(H, H), Linear(H, 5).
    pub linears: Vec<Linear>,
    /// The LayerNorm after each linear layer.
    pub norms: Vec<Norm>,
    /// Negative slope of the LeakyReLUs.
    #[module(skip)]
    pub leaky_slope: f64,
}

impl Fusion {
    /// A freshly initialised Fusion Network of hidden width `config.width`.
    pub fn new(config: &FusionConfig, device: &Device) -> Self {
        let h = config.width;
        let sizes = [(3, h), (h, h), (h, LANDMARKS)];
        Self {
            linears: sizes
                .iter()
                .map(|&(i, o)| Linear::new(i, o, device))
                .collect(),
            norms: sizes.iter().map(|&(_, o)| Norm::new(o, device)).collect(),
            leaky_slope: config.leaky_slope,
        }
    }

    /// Blend weights `[B, R, N, 5]` (positive, summing to one) at the points `x [B, R, N, 3]`,
    /// composed of tensor ops (the fused value-only path is `reverse::fusion::forward`).
    pub fn forward(&self, mut x: Jet<4>) -> Jet<4> {
        let last = self.linears.len() - 1;
        for (i, (linear, norm)) in self.linears.iter().zip(&self.norms).enumerate() {
            x = norm.forward(linear.forward_jet(x));
            if i < last {
                x = x.leaky_relu(self.leaky_slope);
            }
        }
        x.softmax()
    }

    /// Multiply-adds per point.
    pub fn multiply_adds(config: &FusionConfig) -> usize {
        let h = config.width;
        3 * h + h * h + h * LANDMARKS
    }

    /// Parameters (weights, biases, LayerNorm gains and offsets).
    pub fn parameters(config: &FusionConfig) -> usize {
        let h = config.width;
        (3 * h + h) + (h * h + h) + (h * LANDMARKS + LANDMARKS) + 2 * (2 * h + LANDMARKS)
    }
}
