//! Parameter initialisers, a perturbation helper shared by the blocks, and the lock that makes
//! seeded draws reproducible in a process with several threads.

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Distribution, Shape, Tensor};
use std::sync::{Mutex, MutexGuard};

/// Burn's random generator belongs to the device and is shared by every thread of the process:
/// whoever seeds it and draws from it holds this lock meanwhile, so that work started
/// concurrently in one process (the tests of one binary, runs started by a test) each gets
/// exactly the draws its seed gives, not draws interleaved with another thread's.
static SEED_LOCK: Mutex<()> = Mutex::new(());

/// Seeds `device`'s generator and returns the guard of [`SEED_LOCK`]: the draws made while it
/// is held are the seed's. Not reentrant: a holder must not call it (or `seeded`) again.
pub fn seed_exclusively(device: &Device, seed: u64) -> MutexGuard<'static, ()> {
    let guard = SEED_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    device.seed(seed);
    guard
}

/// U(-bound, bound).
pub fn uniform<const D: usize>(shape: impl Into<Shape>, bound: f64, device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Uniform(-bound, bound), device)
}

/// N(0, std^2).
pub fn normal<const D: usize>(shape: impl Into<Shape>, std: f64, device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, std), device)
}

/// SIREN's bound for the weights of layer `index` with `fan_in` inputs (Sitzmann et al. 2020):
/// U(+-1/fan_in) for the first layer, U(+-sqrt(6/fan_in)/omega) after it, so that the
/// pre-activations of sin(omega u) stay in the regime where the network is well conditioned.
pub fn siren_bound(index: usize, fan_in: usize, omega: f64) -> f64 {
    if index == 0 {
        1.0 / fan_in as f64
    } else {
        (6.0 / fan_in as f64).sqrt() / omega
    }
}

/// Perturbs every float parameter by `relative` times its own RMS (N(0, 1) noise), or by
/// N(0, floor^2) where it is all zero. Tests and `check-grad` use it so that zero-initialised
/// layers (TempNet's last) and the symmetric start of LayerNorm do not make a derivative check
/// pass trivially; relative noise keeps the SIREN frequencies where the initialisation put them.
pub fn jitter<M: Module>(module: M, relative: f64, floor: f64) -> M {
    struct Jitter(f64, f64);
    impl ModuleMapper for Jitter {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let (relative, floor) = (self.0, self.1);
            param.map(|t| {
                let rms = t.clone().square().mean().sqrt().into_scalar::<f64>();
                let std = if rms > 0.0 { relative * rms } else { floor };
                let noise = t.random_like(Distribution::Normal(0.0, std));
                t + noise
            })
        }
    }
    module.map(&mut Jitter(relative, floor))
}

/// The same module with every parameter copied (through host memory) to `device`, possibly of
/// another backend: for comparing backends on identical weights.
pub fn copy_to_device<M: Module>(module: M, device: &Device) -> M {
    struct Copy<'a>(&'a Device);
    impl ModuleMapper for Copy<'_> {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let device = self.0;
            param.map(|t| Tensor::from_data(t.into_data(), device))
        }
    }
    module.map(&mut Copy(device))
}

/// The same module copied (through host memory) onto an autodiff `device`, possibly of another
/// backend, as fresh leaves that require gradients exactly where the source's parameters do:
/// a trainable replica for data parallelism. Parameter ids are kept, so gradients line up.
pub fn replicate<M: Module>(module: M, device: &Device) -> M {
    struct Replicate<'a>(&'a Device);
    impl ModuleMapper for Replicate<'_> {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let grad = param.is_require_grad();
            let device = self.0;
            param.map(|t| {
                let t = Tensor::from_data(t.into_data(), device);
                if grad { t.require_grad() } else { t }
            })
        }
    }
    module.map(&mut Replicate(device))
}
