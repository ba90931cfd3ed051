//! The positional encoding gamma of NeRF (supplement):
//! gamma(y) = (sin(2^0 pi y), cos(2^0 pi y), ..., sin(2^(L-1) pi y), cos(2^(L-1) pi y)).
//!
//! Channel order here is [sin of all frequencies and components, cos of the same], a fixed
//! permutation of the paper's order that the following linear layer absorbs.

use crate::jet::Jet;
use burn::tensor::{Tensor, TensorData};

/// Output channels of gamma for `channels` inputs and L = `frequencies` (L = 0: identity).
pub fn encoded_channels(channels: usize, frequencies: usize) -> usize {
    if frequencies == 0 {
        channels
    } else {
        2 * frequencies * channels
    }
}

/// Applies gamma to a jet `[..., C]`, giving `[..., 2 L C]`; L = 0 passes it through.
/// d sin(u) = cos(u) du and d cos(u) = -sin(u) du: sin and cos are evaluated once each (by one
/// call of the fused op, [`crate::sine`], when `fused`).
pub fn encode<const D: usize>(jet: Jet<D>, frequencies: usize, fused: bool) -> Jet<D> {
    if frequencies == 0 {
        return jet;
    }
    let c = jet.value.dims()[D - 1];
    // u = 2^i pi y for every frequency i: one broadcast product with the frequency row
    // against the input repeated L times along the channels.
    let freqs = frequency_row::<D>(frequencies, c, &jet.value.device());
    let u = jet.value.repeat_dim(D - 1, frequencies) * freqs.clone();
    let (sin, cos) = if fused {
        crate::sine::sine_and_cosine(u)
    } else {
        (u.clone().sin(), u.cos())
    };
    let derivatives = jet.derivatives.map(|d| {
        let du = d.repeat_dim(D - 1, frequencies) * freqs;
        Tensor::cat(vec![du.clone() * cos.clone(), -(du * sin.clone())], D - 1)
    });
    Jet::new(Tensor::cat(vec![sin, cos], D - 1), derivatives)
}

/// The row [pi (C times), 2 pi (C times), ..., 2^(L-1) pi (C times)] as `[1, ..., 1, L C]`: the
/// factors 2^i pi of the L frequencies for C channels, in the encoding's channel order.
pub fn frequency_row<const D: usize>(
    frequencies: usize,
    channels: usize,
    device: &burn::tensor::Device,
) -> Tensor<D> {
    let freqs: Vec<f64> = (0..frequencies)
        .flat_map(|i| std::iter::repeat_n(std::f64::consts::PI * f64::from(1u32 << i), channels))
        .collect();
    let mut shape = [1; D];
    shape[D - 1] = frequencies * channels;
    Tensor::<1>::from_data(TensorData::new(freqs, [frequencies * channels]), device).reshape(shape)
}
