//! The two treatments of neutral scans: the paper's bypass (E(p) = p exactly, no penalty) and
//! the code's penalty (ExpNet runs; mean |E(p) - p|^2 over the neutral scans' points).
use burn::tensor::{Tensor, TensorData};
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::config::NeutralMode;
use imface_model::losses::neutral_deformation;
use imface_model::{config::ModelConfig, imface::ImFace};

fn setup(
    mode: NeutralMode,
) -> (
    ImFace,
    Tensor<3>,
    Tensor<2>,
    Tensor<2>,
    burn::tensor::Device,
) {
    let dev = device(BackendKind::Flex, Precision::F64).unwrap();
    let mut cfg = ModelConfig::tiny();
    cfg.neutral = mode;
    let _rng = imface_model::init::seed_exclusively(&dev, 3);
    let net = ImFace::new(&cfg, &dev);
    let net = imface_model::init::jitter(net, 0.5, 0.05);
    let d = cfg.embeddings.dim;
    let points: Vec<f64> = (0..2 * 6 * 3)
        .map(|i| ((i as f64) * 0.37).sin() * 0.6)
        .collect();
    let p = Tensor::<3>::from_data(TensorData::new(points, [2, 6, 3]), &dev);
    let z = |s: f64| {
        let v: Vec<f64> = (0..2 * d)
            .map(|i| ((i as f64 + s) * 0.7).cos() * 0.3)
            .collect();
        Tensor::<2>::from_data(TensorData::new(v, [2, d]), &dev)
    };
    (net, p, z(0.0), z(1.0), dev)
}

fn to_vec(t: Tensor<3>) -> Vec<f64> {
    t.try_into_vec_as::<f64>().unwrap()
}

#[test]
fn bypass_keeps_neutral_points_and_has_no_penalty() {
    let (net, p, z_exp, z_id, _) = setup(NeutralMode::Bypass);
    let neutral = [true, false];
    let out = net.forward(p.clone(), z_exp, z_id, &neutral);
    let (c, q) = (to_vec(out.canonical.clone()), to_vec(p.clone()));
    assert_eq!(&c[..18], &q[..18], "the neutral scan is not deformed");
    assert_ne!(&c[18..], &q[18..], "the other one is");
    let term = neutral_deformation(out.canonical, p, &neutral).into_scalar::<f64>();
    assert_eq!(term, 0.0);
}

#[test]
fn penalty_deforms_neutral_scans_and_measures_it() {
    let (net, p, z_exp, z_id, _) = setup(NeutralMode::Penalty);
    let neutral = [true, false];
    let out = net.forward(p.clone(), z_exp, z_id, &neutral);
    let (c, q) = (to_vec(out.canonical.clone()), to_vec(p.clone()));
    assert_ne!(&c[..18], &q[..18], "ExpNet runs on the neutral scan");
    // By hand: mean over the neutral scan's 6 points of |p' - p|^2.
    let expect: f64 = c[..18]
        .iter()
        .zip(&q[..18])
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        / 6.0;
    let term = neutral_deformation(out.canonical.clone(), p.clone(), &neutral).into_scalar::<f64>();
    assert!(
        (term - expect).abs() <= 1e-12 * expect.max(1.0),
        "{term} vs {expect}"
    );
    assert!(expect > 0.0);
    assert_eq!(
        neutral_deformation(out.canonical, p, &[false, false]).into_scalar::<f64>(),
        0.0
    );
}
