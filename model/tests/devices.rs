//! Data parallelism over several devices: the parts of a batch on two devices of different
//! backends (flex and ndarray here; GPUs in practice) give the same summed gradient as the whole
//! batch on one device.
use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Tensor, TensorData};
use imface_model::backend::{Precision, device_from_spec};
use imface_model::losses::{Batch, LossWeights, loss_terms};
use imface_model::parallel::{gradients, gradients_across};
use imface_model::{Embeddings, ImFace, ModelConfig};

#[test]
fn two_devices_sum_to_the_one_device_gradient() {
    let flex = device_from_spec("flex", Precision::F64).unwrap();
    let ndarray = device_from_spec("ndarray", Precision::F64).unwrap();
    let cfg = ModelConfig::tiny();
    flex.seed(5);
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
        neutral_landmarks: t3(&|i| (i as f64 * 0.8).sin() * 0.4, [b, 5, 3]),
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
        gradients_across(&module, batch.split(4), &[flex.clone(), ndarray], loss);
    assert!(
        (total_one - total_two).abs() <= 1e-9 * total_one.abs(),
        "{total_one} vs {total_two}"
    );
    // Compare every parameter's gradient.
    struct Compare<'a> {
        a: &'a GradientsParams,
        b: &'a GradientsParams,
        worst: f64,
        count: usize,
    }
    impl burn::module::ModuleVisitor for Compare<'_> {
        fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<Tensor<D>>) {
            let (Some(x), Some(y)) = (self.a.get::<D>(p.id), self.b.get::<D>(p.id)) else {
                assert!(self.a.get::<D>(p.id).is_none() && self.b.get::<D>(p.id).is_none());
                return;
            };
            let x = x.try_into_vec_as::<f64>().unwrap();
            let y = y.try_into_vec_as::<f64>().unwrap();
            let scale = x.iter().map(|v| v.abs()).fold(1e-12, f64::max);
            for (u, v) in x.iter().zip(&y) {
                self.worst = self.worst.max((u - v).abs() / scale);
            }
            self.count += 1;
        }
    }
    let mut c = Compare {
        a: &whole,
        b: &split,
        worst: 0.0,
        count: 0,
    };
    module.visit(&mut c);
    assert!(c.count > 10, "{} parameters compared", c.count);
    assert!(c.worst < 1e-9, "worst relative difference {}", c.worst);
    assert!(device_from_spec("flex:1", Precision::F64).is_err());
    assert!(device_from_spec("tpu", Precision::F64).is_err());
}
