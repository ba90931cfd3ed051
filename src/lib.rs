//! The library behind the `imface` program: what the commands do beyond one crate's reach.
//! `demo` is the main job end to end (synthesis, preprocessing, training, fitting with the
//! trained and the shipped model, the PCA baseline, evaluation, renders) and its report; the
//! binary (`src/cli/`) only parses arguments into these options. `robustness` is the
//! foreign-scans suite: held-out faces made foreign, fitted and measured.
#![warn(missing_docs)]
pub mod demo;
pub mod robustness;
