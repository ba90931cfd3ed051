//! The per-row arithmetic the kernels share: sums and dot products that vectorise, the
//! normalisation and activation of a row, LayerNorm's Jacobian applied to a cotangent row, and
//! LayerNorm's backward of a row.

use super::{Params, Real};
use crate::layer_norm::LAYER_NORM_EPS;
use std::mem::MaybeUninit;

// The row functions take every buffer as a slice argument: the compiler then knows that
// outputs and inputs do not overlap (also once inlined) and vectorises each loop.

/// Sum of a row, with independent partial sums so that it vectorises.
#[inline(always)]
pub(super) fn sum<T: Real>(a: &[T]) -> T {
    let mut acc = [T::ZERO; 16];
    let chunks = a.chunks_exact(16);
    let rest = chunks.remainder();
    for c in chunks {
        for (s, &v) in acc.iter_mut().zip(c) {
            *s = *s + v;
        }
    }
    rest.iter()
        .fold(acc.iter().fold(T::ZERO, |s, &v| s + v), |s, &v| s + v)
}

/// Dot product of two rows, vectorised like [`sum`].
#[inline(always)]
pub(super) fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let mut acc = [T::ZERO; 16];
    let ca = a.chunks_exact(16);
    let cb = b.chunks_exact(16);
    let rest = ca.remainder().iter().zip(cb.remainder());
    for (x, y) in ca.zip(cb) {
        for ((s, &u), &v) in acc.iter_mut().zip(x).zip(y) {
            *s = *s + u * v;
        }
    }
    rest.fold(acc.iter().fold(T::ZERO, |s, &v| s + v), |s, (&u, &v)| {
        s + u * v
    })
}

/// Normalises one row: y^ and the LeakyReLU's slope k per channel; returns r = 1 / sigma.
#[inline(always)]
pub(super) fn normalise<T: Real>(z: &[T], p: &Params<'_, T>, yhat: &mut [T], gain: &mut [T]) -> T {
    let inv_h = T::from_f64(1.0 / z.len() as f64);
    for ((y, &zi), &bi) in yhat.iter_mut().zip(z).zip(p.bias) {
        *y = zi + bi;
    }
    let mean = sum(yhat) * inv_h;
    for y in yhat.iter_mut() {
        *y = *y - mean;
    }
    let variance = dot(yhat, yhat) * inv_h;
    let r = (variance + T::from_f64(LAYER_NORM_EPS)).sqrt().recip();
    let slope = p.slope;
    for (((y, k), &g), &b) in yhat
        .iter_mut()
        .zip(gain.iter_mut())
        .zip(p.gamma)
        .zip(p.beta)
    {
        let v = *y * r;
        *y = v;
        *k = if g * v + b > T::ZERO { T::ONE } else { slope };
    }
    r
}

/// x = k (gamma y^ + beta).
#[inline(always)]
pub(super) fn activate<T: Real>(
    yhat: &[T],
    gain: &[T],
    p: &Params<'_, T>,
    x: &mut [MaybeUninit<T>],
) {
    for ((((o, &y), &k), &g), &b) in x.iter_mut().zip(yhat).zip(gain).zip(p.gamma).zip(p.beta) {
        o.write(k * (g * y + b));
    }
}

/// g^ = gamma k g; returns (mean g^, mean g^ y^).
#[inline(always)]
pub(super) fn scale_cotangent<T: Real>(
    g: &[T],
    gain: &[T],
    gamma: &[T],
    yhat: &[T],
    g_hat: &mut [T],
) -> (T, T) {
    let inv_h = T::from_f64(1.0 / g.len() as f64);
    for (((t, &gi), &k), &gm) in g_hat.iter_mut().zip(g).zip(gain).zip(gamma) {
        *t = gm * k * gi;
    }
    (sum(g_hat) * inv_h, dot(g_hat, yhat) * inv_h)
}

/// out = r (a - m1 - y^ m2), LayerNorm's Jacobian applied to a.
#[inline(always)]
pub(super) fn project<T: Real>(
    a: &[T],
    yhat: &[T],
    r: T,
    m1: T,
    m2: T,
    out: &mut [MaybeUninit<T>],
) {
    for ((o, &t), &y) in out.iter_mut().zip(a).zip(yhat) {
        o.write(r * (t - m1 - y * m2));
    }
}

/// LayerNorm's backward from the cotangents of y^ (`yhat_bar`) and of r (`r_bar`) to that of
/// u, r (yb - mean yb - y^ (mean(yb y^) + r_bar r / H)), written to `u_bar` and added to
/// `bias_bar`.
#[inline(always)]
pub(super) fn normalise_backward<T: Real>(
    yhat: &[T],
    r: T,
    yhat_bar: &[T],
    r_bar: T,
    u_bar: &mut [MaybeUninit<T>],
    bias_bar: &mut [T],
) {
    let inv_h = T::from_f64(1.0 / yhat_bar.len() as f64);
    let a = sum(yhat_bar) * inv_h;
    let c = dot(yhat_bar, yhat) * inv_h + r_bar * r * inv_h;
    for (((o, s), &yb), &y) in u_bar
        .iter_mut()
        .zip(bias_bar.iter_mut())
        .zip(yhat_bar)
        .zip(yhat)
    {
        let u = r * (yb - a - y * c);
        o.write(u);
        *s = *s + u;
    }
}
