//! The ImFace network (Zheng et al., CVPR 2022) on Burn: Neural Blend-Fields of landmark-local
//! SIRENs, hypernet-generated ExpNet and IDNet, SE(3) warps, and input gradients carried forward
//! as jets so that the normal and eikonal losses can be trained with first-order autodiff.

pub mod backend;
pub mod blend_field;
pub mod complexity;
pub mod config;
pub mod embeddings;
pub mod exp_net;
pub mod fusion;
pub mod grad_check;
pub mod hypernet;
pub mod id_net;
pub mod imface;
pub mod init;
pub mod jet;
pub mod landmark_net;
pub mod linear;
pub mod losses;
pub mod parallel;
pub mod positional_encoding;
pub mod se3;
pub mod siren;
pub mod temp_net;

pub use config::ModelConfig;
pub use embeddings::Embeddings;
pub use imface::{Conditioned, ImFace, ImFaceOutput};
