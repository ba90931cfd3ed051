//! The trained module: the network and its auto-decoder codes, optimised
//! together (the codes are ordinary parameters of the one module, so Adam
//! and the records treat them like weights).
use burn::module::Module;
use imface_model::{Embeddings, ImFace};

#[derive(Module, Debug)]
pub struct Trainable {
    pub net: ImFace,
    pub codes: Embeddings,
}
