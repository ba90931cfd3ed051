//! Saving and loading the weights (burnpack) and evaluating many points in parallel chunks.

mod common;

use burn::module::Module;
use burn::tensor::{Tensor, TensorData};
use common::{f64_device, to_vec};
use imface_model::init::{jitter, normal, uniform};
use imface_model::parallel::sdf_many;
use imface_model::{config::ModelConfig, imface::ImFace};

#[test]
fn weights_round_trip_through_a_file() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 21);
    let config = ModelConfig::tiny();
    let model = jitter(ImFace::new(&config, &device), 0.2, 0.02);
    let path = std::env::temp_dir().join(format!("imface-model-{}.bpk", std::process::id()));
    model.clone().save_file(&path).expect("save");
    // Burn loads lazily: the file must outlive the first use of the loaded weights.
    let fresh = ImFace::new(&config, &device).load_file(&path);
    let d = config.embeddings.dim;
    let (z_exp, z_id) = (
        normal::<2>([1, d], 0.3, &device),
        normal::<2>([1, d], 0.3, &device),
    );
    let p = uniform::<3>([1, 9, 3], 0.7, &device);
    let a = model.sdf(p.clone(), z_exp.clone(), z_id.clone(), &[false]);
    let b = fresh.sdf(p, z_exp, z_id, &[false]);
    assert_eq!(to_vec(a), to_vec(b));
    std::fs::remove_file(&path).ok();
}

#[test]
fn chunked_parallel_sdf_matches_one_evaluation() {
    let device = f64_device();
    let _rng = imface_model::init::seed_exclusively(&device, 22);
    let config = ModelConfig::tiny();
    let model = jitter(ImFace::new(&config, &device), 0.2, 0.02);
    let d = config.embeddings.dim;
    let cond = model.condition(
        normal([1, d], 0.3, &device),
        normal([1, d], 0.3, &device),
        &[false],
    );
    let points: Vec<[f32; 3]> = (0..37)
        .map(|i| [i as f32 * 0.02 - 0.3, 0.1, -0.2])
        .collect();
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    let p = Tensor::<3>::from_data(TensorData::new(flat, [1, 37, 3]), &device);
    let whole = to_vec(model.sdf_conditioned(&cond, p));
    let chunked = sdf_many(&model, &cond, &points, 5, &device);
    for (a, b) in whole.iter().zip(&chunked) {
        assert!((a - f64::from(*b)).abs() < 1e-6, "{a} vs {b}");
    }
}
