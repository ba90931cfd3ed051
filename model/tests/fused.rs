//! The fused ops in f32 on flex (their vectorised kernels): the sine against Burn's sin and cos,
//! the LayerNorm-LeakyReLU against composed ops ([`layer_norm_reference`]); for the sine
//! the same outputs, input gradients and parameter gradients up to f32 rounding.

mod layer_norm_reference;

use burn::module::Module;
use burn::tensor::Tensor;
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::config::{LANDMARKS, MiniNetKind, ModelConfig};
use imface_model::grad_check::gradient_difference;
use imface_model::init::{jitter, normal, uniform};
use imface_model::losses::{Batch, LossWeights, loss_terms};
use imface_model::sine::{cosine, sine, sine_and_cosine};
use imface_model::{embeddings::Embeddings, imface::ImFace};

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().expect("float data")
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    let scale = b.iter().fold(1e-6f32, |m, x| m.max(x.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

#[derive(Module, Debug)]
struct Trainable {
    net: ImFace,
    codes: Embeddings,
}

#[test]
fn fused_op_values_and_derivatives() {
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    let _rng = imface_model::init::seed_exclusively(&dev, 3);
    let ad = dev.clone().autodiff();
    // Larger than one kernel chunk, and a strided (transposed) input.
    let u = uniform::<2>([300, 130], 60.0, &ad).require_grad();
    let (s, c) = sine_and_cosine(u.clone().transpose());
    assert!(max_diff(&to_vec(s.clone()), &to_vec(u.clone().transpose().sin())) < 1e-6);
    assert!(max_diff(&to_vec(c.clone()), &to_vec(u.clone().transpose().cos())) < 1e-6);
    assert_eq!(
        to_vec(sine(u.clone())),
        to_vec(sine_and_cosine(u.clone()).0)
    );
    assert_eq!(
        to_vec(cosine(u.clone())),
        to_vec(sine_and_cosine(u.clone()).1)
    );
    // d/du sum(a sin u + b cos u) = a cos u - b sin u.
    let (a, b) = (1.5, -0.7);
    let loss = (s.mul_scalar(a) + c.mul_scalar(b)).sum();
    let grad = u.grad(&loss.backward()).unwrap().transpose();
    let inner = u.inner().transpose();
    let want = inner.clone().cos().mul_scalar(a) - inner.sin().mul_scalar(b);
    assert!(max_diff(&to_vec(grad), &to_vec(want)) < 1e-6);
}

#[test]
fn fused_and_plain_kernels_agree_on_the_whole_model() {
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    let _rng = imface_model::init::seed_exclusively(&dev, 4);
    for mininet in [MiniNetKind::PerLandmark, MiniNetKind::Shared] {
        let mut config = ModelConfig {
            mininet,
            ..ModelConfig::paper()
        };
        config.embeddings.identities = 2;
        config.embeddings.scans = 2;
        let net = jitter(ImFace::new(&config, &dev), 0.2, 0.02);
        let codes = jitter(Embeddings::with_counts(&config, 2, 2, &dev), 30.0, 0.3);
        let (b, n) = (2, 200);
        let batch = Batch {
            points: uniform([b, n, 3], 0.7, &dev),
            sdf: uniform([b, n], 0.1, &dev),
            normals: normal([b, n, 3], 0.6, &dev),
            landmarks: uniform([b, LANDMARKS, 3], 0.5, &dev),
            neutral_landmarks: Some(uniform([b, LANDMARKS, 3], 0.5, &dev)),
            neutral: vec![false, true],
        };
        let run = |fused: bool| {
            let mut net = net.clone();
            net.config.fused_kernels = fused;
            let m = Trainable {
                net: with_kernels(net, fused),
                codes: codes.clone(),
            }
            .train();
            let (z_exp, z_id) = m.codes.lookup(&[0, 1], &[0, 1]);
            let out = m.net.forward(
                batch.points.clone(),
                z_exp.clone(),
                z_id.clone(),
                &batch.neutral,
            );
            let loss = loss_terms(&m.net, z_exp, z_id, &batch).total(&LossWeights::default());
            let grads = burn::optim::GradientsParams::from_grads(loss.backward(), &m);
            (to_vec(out.sdf), to_vec(out.grad_sdf), grads, m)
        };
        let (sdf_f, grad_f, grads_f, m) = run(true);
        let (sdf_p, grad_p, grads_p, _) = run(false);
        // The bounds: about four times what this seed measures, per-landmark mini-nets the
        // larger (the fused kernels against Burn's composed ops).
        assert!(max_diff(&sdf_f, &sdf_p) < 5e-5, "{mininet:?} sdf");
        assert!(max_diff(&grad_f, &grad_p) < 2e-4, "{mininet:?} grad_sdf");
        let diff = gradient_difference(&m, &grads_f, &grads_p);
        eprintln!(
            "{mininet:?}: sdf {:.1e}, grad_sdf {:.1e}, parameter gradients {:.1e} worst relative",
            max_diff(&sdf_f, &sdf_p),
            max_diff(&grad_f, &grad_p),
            diff.worst_relative
        );
        assert!(diff.compared > 10 && diff.one_sided == 0, "{diff:?}");
        assert!(diff.worst_relative < 2e-3, "{mininet:?}: {diff:?}");
    }
}

/// The blocks keep their own copy of the kernel switch (in their blend specs): set it there.
fn with_kernels(mut net: ImFace, fused: bool) -> ImFace {
    if let Some(e) = net.exp_net.as_mut() {
        e.field.spec.fused = fused;
    }
    net.id_net.field.spec.fused = fused;
    net.temp_net.field.spec.fused = fused;
    net
}

#[test]
fn fused_layer_norm_matches_composed_ops_f32() {
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    layer_norm_reference::check(&dev, 2e-4);
}

#[test]
fn fused_mul_cos_matches_composed_ops_f32() {
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    let ad = dev.clone().autodiff();
    // u broadcast over two cotangent rows; more elements per row than one kernel chunk
    // (16,384), and a row with |u| beyond the fast reduction's range (libm there).
    let draw = |shape: [usize; 4], scale: f64| {
        let _rng =
            imface_model::init::seed_exclusively(&dev, shape.iter().product::<usize>() as u64);
        uniform::<4>(shape, scale, &dev).to_data()
    };
    for scale in [40.0, 1e5] {
        let (g, u, c) = (
            draw([2, 2, 9000, 3], 1.0),
            draw([2, 1, 9000, 3], scale),
            draw([2, 2, 9000, 3], 1.0),
        );
        let run = |fused: bool| {
            let gt = Tensor::<4>::from_data(g.clone(), &ad).require_grad();
            let ut = Tensor::<4>::from_data(u.clone(), &ad).require_grad();
            let out = if fused {
                imface_model::sine::mul_cos(gt.clone(), ut.clone())
            } else {
                gt.clone() * ut.clone().cos()
            };
            let loss = (out.clone() * Tensor::from_data(c.clone(), &ad)).sum();
            let grads = loss.backward();
            [
                to_vec(out.inner()),
                to_vec(gt.grad(&grads).unwrap()),
                to_vec(ut.grad(&grads).unwrap()),
            ]
        };
        let (fused, composed) = (run(true), run(false));
        for (name, (f, r)) in ["value", "g grad", "u grad"]
            .iter()
            .zip(fused.iter().zip(&composed))
        {
            let err = max_diff(f, r);
            assert!(err < 1e-5, "|u| <= {scale}: {name} differs by {err:.2e}");
        }
    }
}
