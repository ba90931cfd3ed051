//! The layer's two ops as tile tasks: [`Op::NormAct`](super::Op::NormAct) (x of z) and
//! [`Op::Adjoint`](super::Op::Adjoint) (u_bar of the cotangents g, through LayerNorm's
//! Jacobian), each task normalising its z rows once for all of their cotangent rows.

use super::rows::{activate, normalise, project, scale_cotangent};
use super::tiles::{Grid, Output, Shared, Task, for_tiles, scratch};
use super::{Params, Real};

struct NormAct<'a, T> {
    grid: Grid,
    z: &'a [T],
    p: Params<'a, T>,
    x: Shared<T>,
}

impl<T: Real> Task for NormAct<'_, T> {
    type Out = ();
    #[inline(always)]
    fn run(&self, first: usize, rows: usize) {
        let h = self.grid.width;
        let [mut yhat, mut gain] = scratch::<T, 2>(h);
        for i in first..first + rows {
            normalise(&self.z[i * h..(i + 1) * h], &self.p, &mut yhat, &mut gain);
            // SAFETY: row i belongs to this tile only.
            activate(&yhat, &gain, &self.p, unsafe { self.x.slice(i * h, h) });
        }
    }
}

pub(super) fn norm_act<T: Real>(grid: &Grid, z: &[T], p: Params<'_, T>) -> Vec<T> {
    let mut x = Output::new(z.len());
    let task = NormAct {
        grid: *grid,
        z,
        p,
        x: x.shared(),
    };
    for_tiles(grid, &task);
    // SAFETY: the tiles cover every row, and each task writes all of its rows.
    unsafe { x.finish() }
}

struct Adjoint<'a, T> {
    grid: Grid,
    g: &'a [T],
    z: &'a [T],
    p: Params<'a, T>,
    out: Shared<T>,
}

impl<T: Real> Task for Adjoint<'_, T> {
    type Out = ();
    #[inline(always)]
    fn run(&self, first: usize, rows: usize) {
        let (grid, h) = (self.grid, self.grid.width);
        let [mut yhat, mut gain, mut g_hat] = scratch::<T, 3>(h);
        for i in first..first + rows {
            let r = normalise(&self.z[i * h..(i + 1) * h], &self.p, &mut yhat, &mut gain);
            for rep in 0..grid.repeats {
                let at = grid.cotangent_row(i, rep);
                let g = &self.g[at..at + h];
                let (m1, m2) = scale_cotangent(g, &gain, self.p.gamma, &yhat, &mut g_hat);
                // SAFETY: the cotangent rows of z row i belong to this tile only.
                project(&g_hat, &yhat, r, m1, m2, unsafe { self.out.slice(at, h) });
            }
        }
    }
}

pub(super) fn adjoint<T: Real>(grid: &Grid, g: &[T], z: &[T], p: Params<'_, T>) -> Vec<T> {
    let mut out = Output::new(g.len());
    let task = Adjoint {
        grid: *grid,
        g,
        z,
        p,
        out: out.shared(),
    };
    for_tiles(grid, &task);
    // SAFETY: the tiles cover every z row, and each task writes all their cotangent rows.
    unsafe { out.finish() }
}
