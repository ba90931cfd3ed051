//! The Fusion Network's LayerNorm-LeakyReLU, fused: one op for the forward pass, one for its
//! adjoint (the reverse sweep's step through it), each with a hand-written backward.
//!
//! Why a kernel of its own: composed of tensor ops, one Fusion layer is about twelve passes
//! over its `[points, 128]` activations forward (bias, mean, centring, variance, scaling,
//! gain, offset, the LeakyReLU's slope), eight per cotangent row in the adjoint, and twice as
//! many again in autodiff's backward of all of them, each pass a separate, single-threaded
//! elementwise kernel with its own output buffer. Measured before this op: the three blend
//! fields' Fusion Networks took more than half of a training step, ten times their matmuls.
//! Here each of the four passes (forward, adjoint, and their backwards) reads its rows once,
//! keeps a row's statistics in registers, and runs over both cores.
//!
//! The ops, per row of width H (`z` is the layer's matmul output, `b` its bias):
//! - forward: u = z + b, y^ = (u - mean u) r with r = 1 / sqrt(var u + eps), y = gamma y^ +
//!   beta, x = k y with the LeakyReLU's slope k = 1 if y > 0, else `slope` (`slope = 1`: no
//!   activation, the last layer);
//! - adjoint, from the cotangent g of x to that of u: g^ = gamma k g, then
//!   u_bar = r (g^ - mean g^ - y^ mean(g^ y^)). The cotangent may hold R rows per point
//!   (`[B, R, N, H]` against `[B, 1, N, H]`), the reverse sweep's rows.
//!
//! Both recompute a row's statistics from z instead of keeping y^ and r: a row of 128 costs
//! less to recompute than to store and read back. k is piecewise constant, so neither backward
//! has a term through it.
//!
//! Every backend runs the same kernel: flex on its buffers directly, f32 and f64; other
//! backends through a host copy (correct but slow; the model composes tensor ops there
//! instead, [`crate::reverse::fusion`], which stays the reference the tests compare with).

use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::{Backend, Dispatch, backend_extension, tensor::FloatTensor};
use burn::tensor::Tensor;
use kernel::Op;

/// LayerNorm's epsilon (PyTorch's default), shared with the composed ops.
use crate::fusion::LAYER_NORM_EPS;

/// The fused LayerNorm-LeakyReLU ops, per backend. Shapes: `z [B, 1, N, H]`, `bias`, `gamma`,
/// `beta [H]`, cotangents `[B, R, N, H]`.
#[backend_extension(Flex, Cube: cfg(imface_gpu), Autodiff)]
pub trait LayerNormBackend: Backend {
    /// x = LeakyReLU(gamma LayerNorm(z + bias) + beta).
    fn norm_act(
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        let [x] = host::run::<Self, 4, 1>(Op::NormAct, [z, bias, gamma, beta], slope);
        x
    }

    /// The cotangent of u = z + bias from that of x, `g [B, R, N, H]`.
    fn norm_act_adjoint(
        g: FloatTensor<Self>,
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        let [out] = host::run::<Self, 5, 1>(Op::Adjoint, [g, z, bias, gamma, beta], slope);
        out
    }

    /// The backward of [`LayerNormBackend::norm_act`]: (z_bar, bias_bar, gamma_bar, beta_bar)
    /// from x_bar. Not differentiable.
    fn norm_act_backward(
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        slope: f64,
        x_bar: FloatTensor<Self>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        let [a, b, c, d] =
            host::run::<Self, 5, 4>(Op::Backward, [x_bar, z, bias, gamma, beta], slope);
        (a, b, c, d)
    }

    /// The backward of [`LayerNormBackend::norm_act_adjoint`]: (g_bar, z_bar, bias_bar,
    /// gamma_bar) from the cotangent of its output. Not differentiable.
    #[allow(clippy::too_many_arguments)]
    fn norm_act_adjoint_backward(
        g: FloatTensor<Self>,
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        slope: f64,
        out_bar: FloatTensor<Self>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        let [a, b, c, d] = host::run::<Self, 6, 4>(
            Op::AdjointBackward,
            [out_bar, g, z, bias, gamma, beta],
            slope,
        );
        (a, b, c, d)
    }
}

#[cfg(imface_gpu)]
impl LayerNormBackend for burn::backend::Cube {}

/// flex runs the kernels on its own buffers (f32 and f64; other dtypes through the host copy).
impl LayerNormBackend for burn::backend::Flex {
    fn norm_act(
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        let [x] = flex::run(Op::NormAct, [z, bias, gamma, beta], slope);
        x
    }

    fn norm_act_adjoint(
        g: FloatTensor<Self>,
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        let [out] = flex::run(Op::Adjoint, [g, z, bias, gamma, beta], slope);
        out
    }

    fn norm_act_backward(
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        slope: f64,
        x_bar: FloatTensor<Self>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        let [a, b, c, d] = flex::run(Op::Backward, [x_bar, z, bias, gamma, beta], slope);
        (a, b, c, d)
    }

    fn norm_act_adjoint_backward(
        g: FloatTensor<Self>,
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        slope: f64,
        out_bar: FloatTensor<Self>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        let [a, b, c, d] = flex::run(
            Op::AdjointBackward,
            [out_bar, g, z, bias, gamma, beta],
            slope,
        );
        (a, b, c, d)
    }
}

/// The backward of the forward op; state (z, bias, gamma, beta, slope).
#[derive(Debug)]
struct NormActBackward;

impl<B: LayerNormBackend> Backward<B, 4> for NormActBackward {
    type State = (
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        f64,
    );

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let x_bar = grads.consume::<B>(&ops.node);
        let (z, bias, gamma, beta, slope) = ops.state;
        let bars = B::norm_act_backward(z, bias, gamma, beta, slope, x_bar);
        for (parent, bar) in ops
            .parents
            .into_iter()
            .zip([bars.0, bars.1, bars.2, bars.3])
        {
            if let Some(node) = parent {
                grads.register::<B>(node.id, bar);
            }
        }
    }
}

/// The backward of the adjoint op; state (g, z, bias, gamma, beta, slope). beta only decides
/// the LeakyReLU's branch: no gradient reaches it.
#[derive(Debug)]
struct NormActAdjointBackward;

impl<B: LayerNormBackend> Backward<B, 4> for NormActAdjointBackward {
    type State = (
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        f64,
    );

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let out_bar = grads.consume::<B>(&ops.node);
        let (g, z, bias, gamma, beta, slope) = ops.state;
        let bars = B::norm_act_adjoint_backward(g, z, bias, gamma, beta, slope, out_bar);
        for (parent, bar) in ops
            .parents
            .into_iter()
            .zip([bars.0, bars.1, bars.2, bars.3])
        {
            if let Some(node) = parent {
                grads.register::<B>(node.id, bar);
            }
        }
    }
}

impl<B: LayerNormBackend, C: CheckpointStrategy> LayerNormBackend for Autodiff<B, C> {
    fn norm_act(
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        let nodes = [z.node(), bias.node(), gamma.node(), beta.node()];
        let (z, bias, gamma, beta) = (
            z.into_primitive(),
            bias.into_primitive(),
            gamma.into_primitive(),
            beta.into_primitive(),
        );
        match NormActBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let x = B::norm_act(z.clone(), bias.clone(), gamma.clone(), beta.clone(), slope);
                prep.finish((z, bias, gamma, beta, slope), x)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::norm_act(z, bias, gamma, beta, slope)),
        }
    }

    fn norm_act_adjoint(
        g: FloatTensor<Self>,
        z: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        slope: f64,
    ) -> FloatTensor<Self> {
        let nodes = [g.node(), z.node(), bias.node(), gamma.node()];
        let (g, z, bias, gamma, beta) = (
            g.into_primitive(),
            z.into_primitive(),
            bias.into_primitive(),
            gamma.into_primitive(),
            beta.into_primitive(),
        );
        match NormActAdjointBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = B::norm_act_adjoint(
                    g.clone(),
                    z.clone(),
                    bias.clone(),
                    gamma.clone(),
                    beta.clone(),
                    slope,
                );
                prep.finish((g, z, bias, gamma, beta, slope), out)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::norm_act_adjoint(g, z, bias, gamma, beta, slope))
            }
        }
    }
}

/// x = LeakyReLU(gamma LayerNorm(z + bias) + beta) over the last axis of `z [B, 1, N, H]`
/// (any leading shape), by the fused kernel; `slope = 1` for no activation.
pub fn norm_act(
    z: Tensor<4>,
    bias: Tensor<1>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    slope: f64,
) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as LayerNormBackend>::norm_act(
        z.into_dispatch(),
        bias.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        slope,
    ))
}

/// The cotangent of z (and of u = z + bias) `[B, R, N, H]` from that of [`norm_act`]'s output,
/// `g [B, R, N, H]`, at the layer's input `z [B, 1, N, H]`.
pub fn norm_act_adjoint(
    g: Tensor<4>,
    z: Tensor<4>,
    bias: Tensor<1>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    slope: f64,
) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as LayerNormBackend>::norm_act_adjoint(
        g.into_dispatch(),
        z.into_dispatch(),
        bias.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        slope,
    ))
}

/// The kernels on any backend's tensors, through a host copy.
mod host {
    use super::kernel::{self, Op};
    use burn::backend::TensorMetadata;
    use burn::backend::{Backend, tensor::FloatTensor};
    use burn::tensor::{DType, Shape, TensorData};

    /// `op` on the inputs (in [`Op`]'s order); f64 stays f64, other float types run in f32.
    pub fn run<B: Backend, const I: usize, const O: usize>(
        op: Op,
        inputs: [FloatTensor<B>; I],
        slope: f64,
    ) -> [FloatTensor<B>; O] {
        let device = inputs[0].device();
        let dtype = inputs[0].dtype();
        let dims: Vec<Vec<usize>> = inputs.iter().map(|t| t.shape().to_vec()).collect();
        let shapes = op.output_shapes(&dims);
        let msg = "reading a tensor for the fused LayerNorm";
        let data: Vec<TensorData> = inputs
            .into_iter()
            .map(|t| {
                burn::tensor::try_read_sync(B::float_into_data(t))
                    .expect(msg)
                    .expect(msg)
            })
            .collect();
        let outputs: Vec<TensorData> = if dtype == DType::F64 {
            let values: Vec<Vec<f64>> = data
                .iter()
                .map(|d| d.try_to_vec::<f64>().expect("f64"))
                .collect();
            let slices: Vec<&[f64]> = values.iter().map(Vec::as_slice).collect();
            kernel::apply(op, &slices, &dims, slope)
                .into_iter()
                .zip(shapes)
                .map(|(v, s)| TensorData::new(v, Shape::from(s)))
                .collect()
        } else {
            let values: Vec<Vec<f32>> = data
                .into_iter()
                .map(|d| d.convert::<f32>().try_to_vec::<f32>().expect("f32"))
                .collect();
            let slices: Vec<&[f32]> = values.iter().map(Vec::as_slice).collect();
            kernel::apply(op, &slices, &dims, slope)
                .into_iter()
                .zip(shapes)
                .map(|(v, s)| TensorData::new(v, Shape::from(s)).convert_dtype(dtype))
                .collect()
        };
        let mut it = outputs.into_iter().map(|d| B::float_from_data(d, &device));
        std::array::from_fn(|_| it.next().expect("one output per shape"))
    }
}

/// The kernels on flex's buffers: no copies for contiguous f32 and f64 tensors.
mod flex {
    use super::kernel::{self, Op, Real};
    use burn::backend::Flex;
    use burn::backend::flex::FlexTensor;
    use burn::tensor::{DType, Shape, TensorData};
    use std::borrow::Cow;

    /// `op` on the inputs (in [`Op`]'s order).
    pub fn run<const I: usize, const O: usize>(
        op: Op,
        inputs: [FlexTensor; I],
        slope: f64,
    ) -> [FlexTensor; O] {
        let outputs = match inputs[0].dtype() {
            DType::F64 => typed::<f64>(op, &inputs, slope),
            DType::F32 => typed::<f32>(op, &inputs, slope),
            _ => return super::host::run::<Flex, I, O>(op, inputs, slope),
        };
        let mut it = outputs.into_iter();
        std::array::from_fn(|_| it.next().expect("one output per shape"))
    }

    fn typed<T: Real + burn::tensor::Element + bytemuck::Pod>(
        op: Op,
        inputs: &[FlexTensor],
        slope: f64,
    ) -> Vec<FlexTensor> {
        let contiguous: Vec<Cow<FlexTensor>> = inputs
            .iter()
            .map(|t| match t.as_slice::<T>() {
                Some(_) => Cow::Borrowed(t),
                None => Cow::Owned(t.to_contiguous()),
            })
            .collect();
        let slices: Vec<&[T]> = contiguous
            .iter()
            .map(|t| {
                t.as_slice::<T>()
                    .expect("a contiguous tensor of the inputs' float dtype")
            })
            .collect();
        let dims: Vec<Vec<usize>> = inputs.iter().map(|t| t.layout().shape().to_vec()).collect();
        kernel::apply(op, &slices, &dims, slope)
            .into_iter()
            .zip(op.output_shapes(&dims))
            .map(|(v, s)| FlexTensor::from_data(TensorData::new(v, Shape::from(s))))
            .collect()
    }
}

mod kernel;
