//! The positional encoding gamma of NeRF (supplement):
//! gamma(y) = (sin(2^0 pi y), cos(2^0 pi y), ..., sin(2^(L-1) pi y), cos(2^(L-1) pi y)).
//!
//! Channel order here is [sin of all frequencies and components, cos of the same], a fixed
//! permutation of the paper's order that the following linear layer absorbs.

use crate::jet::Jet;
use burn::tensor::Tensor;

/// Output channels of gamma for `channels` inputs and L = `frequencies` (L = 0: identity).
pub fn encoded_channels(channels: usize, frequencies: usize) -> usize {
    if frequencies == 0 {
        channels
    } else {
        2 * frequencies * channels
    }
}

/// Applies gamma to a jet `[..., R, C]`, giving `[..., R, 2 L C]`; L = 0 passes it through.
/// d sin(u) = cos(u) du and d cos(u) = -sin(u) du: sin and cos are evaluated once each.
pub fn encode<const D: usize>(jet: Jet<D>, frequencies: usize) -> Jet<D> {
    if frequencies == 0 {
        return jet;
    }
    // u = 2^i pi y for every frequency i, concatenated along the channels.
    let scaled = (0..frequencies)
        .map(|i| {
            jet.clone()
                .scale(std::f64::consts::PI * f64::from(1u32 << i))
        })
        .collect();
    let u = Jet::cat_channels(scaled);
    let value = u.value();
    let (sin, cos) = (value.clone().sin(), value.cos());
    let derivatives = u
        .derivatives()
        .map(|du| Tensor::cat(vec![du.clone() * cos.clone(), -(du * sin.clone())], D - 1));
    Jet::from_parts(Tensor::cat(vec![sin, cos], D - 1), derivatives)
}
