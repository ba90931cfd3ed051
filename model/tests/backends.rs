//! flex and wgpu (the `wgpu` feature) agree on the same weights, in f32.

mod common;

use burn::tensor::Device;
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::config::ModelConfig;
use imface_model::init::{copy_to_device, jitter, normal, uniform};
use imface_model::{imface::ImFace, imface::ImFaceOutput};

fn to_vec<const D: usize>(t: burn::tensor::Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().expect("float data")
}

fn run(
    model: &ImFace,
    device: &Device,
    inputs: &[Vec<f32>; 3],
    b: usize,
    n: usize,
    d: usize,
) -> (ImFaceOutput, Vec<f32>) {
    use burn::tensor::{Tensor, TensorData};
    let p = Tensor::<3>::from_data(TensorData::new(inputs[0].clone(), [b, n, 3]), device);
    let z_exp = Tensor::<2>::from_data(TensorData::new(inputs[1].clone(), [b, d]), device);
    let z_id = Tensor::<2>::from_data(TensorData::new(inputs[2].clone(), [b, d]), device);
    let neutral = [false, true];
    let out = model.forward(p.clone(), z_exp.clone(), z_id.clone(), &neutral);
    let sdf = to_vec(model.sdf(p, z_exp, z_id, &neutral));
    (out, sdf)
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

#[test]
#[cfg_attr(not(feature = "wgpu"), ignore = "needs the wgpu feature")]
fn backends_agree_on_the_same_weights() {
    let reference = device(BackendKind::Flex, Precision::F32).unwrap();
    let _rng = imface_model::init::seed_exclusively(&reference, 11);
    for config in [
        ModelConfig::tiny(),
        ModelConfig::paper(),
        ModelConfig::code(),
    ] {
        let mut config = config;
        config.embeddings.identities = 2;
        config.embeddings.scans = 2;
        let (b, n, d) = (2, 64, config.embeddings.dim);
        let model = jitter(ImFace::new(&config, &reference), 0.2, 0.02);
        let inputs = [
            to_vec(uniform::<3>([b, n, 3], 0.7, &reference)),
            to_vec(normal::<2>([b, d], 0.3, &reference)),
            to_vec(normal::<2>([b, d], 0.3, &reference)),
        ];
        let (want, want_sdf) = run(&model, &reference, &inputs, b, n, d);
        let kind = BackendKind::Wgpu;
        let other = device(kind, Precision::F32).unwrap();
        let copy = copy_to_device(model.clone(), &other);
        let (got, got_sdf) = run(&copy, &other, &inputs, b, n, d);
        // Each output of the forward pass on both devices, by its field name.
        macro_rules! field {
            ($f:ident) => {
                (stringify!($f), to_vec(want.$f), to_vec(got.$f))
            };
        }
        let pairs = [
            field!(sdf),
            field!(grad_sdf),
            field!(grad_canonical),
            field!(canonical),
            field!(template),
            field!(landmarks),
            ("sdf()", want_sdf, got_sdf),
        ];
        for (name, a, g) in pairs {
            let scale = a.iter().fold(1.0f32, |m, x| m.max(x.abs()));
            let diff = max_diff(&a, &g) / scale;
            eprintln!("{kind} vs flex, {name}: {diff:.2e}");
            // f32 rounding; derivatives of the paper config's high-frequency fields (PE up to
            // 2^5 pi feeding omega = 30 sines) amplify it ~100x (measured 1.7e-4 on ndarray,
            // when this project built it).
            let tolerance = if name.starts_with("grad") { 2e-3 } else { 1e-4 };
            assert!(
                diff < tolerance,
                "{kind} vs flex, {name}: relative difference {diff:.2e}"
            );
        }
    }
}

#[test]
fn wgpu_rejects_f64_and_unbuilt_backends_are_errors() {
    assert!(device(BackendKind::Wgpu, Precision::F64).is_err());
    assert!("tpu".parse::<BackendKind>().is_err());
    assert_eq!("flex".parse::<BackendKind>().unwrap(), BackendKind::Flex);
    assert_eq!("cuda".parse::<BackendKind>().unwrap(), BackendKind::Cuda);
    // ndarray is no longer built; a config or flag that names it is told what to use.
    let err = "ndarray".parse::<BackendKind>().unwrap_err().to_string();
    assert!(err.contains("use flex"), "{err}");
    if !cfg!(feature = "cuda") {
        let err = device(BackendKind::Cuda, Precision::F32)
            .unwrap_err()
            .to_string();
        assert!(err.contains("--features cuda"), "{err}");
        let err = imface_model::backend::device_from_spec("cuda:1", Precision::F32)
            .unwrap_err()
            .to_string();
        assert!(err.contains("--features cuda"), "{err}");
    }
    assert!(imface_model::backend::device_from_spec("flex:1", Precision::F32).is_err());
}

#[test]
#[cfg_attr(
    not(feature = "wgpu"),
    ignore = "needs the wgpu feature (CI's wgpu step runs it on lavapipe)"
)]
fn wgpu_gradients_pass_the_f32_check() {
    assert!(
        BackendKind::Wgpu.is_available(),
        "wgpu built but not available"
    );
    let wgpu = device(BackendKind::Wgpu, Precision::F32).unwrap();
    let options = imface_model::grad_check::GradCheckOptions::default();
    let report = imface_model::grad_check::check(&ModelConfig::tiny(), &wgpu, &options);
    // Input and canonical gradients against f32 central differences. The parameter-gradient
    // part of the check measured 0.58 on wgpu before the workaround of `wgpu_minimal.rs`, 0.17
    // since, the same with the sphere off (flex: 0.03, tolerance 0.1). wgpu's autodiff
    // parameter gradients agree with flex's to 2e-5 (`wgpu_parameter_gradients_match_flex`),
    // so what is left is the f32 finite differences of wgpu's loss, not its gradients.
    assert!(
        report.input_gradient_error < report.input_tolerance
            && report.canonical_gradient_error < report.input_tolerance,
        "{report:?}"
    );
}

/// With the template sphere (`ModelConfig::template_sphere`, on in `tiny`) wgpu's parameter
/// gradients differed from flex's by a relative 1.3-4.1 on lavapipe, through a bug of Burn's
/// CubeCL `sum_dim` in the backward of the sphere's channel sum: `wgpu_minimal.rs`, and the
/// workaround `Jet::sum_channels`. Measured since: 2e-5 (docs/training.md, "On GPUs and on
/// several machines"); bounded at five times that.
#[test]
#[cfg_attr(
    not(feature = "wgpu"),
    ignore = "needs the wgpu feature (CI's wgpu step runs it on lavapipe)"
)]
fn wgpu_parameter_gradients_match_flex() {
    use burn::module::Module;
    use burn::optim::GradientsParams;
    use burn::tensor::{Tensor, TensorData};
    use imface_model::losses::{Batch, LossWeights, loss_terms};
    assert!(
        BackendKind::Wgpu.is_available(),
        "wgpu built but not available"
    );
    let flex = device(BackendKind::Flex, Precision::F32).unwrap();
    let wgpu = device(BackendKind::Wgpu, Precision::F32).unwrap();
    let cfg = ModelConfig::tiny();
    let _rng = imface_model::init::seed_exclusively(&flex, 11);
    let net = jitter(ImFace::new(&cfg, &flex), 0.3, 0.05).train();
    let wgpu_plain = wgpu.clone();
    let on_wgpu = imface_model::init::replicate(net.clone(), &wgpu.autodiff());
    let (b, n, d) = (2, 12, cfg.embeddings.dim);
    let data = |dev: &Device| {
        let t = |f: &dyn Fn(usize) -> f32, dims: [usize; 3]| {
            let v: Vec<f32> = (0..dims.iter().product()).map(f).collect();
            Tensor::<3>::from_data(TensorData::new(v, dims), dev)
        };
        let z = |s: f32| {
            let v: Vec<f32> = (0..b * d)
                .map(|i| ((i as f32 + s) * 0.7).cos() * 0.1)
                .collect();
            Tensor::<2>::from_data(TensorData::new(v, [b, d]), dev)
        };
        let batch = Batch {
            points: t(&|i| (i as f32 * 0.71).sin() * 0.7, [b, n, 3]),
            sdf: Tensor::<2>::from_data(
                TensorData::new(
                    (0..b * n)
                        .map(|i| (i as f32 * 0.3).cos() * 0.1)
                        .collect::<Vec<_>>(),
                    [b, n],
                ),
                dev,
            ),
            normals: t(&|i| (i as f32 * 1.3).cos(), [b, n, 3]),
            landmarks: t(&|i| (i as f32 * 0.9).sin() * 0.4, [b, 5, 3]),
            neutral_landmarks: Some(t(&|i| (i as f32 * 0.8).sin() * 0.4, [b, 5, 3])),
            neutral: vec![true, false],
        };
        (batch, z(0.0), z(1.0))
    };
    let grads = |m: &ImFace, dev: &Device| {
        let (batch, z_exp, z_id) = data(dev);
        let loss = loss_terms(m, z_exp, z_id, &batch).total(&LossWeights::default());
        GradientsParams::from_grads(loss.backward(), m)
    };
    let (a, g) = (grads(&net, &flex), grads(&on_wgpu, &wgpu_plain));
    let c = imface_model::grad_check::gradient_difference(&net, &a, &g);
    assert!(c.compared > 10, "{} parameters compared", c.compared);
    eprintln!("worst relative difference {:.2e}", c.worst_relative);
    assert!(
        c.worst_relative < 1e-4,
        "worst relative difference {:.2e}",
        c.worst_relative
    );
}

#[test]
fn the_fused_sweep_runs_on_flex_alone() {
    use imface_model::backend::runs_fused_sweep;
    let flex = device(BackendKind::Flex, Precision::F32).unwrap();
    assert!(runs_fused_sweep(&flex));
    // An autodiff device answers for the device it wraps.
    assert!(runs_fused_sweep(&flex.clone().autodiff()));
    // Every other backend built in takes the portable path.
    for kind in BackendKind::ALL {
        if kind == BackendKind::Flex || !kind.is_available() {
            continue;
        }
        if let Ok(gpu) = device(kind, Precision::F32) {
            assert!(!runs_fused_sweep(&gpu), "{kind:?}");
            assert!(!runs_fused_sweep(&gpu.autodiff()), "{kind:?}");
        }
    }
}
