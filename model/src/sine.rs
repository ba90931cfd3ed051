//! sin and cos of the SIREN pre-activations as one fused, vectorised op: the network's
//! largest elementwise cost.
//!
//! Why a kernel of its own: every sine neuron needs sin(u) (its value) and cos(u) (its slope,
//! in the jets and in the reverse sweep), and Burn's autodiff then recomputes cos(u) in the
//! backward of `sin` and sin(u) in the backward of `cos`: four scalar libm calls per neuron and
//! step, on one core (flex runs elementwise ops single-threaded). Here
//! - the flex kernel computes sin and cos together by one range reduction and two short
//!   polynomials, vectorised (AVX-512 or AVX2 + FMA, chosen at run time) and split over the
//!   cores with rayon;
//! - [`sine`] and [`cosine`] are differentiable ops whose autodiff backward reuses the other
//!   function's value saved by the forward (d sin u = cos u du, d cos u = -sin u du) instead of
//!   evaluating any trigonometric function again.
//!
//! Other backends (wgpu, CUDA) and f64 compose Burn's own `sin`/`cos`: the same values, so
//! f64 checks stay exact; on wgpu the composed ops are fused by Burn already.
//!
//! Accuracy of the f32 kernel: Cody-Waite reduction by pi/2 in three parts and Cephes'
//! minimax polynomials on [-pi/4, pi/4]; within 2 ulp for |u| <= 4096 (tested against f64), and
//! chunks holding a larger or non-finite |u| are computed by libm itself.

use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::ops::FloatTensorOps;
use burn::backend::{Backend, Dispatch, backend_extension, tensor::FloatTensor};
use burn::tensor::Tensor;

/// The fused trigonometric ops, per backend.
#[backend_extension(Flex, Cube: cfg(imface_gpu), Autodiff)]
pub trait SineBackend: Backend {
    /// (sin u, cos u), not differentiable (backends' own use).
    fn sin_cos(u: FloatTensor<Self>) -> (FloatTensor<Self>, FloatTensor<Self>) {
        (Self::float_sin(u.clone()), Self::float_cos(u))
    }

    /// sin u; under autodiff its backward multiplies by the cos u of the forward.
    fn sine(u: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::float_sin(u)
    }

    /// cos u; under autodiff its backward multiplies by the -sin u of the forward.
    fn cosine(u: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::float_cos(u)
    }

    /// g cos u, the sine layer's adjoint step, with `u` broadcast over the cotangent rows of
    /// `g` (one axis where u has 1). Under autodiff its backward recomputes sin and cos from u.
    fn mul_cos(g: FloatTensor<Self>, u: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::float_mul(g, Self::float_cos(u))
    }

    /// The backward of [`SineBackend::mul_cos`]: (g_bar, u_bar) = (out_bar cos u,
    /// -sum over the rows of out_bar g sin u). Not differentiable.
    fn mul_cos_backward(
        g: FloatTensor<Self>,
        u: FloatTensor<Self>,
        out_bar: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        composed_mul_cos_backward::<Self>(g, u, out_bar)
    }
}

/// [`SineBackend::mul_cos_backward`] composed of the backend's own ops.
fn composed_mul_cos_backward<B: Backend>(
    g: FloatTensor<B>,
    u: FloatTensor<B>,
    out_bar: FloatTensor<B>,
) -> (FloatTensor<B>, FloatTensor<B>) {
    use burn::backend::TensorMetadata;
    let u_shape = u.shape();
    let g_bar = B::float_mul(out_bar.clone(), B::float_cos(u.clone()));
    let u_bar = B::float_neg(B::float_mul(B::float_mul(out_bar, g), B::float_sin(u)));
    (
        g_bar,
        crate::backend::sum_broadcast_axes::<B>(u_bar, &u_shape.to_vec()),
    )
}

#[cfg(imface_gpu)]
impl SineBackend for burn::backend::Cube {}

impl SineBackend for burn::backend::Flex {
    fn sin_cos(u: FloatTensor<Self>) -> (FloatTensor<Self>, FloatTensor<Self>) {
        match flex::sin_cos(&u, true, true) {
            Some((s, c)) => (s.expect("asked for sin"), c.expect("asked for cos")),
            None => (Self::float_sin(u.clone()), Self::float_cos(u)),
        }
    }

    fn sine(u: FloatTensor<Self>) -> FloatTensor<Self> {
        match flex::sin_cos(&u, true, false) {
            Some((s, _)) => s.expect("asked for sin"),
            None => Self::float_sin(u),
        }
    }

    fn cosine(u: FloatTensor<Self>) -> FloatTensor<Self> {
        match flex::sin_cos(&u, false, true) {
            Some((_, c)) => c.expect("asked for cos"),
            None => Self::float_cos(u),
        }
    }

    fn mul_cos(g: FloatTensor<Self>, u: FloatTensor<Self>) -> FloatTensor<Self> {
        match flex::mul_cos(&g, &u) {
            Some(out) => out,
            None => Self::float_mul(g, Self::float_cos(u)),
        }
    }

    fn mul_cos_backward(
        g: FloatTensor<Self>,
        u: FloatTensor<Self>,
        out_bar: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        match flex::mul_cos_backward(&g, &u, &out_bar) {
            Some(bars) => bars,
            None => composed_mul_cos_backward::<Self>(g, u, out_bar),
        }
    }
}

/// Which of the two functions an autodiff op computes.
#[derive(Debug, Clone, Copy)]
enum Which {
    Sin,
    Cos,
}

/// The backward of sin (state cos u) or cos (state sin u, negated here).
#[derive(Debug)]
struct TrigBackward(Which);

impl<B: Backend> Backward<B, 1> for TrigBackward {
    type State = FloatTensor<B>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let other = ops.state;
        unary::<B, _>(ops.parents, ops.node, grads, |grad| match self.0 {
            Which::Sin => B::float_mul(grad, other),
            Which::Cos => B::float_neg(B::float_mul(grad, other)),
        });
    }
}

/// The backward of g cos u; state (g, u).
#[derive(Debug)]
struct MulCosBackward;

impl<B: SineBackend> Backward<B, 2> for MulCosBackward {
    type State = (FloatTensor<B>, FloatTensor<B>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let out_bar = grads.consume::<B>(&ops.node);
        let (g, u) = ops.state;
        let (g_bar, u_bar) = B::mul_cos_backward(g, u, out_bar);
        let [g_node, u_node] = ops.parents;
        if let Some(node) = g_node {
            grads.register::<B>(node.id, g_bar);
        }
        if let Some(node) = u_node {
            grads.register::<B>(node.id, u_bar);
        }
    }
}

/// sin or cos under autodiff: the inner backend's fused kernel gives both, the forward keeps
/// the one the backward needs.
fn trig<B: SineBackend, C: CheckpointStrategy>(
    u: FloatTensor<Autodiff<B, C>>,
    which: Which,
) -> FloatTensor<Autodiff<B, C>> {
    let (primitive, node) = u.into_parts();
    match TrigBackward(which)
        .prepare::<C>([node])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => {
            let (s, c) = B::sin_cos(primitive);
            match which {
                Which::Sin => prep.finish(c, s),
                Which::Cos => prep.finish(s, c),
            }
        }
        OpsKind::UnTracked(prep) => prep.finish(match which {
            Which::Sin => B::sine(primitive),
            Which::Cos => B::cosine(primitive),
        }),
    }
}

impl<B: SineBackend, C: CheckpointStrategy> SineBackend for Autodiff<B, C> {
    /// Both as differentiable ops from one kernel call: sin's node keeps cos as its backward
    /// state and cos's node keeps sin.
    fn sin_cos(u: FloatTensor<Self>) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let sin_node = TrigBackward(Which::Sin)
            .prepare::<C>([u.node()])
            .compute_bound()
            .stateful();
        let cos_node = TrigBackward(Which::Cos)
            .prepare::<C>([u.node()])
            .compute_bound()
            .stateful();
        let (s, c) = B::sin_cos(u.into_primitive());
        let sin = match sin_node {
            OpsKind::Tracked(prep) => prep.finish(c.clone(), s.clone()),
            OpsKind::UnTracked(prep) => prep.finish(s.clone()),
        };
        let cos = match cos_node {
            OpsKind::Tracked(prep) => prep.finish(s, c),
            OpsKind::UnTracked(prep) => prep.finish(c),
        };
        (sin, cos)
    }

    fn sine(u: FloatTensor<Self>) -> FloatTensor<Self> {
        trig::<B, C>(u, Which::Sin)
    }

    fn cosine(u: FloatTensor<Self>) -> FloatTensor<Self> {
        trig::<B, C>(u, Which::Cos)
    }

    fn mul_cos(g: FloatTensor<Self>, u: FloatTensor<Self>) -> FloatTensor<Self> {
        let nodes = [g.node(), u.node()];
        let (g, u) = (g.into_primitive(), u.into_primitive());
        match MulCosBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = B::mul_cos(g.clone(), u.clone());
                prep.finish((g, u), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::mul_cos(g, u)),
        }
    }
}

/// sin u, elementwise, by the fused kernel where there is one.
pub fn sine<const D: usize>(u: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as SineBackend>::sine(u.into_dispatch()))
}

/// cos u, elementwise, by the fused kernel where there is one.
pub fn cosine<const D: usize>(u: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as SineBackend>::cosine(u.into_dispatch()))
}

/// g cos u `[.., R, ..]` with u `[.., 1, ..]` broadcast over g's rows (or of g's shape),
/// differentiable in both; the backward recomputes sin and cos from u.
pub fn mul_cos<const D: usize>(g: Tensor<D>, u: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as SineBackend>::mul_cos(
        g.into_dispatch(),
        u.into_dispatch(),
    ))
}

/// (sin u, cos u), both differentiable, from one evaluation of the kernel.
pub fn sine_and_cosine<const D: usize>(u: Tensor<D>) -> (Tensor<D>, Tensor<D>) {
    let (s, c) = <Dispatch as SineBackend>::sin_cos(u.into_dispatch());
    (Tensor::from_dispatch(s), Tensor::from_dispatch(c))
}

/// The flex kernel.
mod flex {
    use burn::backend::flex::FlexTensor;
    use burn::tensor::{DType, Shape, TensorData};
    use rayon::prelude::*;
    use std::mem::MaybeUninit;

    /// Elements per task: large enough that rayon's overhead vanishes, small enough that both
    /// cores get work from a layer of a few thousand points.
    const CHUNK: usize = 1 << 14;

    /// sin and/or cos of an f32 tensor, contiguous outputs of its shape; None for other
    /// dtypes (the caller composes Burn's ops). The outputs are written once, never zeroed
    /// first.
    #[allow(clippy::type_complexity)]
    pub fn sin_cos(
        u: &FlexTensor,
        want_sin: bool,
        want_cos: bool,
    ) -> Option<(Option<FlexTensor>, Option<FlexTensor>)> {
        if u.dtype() != DType::F32 {
            return None;
        }
        let contiguous;
        let x: &[f32] = match u.as_slice::<f32>() {
            Some(x) => x,
            None => {
                contiguous = u.to_contiguous();
                contiguous.as_slice::<f32>()?
            }
        };
        let shape = u.layout().shape().clone();
        let n = x.len();
        let mut s: Vec<f32> = Vec::with_capacity(if want_sin { n } else { 0 });
        let mut c: Vec<f32> = Vec::with_capacity(if want_cos { n } else { 0 });
        let chunks = n.div_ceil(CHUNK);
        let sin_parts = parts(&mut s, want_sin, n, chunks);
        let cos_parts = parts(&mut c, want_cos, n, chunks);
        x.par_chunks(CHUNK)
            .zip(sin_parts)
            .zip(cos_parts)
            .for_each(|((x, s), c)| super::kernel::sin_cos(x, s, c));
        // SAFETY: every element of the wanted outputs was written by the kernel above (it
        // writes each element of every slice it is given; the chunks cover 0..n).
        unsafe {
            if want_sin {
                s.set_len(n);
            }
            if want_cos {
                c.set_len(n);
            }
        }
        let tensor = |v: Vec<f32>| FlexTensor::from_data(TensorData::new(v, shape.clone()));
        Some((want_sin.then(|| tensor(s)), want_cos.then(|| tensor(c))))
    }

    /// `g [.., R, ..]` against `u [.., 1, ..]` (or the same shape): (outer, rows, inner).
    fn grid(g: &[usize], u: &[usize]) -> Option<(usize, usize, usize)> {
        if g.len() != u.len() {
            return None;
        }
        match g.iter().zip(u).position(|(a, b)| a != b) {
            None => Some((1, 1, u.iter().product())),
            Some(a) => {
                let rest_equal = g.iter().zip(u).skip(a + 1).all(|(x, y)| x == y);
                (u[a] == 1 && rest_equal)
                    .then(|| (u[..a].iter().product(), g[a], u[a + 1..].iter().product()))
            }
        }
    }

    /// A tensor's f32 values, contiguous (copied only when it is not).
    fn values(t: &FlexTensor) -> Option<std::borrow::Cow<'_, [f32]>> {
        if t.dtype() != DType::F32 {
            return None;
        }
        match t.as_slice::<f32>() {
            Some(x) => Some(std::borrow::Cow::Borrowed(x)),
            None => Some(std::borrow::Cow::Owned(
                t.to_contiguous().as_slice::<f32>()?.to_vec(),
            )),
        }
    }

    /// An output pointer shared by tasks that write disjoint ranges.
    #[derive(Clone, Copy)]
    struct Out(*mut MaybeUninit<f32>);
    // SAFETY: the tasks below write disjoint ranges and never read them; the buffers outlive
    // the parallel loops.
    unsafe impl Send for Out {}
    unsafe impl Sync for Out {}

    impl Out {
        /// # Safety
        /// `start..start + len` is inside the buffer and no other live slice overlaps it.
        #[allow(clippy::mut_from_ref)]
        unsafe fn slice(&self, start: usize, len: usize) -> &mut [MaybeUninit<f32>] {
            // SAFETY: the caller's contract.
            unsafe { std::slice::from_raw_parts_mut(self.0.add(start), len) }
        }
    }

    /// The tasks: (outer index, first inner element, elements).
    fn tasks(outer: usize, inner: usize) -> Vec<(usize, usize, usize)> {
        (0..outer)
            .flat_map(|o| {
                (0..inner)
                    .step_by(CHUNK)
                    .map(move |i| (o, i, CHUNK.min(inner - i)))
            })
            .collect()
    }

    /// g cos u with u broadcast over g's rows; None for other dtypes or layouts.
    pub fn mul_cos(g: &FlexTensor, u: &FlexTensor) -> Option<FlexTensor> {
        let (gd, ud) = (g.layout().shape().to_vec(), u.layout().shape().to_vec());
        let (outer, rows, inner) = grid(&gd, &ud)?;
        let (gv, uv) = (values(g)?, values(u)?);
        let n = gv.len();
        let mut out: Vec<f32> = Vec::with_capacity(n);
        let dst = Out(out.spare_capacity_mut().as_mut_ptr());
        tasks(outer, inner).into_par_iter().for_each(|(o, i, len)| {
            let mut cos = vec![MaybeUninit::uninit(); len];
            let u0 = o * inner + i;
            super::kernel::sin_cos(&uv[u0..u0 + len], None, Some(&mut cos));
            for r in 0..rows {
                let at = (o * rows + r) * inner + i;
                // SAFETY: row r of this task's elements, written by this task only.
                let o_row = unsafe { dst.slice(at, len) };
                for ((y, &gi), c) in o_row.iter_mut().zip(&gv[at..at + len]).zip(&cos) {
                    // SAFETY: the kernel wrote every element of `cos`.
                    y.write(gi * unsafe { c.assume_init() });
                }
            }
        });
        // SAFETY: the tasks cover every element (every row of every chunk).
        unsafe { out.set_len(n) };
        Some(FlexTensor::from_data(TensorData::new(out, Shape::from(gd))))
    }

    /// (out_bar cos u, -sum over the rows of out_bar g sin u); None as for [`mul_cos`].
    pub fn mul_cos_backward(
        g: &FlexTensor,
        u: &FlexTensor,
        out_bar: &FlexTensor,
    ) -> Option<(FlexTensor, FlexTensor)> {
        let (gd, ud) = (g.layout().shape().to_vec(), u.layout().shape().to_vec());
        let (outer, rows, inner) = grid(&gd, &ud)?;
        let (gv, uv, bv) = (values(g)?, values(u)?, values(out_bar)?);
        let mut g_bar: Vec<f32> = Vec::with_capacity(gv.len());
        let mut u_bar: Vec<f32> = Vec::with_capacity(uv.len());
        let g_dst = Out(g_bar.spare_capacity_mut().as_mut_ptr());
        let u_dst = Out(u_bar.spare_capacity_mut().as_mut_ptr());
        tasks(outer, inner).into_par_iter().for_each(|(o, i, len)| {
            let (g_dst, u_dst) = (g_dst, u_dst);
            let mut sin = vec![MaybeUninit::uninit(); len];
            let mut cos = vec![MaybeUninit::uninit(); len];
            let u0 = o * inner + i;
            super::kernel::sin_cos(&uv[u0..u0 + len], Some(&mut sin), Some(&mut cos));
            // SAFETY: the kernel wrote every element of both.
            let (sin, cos) = unsafe { (assume_init(&sin), assume_init(&cos)) };
            let mut acc = vec![0f32; len];
            for r in 0..rows {
                let at = (o * rows + r) * inner + i;
                let (gr, br) = (&gv[at..at + len], &bv[at..at + len]);
                // SAFETY: row r of this task's elements, written by this task only.
                let o_row = unsafe { g_dst.slice(at, len) };
                for (((y, a), &b), (&gi, &c)) in o_row
                    .iter_mut()
                    .zip(acc.iter_mut())
                    .zip(br)
                    .zip(gr.iter().zip(cos))
                {
                    y.write(b * c);
                    *a += b * gi;
                }
            }
            // SAFETY: this task's elements of u, written by this task only.
            let u_row = unsafe { u_dst.slice(u0, len) };
            for ((y, &a), &s) in u_row.iter_mut().zip(&acc).zip(sin) {
                y.write(-(a * s));
            }
        });
        // SAFETY: the tasks cover every element of both outputs.
        unsafe {
            g_bar.set_len(gv.len());
            u_bar.set_len(uv.len());
        }
        let tensor =
            |v: Vec<f32>, d: Vec<usize>| FlexTensor::from_data(TensorData::new(v, Shape::from(d)));
        Some((tensor(g_bar, gd), tensor(u_bar, ud)))
    }

    /// # Safety
    /// Every element is initialised.
    unsafe fn assume_init(v: &[MaybeUninit<f32>]) -> &[f32] {
        // SAFETY: MaybeUninit<f32> has f32's layout; initialised by the caller's contract.
        unsafe { &*(v as *const [MaybeUninit<f32>] as *const [f32]) }
    }

    /// The first `n` (allocated, uninitialised) elements of `v` in `chunks` slices of CHUNK,
    /// or as many Nones when the output is not wanted.
    fn parts(
        v: &mut Vec<f32>,
        wanted: bool,
        n: usize,
        chunks: usize,
    ) -> Vec<Option<&mut [MaybeUninit<f32>]>> {
        if wanted {
            v.spare_capacity_mut()[..n]
                .chunks_mut(CHUNK)
                .map(Some)
                .collect()
        } else {
            (0..chunks).map(|_| None).collect()
        }
    }
}

/// The f32 sin/cos kernel on slices.
pub mod kernel {
    /// Above this |x| (or for non-finite x) the chunk goes to libm: the three-part reduction
    /// is exact to ~1 ulp only while j = round(x 2/pi) has few bits.
    pub const REDUCTION_LIMIT: f32 = 4096.0;

    use std::mem::MaybeUninit;

    /// sin and/or cos of every x, written to every element of `sin` / `cos` (same length as
    /// `x`; they need not be initialised).
    pub fn sin_cos(
        x: &[f32],
        sin: Option<&mut [MaybeUninit<f32>]>,
        cos: Option<&mut [MaybeUninit<f32>]>,
    ) {
        // Not `all`: without its early exit the check vectorises (NaN counts as out of range).
        let in_range = x
            .iter()
            .fold(true, |ok, v| ok & (v.abs() <= REDUCTION_LIMIT));
        if !in_range {
            if let Some(s) = sin {
                s.iter_mut().zip(x).for_each(|(o, v)| {
                    o.write(v.sin());
                });
            }
            if let Some(c) = cos {
                c.iter_mut().zip(x).for_each(|(o, v)| {
                    o.write(v.cos());
                });
            }
            return;
        }
        match (sin, cos) {
            (Some(s), Some(c)) => dispatch::<true, true>(x, s, c),
            (Some(s), None) => dispatch::<true, false>(x, s, &mut []),
            (None, Some(c)) => dispatch::<false, true>(x, &mut [], c),
            (None, None) => {}
        }
    }

    type Out<'a> = &'a mut [MaybeUninit<f32>];

    fn dispatch<const S: bool, const C: bool>(x: &[f32], s: Out, c: Out) {
        crate::simd::widest(SinCos::<S, C> { x, s, c })
    }

    /// sin (S) and/or cos (C) of `x` into `s` / `c`, as a kernel for the widest vector unit.
    struct SinCos<'a, const S: bool, const C: bool> {
        x: &'a [f32],
        s: Out<'a>,
        c: Out<'a>,
    }

    impl<const S: bool, const C: bool> crate::simd::Kernel for SinCos<'_, S, C> {
        type Out = ();
        #[inline(always)]
        fn run(self) {
            portable::<S, C>(self.x, self.s, self.c)
        }
    }

    /// Branch-free per element and free of bounds checks (zipped iterators), so that the
    /// compiler vectorises each loop for the enabled instruction set.
    #[inline(always)]
    fn portable<const S: bool, const C: bool>(x: &[f32], s: Out, c: Out) {
        match (S, C) {
            (true, true) => {
                for ((v, so), co) in x.iter().zip(s.iter_mut()).zip(c.iter_mut()) {
                    let (sv, cv) = sin_cos_one(*v);
                    so.write(sv);
                    co.write(cv);
                }
            }
            (true, false) => {
                for (v, so) in x.iter().zip(s.iter_mut()) {
                    so.write(sin_cos_one(*v).0);
                }
            }
            (false, true) => {
                for (v, co) in x.iter().zip(c.iter_mut()) {
                    co.write(sin_cos_one(*v).1);
                }
            }
            (false, false) => {}
        }
    }

    /// (sin x, cos x) for |x| <= [`REDUCTION_LIMIT`], which the callers guarantee.
    #[inline(always)]
    fn sin_cos_one(x: f32) -> (f32, f32) {
        // x = j pi/2 + r, |r| <= pi/4; pi/2 in three parts whose products with j are exact.
        const P1: f32 = 1.570_312_5;
        const P2: f32 = 4.837_513e-4; // 4058 / 2^23, exactly representable
        const P3: f32 = 7.549_79e-8;
        let j = (x * std::f32::consts::FRAC_2_PI).round_ties_even();
        let r = ((x - j * P1) - j * P2) - j * P3;
        let z = r * r;
        // Cephes sinf / cosf on [-pi/4, pi/4].
        let sin_r = ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * r + r;
        let cos_r =
            ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0;
        // SAFETY: |j| <= REDUCTION_LIMIT 2/pi + 1, far inside i32 (the callers check the
        // range): the plain conversion, which vectorises where a saturating `as` does not.
        let q: i32 = unsafe { j.to_int_unchecked() };
        let swap = q & 1 != 0;
        let (a, b) = if swap { (cos_r, sin_r) } else { (sin_r, cos_r) };
        let sin_sign = if q & 2 != 0 { -1.0 } else { 1.0 };
        let cos_sign = if q.wrapping_add(1) & 2 != 0 {
            -1.0
        } else {
            1.0
        };
        (a * sin_sign, b * cos_sign)
    }
}

#[cfg(test)]
mod tests {
    use super::kernel::REDUCTION_LIMIT;
    use std::mem::MaybeUninit;

    /// The kernel on plain slices (initialised outputs are valid uninitialised ones).
    fn sin_cos(x: &[f32], sin: Option<&mut [f32]>, cos: Option<&mut [f32]>) {
        let as_uninit = |s: &mut [f32]| -> &mut [MaybeUninit<f32>] {
            // SAFETY: MaybeUninit<f32> has f32's layout; the kernel only writes.
            unsafe { &mut *(s as *mut [f32] as *mut [MaybeUninit<f32>]) }
        };
        super::kernel::sin_cos(x, sin.map(as_uninit), cos.map(as_uninit));
    }

    /// Distance in units in the last place at the f64 value's magnitude (floored at 2^-24,
    /// where f32 results near a zero of sin are limited by the reduction's absolute error).
    fn ulps(a: f32, exact: f64) -> f64 {
        let scale = exact.abs().max(1.0 / 16_777_216.0 * 8.0);
        let ulp = scale * f64::from(f32::EPSILON);
        (f64::from(a) - exact).abs() / ulp
    }

    #[test]
    fn kernel_matches_f64_within_two_ulp() {
        // A dense sweep near 0 and a spread one up to the reduction limit.
        let mut xs: Vec<f32> = (-20_000..20_000).map(|i| i as f32 * 1.37e-4).collect();
        xs.extend((-20_000..=20_000).map(|i| i as f32 * (REDUCTION_LIMIT / 20_000.0) * 0.9997));
        let mut s = vec![0f32; xs.len()];
        let mut c = vec![0f32; xs.len()];
        sin_cos(&xs, Some(&mut s), Some(&mut c));
        let mut worst = 0.0f64;
        for ((&x, &sv), &cv) in xs.iter().zip(&s).zip(&c) {
            let x64 = f64::from(x);
            worst = worst.max(ulps(sv, x64.sin())).max(ulps(cv, x64.cos()));
        }
        assert!(worst <= 2.0, "worst error {worst:.2} ulp");
    }

    #[test]
    fn out_of_range_and_special_values_follow_libm() {
        let xs = [1e5f32, -3e7, f32::INFINITY, f32::NAN, 0.0, -0.0];
        let mut s = vec![0f32; xs.len()];
        let mut c = vec![0f32; xs.len()];
        sin_cos(&xs, Some(&mut s), Some(&mut c));
        for ((x, sv), cv) in xs.iter().zip(&s).zip(&c) {
            assert!(sv.to_bits() == x.sin().to_bits() || (sv.is_nan() && x.sin().is_nan()));
            assert!(cv.to_bits() == x.cos().to_bits() || (cv.is_nan() && x.cos().is_nan()));
        }
    }

    #[test]
    fn only_the_asked_outputs_are_written() {
        let xs = [0.3f32, 1.1, -2.0];
        let mut c = vec![7f32; 3];
        sin_cos(&xs, None, Some(&mut c));
        for (x, cv) in xs.iter().zip(&c) {
            assert!((cv - x.cos()).abs() < 1e-6);
        }
    }
}
