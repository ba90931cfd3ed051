//! Warps of a point by a field: the SE(3) exponential map of the paper, or a translation.
//!
//! For a twist (w, v) with theta = |w|:
//!   R = I + A \[w\]x + B \[w\]x^2,  t = (I + B \[w\]x + C \[w\]x^2) v,  x' = R x + t,
//!   A = sin(theta)/theta, B = (1 - cos theta)/theta^2, C = (theta - sin theta)/theta^3.
//! A, B, C are smooth functions of s = theta^2 = w.w. They are evaluated as power series in s for
//! s < 1 and in closed form above (with s clamped to >= 1 in that branch, so neither branch can
//! produce a 0/0 whose NaN gradient would leak through the selection). No sqrt of s at 0: the
//! map and its derivatives stay exact as theta -> 0.

use crate::config::WarpKind;
use crate::jet::Jet;
use burn::tensor::{Tensor, TensorData};

/// Below this s = theta^2 the series are used; 7 terms are exact to ~1e-12 there.
const SERIES_LIMIT: f64 = 1.0;
const SERIES_TERMS: usize = 7;

/// Which of A, B, C: series coefficients (-1)^k / (2k + offset)!.
#[derive(Clone, Copy)]
pub(crate) enum Coefficient {
    A = 1,
    B = 2,
    C = 3,
}

fn factorial(n: usize) -> f64 {
    (1..=n).map(|i| i as f64).product()
}

impl Coefficient {
    /// (f(s), f'(s)) by the power series.
    fn series<const D: usize>(self, s: Tensor<D>) -> (Tensor<D>, Tensor<D>) {
        let c: Vec<f64> = (0..SERIES_TERMS)
            .map(|k| (-1f64).powi(k as i32) / factorial(2 * k + self as usize))
            .collect();
        // Horner for the value and for the derivative.
        let mut value = s.zeros_like().add_scalar(c[SERIES_TERMS - 1]);
        for k in (0..SERIES_TERMS - 1).rev() {
            value = (value * s.clone()).add_scalar(c[k]);
        }
        let mut slope = s
            .zeros_like()
            .add_scalar(c[SERIES_TERMS - 1] * (SERIES_TERMS - 1) as f64);
        for k in (1..SERIES_TERMS - 1).rev() {
            slope = (slope * s.clone()).add_scalar(c[k] * k as f64);
        }
        (value, slope)
    }

    /// (f(s), f'(s)) in closed form; valid for s away from 0.
    fn closed<const D: usize>(self, s: Tensor<D>) -> (Tensor<D>, Tensor<D>) {
        let theta = s.clone().sqrt();
        let (sin, cos) = (theta.clone().sin(), theta.clone().cos());
        let one_minus_cos = cos.clone().neg().add_scalar(1.0);
        let s2 = s.clone().square();
        match self {
            Coefficient::A => (
                sin.clone() / theta.clone(),
                (theta.clone() * cos - sin) / (s * theta).mul_scalar(2.0),
            ),
            Coefficient::B => (
                one_minus_cos.clone() / s,
                (theta * sin - one_minus_cos.mul_scalar(2.0)) / s2.mul_scalar(2.0),
            ),
            Coefficient::C => {
                let theta_minus_sin = theta.clone() - sin;
                (
                    theta_minus_sin.clone() / (s * theta.clone()),
                    (theta.clone() * one_minus_cos - theta_minus_sin.mul_scalar(3.0))
                        / (s2 * theta).mul_scalar(2.0),
                )
            }
        }
    }

    /// (f(s), f'(s)) on the whole range.
    pub(crate) fn eval<const D: usize>(self, s: Tensor<D>) -> (Tensor<D>, Tensor<D>) {
        let small = s.clone().lower_elem(SERIES_LIMIT);
        let (series, series_slope) = self.series(s.clone());
        let (closed, closed_slope) = self.closed(s.clamp_min(SERIES_LIMIT));
        (
            closed.mask_where(small.clone(), series),
            closed_slope.mask_where(small, series_slope),
        )
    }

    fn apply(self, s: Jet<4>) -> Jet<4> {
        s.map(|u| self.eval(u))
    }
}

/// x' = exp(w) x + t(w, v) for the twist jet `[B, R, N, 6]` (w then v) at `x [B, R, N, 3]`.
pub fn se3_warp(x: Jet<4>, twist: Jet<4>) -> Jet<4> {
    let w = twist.channels(0, 3);
    let v = twist.channels(3, 3);
    let s = w.clone().dot(w.clone());
    let a = Coefficient::A.apply(s.clone());
    let b = Coefficient::B.apply(s.clone());
    let c = Coefficient::C.apply(s);
    let wx = w.clone().cross(x.clone());
    let wwx = w.clone().cross(wx.clone());
    let wv = w.clone().cross(v.clone());
    let wwv = w.cross(wv.clone());
    let rotated = x + a * wx + b.clone() * wwx;
    let translation = v + b * wv + c * wwv;
    rotated + translation
}

/// x' = x + v, the ablation; `v [B, R, N, 3]`.
pub fn translate(x: Jet<4>, v: Jet<4>) -> Jet<4> {
    x + v
}

/// Applies the configured warp to `x` with the first `warp_outputs` channels of `field`.
pub fn warp(kind: WarpKind, x: Jet<4>, field: Jet<4>) -> Jet<4> {
    match kind {
        WarpKind::Se3 => se3_warp(x, field.channels(0, 6)),
        WarpKind::Translation => translate(x, field.channels(0, 3)),
    }
}

/// The rotation matrix and translation of a twist, for tests and diagnostics:
/// row-major R and t, through the same code as the warp.
pub fn exp_map(twist: [f64; 6], device: &burn::tensor::Device) -> ([[f64; 3]; 3], [f64; 3]) {
    let twist = Tensor::<1>::from_data(TensorData::new(twist.to_vec(), [6]), device);
    let twist = twist.reshape([1, 1, 1, 6]).repeat_dim(2, 4);
    // Warp the origin (gives t) and the unit vectors (gives R e_j + t).
    let unit = vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let points = Tensor::<4>::from_data(TensorData::new(unit, [1, 1, 4, 3]), device);
    let out = se3_warp(Jet::constant(points), Jet::constant(twist));
    let v: Vec<f64> = out.value.try_into_vec_as::<f64>().expect("f64 data");
    let t = [v[0], v[1], v[2]];
    let mut r = [[0.0; 3]; 3];
    for (j, col) in (1..4).enumerate() {
        for i in 0..3 {
            r[i][j] = v[3 * col + i] - t[i];
        }
    }
    (r, t)
}
