//! The evaluation of ImFace without a network: the paper's evaluation protocol over
//! directories of meshes and the linear PCA baseline it compares with. Neither needs Burn,
//! so they sit on the geometry and data crates alone, and `imface eval` and `imface baseline`
//! build without the network's stack; the crates that need the network (`imface-run` and
//! above) carry this crate's [`Error`] whole.
//!
//! - [`protocol`]: one reconstruction against its scan (sampling, the authors' ICP, the
//!   measures) and a set of them;
//! - [`measure`]: what one alignment measures (three Chamfer distances and F-scores, the
//!   normal error);
//! - [`robust`]: the second, robust alignment;
//! - [`pairing`]: reconstructions matched to their ground truth by scan id;
//! - [`report`]: the report and its files (CSV, Markdown, JSON);
//! - [`baseline`]: the PCA morphable model, built from registered scans and fitted to
//!   preprocessed ones;
//! - [`error`]: the crate's error type.
#![warn(missing_docs)]
pub mod baseline;
pub mod error;
pub mod measure;
pub mod pairing;
pub mod protocol;
pub mod report;
pub mod robust;
#[cfg(test)]
mod test_scans;
