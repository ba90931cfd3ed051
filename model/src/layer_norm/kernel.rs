//! The four LayerNorm-LeakyReLU kernels on slices, f32 or f64, split over the cores by tiles
//! of rows and vectorised per row (AVX-512 or AVX2 + FMA, chosen at run time).
//!
//! A row is one point's H activations. The cotangent ops see the points' rows in a grid
//! `[outer, R, inner, H]` against the layer's `[outer, 1, inner, H]`: each task takes a tile
//! of z rows and the R cotangent rows of each, so the R rows' contributions to z's gradient
//! add up in registers instead of in a tensor.

use super::LAYER_NORM_EPS;
use rayon::prelude::*;
use std::mem::MaybeUninit;
use std::ops::{Add, Mul, Neg, Sub};

/// Points per task: about 32k values of a 128-wide layer, small enough that both cores get
/// tiles from the smallest layer of a fitting step.
const TILE_ROWS: usize = 256;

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

/// The rows' layout: z `[outer, 1, inner, width]`, cotangents `[outer, repeats, inner, width]`.
#[derive(Clone, Copy, Debug)]
struct Grid {
    outer: usize,
    repeats: usize,
    inner: usize,
    width: usize,
}

impl Grid {
    /// From the cotangents' shape and z's, which differ in at most one axis (z's is 1).
    fn new(rows: &[usize], z: &[usize]) -> Self {
        assert_eq!(rows.len(), z.len(), "cotangent and layer of one rank");
        let width = *z.last().expect("a tensor of rank >= 1");
        assert_eq!(rows.last(), Some(&width), "cotangent of the layer's width");
        let axis = rows.iter().zip(z).position(|(r, z)| r != z);
        let (outer, repeats, inner) = match axis {
            None => (1, 1, z[..z.len() - 1].iter().product()),
            Some(a) => {
                assert_eq!(z[a], 1, "the layer broadcasts over the cotangent's rows");
                assert!(
                    rows.iter().zip(z).skip(a + 1).all(|(r, z)| r == z),
                    "cotangent and layer differ in one axis"
                );
                (
                    z[..a].iter().product(),
                    rows[a],
                    z[a + 1..z.len() - 1].iter().product(),
                )
            }
        };
        Self {
            outer,
            repeats,
            inner,
            width,
        }
    }

    /// Tiles of z rows: (first z row, rows), never across an `outer` index.
    fn tiles(&self) -> Vec<(usize, usize)> {
        (0..self.outer)
            .flat_map(|o| {
                (0..self.inner)
                    .step_by(TILE_ROWS)
                    .map(move |n| (o * self.inner + n, TILE_ROWS.min(self.inner - n)))
            })
            .collect()
    }

    /// The first element of cotangent row `rep` of z row `row`.
    fn cotangent_row(&self, row: usize, rep: usize) -> usize {
        let (o, n) = (row / self.inner, row % self.inner);
        ((o * self.repeats + rep) * self.inner + n) * self.width
    }
}

struct Params<'a, T> {
    bias: &'a [T],
    gamma: &'a [T],
    beta: &'a [T],
    slope: T,
}

/// Sum of a row, with independent partial sums so that it vectorises.
#[inline(always)]
fn sum<T: Real>(a: &[T]) -> T {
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
fn dot<T: Real>(a: &[T], b: &[T]) -> T {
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

// The row functions take every buffer as a slice argument: the compiler then knows that
// outputs and inputs do not overlap (also once inlined) and vectorises each loop.

/// Normalises one row: y^ and the LeakyReLU's slope k per channel; returns r = 1 / sigma.
#[inline(always)]
fn normalise<T: Real>(z: &[T], p: &Params<'_, T>, yhat: &mut [T], gain: &mut [T]) -> T {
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
fn activate<T: Real>(yhat: &[T], gain: &[T], p: &Params<'_, T>, x: &mut [MaybeUninit<T>]) {
    for ((((o, &y), &k), &g), &b) in x.iter_mut().zip(yhat).zip(gain).zip(p.gamma).zip(p.beta) {
        o.write(k * (g * y + b));
    }
}

/// g^ = gamma k g; returns (mean g^, mean g^ y^).
#[inline(always)]
fn scale_cotangent<T: Real>(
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
fn project<T: Real>(a: &[T], yhat: &[T], r: T, m1: T, m2: T, out: &mut [MaybeUninit<T>]) {
    for ((o, &t), &y) in out.iter_mut().zip(a).zip(yhat) {
        o.write(r * (t - m1 - y * m2));
    }
}

/// LayerNorm's backward from the cotangents of y^ (`yhat_bar`) and of r (`r_bar`) to that of
/// u, r (yb - mean yb - y^ (mean(yb y^) + r_bar r / H)), written to `u_bar` and added to
/// `bias_bar`.
#[inline(always)]
fn normalise_backward<T: Real>(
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

/// A tile's work, compiled into each instruction set's wrapper ([`simd`]).
trait Task: Sync {
    type Out: Send;
    fn run(&self, first: usize, rows: usize) -> Self::Out;
}

/// Runs the task over the grid's tiles on all cores.
fn for_tiles<K: Task>(grid: &Grid, task: &K) -> Vec<K::Out> {
    grid.tiles()
        .into_par_iter()
        .map(|(first, rows)| crate::simd::widest(Rows { task, first, rows }))
        .collect()
}

/// An output buffer, allocated but not initialised, that tasks write at disjoint rows.
struct Output<T> {
    data: Vec<T>,
}

impl<T> Output<T> {
    fn new(len: usize) -> Self {
        Self {
            data: Vec::with_capacity(len),
        }
    }

    fn shared(&mut self) -> Shared<T> {
        let len = self.data.capacity();
        Shared(self.data.spare_capacity_mut().as_mut_ptr(), len)
    }

    /// # Safety
    /// Every element was written through [`Output::shared`].
    unsafe fn finish(mut self) -> Vec<T> {
        let len = self.data.capacity();
        // SAFETY: all `len` elements are initialised (the caller's contract).
        unsafe { self.data.set_len(len) };
        self.data
    }
}

/// A pointer to an [`Output`]'s elements, shared by the tasks.
struct Shared<T>(*mut MaybeUninit<T>, usize);
// SAFETY: tasks write disjoint ranges (their own tiles' rows) and never read them; the
// buffer outlives the parallel loop that uses it.
unsafe impl<T: Send> Sync for Shared<T> {}
unsafe impl<T: Send> Send for Shared<T> {}

impl<T> Shared<T> {
    /// The `len` elements from `start`.
    ///
    /// # Safety
    /// No other live slice of this buffer may overlap them.
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice(&self, start: usize, len: usize) -> &mut [MaybeUninit<T>] {
        assert!(start + len <= self.1, "a row inside the buffer");
        // SAFETY: in bounds (checked above); exclusive by the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.0.add(start), len) }
    }
}

/// Scratch rows of one task.
fn scratch<T: Real, const K: usize>(width: usize) -> [Vec<T>; K] {
    std::array::from_fn(|_| vec![T::ZERO; width])
}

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

fn norm_act<T: Real>(grid: &Grid, z: &[T], p: Params<'_, T>) -> Vec<T> {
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

fn adjoint<T: Real>(grid: &Grid, g: &[T], z: &[T], p: Params<'_, T>) -> Vec<T> {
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

/// Per-channel sums of the tasks, added up after the parallel loop.
fn add_up<T: Real, const K: usize>(parts: Vec<[Vec<T>; K]>, width: usize) -> [Vec<T>; K] {
    let mut total = scratch::<T, K>(width);
    for part in parts {
        for (t, p) in total.iter_mut().zip(part) {
            for (a, b) in t.iter_mut().zip(p) {
                *a = *a + b;
            }
        }
    }
    total
}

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

fn backward<T: Real>(grid: &Grid, x_bar: &[T], z: &[T], p: Params<'_, T>) -> [Vec<T>; 4] {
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

fn adjoint_backward<T: Real>(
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

/// One task's rows as a kernel for the CPU's widest vector unit (`crate::simd`), chosen once
/// per task: its row loops vectorise for that instruction set.
struct Rows<'a, K> {
    task: &'a K,
    first: usize,
    rows: usize,
}

impl<K: Task> crate::simd::Kernel for Rows<'_, K> {
    type Out = K::Out;
    #[inline(always)]
    fn run(self) -> K::Out {
        self.task.run(self.first, self.rows)
    }
}
