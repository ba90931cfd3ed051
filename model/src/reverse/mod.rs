//! Reverse-mode input gradients: the normal and eikonal losses' grad_p f and grad_p' T(I(p'))
//! from a plain forward pass that keeps what its adjoint needs (a "tape") and a hand-written
//! backward sweep, all as ordinary tensor ops, so that Burn's first-order autodiff can
//! differentiate the result once more for training.
//!
//! Why: the forward jets ([`crate::jet`]) push three derivative rows through every layer of
//! every block. The sweep here pushes one cotangent row back through TempNet (the template
//! SDF s0), two through IDNet (s0 alone, for the canonical eikonal term, and s0 + delta) and
//! one through ExpNet: 2 + 3 + 2 = 7 row passes of the network instead of 12, with the
//! matmuls, sines and elementwise work shrinking alike.
//!
//! The files mirror the forward ones: [`siren`], [`encoding`], [`fusion`], [`blend_field`],
//! [`warp`]. Each gives `forward` (value and tape) and `adjoint` (cotangent of the output, with
//! R rows on axis 1 like the jets' derivatives, to cotangent of the input). The forward jets
//! stay the reference: the tests check both modes against each other and against finite
//! differences (`model/tests/reverse.rs`).

pub mod blend_field;
pub mod encoding;
pub mod fusion;
pub mod siren;
pub mod warp;

use crate::imface::{Conditioned, ImFace, ImFaceOutput, neutral_mask};
use crate::siren::LayerParams;
use burn::tensor::Tensor;

/// One warping block's forward: the warped point, the field and both tapes.
struct WarpBlock {
    warped: Tensor<4>,
    field: Tensor<4>,
    blend: blend_field::BlendTape,
    warp: warp::WarpTape,
}

fn warp_block(
    field: &crate::blend_field::BlendField,
    kind: crate::config::WarpKind,
    x: Tensor<4>,
    landmarks: &Tensor<3>,
    params: &[LayerParams],
) -> WarpBlock {
    let (values, blend) = blend_field::forward(field, x.clone(), landmarks, params);
    let (warped, warp) = warp::forward(kind, x, &values);
    WarpBlock {
        warped,
        field: values,
        blend,
        warp,
    }
}

/// The sphere term of the template SDF, |x - c| - r, and its gradient direction
/// (x - c) / |x - c|, at `x [B, 1, N, 3]` (same regularisation as the jets' version).
fn sphere(x: Tensor<4>, sphere: Tensor<1>) -> (Tensor<4>, Tensor<4>) {
    let centre = sphere.clone().narrow(0, 0, 3).reshape([1, 1, 1, 3]);
    let radius = sphere.narrow(0, 3, 1).reshape([1, 1, 1, 1]);
    let d = x - centre;
    let root = d.clone().square().sum_dim(3).add_scalar(1e-12).sqrt();
    (root.clone() - radius, d / root)
}

/// [`ImFace::forward_conditioned`] with the input gradients by the reverse sweep.
pub fn forward(model: &ImFace, cond: &Conditioned, points: Tensor<3>) -> ImFaceOutput {
    let [b, n, _] = points.dims();
    let p = points.unsqueeze_dim::<4>(1); // [B, 1, N, 3]
    let device = p.device();

    // ExpNet: p' = E(p), or p itself (neutral scans, no disentangled fields).
    let expression = match (&model.exp_net, cond.exp_params.as_ref()) {
        (Some(exp), Some(params)) => Some(warp_block(
            &exp.field,
            exp.config.warp,
            p.clone(),
            &cond.landmarks,
            params,
        )),
        _ => None,
    };
    let any_neutral = cond.neutral.iter().any(|&x| x);
    let mask = any_neutral.then(|| neutral_mask(&cond.neutral, &device));
    let canonical = match (&expression, &mask) {
        (Some(e), Some(mask)) => e
            .warped
            .clone()
            .mask_where(mask.clone().expand([b, 1, n, 3]), p.clone()),
        (Some(e), None) => e.warped.clone(),
        (None, _) => p.clone(),
    };

    // IDNet: p'' and delta.
    let id = &model.id_net;
    let id_landmarks = cond.landmarks_neutral.as_ref().unwrap_or(&cond.landmarks);
    let identity = warp_block(
        &id.field,
        id.config.warp,
        canonical.clone(),
        id_landmarks,
        &cond.id_params,
    );
    let warp_channels = id.config.warp_outputs();
    let delta = identity.field.clone().narrow(3, warp_channels, 1); // [B, 1, N, 1]

    // TempNet: s0 = T(p'').
    let temp = &model.temp_net;
    let params = temp.layer_params();
    let template = identity.warped.clone();
    let (field_t, tape_t) = blend_field::forward(
        &temp.field,
        template.clone(),
        &cond.template_landmarks,
        &params,
    );
    let ones = Tensor::<4>::ones([b, 1, n, 1], &device);
    let mut grad_template = blend_field::adjoint(&temp.field, &tape_t, ones.clone());
    let s0 = match &temp.sphere {
        Some(s) => {
            let (value, direction) = sphere(template.clone(), s.val());
            grad_template = grad_template + direction;
            field_t + value
        }
        None => field_t,
    };

    // IDNet's adjoint, two rows: (p''_bar, delta_bar) = (grad s0, 0) gives grad_p' s0, and
    // (grad s0, 1) gives grad_p' (s0 + delta).
    let out_bar = grad_template.repeat_dim(1, 2); // [B, 2, N, 3]
    let delta_bar = Tensor::cat(vec![ones.zeros_like(), ones], 1); // [B, 2, N, 1]
    let (direct, twist_bar) = warp::adjoint(&identity.warp, out_bar);
    let field_bar = Tensor::cat(vec![twist_bar, delta_bar], 3);
    let canonical_bar = direct + blend_field::adjoint(&id.field, &identity.blend, field_bar);
    let grad_canonical = canonical_bar.clone().narrow(1, 0, 1);
    let grad_p_prime = canonical_bar.narrow(1, 1, 1); // [B, 1, N, 3]

    // ExpNet's adjoint: grad_p f = J_E^T grad_p' f (J_E = I for neutral scans).
    let grad_sdf = match (&expression, &model.exp_net) {
        (Some(e), Some(exp)) => {
            let (direct, twist_bar) = warp::adjoint(&e.warp, grad_p_prime.clone());
            let g = direct + blend_field::adjoint(&exp.field, &e.blend, twist_bar);
            match &mask {
                Some(mask) => g.mask_where(mask.clone().expand([b, 1, n, 3]), grad_p_prime),
                None => g,
            }
        }
        _ => grad_p_prime,
    };

    let as_points = |t: Tensor<4>| t.reshape([b, n, 3]);
    let delta = delta.reshape([b, n]);
    ImFaceOutput {
        sdf: s0.reshape([b, n]) + delta.clone(),
        grad_sdf: as_points(grad_sdf),
        grad_canonical: as_points(grad_canonical),
        delta,
        canonical: as_points(canonical),
        template: as_points(template),
        landmarks: cond.landmarks.clone(),
        landmarks_neutral: cond.landmarks_neutral.clone(),
    }
}
