//! Data parallelism over CPU threads for one device.
//!
//! Burn's flex backend threads its matmuls but runs elementwise ops on one core, and most of a
//! jet forward and its backward is elementwise. Splitting the batch into one part per core and
//! running forward and backward of each part on its own thread keeps every core busy; the
//! parameter gradients of the parts are then summed.

use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::Tensor;

/// Threads worth using: the available cores.
pub fn threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Gradients of sum_i loss(module, part_i), each part's forward and backward on its own thread.
/// `loss` should already weight its part (e.g. by its share of the batch for a mean).
/// Returns the gradients and the total loss.
pub fn gradients<M, P, F>(module: &M, parts: Vec<P>, loss: F) -> (GradientsParams, f64)
where
    M: Module + Send + Sync + Clone,
    P: Send,
    F: Fn(&M, P) -> Tensor<1> + Sync,
{
    let results: Vec<(GradientsParams, f64)> = std::thread::scope(|scope| {
        let handles: Vec<_> = parts
            .into_iter()
            .map(|part| {
                let m = module.clone();
                let loss = &loss;
                scope.spawn(move || {
                    let l = loss(&m, part);
                    let value = l.clone().into_scalar::<f64>();
                    (GradientsParams::from_grads(l.backward(), &m), value)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("gradient thread panicked"))
            .collect()
    });
    let mut accumulator = GradientsAccumulator::<M>::new();
    let mut total = 0.0;
    for (grads, value) in results {
        accumulator.accumulate(module, grads);
        total += value;
    }
    (accumulator.grads(), total)
}
