//! The four LayerNorm-LeakyReLU kernels on slices, f32 or f64, split over the cores by tiles
//! of rows and vectorised per row (AVX-512 or AVX2 + FMA, chosen at run time).
//!
//! A row is one point's H activations. The cotangent ops see the points' rows in a grid
//! `[outer, R, inner, H]` against the layer's `[outer, 1, inner, H]`: each task takes a tile
//! of z rows and the R cotangent rows of each, so the R rows' contributions to z's gradient
//! add up in registers instead of in a tensor.
//!
//! Here the element type ([`Real`]), the ops ([`Op`]) and [`apply`], which runs one; the
//! layer's two ops in `forward.rs`, their autodiff backwards in `backward.rs`, the per-row
//! arithmetic they share in `rows.rs`, and the grid of rows, its tiles over the cores and the
//! output buffers the tiles write in `tiles.rs`.

mod backward;
mod forward;
mod rows;
mod tiles;

use backward::{adjoint_backward, backward};
use forward::{adjoint, norm_act};
use std::ops::{Add, Mul, Neg, Sub};
use tiles::Grid;

/// The element types the kernels run in.
pub trait Real:
    Copy
    + Send
    + Sync
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Neg<Output = Self>
    + 'static
{
    const ZERO: Self;
    const ONE: Self;
    fn from_f64(v: f64) -> Self;
    fn sqrt(self) -> Self;
    fn recip(self) -> Self;
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    fn recip(self) -> Self {
        1.0 / self
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn from_f64(v: f64) -> Self {
        v
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    fn recip(self) -> Self {
        1.0 / self
    }
}

/// Which kernel, and the order of its inputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    /// `[z, bias, gamma, beta]` -> `[x]`.
    NormAct,
    /// `[g, z, bias, gamma, beta]` -> `[u_bar]` (shaped like g).
    Adjoint,
    /// `[x_bar, z, bias, gamma, beta]` -> `[z_bar, bias_bar, gamma_bar, beta_bar]`.
    Backward,
    /// `[out_bar, g, z, bias, gamma, beta]` -> `[g_bar, z_bar, bias_bar, gamma_bar]`.
    AdjointBackward,
}

impl Op {
    /// The outputs' shapes from the inputs' (in the op's order).
    pub fn output_shapes(self, dims: &[Vec<usize>]) -> Vec<Vec<usize>> {
        let h = dims.last().expect("inputs").clone();
        match self {
            Op::NormAct | Op::Adjoint => vec![dims[0].clone()],
            Op::Backward => vec![dims[1].clone(), h.clone(), h.clone(), h],
            Op::AdjointBackward => vec![dims[1].clone(), dims[2].clone(), h.clone(), h],
        }
    }
}

/// Runs `op` on the inputs (in its order) with the LeakyReLU slope; the outputs in order.
pub fn apply<T: Real>(op: Op, inputs: &[&[T]], dims: &[Vec<usize>], slope: f64) -> Vec<Vec<T>> {
    let (rows_of, z_at) = match op {
        Op::NormAct => (0, 0),
        Op::Adjoint | Op::Backward => (0, 1),
        Op::AdjointBackward => (1, 2),
    };
    let grid = Grid::new(&dims[rows_of], &dims[z_at]);
    let params = Params {
        bias: inputs[z_at + 1],
        gamma: inputs[z_at + 2],
        beta: inputs[z_at + 3],
        slope: T::from_f64(slope),
    };
    assert_eq!(params.bias.len(), grid.width, "bias of the layer's width");
    let z = inputs[z_at];
    match op {
        Op::NormAct => vec![norm_act(&grid, z, params)],
        Op::Adjoint => vec![adjoint(&grid, inputs[0], z, params)],
        Op::Backward => backward(&grid, inputs[0], z, params).into(),
        Op::AdjointBackward => adjoint_backward(&grid, inputs[0], inputs[1], z, params).into(),
    }
}

struct Params<'a, T> {
    bias: &'a [T],
    gamma: &'a [T],
    beta: &'a [T],
    slope: T,
}
