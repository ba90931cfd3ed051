//! Shared helpers of the model tests (f64 on flex unless a test says otherwise).
#![allow(dead_code)]

use burn::tensor::{Device, Tensor};
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::jet::{Jet, seed};

pub fn f64_device() -> Device {
    device(BackendKind::Flex, Precision::F64).expect("flex computes in f64")
}

pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.try_into_vec_as::<f64>().expect("float data")
}

/// max |a - n| / max |n|.
pub fn max_error(analytic: &[f64], numeric: &[f64]) -> f64 {
    assert_eq!(analytic.len(), numeric.len());
    let scale = numeric
        .iter()
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(1e-12);
    analytic
        .iter()
        .zip(numeric)
        .fold(0.0f64, |m, (a, n)| m.max((a - n).abs()))
        / scale
}

/// Step of the central differences in f64.
pub const H: f64 = 1e-6;
/// Tolerance of jets against central differences in f64.
pub const TOL: f64 = 1e-6;

/// Compares the derivatives a jet function carries with central differences of its value:
/// returns max |J - J_fd| / max |J_fd| over all points, axes and channels.
/// `f` maps the seed jet of `points [B, N, 3]` to a jet `[B, R, N, C]`.
pub fn jet_error(f: &dyn Fn(Jet<4>) -> Jet<4>, points: Tensor<3>) -> f64 {
    let out = f(seed(points.clone(), true));
    let [b, _, n, c] = out.value.dims();
    let derivatives = out
        .derivatives
        .clone()
        .expect("the jet carries derivatives");
    let analytic = to_vec(derivatives.expand([b, 3, n, c])); // [B, 3, N, C]
    let device = points.device();
    let mut numeric = vec![0.0; b * 3 * n * c];
    for k in 0..3 {
        let mut e = vec![0.0f64; 3];
        e[k] = H;
        let e = Tensor::<3>::from_data(burn::tensor::TensorData::new(e, [1, 1, 3]), &device);
        let plus = to_vec(f(seed(points.clone() + e.clone(), false)).value);
        let minus = to_vec(f(seed(points.clone() - e, false)).value);
        for bi in 0..b {
            for i in 0..n * c {
                let numeric_at = ((bi * 3 + k) * n * c) + i;
                let at = bi * n * c + i;
                numeric[numeric_at] = (plus[at] - minus[at]) / (2.0 * H);
            }
        }
    }
    // Plain evaluation and the jet's value agree too.
    let plain = to_vec(f(seed(points.clone(), false)).value);
    let value = to_vec(out.value);
    assert!(
        max_error(&value, &plain) < 1e-12,
        "value differs from the plain evaluation"
    );
    max_error(&analytic, &numeric)
}

/// Points in [-0.7, 0.7]^3, `[B, N, 3]`.
pub fn points(b: usize, n: usize, device: &Device) -> Tensor<3> {
    imface_model::init::uniform([b, n, 3], 0.7, device)
}

/// Every variant of the network, small (the tiny preset): the layouts first (per landmark,
/// shared, shared without PE, vanilla), then the other switches.
pub fn variants() -> Vec<(&'static str, imface_model::ModelConfig)> {
    use imface_model::ModelConfig;
    use imface_model::config::{MiniNetKind, NeutralMode, WarpKind};
    let tiny = ModelConfig::tiny();
    let shared = ModelConfig {
        mininet: MiniNetKind::Shared,
        ..tiny.clone()
    };
    let mut shared_no_pe = shared.clone();
    shared_no_pe.siren.pe_frequencies = 0;
    let with = |f: &dyn Fn(&mut ModelConfig)| {
        let mut c = tiny.clone();
        f(&mut c);
        c
    };
    vec![
        ("per_landmark", tiny.clone()),
        ("shared", shared),
        ("shared without PE", shared_no_pe),
        ("vanilla (blend = false)", with(&|c| c.blend = false)),
        ("translation", with(&|c| c.warp = WarpKind::Translation)),
        ("disentangle = false", with(&|c| c.disentangle = false)),
        (
            "extended_expressions = false",
            with(&|c| c.extended_expressions = false),
        ),
        ("no template sphere", with(&|c| c.template_sphere = false)),
        (
            "neutral penalty",
            with(&|c| c.neutral = NeutralMode::Penalty),
        ),
    ]
}
