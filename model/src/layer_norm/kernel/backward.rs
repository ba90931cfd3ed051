//! The autodiff backwards of the layer's two ops as tile tasks:
//! [`Op::Backward`](super::Op::Backward) (of x) and
//! [`Op::AdjointBackward`](super::Op::AdjointBackward) (of the adjoint), each task summing the
//! parameters' cotangents over its rows, added up over the tasks after the parallel loop.

use super::rows::{dot, normalise, normalise_backward, scale_cotangent, sum};
use super::tiles::{Grid, Output, Shared, Task, add_up, for_tiles, scratch};
use super::{Params, Real};
use std::mem::MaybeUninit;

struct Backward<'a, T> {
    grid: Grid,
    x_bar: &'a [T],
    z: &'a [T],
    p: Params<'a, T>,
    z_bar: Shared<T>,
}

impl<T: Real> Task for Backward<'_, T> {
    /// The task's (bias_bar, gamma_bar, beta_bar).
    type Out = [Vec<T>; 3];
    #[inline(always)]
    fn run(&self, first: usize, rows: usize) -> [Vec<T>; 3] {
        let h = self.grid.width;
        let [mut yhat, mut gain, mut yhat_bar] = scratch::<T, 3>(h);
        let mut sums = scratch::<T, 3>(h);
        let [bias_bar, gamma_bar, beta_bar] = &mut sums;
        for i in first..first + rows {
            let r = normalise(&self.z[i * h..(i + 1) * h], &self.p, &mut yhat, &mut gain);
            let x_bar = &self.x_bar[i * h..(i + 1) * h];
            for (((((yb, &xb), &k), &y), &g), (gb, bb)) in yhat_bar
                .iter_mut()
                .zip(x_bar)
                .zip(&gain)
                .zip(&yhat)
                .zip(self.p.gamma)
                .zip(gamma_bar.iter_mut().zip(beta_bar.iter_mut()))
            {
                let y_bar = xb * k;
                *gb = *gb + y_bar * y;
                *bb = *bb + y_bar;
                *yb = y_bar * g;
            }
            // SAFETY: row i belongs to this tile only.
            let u_bar = unsafe { self.z_bar.slice(i * h, h) };
            normalise_backward(&yhat, r, &yhat_bar, T::ZERO, u_bar, bias_bar);
        }
        sums
    }
}

pub(super) fn backward<T: Real>(
    grid: &Grid,
    x_bar: &[T],
    z: &[T],
    p: Params<'_, T>,
) -> [Vec<T>; 4] {
    let mut z_bar = Output::new(z.len());
    let task = Backward {
        grid: *grid,
        x_bar,
        z,
        p,
        z_bar: z_bar.shared(),
    };
    let [bias_bar, gamma_bar, beta_bar] = add_up(for_tiles(grid, &task), grid.width);
    // SAFETY: the tiles cover every row, and each task writes all of its rows.
    [unsafe { z_bar.finish() }, bias_bar, gamma_bar, beta_bar]
}

struct AdjointBackward<'a, T> {
    grid: Grid,
    out_bar: &'a [T],
    g: &'a [T],
    z: &'a [T],
    p: Params<'a, T>,
    g_bar: Shared<T>,
    z_bar: Shared<T>,
}

impl<T: Real> Task for AdjointBackward<'_, T> {
    /// The task's (bias_bar, gamma_bar).
    type Out = [Vec<T>; 2];
    #[inline(always)]
    fn run(&self, first: usize, rows: usize) -> [Vec<T>; 2] {
        let (grid, h) = (self.grid, self.grid.width);
        let inv_h = T::from_f64(1.0 / h as f64);
        let [mut yhat, mut gain, mut g_hat, mut v_bar, mut yhat_bar] = scratch::<T, 5>(h);
        let mut sums = scratch::<T, 2>(h);
        let [bias_bar, gamma_bar] = &mut sums;
        for i in first..first + rows {
            let r = normalise(&self.z[i * h..(i + 1) * h], &self.p, &mut yhat, &mut gain);
            yhat_bar.iter_mut().for_each(|v| *v = T::ZERO);
            let mut r_bar = T::ZERO;
            for rep in 0..grid.repeats {
                let at = grid.cotangent_row(i, rep);
                let (g, out_bar) = (&self.g[at..at + h], &self.out_bar[at..at + h]);
                // The adjoint's forward: g^ = gamma k g, v = g^ - m1 - y^ m2, out = r v.
                let (m1, m2) = scale_cotangent(g, &gain, self.p.gamma, &yhat, &mut g_hat);
                r_bar = r_bar + cotangent_of_v(out_bar, &g_hat, &yhat, r, m1, m2, &mut v_bar);
                let pm = sum(&v_bar) * inv_h;
                let q = dot(&v_bar, &yhat) * inv_h;
                // SAFETY: the cotangent rows of z row i belong to this tile only.
                let g_bar = unsafe { self.g_bar.slice(at, h) };
                through_g_hat(
                    &v_bar,
                    &yhat,
                    &gain,
                    self.p.gamma,
                    g,
                    pm,
                    q,
                    g_bar,
                    gamma_bar,
                );
                // y^'s cotangent from v = g^ - m1 - y^ m2 (m2 = mean g^ y^ depends on y^ too).
                for ((yb, &vb), &t) in yhat_bar.iter_mut().zip(&v_bar).zip(&g_hat) {
                    *yb = *yb - m2 * vb - t * q;
                }
            }
            // SAFETY: row i belongs to this tile only.
            let u_bar = unsafe { self.z_bar.slice(i * h, h) };
            normalise_backward(&yhat, r, &yhat_bar, r_bar, u_bar, bias_bar);
        }
        sums
    }
}

/// v_bar = r out_bar; returns r's cotangent <out_bar, v> with v = g^ - m1 - y^ m2.
#[inline(always)]
fn cotangent_of_v<T: Real>(
    out_bar: &[T],
    g_hat: &[T],
    yhat: &[T],
    r: T,
    m1: T,
    m2: T,
    v_bar: &mut [T],
) -> T {
    for (vb, &ob) in v_bar.iter_mut().zip(out_bar) {
        *vb = r * ob;
    }
    // <out_bar, g^> - m1 sum(out_bar) - m2 <out_bar, y^>, each sum vectorised.
    dot(out_bar, g_hat) - m1 * sum(out_bar) - m2 * dot(out_bar, yhat)
}

/// g^'s cotangent g^_bar = v_bar - mean v_bar - y^ mean(v_bar y^), then through
/// g^ = gamma k g: g_bar = g^_bar gamma k, gamma_bar += g^_bar k g.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn through_g_hat<T: Real>(
    v_bar: &[T],
    yhat: &[T],
    gain: &[T],
    gamma: &[T],
    g: &[T],
    pm: T,
    q: T,
    g_bar: &mut [MaybeUninit<T>],
    gamma_bar: &mut [T],
) {
    for ((((((o, &vb), &y), &k), &gm), &gi), gb) in g_bar
        .iter_mut()
        .zip(v_bar)
        .zip(yhat)
        .zip(gain)
        .zip(gamma)
        .zip(g)
        .zip(gamma_bar.iter_mut())
    {
        let ghat_bar = vb - pm - y * q;
        o.write(ghat_bar * gm * k);
        *gb = *gb + ghat_bar * k * gi;
    }
}

pub(super) fn adjoint_backward<T: Real>(
    grid: &Grid,
    out_bar: &[T],
    g: &[T],
    z: &[T],
    p: Params<'_, T>,
) -> [Vec<T>; 4] {
    let mut g_bar = Output::new(g.len());
    let mut z_bar = Output::new(z.len());
    let task = AdjointBackward {
        grid: *grid,
        out_bar,
        g,
        z,
        p,
        g_bar: g_bar.shared(),
        z_bar: z_bar.shared(),
    };
    let [bias_bar, gamma_bar] = add_up(for_tiles(grid, &task), grid.width);
    // SAFETY: the tiles cover every z row and its cotangent rows, each task writes all of them.
    unsafe { [g_bar.finish(), z_bar.finish(), bias_bar, gamma_bar] }
}
