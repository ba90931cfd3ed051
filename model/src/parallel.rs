//! Data parallelism: over CPU threads for one device, and over several devices of one process.
//!
//! Burn's flex backend threads its matmuls but runs elementwise ops on one core, and most of a
//! jet forward and its backward is elementwise. Splitting the batch into one part per core and
//! running forward and backward of each part on its own worker of rayon's pool keeps every
//! core busy; the parameter gradients of the parts are then summed.
//!
//! Over several devices ([`gradients_across`], e.g. `--devices cuda:0,cuda:1`) each part runs on
//! one device, and the gradients of the devices are summed one of two ways, chosen by
//! [`has_native_collective`]:
//!
//! - Every device CUDA (distinct GPUs, NCCL loadable): Burn's own collective. Each device sums
//!   its parts on itself, then one `burn::tensor::distributed::all_reduce` per parameter sums
//!   the devices' sums on the GPUs (NCCL, through cubecl-cuda), and device 0's result is kept.
//!   No gradient goes through host memory.
//! - Anything else (flex, wgpu, a list mixing backends, or CUDA without NCCL): every part's
//!   gradients are copied through host memory to the first device and summed there, in the
//!   parts' order. Burn 0.22.1 has no collective for these: flex's `DistributedOps` is the
//!   empty default (its `all_reduce` is `unimplemented!()`, and the dispatch backend does not
//!   even route collectives to flex), and wgpu's cubecl server keeps the default
//!   `ServerCommunication` (every collective `NoDeviceTransport`) with no device transport, so
//!   cubecl's client panics on its `all_reduce` (burn-backend-extension's catalog marks the one
//!   Cube entry as distributed although, as it says, only CUDA implements it).
//!
//! The two sums group the parts differently (per device, then across devices, instead of one
//! running sum in part order), so a CUDA run is not bit for bit the host path's sum.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::distributed::{CollectiveTensor, ReduceOperation, all_reduce};
use burn::tensor::{Device, Tensor};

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
    let (mut sums, total) = in_waves(module, parts, threads(), Spread::Pool, 1, |_, part| {
        // Fresh autodiff leaves per thread: parts sharing leaf nodes would share one autodiff
        // graph, whose backward runs under a single lock (burn-autodiff's GraphMutexClient),
        // serialising the threads.
        let m = module.valid().train();
        let l = loss(&m, part);
        let value = l.clone().into_scalar::<f64>();
        (GradientsParams::from_grads(l.backward(), &m), value)
    });
    (sums.remove(0), total)
}

/// Where the parts of a wave run.
#[derive(Clone, Copy)]
enum Spread {
    /// As tasks of rayon's pool, one worker per core. The kernels inside a part (the fused
    /// sine and layer norm, gemm) are rayon tasks too, so both levels share the pool's workers.
    /// Parts on threads of their own would each hand their kernels to the same pool and wait:
    /// twice as many threads as cores, trading places (slower for fits and training steps
    /// alike: BENCHMARKS.md, "the parts as tasks of rayon's pool").
    Pool,
    /// Each part on a thread of its own: parts on other devices, which mostly wait for them,
    /// all run at once instead of holding the CPU pool's workers.
    OwnThreads,
}

/// Runs `work(j, part_j)`, `wave` parts at a time spread as `spread` says, and sums the
/// gradients it returns into `sums` sums (part j into sum `j % sums`: one sum, or one per
/// device) and the losses into one total, each in the parts' order (so the sums do not depend
/// on which part finished first).
fn in_waves<M, P, W>(
    module: &M,
    parts: Vec<P>,
    wave: usize,
    spread: Spread,
    sums: usize,
    work: W,
) -> (Vec<GradientsParams>, f64)
where
    M: Module,
    P: Send,
    W: Fn(usize, P) -> (GradientsParams, f64) + Sync,
{
    let sums = sums.max(1);
    let mut accumulators: Vec<GradientsAccumulator<M>> =
        (0..sums).map(|_| GradientsAccumulator::new()).collect();
    let mut total = 0.0;
    let mut parts = parts.into_iter().enumerate().peekable();
    while parts.peek().is_some() {
        let batch: Vec<(usize, P)> = parts.by_ref().take(wave.max(1)).collect();
        let first = batch[0].0;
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
        for (j, (grads, value)) in (first..).zip(results) {
            accumulators[j % sums].accumulate(module, grads);
            total += value;
        }
    }
    let grads = accumulators.iter_mut().map(|a| a.grads()).collect();
    (grads, total)
}

/// [`gradients`] over several devices (data parallelism): part j runs on `devices[j % n]` with
/// its own copy of the module (weights copied through host memory, so the devices may belong to
/// different backends). The sum lands on `devices[0]`, the plain device of `module`'s
/// parameters: where [`has_native_collective`] says so, each device sums its own parts and
/// Burn's all-reduce sums the devices (on the GPUs); otherwise every part's gradients are copied
/// through host memory to `devices[0]` and summed there in the parts' order (see the module
/// comment). `loss` receives the device its part runs on and moves its data there. One device
/// is exactly [`gradients`].
pub fn gradients_across<M, P, F>(
    module: &M,
    parts: Vec<P>,
    devices: &[Device],
    loss: F,
) -> (GradientsParams, f64)
where
    M: Module + Send + Sync + Clone,
    P: Send,
    F: Fn(&M, P, &Device) -> Tensor<1> + Sync,
{
    assert!(!devices.is_empty(), "at least one device");
    if devices.len() == 1 {
        return gradients(module, parts, |m, p| loss(m, p, &devices[0]));
    }
    let main = &devices[0];
    let collective = has_native_collective(devices);
    // Copies on the other devices' autodiff, made once per call (the weights change every
    // step); `replicate` keeps the parameter ids, so the gradients line up.
    let copies: Vec<M> = devices[1..]
        .iter()
        .map(|d| crate::init::replicate(module.clone(), &d.clone().autodiff()))
        .collect();
    let wave = threads().max(devices.len());
    // Collective: one sum per device, on that device. Host: one sum, on `main`.
    let sums = if collective { devices.len() } else { 1 };
    let (sums, total) = in_waves(module, parts, wave, Spread::OwnThreads, sums, |j, part| {
        let k = j % devices.len();
        let m = if k == 0 {
            module.valid().train()
        } else {
            copies[k - 1].clone()
        };
        let l = loss(&m, part, &devices[k]);
        let value = l.clone().into_scalar::<f64>();
        let grads = GradientsParams::from_grads(l.backward(), &m);
        let grads = if k == 0 || collective {
            grads
        } else {
            grads_to(grads, &m, main)
        };
        (grads, value)
    });
    let grads = if collective {
        all_reduce_sum(module, sums, devices)
    } else {
        sums.into_iter().next().unwrap_or_default()
    };
    (grads, total)
}

/// Whether the gradients of `devices` can be summed by Burn's own collective
/// (`burn::tensor::distributed::all_reduce`) instead of through host memory: every device is a
/// CUDA GPU, no GPU is listed twice, and NCCL can be loaded. Burn 0.22.1 implements the
/// collective for CUDA only (NCCL, in cubecl-cuda); flex has none (`all_reduce` is
/// `unimplemented!()`) and wgpu's server refuses it (`NoDeviceTransport`), so those, and any
/// list that mixes backends, say no.
pub fn has_native_collective(devices: &[Device]) -> bool {
    let plain: Vec<Device> = devices.iter().map(|d| d.clone().inner()).collect();
    // One GPU twice would take one NCCL rank twice: the group would wait for a rank that
    // never comes.
    let distinct = plain
        .iter()
        .enumerate()
        .all(|(i, d)| !plain[..i].contains(d));
    !plain.is_empty() && distinct && devices.iter().all(is_cuda) && nccl_present()
}

/// Whether `device` (plain or autodiff) is a CUDA GPU.
fn is_cuda(device: &Device) -> bool {
    #[cfg(feature = "cuda")]
    {
        matches!(
            device.clone().inner().as_dispatch(),
            burn::backend::DispatchDevice::Cube(burn::backend::cubecl::Device::Cuda(_))
        )
    }
    #[cfg(not(feature = "cuda"))]
    {
        let _ = device;
        false
    }
}

/// Whether NCCL can be loaded, as cubecl-cuda decides it: its server enables collectives only
/// where cudarc's `nccl::sys::is_culib_present()` finds the library, and panics on an
/// `all_reduce` otherwise ("no transport between its devices"). The names tried are those of
/// cudarc 0.19's candidates that do not depend on the CUDA version it was built for, so this
/// never says yes where cudarc says no. Note that they miss `libnccl.so.2` alone (the runtime
/// package without the `libnccl.so` link of the -dev one): there the host path runs.
fn nccl_present() -> bool {
    #[cfg(all(feature = "cuda", target_os = "linux", target_env = "gnu"))]
    {
        static PRESENT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *PRESENT.get_or_init(|| {
            const NAMES: [&std::ffi::CStr; 11] = [
                c"libnccl.so",
                c"libnccl64.so",
                c"libnccl64_10.so",
                c"libnccl64_11.so",
                c"libnccl64_12.so",
                c"libnccl64_9.so",
                c"libnccl.so.12",
                c"libnccl.so.11",
                c"libnccl.so.10",
                c"libnccl.so.9",
                c"libnccl.so.1",
            ];
            NAMES.iter().any(|name| {
                // SAFETY: `name` is a NUL-terminated string; the handle is closed at once,
                // as libloading does in cudarc's probe (RTLD_LAZY | RTLD_LOCAL, its default).
                unsafe {
                    let handle = libc::dlopen(name.as_ptr(), libc::RTLD_LAZY | libc::RTLD_LOCAL);
                    if handle.is_null() {
                        false
                    } else {
                        libc::dlclose(handle);
                        true
                    }
                }
            })
        })
    }
    #[cfg(not(all(feature = "cuda", target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

/// The sum over the devices of `per_device[k]` (the gradients summed on `devices[k]`), on
/// `devices[0]`: one all-reduce per parameter of `module`, as Burn documents it (the book's
/// "Distributed Computing": every participant submits its tensor with the same device list,
/// then each result is resolved). Issued from this one thread, as Burn's own
/// `DistributedSyncServer` issues a parameter's reduction for every device: each submission
/// only queues work on that device's server thread, so the devices join NCCL's group together.
/// Everything is issued before anything is resolved, so no device waits on a peer whose part
/// of the group has not been submitted yet.
///
/// No `DistributedContext` is needed: in Burn 0.22.1 it only starts the gradient-sync server of
/// Burn's own DDP (autodiff's distributed parameters), which `all_reduce` never consults; NCCL's
/// group for a device list is joined on first use and kept (cubecl's `ensure_init_collective`),
/// as Burn's `test_all_reduce` relies on. A live context would instead make every CUDA backward
/// of the process report to that server.
fn all_reduce_sum<M: Module>(
    module: &M,
    per_device: Vec<GradientsParams>,
    devices: &[Device],
) -> GradientsParams {
    /// A parameter's reductions, one per device, resolved once all are issued.
    type Pending = Box<dyn FnOnce(&mut GradientsParams)>;
    struct Reduce<'a> {
        per_device: Vec<GradientsParams>,
        devices: &'a [Device],
        pending: Vec<Pending>,
    }
    impl ModuleVisitor for Reduce<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let grads: Vec<Option<Tensor<D>>> = self
                .per_device
                .iter_mut()
                .map(|g| g.remove::<D>(param.id))
                .collect();
            // A parameter no part used has no gradient anywhere: nothing to reduce.
            let Some(like) = grads.iter().flatten().next() else {
                return;
            };
            let (shape, dtype) = (like.shape(), like.dtype());
            // Every rank of the group has to take part, in the same order of parameters: a
            // device that ran no part (or none that reached this parameter) adds zeros.
            let reduced: Vec<CollectiveTensor<D>> = grads
                .into_iter()
                .zip(self.devices)
                .map(|(g, device)| {
                    let g = g.unwrap_or_else(|| Tensor::zeros(shape.clone(), (device, dtype)));
                    all_reduce(g, ReduceOperation::Sum, self.devices.to_vec())
                })
                .collect();
            let id = param.id;
            self.pending
                .push(Box::new(move |out| keep_first(reduced, id, out)));
        }
    }
    /// Registers the first device's result of one parameter's reductions in `out`. The other
    /// devices' copies are resolved too before they are dropped: the reduction writes them on
    /// the collective stream, and resolving makes the device's compute stream wait for it
    /// before their memory is reused.
    fn keep_first<const D: usize>(
        reduced: Vec<CollectiveTensor<D>>,
        id: burn::module::ParamId,
        out: &mut GradientsParams,
    ) {
        let mut reduced = reduced.into_iter();
        let main = reduced.next().expect("one reduction per device").resolve();
        for other in reduced {
            drop(other.resolve());
        }
        out.register::<D>(id, main);
    }
    let mut reduce = Reduce {
        per_device,
        devices,
        pending: Vec::new(),
    };
    module.visit(&mut reduce);
    let mut out = GradientsParams::new();
    for resolve in reduce.pending {
        resolve(&mut out);
    }
    out
}

/// The gradients of `module`'s parameters copied (through host memory) to `device`.
fn grads_to<M: Module>(mut grads: GradientsParams, module: &M, device: &Device) -> GradientsParams {
    struct Move<'a> {
        grads: &'a mut GradientsParams,
        device: &'a Device,
    }
    impl ModuleVisitor for Move<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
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

/// One part of a batch, run as one task: scans `first..first + len`, points `p0..p0 + plen` of
/// each, its loss weighted by `weight` (its share of the points). Fitting cuts its groups so
/// ([`plan_scan_parts`]); training cuts by scans alone ([`parts_with`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanPart {
    /// The first scan.
    pub first: usize,
    /// Scans.
    pub len: usize,
    /// The first point of each scan.
    pub p0: usize,
    /// Points of each scan.
    pub plen: usize,
    /// The share of each scan's points.
    pub weight: f64,
}

/// Parts of `scans` scans of `points` points each, at least as many as `threads`: by scans when
/// there are enough, else each scan's points split into pieces (one scan alone still uses every
/// core).
pub fn plan_scan_parts(scans: usize, points: usize, threads: usize) -> Vec<ScanPart> {
    if scans >= threads {
        let mut first = 0;
        return (0..threads)
            .map(|i| {
                let len = scans / threads + usize::from(i < scans % threads);
                let p = ScanPart {
                    first,
                    len,
                    p0: 0,
                    plen: points,
                    weight: 1.0,
                };
                first += len;
                p
            })
            .collect();
    }
    let pieces = (threads / scans.max(1)).clamp(1, points.max(1));
    (0..scans)
        .flat_map(|i| {
            (0..pieces).map(move |k| {
                let p0 = k * points / pieces;
                let plen = (k + 1) * points / pieces - p0;
                ScanPart {
                    first: i,
                    len: 1,
                    p0,
                    plen,
                    weight: plen as f64 / points as f64,
                }
            })
        })
        .collect()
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
    model: &crate::imface::ImFace,
    cond: &crate::imface::Conditioned,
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
    model: &crate::imface::ImFace,
    cond: &crate::imface::Conditioned,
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
    model: &crate::imface::ImFace,
    cond: &crate::imface::Conditioned,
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

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    #[test]
    fn parts_cover_every_scan_and_point_once() {
        for (scans, points, threads) in [
            (1, 1024, 2),
            (1, 1000, 3),
            (3, 64, 2),
            (5, 10, 8),
            (2, 7, 16),
        ] {
            let parts = plan_scan_parts(scans, points, threads);
            assert!(parts.len() >= threads.min(scans));
            let mut covered = vec![0u32; scans * points];
            for p in &parts {
                for s in p.first..p.first + p.len {
                    for k in p.p0..p.p0 + p.plen {
                        covered[s * points + k] += 1;
                    }
                }
                assert!((p.weight - p.plen as f64 / points as f64).abs() < 1e-12);
            }
            assert!(
                covered.iter().all(|&c| c == 1),
                "{scans} {points} {threads}"
            );
        }
    }

    /// One weight, whose gradient under `w * c` is `c`.
    #[derive(Module, Debug)]
    struct Weight {
        w: Param<Tensor<1>>,
    }

    #[test]
    fn flex_devices_have_no_native_collective() {
        let flex = Device::flex();
        assert!(!has_native_collective(&[flex.clone(), flex.clone()]));
        let trainable = flex.clone().autodiff();
        assert!(!has_native_collective(&[trainable, flex.clone()]));
        assert!(!has_native_collective(&[flex]));
        assert!(!has_native_collective(&[]));
    }

    #[cfg(feature = "cuda")]
    #[test]
    fn only_a_list_of_distinct_cuda_devices_may_use_the_collective() {
        // Naming a CUDA device opens nothing, so this runs on machines without a GPU.
        let (cuda0, cuda1) = (Device::cuda(0), Device::cuda(1));
        assert!(is_cuda(&cuda0) && is_cuda(&cuda0.clone().autodiff()));
        assert!(!is_cuda(&Device::flex()));
        // A mixed list, and one GPU twice, take the host path.
        assert!(!has_native_collective(&[cuda0.clone(), Device::flex()]));
        assert!(!has_native_collective(&[Device::flex(), cuda1.clone()]));
        assert!(!has_native_collective(&[cuda0.clone(), cuda0.clone()]));
        assert_eq!(has_native_collective(&[cuda0, cuda1]), nccl_present());
    }

    #[cfg(feature = "wgpu")]
    #[test]
    fn wgpu_devices_have_no_native_collective() {
        let gpu = |i| Device::wgpu(burn::tensor::DeviceKind::DiscreteGpu(i));
        assert!(!has_native_collective(&[gpu(0), gpu(1)]));
        assert!(!has_native_collective(&[gpu(0), Device::flex()]));
    }

    /// The host path sums the parts' gradients in the parts' order, whichever device ran them:
    /// with gradients 1e20, 1, -1e20 that is (1e20 + 1) - 1e20 = 0, where summing each
    /// device's parts first (parts 0 and 2 on the first device, 1 on the second) would give
    /// (1e20 - 1e20) + 1 = 1.
    #[test]
    fn the_host_path_sums_in_part_order() {
        let flex = Device::flex();
        let devices = [flex.clone(), flex.clone()];
        assert!(!has_native_collective(&devices));
        let module = Weight {
            w: Param::from_tensor(Tensor::<1>::from_data(TensorData::from([1.0f32]), &flex)),
        }
        .train();
        let loss = |m: &Weight, c: f64, dev: &Device| {
            assert_eq!(dev, &flex);
            m.w.val().mul_scalar(c).sum()
        };
        let gradient = |parts: Vec<f64>| {
            let (grads, _) = gradients_across(&module, parts, &devices, loss);
            let g = grads.get::<1>(module.w.id).expect("a gradient");
            g.into_scalar::<f64>()
        };
        assert_eq!(gradient(vec![1e20, 1.0, -1e20]), 0.0);
        assert_eq!(gradient(vec![1e20, -1e20, 1.0]), 1.0);
        // More parts than one wave of threads: still one running sum in part order.
        let mut many = vec![0.0; 2 * threads().max(2) + 1];
        many[0] = 1e20;
        many[1] = 1.0;
        let last = many.len() - 1;
        many[last] = -1e20;
        assert_eq!(gradient(many), 0.0);
    }
}
