//! Data parallelism over several devices: the parts of a batch on two devices (two handles of
//! flex, the one CPU backend, here; GPUs in practice) give the same summed gradient as the
//! whole batch on one device.
use burn::module::Module;
use burn::tensor::{Tensor, TensorData};
use imface_model::backend::{Precision, device_from_spec};
use imface_model::losses::{Batch, LossWeights, loss_terms};
use imface_model::parallel::{gradients, gradients_across};
use imface_model::{config::ModelConfig, embeddings::Embeddings, imface::ImFace};

#[test]
fn two_devices_sum_to_the_one_device_gradient() {
    let flex = device_from_spec("flex", Precision::F64).unwrap();
    let second = device_from_spec("flex", Precision::F64).unwrap();
    let cfg = ModelConfig::tiny();
    let _rng = imface_model::init::seed_exclusively(&flex, 5);
    // Built and jittered on the plain device, then made trainable: leaves on autodiff.
    let net = imface_model::init::jitter(ImFace::new(&cfg, &flex), 0.3, 0.05);
    let codes = Embeddings::with_counts(&cfg, 4, 4, &flex);
    #[derive(Module, Debug)]
    struct Both {
        net: ImFace,
        codes: Embeddings,
    }
    let module = Both { net, codes }.train();
    assert!(module.net.id_net.num_params() > 0);
    let (b, n) = (4, 16);
    let t3 = |f: &dyn Fn(usize) -> f64, d: [usize; 3]| {
        let v: Vec<f64> = (0..d.iter().product()).map(f).collect();
        Tensor::<3>::from_data(TensorData::new(v, d), &flex)
    };
    let batch = Batch {
        points: t3(&|i| (i as f64 * 0.71).sin() * 0.7, [b, n, 3]),
        sdf: Tensor::<2>::from_data(
            TensorData::new(
                (0..b * n)
                    .map(|i| (i as f64 * 0.3).cos() * 0.1)
                    .collect::<Vec<_>>(),
                [b, n],
            ),
            &flex,
        ),
        normals: t3(&|i| (i as f64 * 1.3).cos(), [b, n, 3]),
        landmarks: t3(&|i| (i as f64 * 0.9).sin() * 0.4, [b, 5, 3]),
        neutral_landmarks: Some(t3(&|i| (i as f64 * 0.8).sin() * 0.4, [b, 5, 3])),
        neutral: vec![true, false, false, true],
    };
    let w = LossWeights::default();
    let loss = |m: &Both, (first, part): (usize, Batch), dev: &burn::tensor::Device| {
        let part = part.to_device(dev);
        let rows: Vec<usize> = (first..first + part.neutral.len()).collect();
        let (z_exp, z_id) = m.codes.lookup(&rows, &rows);
        let share = part.neutral.len() as f64 / b as f64;
        loss_terms(&m.net, z_exp, z_id, &part)
            .total(&w)
            .mul_scalar(share)
    };
    let (whole, total_one) = gradients(&module, batch.split(1), |m, p| loss(m, p, &flex));
    let (split, total_two) =
        gradients_across(&module, batch.split(4), &[flex.clone(), second], loss);
    assert!(
        (total_one - total_two).abs() <= 1e-9 * total_one.abs(),
        "{total_one} vs {total_two}"
    );
    // Compare every parameter's gradient.
    let diff = imface_model::grad_check::gradient_difference(&module, &whole, &split);
    assert_eq!(
        diff.one_sided, 0,
        "a parameter has a gradient on one side only"
    );
    assert!(diff.compared > 10, "{} parameters compared", diff.compared);
    assert!(
        diff.worst_relative < 1e-9,
        "worst relative difference {}",
        diff.worst_relative
    );
    assert!(device_from_spec("flex:1", Precision::F64).is_err());
    assert!(device_from_spec("tpu", Precision::F64).is_err());
}
