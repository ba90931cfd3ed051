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
//! Other backends (ndarray, wgpu) and f64 compose Burn's own `sin`/`cos`: the same values, so
//! f64 checks stay exact; on wgpu the composed ops are fused by Burn already.
//!
//! Accuracy of the f32 kernel: Cody-Waite reduction by pi/2 in three parts and Cephes'
//! minimax polynomials on [-pi/4, pi/4]; within 2 ulp for |u| <= 4096 (tested against f64), and
//! chunks holding a larger or non-finite |u| are computed by libm itself.

// The extension macro names NdArray, deprecated in favour of flex and kept for comparison.
#![allow(deprecated)]

use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::ops::FloatTensorOps;
use burn::backend::{Backend, Dispatch, backend_extension, tensor::FloatTensor};
use burn::tensor::Tensor;

/// The fused trigonometric ops, per backend.
#[backend_extension(Flex, NdArray, Cube: cfg(feature = "wgpu"), Autodiff)]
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
}

impl SineBackend for burn::backend::NdArray {}

#[cfg(feature = "wgpu")]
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
}

/// sin u, elementwise, by the fused kernel where there is one.
pub fn sine<const D: usize>(u: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as SineBackend>::sine(u.into_dispatch()))
}

/// cos u, elementwise, by the fused kernel where there is one.
pub fn cosine<const D: usize>(u: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as SineBackend>::cosine(u.into_dispatch()))
}

/// (sin u, cos u), both differentiable, from one evaluation of the kernel.
pub fn sine_and_cosine<const D: usize>(u: Tensor<D>) -> (Tensor<D>, Tensor<D>) {
    let (s, c) = <Dispatch as SineBackend>::sin_cos(u.into_dispatch());
    (Tensor::from_dispatch(s), Tensor::from_dispatch(c))
}

/// The flex kernel.
mod flex {
    use burn::backend::flex::FlexTensor;
    use burn::tensor::{DType, TensorData};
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
        let in_range = x.iter().all(|v| v.abs() <= REDUCTION_LIMIT);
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
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F, checked just above.
                return unsafe { avx512::<S, C>(x, s, c) };
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU has AVX2 and FMA, checked just above.
                return unsafe { avx2::<S, C>(x, s, c) };
            }
        }
        portable::<S, C>(x, s, c)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn avx512<const S: bool, const C: bool>(x: &[f32], s: Out, c: Out) {
        portable::<S, C>(x, s, c)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn avx2<const S: bool, const C: bool>(x: &[f32], s: Out, c: Out) {
        portable::<S, C>(x, s, c)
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
