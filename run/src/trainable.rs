//! The trained module: the network and its auto-decoder codes, optimised
//! together (the codes are ordinary parameters of the one module, so Adam
//! and the records treat them like weights).
use burn::module::Module;
use imface_model::{embeddings::Embeddings, imface::ImFace};

/// The network and the training scans' codes, as one module.
#[derive(Module, Debug)]
pub struct Trainable {
    /// The ImFace network.
    pub net: ImFace,
    /// z_exp and z_id of the training scans and identities.
    pub codes: Embeddings,
}
