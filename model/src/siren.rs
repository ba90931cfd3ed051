//! SIREN mini-nets (Sitzmann et al. 2020): sine layers sin(omega (W x + b)), linear output.
//!
//! A group of G mini-nets (one per landmark, or a single one) is evaluated at once: inputs are
//! jets `[B, G, N, R, in]` and every layer's weights are `[Bw, G, in, out]`, Bw = B for weights a
//! hypernet generated per sample and Bw = 1 for ordinary weights, broadcast over the samples.

use crate::jet::Jet;
use burn::tensor::Tensor;

/// One layer's parameters for a group of mini-nets.
#[derive(Clone, Debug)]
pub struct LayerParams {
    /// `[Bw, G, in, out]`.
    pub weight: Tensor<4>,
    /// `[Bw, G, 1, out]`.
    pub bias: Tensor<4>,
}

/// The layer sizes of a SIREN: `hidden_layers + 1` sine layers of `width`, then a linear one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SirenShape {
    pub inputs: usize,
    pub width: usize,
    pub hidden_layers: usize,
    pub outputs: usize,
}

impl SirenShape {
    /// (in, out) of every linear layer, first to last.
    pub fn layers(&self) -> Vec<(usize, usize)> {
        let mut layers = vec![(self.inputs, self.width)];
        layers.extend(std::iter::repeat_n(
            (self.width, self.width),
            self.hidden_layers,
        ));
        layers.push((self.width, self.outputs));
        layers
    }

    /// Weights and biases of one mini-net.
    pub fn parameters(&self) -> usize {
        self.layers().iter().map(|(i, o)| i * o + o).sum()
    }

    /// Multiply-adds per point of one mini-net.
    pub fn multiply_adds(&self) -> usize {
        self.layers().iter().map(|(i, o)| i * o).sum()
    }

    /// Sines per point of one mini-net.
    pub fn sines(&self) -> usize {
        (self.hidden_layers + 1) * self.width
    }
}

/// Applies `x W + b` to a jet `[B, G, N, R, in]`: one batched matmul for the value and the
/// derivative rows together, the bias on the value row only.
pub fn linear(x: Jet<5>, layer: &LayerParams) -> Jet<5> {
    let [b, g, n, r, c] = x.dims();
    let [bw, _, _, out] = layer.weight.dims();
    let y = x
        .tensor
        .reshape([b, g, n * r, c])
        .matmul(layer.weight.clone())
        .reshape([b, g, n, r, out]);
    let bias = Jet::<5>::constant(layer.bias.clone().reshape([bw, g, 1, 1, out]), r);
    Jet::new(y + bias.tensor)
}

/// The whole SIREN: sine after every layer but the last.
pub fn forward(mut x: Jet<5>, layers: &[LayerParams], omega: f64) -> Jet<5> {
    let last = layers.len() - 1;
    for (i, layer) in layers.iter().enumerate() {
        x = linear(x, layer);
        if i < last {
            x = x.sine(omega);
        }
    }
    x
}
