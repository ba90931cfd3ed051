//! The reverse sweep (`imface_model::reverse`) against the forward jets, in f64: every piece's
//! adjoint is the transpose of the jets' Jacobian, and the whole model gives the same outputs
//! and the same parameter gradients in both modes, for every variant.

mod common;

use burn::module::Module;
use burn::tensor::Tensor;
use common::{f64_device, hyper_block_params, max_error, points, to_vec, variants};
use imface_model::blend_field::BlendField;
use imface_model::config::{InputGradients, LANDMARKS, ModelConfig, WarpKind};
use imface_model::fusion::Fusion;
use imface_model::grad_check::gradient_difference;
use imface_model::init::{jitter, normal, uniform};
use imface_model::jet::{Jet, seed};
use imface_model::linear::Linear;
use imface_model::losses::{Batch, LossWeights, Term, loss_terms};
use imface_model::positional_encoding::encode;
use imface_model::reverse;
use imface_model::se3::se3_warp;
use imface_model::{embeddings::Embeddings, imface::ImFace};

/// Agreement of two exact derivatives computed two ways, in f64.
const TOL: f64 = 1e-10;

/// max |J^T c - reverse(c)| / max |J^T c| for a jet function `jet_f` of `x [B, N, 3]` to
/// `[B, 1, N, C]` and its reverse form `reverse_f(x [B, 1, N, 3], c [B, R, N, C])` giving the
/// value and x_bar `[B, R, N, 3]`, with a random cotangent of two rows. Also checks the values.
fn adjoint_error(
    jet_f: &dyn Fn(Jet<4>) -> Jet<4>,
    reverse_f: &dyn Fn(Tensor<4>, Tensor<4>) -> (Tensor<4>, Tensor<4>),
    x: Tensor<3>,
) -> f64 {
    let out = jet_f(seed(x.clone(), true));
    let [b, _, n, c] = out.value.dims();
    let jacobian = out
        .derivatives
        .clone()
        .expect("derivatives")
        .expand([b, 3, n, c]);
    let cotangent = normal::<4>([b, 2, n, c], 1.0, &x.device());
    // (J^T c)[b, r, n, i] = sum_c J[b, i, n, c] c[b, r, n, c]
    let expected: Tensor<4> = (jacobian.unsqueeze_dim::<5>(1) * cotangent.clone().unsqueeze_dim(2))
        .sum_dim(4)
        .squeeze_dim::<4>(4)
        .swap_dims(2, 3);
    let (value, x_bar) = reverse_f(x.unsqueeze_dim(1), cotangent);
    assert!(
        max_error(&to_vec(value), &to_vec(out.value)) < 1e-13,
        "the reverse forward's value differs from the jets'"
    );
    max_error(&to_vec(x_bar), &to_vec(expected))
}

fn assert_small(name: &str, err: f64) {
    assert!(err < TOL, "{name}: reverse vs jets {err:.3e} >= {TOL:.0e}");
}

#[test]
fn fusion_adjoint_is_the_transposed_jacobian() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 11);
    let fusion = jitter(
        Fusion::new(&ModelConfig::paper().fusion, &device),
        0.2,
        0.02,
    );
    // The composed ops and the fused LayerNorm-LeakyReLU kernels.
    for fused in [false, true] {
        let err = adjoint_error(
            &|x| fusion.forward(x),
            &|x, c| {
                let (w, tape) = reverse::fusion::forward(&fusion, x, fused);
                (w, reverse::fusion::adjoint(&tape, c))
            },
            points(2, 6, &device),
        );
        assert_small(&format!("fusion, fused = {fused}"), err);
    }
}

#[test]
fn encoding_adjoint_is_the_transposed_jacobian() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 12);
    let lin = Linear::new(3, 4, &device);
    for frequencies in [0, 1, 3] {
        // gamma(x W): the linear layer's adjoint is c W^T.
        let err = adjoint_error(
            &|x| encode(lin.forward_jet(x), frequencies, false),
            &|x, c| {
                let y = lin.forward_jet(Jet::constant(x)).value;
                let e = reverse::encoding::forward(y, frequencies, false);
                let g = reverse::encoding::adjoint(&e, c, frequencies);
                let [b, r, n, k] = g.dims();
                let back = g
                    .reshape([b * r * n, k])
                    .matmul(lin.weight.val().transpose());
                (e, back.reshape([b, r, n, 3]))
            },
            points(2, 5, &device),
        );
        assert_small(&format!("encoding, L = {frequencies}"), err);
    }
}

#[test]
fn warp_adjoint_is_the_transposed_jacobian() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 13);
    let lin = Linear::new(3, 6, &device);
    // theta from ~0.05 (series branch) to several radians (closed form), and the translation.
    for (scale, kind) in [
        (0.1, WarpKind::Se3),
        (1.0, WarpKind::Se3),
        (4.0, WarpKind::Se3),
        (1.0, WarpKind::Translation),
    ] {
        let err = adjoint_error(
            &|x| {
                let field = lin.forward_jet(x.clone()).scale(scale);
                match kind {
                    WarpKind::Se3 => se3_warp(x, field),
                    WarpKind::Translation => x + field.channels(0, 3),
                }
            },
            &|x, c| {
                let field = lin
                    .forward_jet(Jet::constant(x.clone()))
                    .value
                    .mul_scalar(scale);
                let (warped, tape) = reverse::warp::forward(kind, x, &field);
                let (direct, field_bar) = reverse::warp::adjoint(&tape, c);
                // The field's own adjoint: field_bar W^T scale (only its warp channels).
                let [b, r, n, k] = field_bar.dims();
                let w = lin
                    .weight
                    .val()
                    .narrow(1, 0, k)
                    .transpose()
                    .mul_scalar(scale);
                let through = field_bar
                    .reshape([b * r * n, k])
                    .matmul(w)
                    .reshape([b, r, n, 3]);
                (warped, direct + through)
            },
            points(2, 8, &device),
        );
        assert_small(&format!("{kind:?} warp at scale {scale}"), err);
    }
}

#[test]
fn blend_field_adjoint_every_layout() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 14);
    for (name, config) in variants().into_iter().take(4) {
        let field = jitter(BlendField::new(&config, 3, &device), 0.2, 0.02);
        let params = hyper_block_params(&config, &field, &device);
        let landmarks = uniform([2, LANDMARKS, 3], 0.5, &device);
        let err = adjoint_error(
            &|x| field.forward(x, &landmarks, &params),
            &|x, c| {
                let (v, tape) = reverse::blend_field::forward(&field, x, &landmarks, &params);
                (v, reverse::blend_field::adjoint(&field, &tape, c))
            },
            points(2, 6, &device),
        );
        assert_small(&format!("blend field, {name}"), err);
    }
}

fn with_mode(model: &ImFace, mode: InputGradients) -> ImFace {
    let mut m = model.clone();
    m.config.input_gradients = mode;
    m
}

#[test]
fn whole_model_outputs_agree_in_both_modes() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 15);
    for (name, config) in variants() {
        let model = jitter(ImFace::new(&config, &device), 0.2, 0.02);
        let d = config.embeddings.dim;
        let (z_exp, z_id) = (normal([3, d], 0.3, &device), normal([3, d], 0.3, &device));
        let p = points(3, 9, &device);
        // A neutral scan among expressive ones; and all neutral (no ExpNet at all).
        for neutral in [[false, true, false], [true, true, true]] {
            let run = |mode| {
                with_mode(&model, mode).forward(p.clone(), z_exp.clone(), z_id.clone(), &neutral)
            };
            let (r, f) = (run(InputGradients::Reverse), run(InputGradients::Forward));
            let pairs = [
                ("sdf", to_vec(r.sdf), to_vec(f.sdf)),
                ("grad_sdf", to_vec(r.grad_sdf), to_vec(f.grad_sdf)),
                (
                    "grad_canonical",
                    to_vec(r.grad_canonical),
                    to_vec(f.grad_canonical),
                ),
                ("delta", to_vec(r.delta), to_vec(f.delta)),
                ("canonical", to_vec(r.canonical), to_vec(f.canonical)),
                ("template", to_vec(r.template), to_vec(f.template)),
            ];
            for (what, a, b) in pairs {
                assert_small(&format!("{name}, {neutral:?}: {what}"), max_error(&a, &b));
            }
        }
    }
}

#[derive(Module, Debug)]
struct Trainable {
    net: ImFace,
    codes: Embeddings,
}

#[test]
fn parameter_gradients_agree_in_both_modes() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 16);
    for (name, config) in variants() {
        let net = jitter(ImFace::new(&config, &device), 0.2, 0.02);
        let codes = jitter(Embeddings::with_counts(&config, 3, 3, &device), 30.0, 0.3);
        let (b, n) = (3, 7);
        let batch = Batch {
            points: points(b, n, &device),
            sdf: uniform([b, n], 0.1, &device),
            normals: normal([b, n, 3], 0.6, &device),
            landmarks: uniform([b, LANDMARKS, 3], 0.5, &device),
            neutral_landmarks: Some(uniform([b, LANDMARKS, 3], 0.5, &device)),
            neutral: vec![false, true, false],
        };
        let weights = LossWeights::default().with(Term::NeutralDeformation, 1e2);
        let grads = |mode| {
            let m = Trainable {
                net: with_mode(&net, mode),
                codes: codes.clone(),
            }
            .train();
            let (z_exp, z_id) = m.codes.lookup(&[0, 1, 2], &[0, 1, 2]);
            let loss = loss_terms(&m.net, z_exp, z_id, &batch).total(&weights);
            (
                burn::optim::GradientsParams::from_grads(loss.backward(), &m),
                m,
            )
        };
        let (reverse_grads, m) = grads(InputGradients::Reverse);
        let (forward_grads, _) = grads(InputGradients::Forward);
        let diff = gradient_difference(&m, &reverse_grads, &forward_grads);
        assert!(
            diff.compared > 10 && diff.one_sided == 0,
            "{name}: {diff:?}"
        );
        assert!(
            diff.worst_relative < 1e-9,
            "{name}: parameter gradients differ by {:.3e}",
            diff.worst_relative
        );
    }
}
