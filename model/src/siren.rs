//! SIREN mini-nets (Sitzmann et al. 2020): sine layers sin(omega (W x + b)), linear output.
//!
//! A group of G mini-nets (one per landmark, or a single one) is evaluated at once: inputs are
//! jets `[B, G, R, N, in]` and every layer's weights are `[Bw, G, in, out]`, Bw = B for weights a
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
    /// Input channels (after positional encoding).
    pub inputs: usize,
    /// Channels of every sine layer.
    pub width: usize,
    /// Sine layers after the first.
    pub hidden_layers: usize,
    /// Channels of the linear output layer.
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

/// Applies `x W + b` to a jet `[B, G, R, N, in]`: one batched matmul for the value, one for
/// the derivatives, the bias on the value only; `fused`: by the write-once matmul op
/// ([`crate::matmul`]).
pub fn linear(x: Jet<5>, layer: &LayerParams, fused: bool) -> Jet<5> {
    let [bw, g, _, out] = layer.weight.dims();
    let apply = |t: Tensor<5>| {
        let [b, g, r, n, c] = t.dims();
        let rows = t.reshape([b, g, r * n, c]);
        let y = if fused {
            crate::matmul::matmul(rows, layer.weight.clone())
        } else {
            rows.matmul(layer.weight.clone())
        };
        // Broadcast derivatives (b or g = 1) come out with the weights' batch and groups.
        let [b, g, _, _] = y.dims();
        y.reshape([b, g, r, n, out])
    };
    let value = apply(x.value) + layer.bias.clone().reshape([bw, g, 1, 1, out]);
    Jet::new(value, x.derivatives.map(apply))
}

/// The whole SIREN: sin(omega (x W + b)) after every layer but the last. omega is folded into
/// the (small) weights and biases rather than multiplied into the (large) activations:
/// d sin(omega u) = cos(omega u) omega du is then cos(u') du' with u' = x (omega W) + omega b.
/// `fused`: the sines by the fused op ([`crate::sine`]), the products by [`crate::matmul`].
pub fn forward(mut x: Jet<5>, layers: &[LayerParams], omega: f64, fused: bool) -> Jet<5> {
    let last = layers.len() - 1;
    for (i, layer) in layers.iter().enumerate() {
        if i < last {
            let scaled = LayerParams {
                weight: layer.weight.clone().mul_scalar(omega),
                bias: layer.bias.clone().mul_scalar(omega),
            };
            x = linear(x, &scaled, fused).sine_with(1.0, fused);
        } else {
            x = linear(x, layer, fused);
        }
    }
    x
}
