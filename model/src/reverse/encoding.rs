//! The positional encoding gamma, reverse mode. Its forward value holds sin(a) and cos(a) of
//! a = 2^i pi y, which is all its adjoint needs:
//! d/dy of <e_sin, sin a> + <e_cos, cos a> = sum_i 2^i pi (e_sin cos a - e_cos sin a).

use crate::jet::Jet;
use crate::positional_encoding::{encode, frequency_row};
use burn::tensor::Tensor;

/// gamma(y) `[..., 2 L C]` of `y [..., C]` (L = 0: y itself); `fused`: sin and cos by the
/// fused op.
pub fn forward<const D: usize>(y: Tensor<D>, frequencies: usize, fused: bool) -> Tensor<D> {
    encode(Jet::constant(y), frequencies, fused).value
}

/// The cotangent of y `[..., C]` from the encoding's value `[..., 2 L C]` (broadcast over the
/// cotangent's rows) and its cotangent `[..., 2 L C]`.
pub fn adjoint<const D: usize>(
    encoded: &Tensor<D>,
    cotangent: Tensor<D>,
    frequencies: usize,
) -> Tensor<D> {
    if frequencies == 0 {
        return cotangent;
    }
    let lc = encoded.dims()[D - 1] / 2;
    let c = lc / frequencies;
    let sin = encoded.clone().narrow(D - 1, 0, lc);
    let cos = encoded.clone().narrow(D - 1, lc, lc);
    let e_sin = cotangent.clone().narrow(D - 1, 0, lc);
    let e_cos = cotangent.narrow(D - 1, lc, lc);
    let freqs = frequency_row::<D>(frequencies, c, &encoded.device());
    let per_frequency = (e_sin * cos - e_cos * sin) * freqs; // [..., L C]
    // Sum the L frequency blocks: [M, L, C] -> [M, C].
    let mut dims = per_frequency.dims();
    let m: usize = dims[..D - 1].iter().product();
    let summed = per_frequency.reshape([m, frequencies, c]).sum_dim(1);
    dims[D - 1] = c;
    summed.reshape(dims)
}
