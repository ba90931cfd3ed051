//! Gradients summed over batch parts on threads equal the gradients of the whole batch.

mod common;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::Tensor;
use common::{f64_device, max_error, to_vec};
use imface_model::config::{LANDMARKS, ModelConfig};
use imface_model::init::{jitter, normal, uniform};
use imface_model::losses::{Batch, LossWeights, loss_terms};
use imface_model::parallel::gradients;
use imface_model::{embeddings::Embeddings, imface::ImFace};

#[derive(Module, Debug)]
struct Trainable {
    net: ImFace,
    codes: Embeddings,
}

/// Parameter ids with their ranks.
struct Ids(Vec<(ParamId, usize)>);
impl ModuleVisitor for Ids {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push((param.id, D));
    }
}

fn flat(grads: &GradientsParams, ids: &[(ParamId, usize)]) -> Vec<f64> {
    let mut out = Vec::new();
    for &(id, rank) in ids {
        let g = match rank {
            1 => grads.get::<1>(id).map(to_vec),
            2 => grads.get::<2>(id).map(to_vec),
            3 => grads.get::<3>(id).map(to_vec),
            4 => grads.get::<4>(id).map(to_vec),
            _ => None,
        };
        out.extend(g.unwrap_or_default());
    }
    out
}

/// A tiny network with its codes, a batch of four scans, and the loss of a part of it.
fn problem() -> (
    Trainable,
    Batch,
    impl Fn(&Trainable, usize, &Batch) -> Tensor<1> + Sync,
) {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 31);
    let config = ModelConfig::tiny();
    let net = jitter(ImFace::new(&config, &device), 0.2, 0.02);
    let codes = jitter(Embeddings::with_counts(&config, 4, 4, &device), 10.0, 0.1);
    let trainable = Trainable { net, codes }.train();
    let (b, n) = (4, 6);
    let batch = Batch {
        points: uniform([b, n, 3], 0.7, &device),
        sdf: uniform([b, n], 0.1, &device),
        normals: normal([b, n, 3], 0.6, &device),
        landmarks: uniform([b, LANDMARKS, 3], 0.5, &device),
        neutral_landmarks: Some(uniform([b, LANDMARKS, 3], 0.5, &device)),
        neutral: vec![true, false, false, false],
    };
    let weights = LossWeights::default();
    let loss = move |m: &Trainable, start: usize, part: &Batch| {
        let ids: Vec<usize> = (start..start + part.neutral.len()).collect();
        let (z_exp, z_id) = m.codes.lookup(&ids, &ids);
        let share = part.neutral.len() as f64 / b as f64;
        loss_terms(&m.net, z_exp, z_id, part)
            .total(&weights)
            .mul_scalar(share)
    };
    (trainable, batch, loss)
}

#[test]
fn parts_on_threads_sum_to_the_whole_batch_gradient() {
    let (trainable, batch, loss) = problem();
    let whole = loss(&trainable, 0, &batch);
    let whole_value = whole.clone().into_scalar::<f64>();
    let whole = GradientsParams::from_grads(whole.backward(), &trainable);
    let (parts, value) = gradients(&trainable, batch.split(3), |m, (start, part)| {
        loss(m, start, &part)
    });
    assert!(
        (value - whole_value).abs() <= 1e-9 * whole_value.abs(),
        "{value} vs {whole_value}"
    );
    let mut ids = Ids(Vec::new());
    trainable.visit(&mut ids);
    let (a, p) = (flat(&whole, &ids.0), flat(&parts, &ids.0));
    assert!(
        a.len() > 1000,
        "gradients of all parameters present: {}",
        a.len()
    );
    assert_eq!(a.len(), p.len());
    assert!(max_error(&p, &a) < 1e-10, "{}", max_error(&p, &a));
}

/// The parts' gradients are summed in the parts' order, not in the order they finish: with the
/// first part of each wave made to finish last, the sum is bit for bit the one made part after
/// part (floating-point addition is not associative, so another order shows in the bits).
#[test]
fn the_parts_sum_in_their_order_whichever_finishes_first() {
    let (trainable, batch, loss) = problem();
    let mut ids = Ids(Vec::new());
    trainable.visit(&mut ids);
    let parts = batch.split(4);
    assert_eq!(
        parts.len(),
        4,
        "more parts than the two cores of CI: several waves"
    );
    let mut in_order = GradientsAccumulator::<Trainable>::new();
    let mut in_order_value = 0.0;
    for part in parts.clone() {
        let (g, v) = gradients(&trainable, vec![part], |m, (start, part)| {
            loss(m, start, &part)
        });
        in_order.accumulate(&trainable, g);
        in_order_value += v;
    }
    let in_order = flat(&in_order.grads(), &ids.0);
    let (grads, value) = gradients(&trainable, parts, |m, (start, part)| {
        // Earlier parts finish later.
        std::thread::sleep(std::time::Duration::from_millis(40 * (4 - start) as u64));
        loss(m, start, &part)
    });
    assert_eq!(value.to_bits(), in_order_value.to_bits());
    let parallel = flat(&grads, &ids.0);
    assert_eq!(parallel.len(), in_order.len());
    assert!(
        parallel
            .iter()
            .zip(&in_order)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "the sum depends on the order the parts finished in"
    );
}
