//! SIREN mini-nets, reverse mode: the plain forward keeps cos(u) of every sine layer, and the
//! adjoint maps a cotangent of the output back to the input, g <- (g * cos u) W^T per layer.
//! With the fused kernels the tape keeps u instead, and g cos u is one op that recomputes the
//! cosine ([`crate::sine::mul_cos`]): its backward then needs no product of its own.
//!
//! Shapes as in [`crate::siren`]: inputs `[B, G, 1, N, in]` (the row axis of size 1),
//! weights `[Bw, G, in, out]`; cotangents carry R rows, `[B, G, R, N, C]`.

use crate::siren::LayerParams;
use burn::tensor::Tensor;

/// What the adjoint needs of a forward pass: every layer's weights (omega folded into the
/// sine layers') and the cosines of the sine layers' pre-activations.
#[derive(Clone, Debug)]
pub struct SirenTape {
    /// `[Bw, G, in, out]`, first to last.
    weights: Vec<Tensor<4>>,
    /// cos(u), or u itself with the fused kernels, `[B, G, 1, N, width]`, one per sine layer.
    cosines: Vec<Tensor<5>>,
    /// The fused kernels (also [`crate::matmul`] for the products).
    fused: bool,
}

/// `x W` over the rows: `[B, G, R, N, in]` by `[Bw, G, in, out]`; `fused`: by the write-once
/// matmul op.
fn apply(t: Tensor<5>, weight: Tensor<4>, fused: bool) -> Tensor<5> {
    let [b, g, r, n, c] = t.dims();
    let out = weight.dims()[3];
    let rows = t.reshape([b, g, r * n, c]);
    let y = if fused {
        crate::matmul::matmul(rows, weight)
    } else {
        rows.matmul(weight)
    };
    let [b, g, _, _] = y.dims();
    y.reshape([b, g, r, n, out])
}

/// The SIREN's output `[B, G, 1, N, out]` at `x [B, G, 1, N, in]`, and what its adjoint needs.
/// omega is folded into the sine layers' weights and biases, as in the jets; `fused`: sin and
/// cos by the fused op ([`crate::sine`]).
pub fn forward(
    mut x: Tensor<5>,
    layers: &[LayerParams],
    omega: f64,
    fused: bool,
) -> (Tensor<5>, SirenTape) {
    let last = layers.len() - 1;
    let mut weights = Vec::with_capacity(layers.len());
    let mut cosines = Vec::with_capacity(last);
    for (i, layer) in layers.iter().enumerate() {
        let (weight, bias) = if i < last {
            (
                layer.weight.clone().mul_scalar(omega),
                layer.bias.clone().mul_scalar(omega),
            )
        } else {
            (layer.weight.clone(), layer.bias.clone())
        };
        let [bw, g, _, out] = weight.dims();
        let u = apply(x, weight.clone(), fused) + bias.reshape([bw, g, 1, 1, out]);
        x = if i < last {
            if fused {
                cosines.push(u.clone());
                crate::sine::sine(u)
            } else {
                cosines.push(u.clone().cos());
                u.sin()
            }
        } else {
            u
        };
        weights.push(weight);
    }
    (
        x,
        SirenTape {
            weights,
            cosines,
            fused,
        },
    )
}

/// The cotangent of the input `[B, G, R, N, in]` from that of the output `[B, G, R, N, out]`.
pub fn adjoint(tape: &SirenTape, mut cotangent: Tensor<5>) -> Tensor<5> {
    for (i, weight) in tape.weights.iter().enumerate().rev() {
        if i < tape.cosines.len() {
            cotangent = if tape.fused {
                crate::sine::mul_cos(cotangent, tape.cosines[i].clone())
            } else {
                cotangent * tape.cosines[i].clone()
            };
        }
        cotangent = apply(cotangent, weight.clone().swap_dims(2, 3), tape.fused);
    }
    cotangent
}
