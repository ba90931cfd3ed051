//! The grid of rows a kernel runs over and its tiles, one task each on all cores and each
//! compiled for the widest vector unit; the uninitialised output buffers the tasks write at
//! disjoint rows, and the per-channel sums they add up after the parallel loop.

use super::Real;
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// Points per task: about 32k values of a 128-wide layer, small enough that both cores get
/// tiles from the smallest layer of a fitting step.
const TILE_ROWS: usize = 256;

/// The rows' layout: z `[outer, 1, inner, width]`, cotangents `[outer, repeats, inner, width]`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Grid {
    pub(super) outer: usize,
    pub(super) repeats: usize,
    pub(super) inner: usize,
    pub(super) width: usize,
}

impl Grid {
    /// From the cotangents' shape and z's, which differ in at most one axis (z's is 1).
    pub(super) fn new(rows: &[usize], z: &[usize]) -> Self {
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
    pub(super) fn cotangent_row(&self, row: usize, rep: usize) -> usize {
        let (o, n) = (row / self.inner, row % self.inner);
        ((o * self.repeats + rep) * self.inner + n) * self.width
    }
}

/// A tile's work, compiled into each instruction set's wrapper ([`simd`]).
pub(super) trait Task: Sync {
    type Out: Send;
    fn run(&self, first: usize, rows: usize) -> Self::Out;
}

/// Runs the task over the grid's tiles on all cores.
pub(super) fn for_tiles<K: Task>(grid: &Grid, task: &K) -> Vec<K::Out> {
    grid.tiles()
        .into_par_iter()
        .map(|(first, rows)| crate::simd::widest(Rows { task, first, rows }))
        .collect()
}

/// An output buffer, allocated but not initialised, that tasks write at disjoint rows.
pub(super) struct Output<T> {
    data: Vec<T>,
}

impl<T> Output<T> {
    pub(super) fn new(len: usize) -> Self {
        Self {
            data: Vec::with_capacity(len),
        }
    }

    pub(super) fn shared(&mut self) -> Shared<T> {
        let len = self.data.capacity();
        Shared(self.data.spare_capacity_mut().as_mut_ptr(), len)
    }

    /// # Safety
    /// Every element was written through [`Output::shared`].
    pub(super) unsafe fn finish(mut self) -> Vec<T> {
        let len = self.data.capacity();
        // SAFETY: all `len` elements are initialised (the caller's contract).
        unsafe { self.data.set_len(len) };
        self.data
    }
}

/// A pointer to an [`Output`]'s elements, shared by the tasks.
pub(super) struct Shared<T>(*mut MaybeUninit<T>, usize);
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
    pub(super) unsafe fn slice(&self, start: usize, len: usize) -> &mut [MaybeUninit<T>] {
        assert!(start + len <= self.1, "a row inside the buffer");
        // SAFETY: in bounds (checked above); exclusive by the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.0.add(start), len) }
    }
}

/// Scratch rows of one task.
pub(super) fn scratch<T: Real, const K: usize>(width: usize) -> [Vec<T>; K] {
    std::array::from_fn(|_| vec![T::ZERO; width])
}

/// Per-channel sums of the tasks, added up after the parallel loop.
pub(super) fn add_up<T: Real, const K: usize>(
    parts: Vec<[Vec<T>; K]>,
    width: usize,
) -> [Vec<T>; K] {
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
