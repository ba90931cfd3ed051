//! The fused LayerNorm-LeakyReLU ops against composed tensor ops in f64: flex's kernel, values
//! and gradients to rounding (the f32 kernel: `fused.rs`); with the `wgpu` feature, the host
//! path that backends without a kernel of their own take, on wgpu in f32.

mod layer_norm_reference;

use burn::tensor::Tensor;
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::init::normal;
use imface_model::layer_norm::norm_act;
use layer_norm_reference::{check, to_vec};

#[test]
fn fused_ops_match_composed_ops_f64_flex() {
    check(&device(BackendKind::Flex, Precision::F64).unwrap(), 1e-12);
}

#[test]
#[cfg_attr(not(feature = "wgpu"), ignore = "needs the wgpu feature")]
fn fused_ops_match_composed_ops_f32_wgpu_host_path() {
    // The f32 tolerance of `fused.rs`.
    check(&device(BackendKind::Wgpu, Precision::F32).unwrap(), 2e-4);
}

#[test]
fn strided_inputs_give_the_contiguous_result() {
    let dev = device(BackendKind::Flex, Precision::F64).unwrap();
    let _rng = imface_model::init::seed_exclusively(&dev, 5);
    // A transposed view (strided in memory) and the same values laid out densely.
    let strided = normal::<4>([2, 1, 9, 12], 1.0, &dev).swap_dims(2, 3);
    let z = Tensor::<4>::from_data(strided.to_data(), &dev);
    let bias = normal::<1>([9], 0.5, &dev);
    let gamma = normal::<1>([9], 1.0, &dev);
    let beta = normal::<1>([9], 0.5, &dev);
    let a = norm_act(z, bias.clone(), gamma.clone(), beta.clone(), 0.01);
    let b = norm_act(strided, bias, gamma, beta, 0.01);
    assert_eq!(to_vec(a), to_vec(b));
}
