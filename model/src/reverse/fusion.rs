//! The Fusion Network, reverse mode: Linear-LayerNorm-LeakyReLU twice, Linear-LayerNorm, then
//! softmax, with the adjoint of each. LayerNorm's and softmax's Jacobians are symmetric, so
//! their adjoints have the same form as the jets' rules ([`crate::jet::Jet::layer_norm`],
//! [`crate::jet::Jet::softmax`]) applied to the cotangent.
//!
//! With the fused kernels on, each LayerNorm-LeakyReLU and its adjoint is one op
//! ([`crate::layer_norm`]); the composed ops here stay the reference it is tested against.

use crate::fusion::{Fusion, LAYER_NORM_EPS};
use crate::layer_norm;
use burn::tensor::Tensor;

/// One layer's part of the tape.
#[derive(Clone, Debug)]
enum LayerTape {
    Composed(ComposedTape),
    Fused(FusedTape),
}

/// What the fused ops need: the matmul's output z `[B, 1, N, out]`, the layer's parameters
/// and the slope (1 after the last layer: no activation).
#[derive(Clone, Debug)]
struct FusedTape {
    weight: Tensor<2>,
    z: Tensor<4>,
    bias: Tensor<1>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    slope: f64,
}

/// The composed ops' intermediates.
#[derive(Clone, Debug)]
struct ComposedTape {
    /// `[in, out]`.
    weight: Tensor<2>,
    /// The normalised pre-activation y^ `[B, 1, N, out]` and 1 / sigma `[B, 1, N, 1]`.
    normalised: Tensor<4>,
    inv_sigma: Tensor<4>,
    /// `[1, 1, 1, out]`.
    gamma: Tensor<4>,
    /// LeakyReLU's slope, 1 or the negative slope (absent after the last layer).
    gain: Option<Tensor<4>>,
}

/// What the adjoint needs of a forward pass.
#[derive(Clone, Debug)]
pub struct FusionTape {
    layers: Vec<LayerTape>,
    /// The blend weights `[B, 1, N, 5]`.
    weights: Tensor<4>,
}

/// `t [a, b, c, in]` times `w [in, out]`; `fused`: by the write-once matmul op
/// ([`crate::matmul`]).
fn apply(t: Tensor<4>, w: Tensor<2>, fused: bool) -> Tensor<4> {
    let [a, b, c, d] = t.dims();
    let out = w.dims()[1];
    let rows = t.reshape([a * b * c, d]);
    let y = if fused {
        crate::matmul::matmul(rows, w)
    } else {
        rows.matmul(w)
    };
    y.reshape([a, b, c, out])
}

/// Blend weights `[B, 1, N, 5]` at `x [B, 1, N, 3]`, and what the adjoint needs; `fused`:
/// LayerNorm-LeakyReLU by the fused ops.
pub fn forward(fusion: &Fusion, mut x: Tensor<4>, fused: bool) -> (Tensor<4>, FusionTape) {
    let last = fusion.linears.len() - 1;
    let mut layers = Vec::new();
    for (i, (linear, norm)) in fusion.linears.iter().zip(&fusion.norms).enumerate() {
        let weight = linear.weight.val();
        if fused {
            let tape = FusedTape {
                z: apply(x, weight.clone(), true),
                weight,
                bias: linear.bias.val(),
                gamma: norm.gamma.val(),
                beta: norm.beta.val(),
                slope: if i < last { fusion.leaky_slope } else { 1.0 },
            };
            x = layer_norm::norm_act(
                tape.z.clone(),
                tape.bias.clone(),
                tape.gamma.clone(),
                tape.beta.clone(),
                tape.slope,
            );
            layers.push(LayerTape::Fused(tape));
            continue;
        }
        let out = linear.outputs();
        let u = apply(x, weight.clone(), false) + linear.bias.val().reshape([1, 1, 1, out]);
        let centred = u.clone() - u.mean_dim(3);
        let variance = centred.clone().square().mean_dim(3);
        let inv_sigma = variance.add_scalar(LAYER_NORM_EPS).sqrt().recip();
        let normalised = centred * inv_sigma.clone();
        let gamma = norm.gamma.val().reshape([1, 1, 1, out]);
        let y = normalised.clone() * gamma.clone() + norm.beta.val().reshape([1, 1, 1, out]);
        let gain = (i < last).then(|| {
            let slope = fusion.leaky_slope;
            y.clone()
                .greater_elem(0.0)
                .float()
                .mul_scalar(1.0 - slope)
                .add_scalar(slope)
        });
        x = match &gain {
            Some(g) => y * g.clone(),
            None => y,
        };
        layers.push(LayerTape::Composed(ComposedTape {
            weight,
            normalised,
            inv_sigma,
            gamma,
            gain,
        }));
    }
    let weights = burn::tensor::activation::softmax(x, 3);
    let tape = FusionTape {
        layers,
        weights: weights.clone(),
    };
    (weights, tape)
}

/// The cotangent of x `[B, R, N, 3]` from that of the blend weights `[B, R, N, 5]`.
pub fn adjoint(tape: &FusionTape, cotangent: Tensor<4>) -> Tensor<4> {
    let w = tape.weights.clone();
    let inner = (cotangent.clone() * w.clone()).sum_dim(3);
    let mut g = w * (cotangent - inner);
    for layer in tape.layers.iter().rev() {
        let layer = match layer {
            LayerTape::Fused(t) => {
                let u = layer_norm::norm_act_adjoint(
                    g,
                    t.z.clone(),
                    t.bias.clone(),
                    t.gamma.clone(),
                    t.beta.clone(),
                    t.slope,
                );
                g = apply(u, t.weight.clone().transpose(), true);
                continue;
            }
            LayerTape::Composed(layer) => layer,
        };
        if let Some(gain) = &layer.gain {
            g = g * gain.clone();
        }
        let g_hat = g * layer.gamma.clone();
        let y = layer.normalised.clone();
        let mean = g_hat.clone().mean_dim(3);
        let mean_y = (g_hat.clone() * y.clone()).mean_dim(3);
        let u = (g_hat - mean - y * mean_y) * layer.inv_sigma.clone();
        g = apply(u, layer.weight.clone().transpose(), false);
    }
    g
}

impl FusionTape {
    /// The blend weights `[B, 1, N, 5]` of the forward pass.
    pub fn weights(&self) -> Tensor<4> {
        self.weights.clone()
    }
}
