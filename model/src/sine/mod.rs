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
//! Accuracy of the f32 kernel ([`kernel`]): Cody-Waite reduction by pi/2 in three parts and
//! Cephes' minimax polynomials on [-pi/4, pi/4]; within 2 ulp for |u| <= 4096 (tested against
//! f64), and chunks holding a larger or non-finite |u| are computed by libm itself.

use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::ops::FloatTensorOps;
use burn::backend::{Backend, Dispatch, backend_extension, tensor::FloatTensor};
use burn::tensor::Tensor;

pub mod kernel;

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
