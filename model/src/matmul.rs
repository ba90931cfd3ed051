//! Matrix products that write their output once: the network's matmuls (SIREN and Fusion
//! layers, forward, adjoint and their backwards) on flex, straight into fresh buffers.
//!
//! Why an op of its own: flex's matmul allocates every output as zeroed bytes and then copies
//! them into an aligned buffer before gemm overwrites them, two extra passes (and their page
//! faults) over every product; measured, 14% of a training step. Autodiff's backward of a
//! matmul then adds a third: the weight gradient of a shared weight (TempNet's, the Fusion
//! Network's) is computed per sample and summed afterwards. Here
//! - [`matmul`] is a differentiable op whose forward is one gemm per matrix into an
//!   uninitialised buffer;
//! - its backward computes out_bar rhs^T and lhs^T out_bar on transposed views (no copies),
//!   accumulating over broadcast batch dimensions inside gemm ([`MatmulBackend::matmul_into`]).
//!
//! Other backends compose Burn's matmul and sums: the same products.

use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::ops::FloatTensorOps;
use burn::backend::{Backend, Dispatch, TensorMetadata, backend_extension, tensor::FloatTensor};
use burn::tensor::Tensor;

/// Batched products `lhs [.., M, K] rhs [.., K, N]` with broadcast batch dimensions.
#[backend_extension(Flex, Cube: cfg(imface_gpu), Autodiff)]
pub trait MatmulBackend: Backend {
    /// The product; under autodiff a tracked op with the backward described in the module.
    fn matmul(lhs: FloatTensor<Self>, rhs: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::float_matmul(lhs, rhs)
    }

    /// The product, summed over the batch dimensions where `out_batch` is 1 (and the
    /// broadcast batch is not): `[out_batch.., M, N]`. Not differentiable.
    fn matmul_into(
        lhs: FloatTensor<Self>,
        rhs: FloatTensor<Self>,
        out_batch: Vec<usize>,
    ) -> FloatTensor<Self> {
        crate::backend::sum_broadcast_axes::<Self>(Self::float_matmul(lhs, rhs), &out_batch)
    }
}

#[cfg(imface_gpu)]
impl MatmulBackend for burn::backend::Cube {}

impl MatmulBackend for burn::backend::Flex {
    fn matmul(lhs: FloatTensor<Self>, rhs: FloatTensor<Self>) -> FloatTensor<Self> {
        let batch = flex::broadcast_batch(&lhs, &rhs);
        Self::matmul_into(lhs, rhs, batch)
    }

    fn matmul_into(
        lhs: FloatTensor<Self>,
        rhs: FloatTensor<Self>,
        out_batch: Vec<usize>,
    ) -> FloatTensor<Self> {
        use burn::tensor::DType;
        match (lhs.dtype(), rhs.dtype()) {
            (DType::F32, DType::F32) => flex::matmul_into::<f32>(&lhs, &rhs, &out_batch),
            (DType::F64, DType::F64) => flex::matmul_into::<f64>(&lhs, &rhs, &out_batch),
            _ => {
                crate::backend::sum_broadcast_axes::<Self>(Self::float_matmul(lhs, rhs), &out_batch)
            }
        }
    }
}

/// The backward of [`MatmulBackend::matmul`]; state (lhs, rhs).
#[derive(Debug)]
struct MatmulBackward;

impl<B: MatmulBackend> Backward<B, 2> for MatmulBackward {
    type State = (FloatTensor<B>, FloatTensor<B>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let out_bar = grads.consume::<B>(&ops.node);
        let (lhs, rhs) = ops.state;
        let [lhs_node, rhs_node] = ops.parents;
        let batch = |t: &FloatTensor<B>| {
            let s = t.shape();
            s[..s.num_dims() - 2].to_vec()
        };
        if let Some(node) = rhs_node {
            let rhs_batch = batch(&rhs);
            let rhs_bar =
                B::matmul_into(B::float_transpose(lhs.clone()), out_bar.clone(), rhs_batch);
            grads.register::<B>(node.id, rhs_bar);
        }
        if let Some(node) = lhs_node {
            let lhs_batch = batch(&lhs);
            let lhs_bar = B::matmul_into(out_bar, B::float_transpose(rhs), lhs_batch);
            grads.register::<B>(node.id, lhs_bar);
        }
    }
}

impl<B: MatmulBackend, C: CheckpointStrategy> MatmulBackend for Autodiff<B, C> {
    fn matmul(lhs: FloatTensor<Self>, rhs: FloatTensor<Self>) -> FloatTensor<Self> {
        let nodes = [lhs.node(), rhs.node()];
        let (lhs, rhs) = (lhs.into_primitive(), rhs.into_primitive());
        match MatmulBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = B::matmul(lhs.clone(), rhs.clone());
                prep.finish((lhs, rhs), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::matmul(lhs, rhs)),
        }
    }
}

/// `lhs [.., M, K] rhs [.., K, N]` with broadcast batch dimensions (each 1 or equal).
pub fn matmul<const D: usize>(lhs: Tensor<D>, rhs: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as MatmulBackend>::matmul(
        lhs.into_dispatch(),
        rhs.into_dispatch(),
    ))
}

/// The flex kernel: gemm on the inputs' strided buffers, into an uninitialised output.
mod flex {
    use burn::backend::flex::FlexTensor;
    use burn::tensor::{Element, Shape, TensorData};
    use rayon::prelude::*;

    /// Below this many multiply-adds per matrix gemm runs on one core (and the batch is
    /// split over the cores instead), as flex's own matmul does.
    const PARALLEL_GEMM: usize = 192 * 192 * 192;
    /// Above this many multiply-adds in all the batch's matrices run in parallel.
    const PARALLEL_BATCH: usize = 128 * 128 * 128;

    fn dims(t: &FlexTensor) -> Vec<usize> {
        t.layout().shape().to_vec()
    }

    /// The broadcast batch shape of two operands of one rank.
    pub fn broadcast_batch(lhs: &FlexTensor, rhs: &FlexTensor) -> Vec<usize> {
        let (l, r) = (dims(lhs), dims(rhs));
        assert_eq!(l.len(), r.len(), "matmul operands of one rank");
        assert!(l.len() >= 2, "matmul operands of rank >= 2");
        l[..l.len() - 2]
            .iter()
            .zip(&r[..r.len() - 2])
            .map(|(&a, &b)| {
                assert!(
                    a == b || a == 1 || b == 1,
                    "batch dimensions {l:?} and {r:?}"
                );
                a.max(b)
            })
            .collect()
    }

    /// Element offsets of one operand's matrices along the broadcast batch (0 where its
    /// dimension is 1).
    fn batch_strides(t: &FlexTensor) -> Vec<isize> {
        let shape = dims(t);
        let strides = t.layout().strides();
        shape[..shape.len() - 2]
            .iter()
            .zip(strides)
            .map(|(&s, &st)| if s == 1 { 0 } else { st })
            .collect()
    }

    pub fn matmul_into<T: Element + bytemuck::Pod + Unit>(
        lhs: &FlexTensor,
        rhs: &FlexTensor,
        out_batch: &[usize],
    ) -> FlexTensor {
        let batch = broadcast_batch(lhs, rhs);
        let (l, r) = (dims(lhs), dims(rhs));
        let rank = l.len();
        let (m, k, n) = (l[rank - 2], l[rank - 1], r[rank - 1]);
        assert_eq!(r[rank - 2], k, "matmul inner dimensions {l:?} and {r:?}");
        assert_eq!(
            out_batch.len(),
            batch.len(),
            "output batch of the operands' rank"
        );
        assert!(
            out_batch
                .iter()
                .zip(&batch)
                .all(|(&o, &b)| o == 1 || o == b),
            "output batch {out_batch:?} against {batch:?}"
        );
        let (ls, rs) = (lhs.layout().strides(), rhs.layout().strides());
        let (lhs_rs, lhs_cs) = (ls[rank - 2], ls[rank - 1]);
        let (rhs_rs, rhs_cs) = (rs[rank - 2], rs[rank - 1]);
        let (lhs_batch, rhs_batch) = (batch_strides(lhs), batch_strides(rhs));
        let lhs_data: &[T] = lhs.storage();
        let rhs_data: &[T] = rhs.storage();
        let (lhs_start, rhs_start) = (lhs.layout().start_offset(), rhs.layout().start_offset());

        // Each output matrix gathers the batch entries that map to it, in order.
        let outputs: usize = out_batch.iter().product();
        let entries: usize = batch.iter().product();
        let mut sources: Vec<Vec<(isize, isize)>> = vec![Vec::new(); outputs];
        for e in 0..entries {
            let (mut rest, mut lo, mut ro, mut oi, mut ostride) = (e, 0isize, 0isize, 0, 1);
            for d in (0..batch.len()).rev() {
                let i = rest % batch[d];
                rest /= batch[d];
                lo += i as isize * lhs_batch[d];
                ro += i as isize * rhs_batch[d];
                if out_batch[d] != 1 {
                    oi += i * ostride;
                }
                ostride *= out_batch[d];
            }
            sources[oi].push((lo, ro));
        }

        let size = m * n;
        let mut out: Vec<T> = Vec::with_capacity(outputs * size);
        let base = SendPtr(out.spare_capacity_mut().as_mut_ptr().cast::<T>());
        let per_matrix = m.saturating_mul(n).saturating_mul(k);
        let total = per_matrix.saturating_mul(entries);
        let one_matrix = |o: usize, parallelism: gemm::Parallelism| {
            let dst = base;
            // SAFETY: output matrix o is [o size, (o + 1) size) of the allocation, written by
            // this call only; the operands' offsets stay inside their buffers (they come from
            // their layouts); k = 0 products are zero-filled instead of calling gemm.
            unsafe {
                let dst = dst.0.add(o * size);
                if k == 0 || sources[o].is_empty() {
                    for i in 0..size {
                        dst.add(i).write(T::ZERO);
                    }
                    return;
                }
                for (j, &(lo, ro)) in sources[o].iter().enumerate() {
                    gemm::gemm(
                        m,
                        n,
                        k,
                        dst,
                        1,
                        n as isize,
                        j > 0,
                        lhs_data.as_ptr().add(lhs_start).offset(lo),
                        lhs_cs,
                        lhs_rs,
                        rhs_data.as_ptr().add(rhs_start).offset(ro),
                        rhs_cs,
                        rhs_rs,
                        T::ONE,
                        T::ONE,
                        false,
                        false,
                        false,
                        parallelism,
                    );
                }
            }
        };
        let batch_parallel = outputs >= 4 && total >= PARALLEL_BATCH;
        if per_matrix >= PARALLEL_GEMM && !batch_parallel {
            (0..outputs).for_each(|o| one_matrix(o, gemm::Parallelism::Rayon(0)));
        } else if total >= PARALLEL_BATCH && outputs > 1 {
            (0..outputs)
                .into_par_iter()
                .for_each(|o| one_matrix(o, gemm::Parallelism::None));
        } else {
            (0..outputs).for_each(|o| one_matrix(o, gemm::Parallelism::None));
        }
        // SAFETY: every output matrix was written above (by gemm or zero-filled).
        unsafe { out.set_len(outputs * size) };
        let mut shape = out_batch.to_vec();
        shape.extend([m, n]);
        FlexTensor::from_data(TensorData::new(out, Shape::from(shape)))
    }

    /// 0 and 1 of the element types gemm multiplies here.
    pub trait Unit: Copy + Send + Sync + 'static {
        const ZERO: Self;
        const ONE: Self;
    }
    impl Unit for f32 {
        const ZERO: Self = 0.0;
        const ONE: Self = 1.0;
    }
    impl Unit for f64 {
        const ZERO: Self = 0.0;
        const ONE: Self = 1.0;
    }

    /// The output pointer, shared by the tasks that write disjoint matrices of it.
    #[derive(Clone, Copy)]
    struct SendPtr<T>(*mut T);
    // SAFETY: tasks write disjoint ranges only, while the buffer outlives them.
    unsafe impl<T> Send for SendPtr<T> {}
    unsafe impl<T> Sync for SendPtr<T> {}
}
