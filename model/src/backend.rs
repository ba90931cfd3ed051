//! Run-time choice of the Burn backend and of the float precision.
//!
//! Burn 0.22 tensors carry their backend in their `Device`, so the whole model runs unchanged on
//! flex (the pure-Rust CPU backend, threaded with rayon), wgpu (cargo feature `wgpu`: Vulkan,
//! Metal, DX12 or lavapipe) and CUDA (cargo feature `cuda`: NVIDIA GPUs through the driver,
//! loaded at run time, so the feature builds without a GPU or toolkit). Burn's ndarray backend
//! is not built: Burn 0.22 deprecates it in favour of flex, and it was the costliest crate of
//! every build (~15 core-minutes at opt-level 3) for no user-facing gain.

use burn::tensor::{Device, FloatDType};
use std::fmt;
use std::str::FromStr;

/// A Burn backend the model can run on, chosen at run time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendKind {
    /// flex: the recommended pure-Rust CPU backend (rayon threads).
    Flex,
    /// wgpu: Vulkan, Metal, DX12 or lavapipe, f32 only (cargo feature `wgpu`).
    Wgpu,
    /// CUDA on NVIDIA GPUs (cargo feature `cuda`).
    Cuda,
}

impl BackendKind {
    /// Every backend, built in or not.
    pub const ALL: [BackendKind; 3] = [BackendKind::Flex, BackendKind::Wgpu, BackendKind::Cuda];

    /// Whether this build contains the backend (wgpu and cuda need their cargo features).
    pub fn is_available(self) -> bool {
        match self {
            BackendKind::Flex => true,
            BackendKind::Wgpu => cfg!(feature = "wgpu"),
            BackendKind::Cuda => cfg!(feature = "cuda"),
        }
    }

    /// Whether the backend computes in f64 (wgpu shaders are f32 only).
    pub fn supports_f64(self) -> bool {
        !matches!(self, BackendKind::Wgpu)
    }

    /// The cargo feature that builds the backend in.
    fn feature(self) -> &'static str {
        match self {
            BackendKind::Flex => "default",
            BackendKind::Wgpu => "wgpu",
            BackendKind::Cuda => "cuda",
        }
    }
}

impl fmt::Display for BackendKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BackendKind::Flex => "flex",
            BackendKind::Wgpu => "wgpu",
            BackendKind::Cuda => "cuda",
        })
    }
}

/// Written and read by name (`"flex"`), so a config's mistyped backend fails when the config
/// is read, naming what is expected.
impl serde::Serialize for BackendKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for BackendKind {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

impl FromStr for BackendKind {
    type Err = BackendError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "flex" => Ok(BackendKind::Flex),
            "ndarray" => Err(BackendError::Removed),
            "wgpu" => Ok(BackendKind::Wgpu),
            "cuda" => Ok(BackendKind::Cuda),
            other => Err(BackendError::Unknown(other.to_string())),
        }
    }
}

/// The default float precision of a device's tensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// 32-bit floats (training and inference).
    F32,
    /// 64-bit floats (gradient checks; not on wgpu).
    F64,
}

impl Precision {
    fn dtype(self) -> FloatDType {
        match self {
            Precision::F32 => FloatDType::F32,
            Precision::F64 => FloatDType::F64,
        }
    }
}

/// Why a backend or device could not be had.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// A backend name that is none of ours.
    #[error("unknown backend `{0}` (expected flex, wgpu or cuda)")]
    Unknown(String),
    /// Burn's ndarray backend, which this project no longer builds.
    #[error(
        "backend `ndarray` is not built (Burn 0.22 deprecates it in favour of `flex`): use flex"
    )]
    Removed,
    /// A backend whose cargo feature this build lacks.
    #[error("backend `{0}` is not in this build (rebuild with `--features {feature}`)", feature = .0.feature())]
    NotBuilt(BackendKind),
    /// A device string of no known form.
    #[error("device `{0}`: expected flex, wgpu, wgpu:N (the N-th discrete GPU), cuda or cuda:N")]
    BadDevice(String),
    /// f64 asked of a backend that computes in f32 only.
    #[error("backend `{0}` does not compute in f64")]
    NoF64(BackendKind),
    /// A device whose precision was already fixed to another one in this process.
    #[error("backend `{backend}` already computes in {current:?}, {wanted:?} was asked for")]
    Precision {
        /// The backend.
        backend: BackendKind,
        /// The precision its device already has.
        current: FloatDType,
        /// The precision asked for.
        wanted: Precision,
    },
}

/// The device of a backend with the given default float precision.
///
/// Burn fixes a device's default dtype at its first tensor, once per process: asking for the
/// precision it already has is fine, asking for another one is an error.
pub fn device(kind: BackendKind, precision: Precision) -> Result<Device, BackendError> {
    tune_allocator();
    if !kind.is_available() {
        return Err(BackendError::NotBuilt(kind));
    }
    if precision == Precision::F64 && !kind.supports_f64() {
        return Err(BackendError::NoF64(kind));
    }
    let mut device = raw_device(kind);
    let wanted = precision.dtype();
    if device.configure(wanted).is_err() {
        let current = device.settings().float_dtype;
        if current != wanted {
            return Err(BackendError::Precision {
                backend: kind,
                current,
                wanted: precision,
            });
        }
    }
    Ok(device)
}

/// A device named on a command line: `flex`, `wgpu` (the default adapter),
/// `wgpu:N` (the N-th discrete GPU), `cuda` or `cuda:N`. The CPU backend is one device
/// (it threads inside).
pub fn device_from_spec(spec: &str, precision: Precision) -> Result<Device, BackendError> {
    let (kind, index) = match spec.trim().split_once(':') {
        Some((k, i)) => (k, Some(i)),
        None => (spec.trim(), None),
    };
    let kind: BackendKind = kind.parse()?;
    let Some(index) = index else {
        return device(kind, precision);
    };
    let index: usize = index
        .parse()
        .map_err(|_| BackendError::BadDevice(spec.to_string()))?;
    if !matches!(kind, BackendKind::Wgpu | BackendKind::Cuda) {
        return Err(BackendError::BadDevice(spec.to_string()));
    }
    if !kind.is_available() {
        return Err(BackendError::NotBuilt(kind));
    }
    tune_allocator();
    let mut d = indexed_device(kind, index);
    let _ = d.configure(precision.dtype());
    Ok(d)
}

/// The `index`-th GPU of a GPU backend that is built in.
fn indexed_device(kind: BackendKind, index: usize) -> Device {
    let _ = index;
    match kind {
        #[cfg(feature = "wgpu")]
        BackendKind::Wgpu => Device::wgpu(burn::tensor::DeviceKind::DiscreteGpu(index)),
        #[cfg(feature = "cuda")]
        BackendKind::Cuda => Device::cuda(index),
        other => unreachable!("{other} has no numbered devices in this build (checked by callers)"),
    }
}

fn raw_device(kind: BackendKind) -> Device {
    match kind {
        BackendKind::Flex => Device::flex(),
        #[cfg(feature = "wgpu")]
        BackendKind::Wgpu => Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
        #[cfg(feature = "cuda")]
        BackendKind::Cuda => Device::cuda(burn::tensor::DeviceIndex::Default),
        #[allow(unreachable_patterns)]
        other => unreachable!("{other} is not in this build (checked by is_available)"),
    }
}

/// Whether the reverse sweep and the fused CPU kernels run on this device: on flex, the CPU
/// backend they are written for and tested against (an autodiff device answers for the device
/// it wraps). Every other backend, those of today (wgpu and CUDA, where the reverse sweep's input
/// gradients disagree with flex's, [`crate::imface`], and the fused ops would go through host
/// copies) and any added later, runs the jets and Burn's composed ops, the path every backend
/// supports (Burn fuses them on the GPU).
pub fn runs_fused_sweep(device: &Device) -> bool {
    matches!(
        device.clone().inner().as_dispatch(),
        burn::backend::DispatchDevice::Flex(_)
    )
}

/// `t` summed over the axes where `target` is 1 and `t` is not (keeping them, as 1): the
/// gradient of a tensor that was broadcast to `t`'s shape. Backend primitives, for the
/// composed forms of the fused ops ([`crate::sine`], [`crate::matmul`]).
pub(crate) fn sum_broadcast_axes<B: burn::backend::Backend>(
    mut t: burn::backend::tensor::FloatTensor<B>,
    target: &[usize],
) -> burn::backend::tensor::FloatTensor<B> {
    use burn::backend::TensorMetadata;
    let shape = t.shape();
    for (d, &size) in target.iter().enumerate() {
        if size == 1 && shape[d] != 1 {
            t = B::float_sum_dim(t, d);
        }
    }
    t
}

/// Makes glibc malloc keep freed memory for reuse (process-wide, idempotent; called by
/// `device`). The model allocates and frees tensors of tens to hundreds of MB per layer; by
/// default glibc serves each from a fresh mmap and unmaps it on free, so every allocation pays
/// page faults and the kernel zeroing the pages: a quarter of a training step in a profile.
pub fn tune_allocator() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: mallopt only changes allocator parameters; called once, before heavy use.
        unsafe {
            libc::mallopt(libc::M_MMAP_MAX, 0); // no mmap: every block from the heap
            libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX); // never shrink the heap
            libc::mallopt(libc::M_TOP_PAD, 64 << 20); // grow it in 64 MiB steps
        }
    });
}
