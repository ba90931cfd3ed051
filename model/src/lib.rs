//! The ImFace network (Zheng et al., CVPR 2022) on Burn: Neural Blend-Fields of landmark-local
//! SIRENs, hypernet-generated ExpNet and IDNet, SE(3) warps, and exact input gradients as
//! ordinary tensor ops, so that the normal and eikonal losses can be trained with first-order
//! autodiff: by a hand-written reverse sweep ([`reverse`], the default) or forward jets
//! ([`jet`], the reference), chosen by `ModelConfig::input_gradients`.
//!
//! Where things are: [`config`] (serde, paper defaults, `code()` preset), [`jet`] (value +
//! Jacobian tensors and their layer rules), [`reverse`] (forward with tape, and the adjoint
//! of every block), [`sine`] (the fused, vectorised sin/cos op and its backward), [`siren`], [`positional_encoding`], [`fusion`],
//! [`blend_field`], [`hypernet`], [`se3`], [`exp_net`], [`id_net`], [`temp_net`],
//! [`landmark_net`], [`embeddings`], [`imface`] (the whole model), [`forward`] (its forward
//! pass with input gradients, by the sweep or the jets), [`losses`] (the terms, declared in one table and
//! computed per scan for training and fitting),
//! [`backend`] (flex | wgpu | cuda at run time), [`parallel`] (batch parts on threads),
//! [`complexity`] (parameter and FLOP counts), [`grad_check`] (finite-difference checks).
//!
//! Training use, for B scans of N points:
//! ```ignore
//! let device = backend::device(BackendKind::Flex, Precision::F32)?;
//! let model = ImFace::new(&config, &device);          // .train() for autodiff
//! let codes = Embeddings::new(&config, &device);
//! let (z_exp, z_id) = codes.lookup(&expression_rows, &identity_rows);
//! let terms = losses::loss_terms(&model, z_exp, z_id, &batch);  // forward with Jacobian
//! let loss = terms.total(&LossWeights::default());
//! ```
//! `ImFace::forward` returns s, grad_p s, grad_p' T(I(p')), delta, p', p'' and the landmarks;
//! `ImFace::sdf` (or `condition` + `sdf_conditioned`, or `parallel::sdf_many`) evaluates
//! without the Jacobian for meshing; `ImFace::warp_points` maps landmarks through E and I.
#![warn(missing_docs)]

pub mod backend;
pub mod blend_field;
pub mod complexity;
pub mod config;
pub mod embeddings;
pub mod exp_net;
pub mod forward;
pub mod fusion;
pub mod grad_check;
pub mod hypernet;
pub mod id_net;
pub mod imface;
pub mod init;
pub mod jet;
pub mod landmark_net;
pub mod layer_norm;
pub mod linear;
pub mod losses;
pub mod matmul;
pub mod parallel;
pub mod positional_encoding;
pub mod reverse;
pub mod se3;
mod simd;
pub mod sine;
pub mod siren;
pub mod temp_net;

/// Every GPU build implements every fused op for Cube (the device type of every CubeCL
/// runtime): the ops' `#[backend_extension]` lists route Cube under `cfg(imface_gpu)` (set by
/// `build.rs` for any GPU feature), and this fails to compile where an implementation is
/// missing. `tests/extension_lists.rs` checks that each list names Cube under that condition.
#[cfg(imface_gpu)]
const _: fn() = || {
    fn fused<B: sine::SineBackend + matmul::MatmulBackend + layer_norm::LayerNormBackend>() {}
    fused::<burn::backend::Cube>();
};

#[cfg(all(any(feature = "wgpu", feature = "cuda"), not(imface_gpu)))]
compile_error!("a GPU feature is on but build.rs did not set imface_gpu");
