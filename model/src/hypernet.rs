//! Hyper Nets: MLPs from a latent code to the parameters of a group of mini-nets.
//!
//! One hypernet per weight tensor and per bias tensor of every mini-net (the paper's phi_n, the
//! code's per-parameter HyperNetwork). The G hypernets of the same tensor of the G mini-nets of a
//! group have equal shapes, so they are stored as one bank `[G, in, out]` and run as batched
//! matmuls on all samples at once.

use crate::config::HyperNetConfig;
use crate::init::{normal, siren_bound, uniform};
use crate::siren::{LayerParams, SirenShape};
use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, activation::relu};

/// G independent linear layers `[G, in, out]`, applied to the same input.
#[derive(Module, Debug)]
pub struct BankLinear {
    /// Weights `[G, in, out]`.
    pub weight: Param<Tensor<3>>,
    /// Biases `[G, 1, out]`.
    pub bias: Param<Tensor<3>>,
}

impl BankLinear {
    fn new(weight: Tensor<3>, bias: Tensor<3>) -> Self {
        Self {
            weight: Param::from_tensor(weight),
            bias: Param::from_tensor(bias),
        }
    }

    /// `[1 or G, B, in]` to `[G, B, out]`.
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        x.matmul(self.weight.val()) + self.bias.val()
    }
}

/// A bank of G ReLU MLPs that emit one generated tensor (flattened) per mini-net.
#[derive(Module, Debug)]
pub struct HyperMlp {
    /// The hidden layers (ReLU after each) and the output layer.
    pub layers: Vec<BankLinear>,
}

impl HyperMlp {
    /// `target_bound`: the generated tensor at z = 0 is U(+-target_bound), the initialisation
    /// the mini-net would have with ordinary weights; the last layer's weights are
    /// Kaiming-normal times `last_layer_scale`, so the code only perturbs it at first.
    fn new(
        config: &HyperNetConfig,
        groups: usize,
        code: usize,
        numel: usize,
        target_bound: f64,
        device: &Device,
    ) -> Self {
        let h = config.width;
        let mut layers = Vec::new();
        let mut fan_in = code;
        for _ in 0..config.hidden_layers {
            let std = (2.0 / fan_in as f64).sqrt();
            layers.push(BankLinear::new(
                normal([groups, fan_in, h], std, device),
                Tensor::zeros([groups, 1, h], device),
            ));
            fan_in = h;
        }
        let std = (2.0 / fan_in as f64).sqrt() * config.last_layer_scale;
        layers.push(BankLinear::new(
            normal([groups, fan_in, numel], std, device),
            uniform([groups, 1, numel], target_bound, device),
        ));
        Self { layers }
    }

    /// `z [B, code]` to `[B, G, numel]`.
    fn forward(&self, z: Tensor<2>) -> Tensor<3> {
        let mut x = z.unsqueeze_dim::<3>(0);
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                x = relu(x);
            }
        }
        x.swap_dims(0, 1)
    }
}

/// The hypernets of one layer of the mini-nets: its weight and its bias.
#[derive(Module, Debug)]
pub struct HyperLayer {
    /// Generates the layer's weights (`in * out` values per mini-net).
    pub weight: HyperMlp,
    /// Generates the layer's biases (`out` values per mini-net).
    pub bias: HyperMlp,
    /// (in, out) of the generated layer.
    #[module(skip)]
    pub shape: (usize, usize),
}

/// All hypernets of a group of G mini-nets of one shape.
#[derive(Module, Debug)]
pub struct HyperNet {
    /// One per layer of the mini-nets.
    pub layers: Vec<HyperLayer>,
    /// G, the mini-nets of the group.
    #[module(skip)]
    pub groups: usize,
}

impl HyperNet {
    /// The hypernets of `groups` mini-nets of shape `target` from codes of size `code`,
    /// initialised so that z = 0 gives the SIREN initialisation for `omega`.
    pub fn new(
        config: &HyperNetConfig,
        groups: usize,
        code: usize,
        target: SirenShape,
        omega: f64,
        device: &Device,
    ) -> Self {
        let layers = target
            .layers()
            .into_iter()
            .enumerate()
            .map(|(i, (fan_in, out))| HyperLayer {
                weight: HyperMlp::new(
                    config,
                    groups,
                    code,
                    fan_in * out,
                    siren_bound(i, fan_in, omega),
                    device,
                ),
                bias: HyperMlp::new(config, groups, code, out, 1.0 / fan_in as f64, device),
                shape: (fan_in, out),
            })
            .collect();
        Self { layers, groups }
    }

    /// The mini-net parameters for each sample's code `z [B, code]`: weights `[B, G, in, out]`.
    pub fn generate(&self, z: Tensor<2>) -> Vec<LayerParams> {
        let b = z.dims()[0];
        let g = self.groups;
        self.layers
            .iter()
            .map(|layer| {
                let (fan_in, out) = layer.shape;
                LayerParams {
                    weight: layer.weight.forward(z.clone()).reshape([b, g, fan_in, out]),
                    bias: layer.bias.forward(z.clone()).reshape([b, g, 1, out]),
                }
            })
            .collect()
    }
}
