//! The smallest reproduction of the wgpu parameter-gradient bug of the template sphere
//! (issue 12; `backends.rs`, `wgpu_parameter_gradients_match_flex`).
//!
//! Burn 0.22.1's CubeCL backend (wgpu) gets `sum_dim` over an axis of size 1 wrong when that
//! axis is not innermost in memory: `[1, 2, 2, 3].permute([1, 3, 2, 0]).sum_dim(3)` should be
//! the permuted tensor itself, wgpu returns other elements of it. Flex (and ndarray, when this project built it) is right.
//! No matching upstream issue was found (tracel-ai/burn#4861 fixed a similar stride bug in
//! flex's `sum_dim`).
//!
//! Autodiff meets the bug in the backward of every `sum_dim`, which sums its incoming gradient
//! over the kept (size-1) axis. On wgpu that gradient often has this layout: an elementwise op
//! with a permuted operand writes its output in the operand's memory order, with the size-1
//! axes outermost. In the model, the template sphere's |p - c| summed (d p)·(p - c) over the
//! channels by `sum_dim`, times the slope 1 / |p - c|, and the input gradients are permuted
//! (`swap_dims`) into `[B, N, 3]` before the losses: the smallest chain of that shape is
//! [`gradient_of_a_channel_sum_times_a_broadcast_factor`]. The model now sums channels by
//! narrowing and adding (`Jet::sum_channels`), which gives the right gradients on wgpu too.
//!
//! The wgpu assertions here pin the bug: when a Burn upgrade fixes it they fail, and the
//! workaround in `Jet::sum_channels` can go.

use burn::tensor::{Device, Tensor, TensorData};
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::jet::Jet;

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().expect("float data")
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

fn backends() -> Vec<BackendKind> {
    [BackendKind::Flex, BackendKind::Wgpu]
        .into_iter()
        .filter(|k| k.is_available())
        .collect()
}

/// The forward op alone: two ops, no autodiff.
#[test]
fn sum_over_a_size_one_axis_that_is_outermost_in_memory() {
    // x[0, i, j, k] = 6 i + 3 j + k; p = x.permute([1, 3, 2, 0]) has p[i, k, j, 0] = x[0, i, j, k],
    // and summing p over its size-1 axis 3 changes nothing.
    let expected = [0.0, 3.0, 1.0, 4.0, 2.0, 5.0, 6.0, 9.0, 7.0, 10.0, 8.0, 11.0];
    for kind in backends() {
        let dev = device(kind, Precision::F32).unwrap();
        let x = Tensor::<4>::from_data(
            TensorData::new((0..12).map(|i| i as f32).collect::<Vec<_>>(), [1, 2, 2, 3]),
            &dev,
        );
        let p = x.permute([1, 3, 2, 0]);
        assert_eq!(
            to_vec(p.clone()),
            expected,
            "{kind}: the permuted view itself"
        );
        let summed = to_vec(p.sum_dim(3));
        if kind == BackendKind::Wgpu {
            // Measured on lavapipe: [0, 1, 0, 1, 2, 3, 6, 7, 6, 7, 8, 9].
            assert!(
                max_diff(&summed, &expected) > 0.5,
                "wgpu's sum_dim over a permuted size-1 axis is right now: the workaround in \
                 Jet::sum_channels can go"
            );
        } else {
            assert_eq!(summed, expected, "{kind}");
        }
    }
}

fn leaf<const D: usize>(dims: [usize; D], phase: f32, dev: &Device) -> Tensor<D> {
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|i| ((i as f32 + phase) * 0.77).sin() * 0.6 + 0.1)
        .collect();
    Tensor::<D>::from_data(TensorData::new(v, dims), dev).require_grad()
}

/// loss = sum(swap_dims(sum_dim(x, 3) * s, 1, 2)) for x `[B, 3, N, 3]` and s `[B, 1, N, 1]`, the
/// shape of the sphere's derivative jet. Its gradient with respect to x is s, broadcast. `sum`:
/// the channel sum to use. Returns (d loss / d x, s).
fn channel_sum_gradient(
    dev: &Device,
    sum: &dyn Fn(Tensor<4>) -> Tensor<4>,
) -> (Vec<f32>, Tensor<4>) {
    let (b, n) = (2, 12);
    let x = leaf([b, 3, n, 3], 0.0, dev);
    let s = leaf([b, 1, n, 1], 3.0, dev);
    let loss = (sum(x.clone()) * s.clone()).swap_dims(1, 2).sum();
    let grads = loss.backward();
    (to_vec(x.grad(&grads).expect("x requires grad")), s)
}

#[test]
fn gradient_of_a_channel_sum_times_a_broadcast_factor() {
    for kind in backends() {
        let dev = device(kind, Precision::F32).unwrap().autodiff();
        let (grad, s) = channel_sum_gradient(&dev, &|x| x.sum_dim(3));
        let expected = to_vec(s.detach().expand([2, 3, 12, 3]));
        let err = max_diff(&grad, &expected);
        if kind == BackendKind::Wgpu {
            // Measured on lavapipe: 0.59 relative.
            assert!(
                err > 0.1,
                "wgpu's sum_dim backward is right now ({err:.2e}): the workaround in \
                 Jet::sum_channels can go"
            );
        } else {
            assert!(err < 1e-6, "{kind}: {err:.2e}");
        }
        // The workaround, as the model sums channels: right on every backend.
        let (grad, _) = channel_sum_gradient(&dev, &|x| Jet::new(x, None).sum_channels().value);
        let err = max_diff(&grad, &expected);
        assert!(err < 1e-6, "{kind}, narrow and add: {err:.2e}");
    }
}
