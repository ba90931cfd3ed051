//! The Neural Blend-Field, reverse mode: v(x) = sum_n w_n(x) psi_n(x - l_n) as a plain forward
//! that keeps its intermediates, and the adjoint of v with respect to x:
//! x_bar = sum_n [ gamma^T psi_n^T (w_n v_bar) ] + w^T (<psi_n, v_bar>)_n.
//! Layouts as in [`crate::blend_field`]: five SIRENs on gamma(x - l_n), one SIREN on the five
//! concatenated offsets with five heads, or the vanilla SIREN on gamma(x).

use super::{encoding, fusion, siren};
use crate::blend_field::{BlendField, Layout};
use crate::config::LANDMARKS;
use crate::siren::LayerParams;
use burn::tensor::Tensor;

/// What the adjoint needs of a forward pass.
#[derive(Clone, Debug)]
pub struct BlendTape {
    /// The encoded local inputs, the SIREN's input (`[B, K, 1, N, C]`, or `[B, 1, N, C]` for
    /// the shared and vanilla layouts).
    encoded: Encoded,
    siren: siren::SirenTape,
    /// psi `[B, 1, N, K, out]` and the fusion tape (absent in the vanilla layout).
    blend: Option<(Tensor<5>, fusion::FusionTape)>,
}

#[derive(Clone, Debug)]
enum Encoded {
    PerLandmark(Tensor<5>),
    Flat(Tensor<4>),
}

/// v(x) `[B, 1, N, outputs]` at `x [B, 1, N, 3]` with landmarks `[B, 5, 3]` and the mini-net
/// parameters, and what the adjoint needs.
pub fn forward(
    field: &BlendField,
    x: Tensor<4>,
    landmarks: &Tensor<3>,
    params: &[LayerParams],
) -> (Tensor<4>, BlendTape) {
    let [b, _, n, _] = x.dims();
    let k = LANDMARKS;
    let spec = field.spec;
    let (pe, omega, out) = (spec.pe_frequencies, spec.omega, spec.outputs);
    let (encoded, psi, siren_tape) = match spec.layout {
        Layout::Vanilla => {
            let e = encoding::forward(x.clone(), pe, spec.fused);
            let (v, siren) =
                siren::forward(e.clone().unsqueeze_dim::<5>(1), params, omega, spec.fused);
            let tape = BlendTape {
                encoded: Encoded::Flat(e),
                siren,
                blend: None,
            };
            return (v.squeeze_dim(1), tape);
        }
        Layout::PerLandmark => {
            let offsets =
                x.clone().unsqueeze_dim::<5>(1) - landmarks.clone().reshape([b, k, 1, 1, 3]);
            let e = encoding::forward(offsets, pe, spec.fused);
            let (psi, t) = siren::forward(e.clone(), params, omega, spec.fused);
            // [B, K, 1, N, out] -> [B, 1, N, K, out]
            (Encoded::PerLandmark(e), psi.permute([0, 2, 3, 1, 4]), t)
        }
        Layout::Shared => {
            let offsets = x.clone().repeat_dim(3, k) - landmarks.clone().reshape([b, 1, 1, 3 * k]);
            let e = encoding::forward(offsets, pe, spec.fused);
            let (psi, t) =
                siren::forward(e.clone().unsqueeze_dim::<5>(1), params, omega, spec.fused);
            (Encoded::Flat(e), psi.reshape([b, 1, n, k, out]), t)
        }
    };
    let fusion = field
        .fusion
        .as_ref()
        .expect("a blend field has a fusion network");
    let (w, fusion_tape) = fusion::forward(fusion, x, spec.fused);
    let v: Tensor<4> = (w.unsqueeze_dim::<5>(4) * psi.clone())
        .sum_dim(3)
        .squeeze_dim(3);
    let tape = BlendTape {
        encoded,
        siren: siren_tape,
        blend: Some((psi, fusion_tape)),
    };
    (v, tape)
}

/// The cotangent of x `[B, R, N, 3]` from that of v `[B, R, N, outputs]`.
pub fn adjoint(field: &BlendField, tape: &BlendTape, cotangent: Tensor<4>) -> Tensor<4> {
    let spec = field.spec;
    let pe = spec.pe_frequencies;
    let [b, r, n, out] = cotangent.dims();
    let k = LANDMARKS;
    let Some((psi, fusion_tape)) = &tape.blend else {
        let Encoded::Flat(e) = &tape.encoded else {
            unreachable!("the vanilla layout encodes x itself")
        };
        let g: Tensor<4> = siren::adjoint(&tape.siren, cotangent.unsqueeze_dim(1)).squeeze_dim(1);
        return encoding::adjoint(e, g, pe);
    };
    let w = fusion_tape.weights();
    let v_bar = cotangent.unsqueeze_dim::<5>(3); // [B, R, N, 1, out]
    let w_bar: Tensor<4> = (psi.clone() * v_bar.clone()).sum_dim(4).squeeze_dim(4); // [B, R, N, K]
    let psi_bar = w.unsqueeze_dim::<5>(4) * v_bar; // [B, R, N, K, out]
    let from_fusion = fusion::adjoint(fusion_tape, w_bar);
    let from_fields = match &tape.encoded {
        Encoded::PerLandmark(e) => {
            // [B, R, N, K, out] -> [B, K, R, N, out]
            let g = siren::adjoint(&tape.siren, psi_bar.permute([0, 3, 1, 2, 4]));
            let offsets = encoding::adjoint(e, g, pe); // [B, K, R, N, 3]
            offsets.sum_dim(1).squeeze_dim::<4>(1)
        }
        Encoded::Flat(e) => {
            let g = siren::adjoint(&tape.siren, psi_bar.reshape([b, 1, r, n, k * out]));
            let offsets = encoding::adjoint(e, g.squeeze_dim::<4>(1), pe); // [B, R, N, 3 K]
            // x was repeated K times along the channels.
            offsets.reshape([b, r, n, k, 3]).sum_dim(3).squeeze_dim(3)
        }
    };
    from_fields + from_fusion
}
