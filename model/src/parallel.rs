//! Data parallelism over CPU threads for one device.
//!
//! Burn's flex backend threads its matmuls but runs elementwise ops on one core, and most of a
//! jet forward and its backward is elementwise. Splitting the batch into one part per core and
//! running forward and backward of each part on its own worker of rayon's pool keeps every
//! core busy; the parameter gradients of the parts are then summed.

use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::Tensor;

/// Threads worth using: the workers of rayon's pool, where the parts run (the available cores,
/// unless `RAYON_NUM_THREADS` says fewer or more).
pub fn threads() -> usize {
    rayon::current_num_threads()
}

/// Gradients of sum_i loss(module, part_i): each part's forward and backward as a task of
/// rayon's pool, at most `threads()` parts at a time (more parts than cores bound the memory that
/// autodiff holds: a part's graph is freed by its backward before the next wave starts).
/// `loss` should already weight its part (e.g. by its share of the batch for a mean). Data the
/// parts read should live on the plain (non-autodiff) device, for the same reason as the leaves.
/// Returns the gradients and the total loss.
pub fn gradients<M, P, F>(module: &M, parts: Vec<P>, loss: F) -> (GradientsParams, f64)
where
    M: Module + Send + Sync + Clone,
    P: Send,
    F: Fn(&M, P) -> Tensor<1> + Sync,
{
    in_waves(module, parts, threads(), Spread::Pool, |_, part| {
        // Fresh autodiff leaves per thread: parts sharing leaf nodes would share one autodiff
        // graph, whose backward runs under a single lock (burn-autodiff's GraphMutexClient),
        // serialising the threads.
        let m = module.valid().train();
        let l = loss(&m, part);
        let value = l.clone().into_scalar::<f64>();
        (GradientsParams::from_grads(l.backward(), &m), value)
    })
}

/// Where the parts of a wave run.
#[derive(Clone, Copy)]
enum Spread {
    /// As tasks of rayon's pool, one worker per core. The kernels inside a part (the fused
    /// sine and layer norm, gemm) are rayon tasks too, so both levels share the pool's workers.
    /// Parts on threads of their own would each hand their kernels to the same pool and wait:
    /// twice as many threads as cores, trading places (measured: one scan's fit took ~1.3x as
    /// long that way, a training step 1.1-1.5x; BENCHMARKS.md, 2026-12-21).
    Pool,
    /// Each part on a thread of its own: parts on other devices, which mostly wait for them,
    /// all run at once instead of holding the CPU pool's workers.
    OwnThreads,
}

/// Runs `work(j, part_j)`, `wave` parts at a time spread as `spread` says, and sums the
/// gradients and losses it returns in the parts' order (so the sum does not depend on which
/// part finished first).
fn in_waves<M, P, W>(
    module: &M,
    parts: Vec<P>,
    wave: usize,
    spread: Spread,
    work: W,
) -> (GradientsParams, f64)
where
    M: Module,
    P: Send,
    W: Fn(usize, P) -> (GradientsParams, f64) + Sync,
{
    let mut accumulator = GradientsAccumulator::<M>::new();
    let mut total = 0.0;
    let mut parts = parts.into_iter().enumerate().peekable();
    while parts.peek().is_some() {
        let batch: Vec<(usize, P)> = parts.by_ref().take(wave.max(1)).collect();
        let work = &work;
        let results: Vec<(GradientsParams, f64)> = match spread {
            Spread::Pool => {
                use rayon::prelude::*;
                batch
                    .into_par_iter()
                    .map(|(j, part)| work(j, part))
                    .collect()
            }
            Spread::OwnThreads => std::thread::scope(|scope| {
                let handles: Vec<_> = batch
                    .into_iter()
                    .map(|(j, part)| scope.spawn(move || work(j, part)))
                    .collect();
                handles
                    .into_iter()
                    .map(|h| h.join().expect("gradient thread panicked"))
                    .collect()
            }),
        };
        for (grads, value) in results {
            accumulator.accumulate(module, grads);
            total += value;
        }
    }
    (accumulator.grads(), total)
}

/// [`gradients`] over several devices (data parallelism): part j runs on `devices[j % n]` with
/// its own copy of the module (weights copied through host memory, so the devices may belong to
/// different backends); its gradients come back to `devices[0]`, the plain device of `module`'s
/// parameters, and all are summed there. `loss` receives the device its part runs on and moves
/// its data there. One device is exactly [`gradients`].
pub fn gradients_across<M, P, F>(
    module: &M,
    parts: Vec<P>,
    devices: &[burn::tensor::Device],
    loss: F,
) -> (GradientsParams, f64)
where
    M: Module + Send + Sync + Clone,
    P: Send,
    F: Fn(&M, P, &burn::tensor::Device) -> Tensor<1> + Sync,
{
    assert!(!devices.is_empty(), "at least one device");
    if devices.len() == 1 {
        return gradients(module, parts, |m, p| loss(m, p, &devices[0]));
    }
    let main = &devices[0];
    // Copies on the other devices' autodiff, made once per call (the weights change every
    // step); `replicate` keeps the parameter ids, so the gradients line up.
    let copies: Vec<M> = devices[1..]
        .iter()
        .map(|d| crate::init::replicate(module.clone(), &d.clone().autodiff()))
        .collect();
    let wave = threads().max(devices.len());
    in_waves(module, parts, wave, Spread::OwnThreads, |j, part| {
        let k = j % devices.len();
        let m = if k == 0 {
            module.valid().train()
        } else {
            copies[k - 1].clone()
        };
        let l = loss(&m, part, &devices[k]);
        let value = l.clone().into_scalar::<f64>();
        let grads = GradientsParams::from_grads(l.backward(), &m);
        let grads = if k == 0 {
            grads
        } else {
            grads_to(grads, &m, main)
        };
        (grads, value)
    })
}

/// The gradients of `module`'s parameters copied (through host memory) to `device`.
fn grads_to<M: Module>(
    mut grads: GradientsParams,
    module: &M,
    device: &burn::tensor::Device,
) -> GradientsParams {
    struct Move<'a> {
        grads: &'a mut GradientsParams,
        device: &'a burn::tensor::Device,
    }
    impl burn::module::ModuleVisitor for Move<'_> {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            if let Some(g) = self.grads.remove::<D>(param.id) {
                let moved = Tensor::<D>::from_data(g.into_data(), self.device);
                self.grads.register::<D>(param.id, moved);
            }
        }
    }
    module.visit(&mut Move {
        grads: &mut grads,
        device,
    });
    grads
}

/// Parts for `gradients`: at least one per core, and few enough points per part
/// (`max_points`) that autodiff's memory stays bounded.
pub fn parts_for(scans: usize, points_per_scan: usize, max_points: usize) -> usize {
    parts_with(scans, points_per_scan, max_points, threads())
}

/// [`parts_for`] as on a machine with `threads` cores: the partition of a multi-process run,
/// which every process must cut alike (the parts' gradients are summed in their own order, so
/// the partition decides the floating-point result).
pub fn parts_with(
    scans: usize,
    points_per_scan: usize,
    max_points: usize,
    threads: usize,
) -> usize {
    let by_memory = (scans * points_per_scan).div_ceil(max_points.max(1));
    by_memory.max(threads).min(scans.max(1))
}

/// f at many points of one batch of faces (`cond` for B = 1), `chunk` points per evaluation,
/// the chunks spread over the threads: the no-Jacobian path for meshing. `points` are rows of
/// (x, y, z); the result has one value per point.
pub fn sdf_many(
    model: &crate::ImFace,
    cond: &crate::Conditioned,
    points: &[[f32; 3]],
    chunk: usize,
    device: &burn::tensor::Device,
) -> Vec<f32> {
    map_chunks(points, chunk, 1, device, |p| {
        model.sdf_conditioned(cond, p).reshape([-1])
    })
}

/// grad_p f at many points (`cond` for B = 1), like [`sdf_many`] but through the forward with
/// Jacobian: the analytic normals of a mesh.
pub fn sdf_gradient_many(
    model: &crate::ImFace,
    cond: &crate::Conditioned,
    points: &[[f32; 3]],
    chunk: usize,
    device: &burn::tensor::Device,
) -> Vec<[f32; 3]> {
    map_vectors(points, chunk, device, |p| {
        model.forward_conditioned(cond, p).grad_sdf
    })
}

/// p'' = I(E(p)) of many points (`cond` for B = 1): where each point lands in the template
/// space, for dense correspondence.
pub fn template_many(
    model: &crate::ImFace,
    cond: &crate::Conditioned,
    points: &[[f32; 3]],
    chunk: usize,
    device: &burn::tensor::Device,
) -> Vec<[f32; 3]> {
    map_vectors(points, chunk, device, |p| model.warp_points(cond, p).1)
}

/// [`map_chunks`] for a 3-vector per point (`f` returns `[1, n, 3]`).
fn map_vectors<F>(
    points: &[[f32; 3]],
    chunk: usize,
    device: &burn::tensor::Device,
    f: F,
) -> Vec<[f32; 3]>
where
    F: Fn(Tensor<3>) -> Tensor<3> + Sync,
{
    let flat = map_chunks(points, chunk, 3, device, |p| f(p).reshape([-1]));
    flat.chunks_exact(3).map(|g| [g[0], g[1], g[2]]).collect()
}

/// `f` on chunks of `points` (as `[1, n, 3]` tensors), `width` outputs per point, the chunks
/// spread over the threads.
fn map_chunks<F>(
    points: &[[f32; 3]],
    chunk: usize,
    width: usize,
    device: &burn::tensor::Device,
    f: F,
) -> Vec<f32>
where
    F: Fn(Tensor<3>) -> Tensor<1> + Sync,
{
    use burn::tensor::TensorData;
    use rayon::prelude::*;
    // Few points (a coarse level of the sparse grid) still go to every core.
    let chunk = chunk.min(points.len().div_ceil(threads())).max(1);
    let mut out = vec![0.0f32; points.len() * width];
    // Chunks as rayon tasks: the kernels inside (the fused sine, layer norm, gemm) are rayon
    // tasks too, so the pool's workers share both levels without more threads than cores.
    out.par_chunks_mut(chunk * width)
        .zip(points.par_chunks(chunk))
        .for_each(|(slot, c)| {
            let flat: Vec<f32> = c.iter().flatten().copied().collect();
            let p = Tensor::<3>::from_data(TensorData::new(flat, [1, c.len(), 3]), device);
            let values = f(p).try_into_vec_as::<f32>().expect("float data");
            slot.copy_from_slice(&values);
        });
    out
}
