//! Every block's forward Jacobian against central finite differences, in f64.

mod common;

use burn::tensor::Tensor;
use common::{TOL, f64_device, hyper_block_params, jet_error, points, to_vec, variants};
use imface_model::blend_field::BlendField;
use imface_model::config::{InputGradients, ModelConfig};
use imface_model::exp_net::ExpNet;
use imface_model::fusion::Fusion;
use imface_model::grad_check::{GradCheckOptions, check};
use imface_model::id_net::IdNet;
use imface_model::init::{jitter, normal, uniform};
use imface_model::jet::Jet;
use imface_model::linear::Linear;
use imface_model::positional_encoding::encode;
use imface_model::se3::{se3_warp, translate};
use imface_model::temp_net::TempNet;
use imface_model::{config::LANDMARKS, imface::ImFace};

fn assert_small(name: &str, err: f64) {
    assert!(
        err < TOL,
        "{name}: jet vs finite differences {err:.3e} >= {TOL:.0e}"
    );
}

#[test]
fn elementwise_jet_ops() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 1);
    let lin = Linear::new(3, 6, &device);
    let gamma = uniform([6], 1.0, &device);
    let beta = uniform([6], 1.0, &device);
    let p = points(2, 5, &device);
    type Case<'a> = (&'static str, Box<dyn Fn(Jet<4>) -> Jet<4> + 'a>);
    let cases: Vec<Case> = vec![
        ("linear", Box::new(|x| lin.forward_jet(x))),
        ("sine", Box::new(|x| lin.forward_jet(x).sine(30.0))),
        (
            "leaky_relu",
            Box::new(|x| lin.forward_jet(x).leaky_relu(0.01)),
        ),
        ("relu", Box::new(|x| lin.forward_jet(x).relu())),
        ("softmax", Box::new(|x| lin.forward_jet(x).softmax())),
        (
            "layer_norm",
            Box::new(|x| {
                lin.forward_jet(x)
                    .layer_norm(gamma.clone(), beta.clone(), 1e-5)
            }),
        ),
        ("positional_encoding", Box::new(|x| encode(x, 4, false))),
        (
            "product",
            Box::new(|x| lin.forward_jet(x.clone()).sine(2.0) * lin.forward_jet(x)),
        ),
        (
            "cross",
            Box::new(|x| {
                let a = lin.forward_jet(x.clone()).channels(0, 3).sine(3.0);
                a.cross(x)
            }),
        ),
        (
            "dot",
            Box::new(|x| lin.forward_jet(x.clone()).channels(3, 3).dot(x)),
        ),
    ];
    for (name, f) in cases {
        assert_small(name, jet_error(&*f, p.clone()));
    }
}

#[test]
fn fusion_network() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 2);
    let fusion = jitter(
        Fusion::new(&ModelConfig::paper().fusion, &device),
        0.2,
        0.02,
    );
    let err = jet_error(&|x| fusion.forward(x), points(2, 6, &device));
    assert_small("fusion", err);
}

/// A twist field of the point: w(x) = A (x - x0) + small sine terms, v(x) = B x.
fn twist_field(scale: f64) -> impl Fn(Jet<4>, &Linear) -> Jet<4> {
    move |x: Jet<4>, lin: &Linear| lin.forward_jet(x).scale(scale)
}

#[test]
fn se3_warp_and_translation() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 3);
    let lin = Linear::new(3, 6, &device);
    for scale in [0.1, 1.0, 4.0] {
        // theta from ~0.05 (series branch) to several radians (closed form).
        let twist = twist_field(scale);
        let err = jet_error(
            &|x| se3_warp(x.clone(), twist(x, &lin)),
            points(2, 8, &device),
        );
        assert_small(&format!("se3 at scale {scale}"), err);
    }
    let err = jet_error(
        &|x| translate(x.clone(), lin.forward_jet(x).channels(0, 3)),
        points(2, 8, &device),
    );
    assert_small("translation", err);
}

#[test]
fn se3_jacobian_through_theta_zero() {
    // w(x) = x - x0 vanishes at x0: the derivatives at theta = 0 exactly and the finite
    // differences around it (theta ~ 1e-6) use the series branch.
    let device = f64_device();
    let x0 = Tensor::<3>::from_data([[[0.2, -0.1, 0.3]]], &device);
    let offset = Jet::constant(x0.clone().unsqueeze_dim::<4>(1));
    let f = |x: Jet<4>| {
        let w = x.clone() - offset.clone();
        let twist = Jet::cat_channels(vec![w, x.clone().scale(0.5)]);
        se3_warp(x, twist)
    };
    assert_small("se3 at theta = 0", jet_error(&f, x0));
}

#[test]
fn blend_field_every_layout() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 4);
    for (name, config) in variants() {
        let field = jitter(BlendField::new(&config, 3, &device), 0.2, 0.02);
        let params = hyper_block_params(&config, &field, &device);
        let landmarks = uniform([2, LANDMARKS, 3], 0.5, &device);
        let err = jet_error(
            &|x| field.forward(x, &landmarks, &params),
            points(2, 6, &device),
        );
        assert_small(&format!("blend field, {name}"), err);
    }
}

#[test]
fn exp_id_and_temp_nets() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 5);
    for (name, config) in variants() {
        let d = config.embeddings.dim;
        let landmarks = uniform([2, LANDMARKS, 3], 0.5, &device);
        let exp = jitter(ExpNet::new(&config, &device), 0.2, 0.02);
        let params = exp.generate(normal([2, d], 0.5, &device));
        let err = jet_error(
            &|x| exp.forward(x, &landmarks, &params),
            points(2, 5, &device),
        );
        assert_small(&format!("ExpNet, {name}"), err);

        let id = jitter(IdNet::new(&config, &device), 0.2, 0.02);
        let code = if config.disentangle { d } else { 2 * d };
        let params = id.generate(normal([2, code], 0.5, &device));
        let f = |x| {
            let (warped, delta) = id.forward(x, &landmarks, &params);
            Jet::cat_channels(vec![warped, delta])
        };
        assert_small(
            &format!("IDNet, {name}"),
            jet_error(&f, points(2, 5, &device)),
        );

        let temp = jitter(TempNet::new(&config, &device), 0.2, 0.02);
        let err = jet_error(&|x| temp.forward(x, &landmarks), points(2, 5, &device));
        assert_small(&format!("TempNet, {name}"), err);
    }
}

#[test]
fn whole_model_every_variant_inputs_and_parameters() {
    let device = f64_device();
    for (name, config) in variants() {
        for mode in [InputGradients::Reverse, InputGradients::Forward] {
            let config = ModelConfig {
                input_gradients: mode,
                ..config.clone()
            };
            let report = check(&config, &device, &GradCheckOptions::default());
            assert!(report.passed, "{name}, {mode:?}: {report:?}");
        }
    }
}

#[test]
fn paper_and_code_sizes() {
    let device = f64_device();
    let options = GradCheckOptions {
        points: 3,
        parameters: 10,
        seed: 3,
    };
    for (name, config) in [
        ("paper", ModelConfig::paper()),
        ("code", ModelConfig::code()),
    ] {
        let mut config = config;
        // Embedding tables do not enter the check; keep them small.
        config.embeddings.identities = 2;
        config.embeddings.scans = 2;
        let report = check(&config, &device, &options);
        assert!(report.passed, "{name}: {report:?}");
    }
}

#[test]
fn neutral_scans_bypass_the_expression_net_exactly() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 6);
    let config = ModelConfig::tiny();
    let model = jitter(ImFace::new(&config, &device), 0.2, 0.02);
    let d = config.embeddings.dim;
    let (z_exp, z_id) = (normal([2, d], 0.5, &device), normal([2, d], 0.5, &device));
    let p = points(2, 7, &device);
    let out = model.forward(p.clone(), z_exp.clone(), z_id.clone(), &[true, false]);
    let (p_v, canonical) = (to_vec(p.clone()), to_vec(out.canonical.clone()));
    let half = p_v.len() / 2;
    assert_eq!(
        &canonical[..half],
        &p_v[..half],
        "neutral scan: p' = p bit for bit"
    );
    assert_ne!(
        &canonical[half..],
        &p_v[half..],
        "expressive scan is warped"
    );
    // Neutral scan alone: grad_p f is the canonical-space gradient of f (J_E = I) and the
    // result does not depend on z_exp at all.
    let first = |t: Tensor<2>| t.narrow(0, 0, 1);
    let p0 = p.narrow(0, 0, 1);
    let a = model.forward(
        p0.clone(),
        first(z_exp.clone()),
        first(z_id.clone()),
        &[true],
    );
    let b = model.forward(p0, first(z_exp).mul_scalar(3.0), first(z_id), &[true]);
    assert_eq!(
        to_vec(a.sdf.clone()),
        to_vec(b.sdf),
        "z_exp ignored for neutral scans"
    );
    assert_eq!(to_vec(a.grad_sdf), to_vec(b.grad_sdf));
    let batch_sdf = to_vec(out.sdf);
    assert_eq!(
        &batch_sdf[..7],
        &to_vec(a.sdf)[..],
        "batch and single scan agree exactly"
    );
}

/// With Burn's own sin and cos instead of the fused sine op (`fused_kernels = false`, what the
/// GPU backends compose) the whole-model check holds too, in both modes.
#[test]
fn whole_model_with_composed_sines_in_f64() {
    let device = f64_device();
    for (name, config) in variants().into_iter().take(3) {
        for mode in [InputGradients::Reverse, InputGradients::Forward] {
            let config = ModelConfig {
                input_gradients: mode,
                fused_kernels: false,
                ..config.clone()
            };
            let report = check(&config, &device, &GradCheckOptions::default());
            assert!(
                report.passed,
                "composed sines, {name}, {mode:?}: {report:?}"
            );
        }
    }
}
