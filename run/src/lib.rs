//! The run directory: what `imface train` writes and everything after it reads (and
//! `imface export` writes again, without checkpoints, for sharing). The training
//! config (`config.toml`, with its learning-rate schedule), the names of the code tables'
//! rows (`codes.json`), the file names, the trained module (network and codes) and loading
//! it, and the error type of the crates above the model ([`error`]). Training
//! (`imface-train`) writes runs; inference (`imface-infer`) reads them without depending on
//! the trainer.
#![warn(missing_docs)]
pub mod code_names;
pub mod config;
pub mod error;
pub mod export;
pub mod files;
pub mod load;
pub mod refined;
pub mod schedule;
pub mod trainable;
