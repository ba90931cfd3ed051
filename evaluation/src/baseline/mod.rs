//! The linear baseline of the paper's Table 1 (the FLAME / FaceScape
//! bilinear row): a PCA morphable model of registered training scans of one
//! topology, identity and expression separately,
//!
//!   x(a, b) = mean + U_id a + U_exp b,
//!
//! with U_id the principal components of the neutral faces (centred on their
//! mean) and U_exp those of the expression offsets (scan minus the neutral
//! face of the same person; not centred, so b = 0 is neutral). Every scan is
//! first put in the normalised frame of `imface preprocess` (five-landmark
//! alignment, origin 40 mm behind the nose tip, 1 unit = 100 mm), so the
//! model lives where the ground truth and ImFace live.
//!
//! - [`build`]: the model from scans (PCA through the Gram matrix of the
//!   scans, which is small, rather than of the 3V coordinates);
//! - [`fit`]: coefficients for a preprocessed scan by landmarks and
//!   closest points (ICP-style alternation with a regularised linear least
//!   squares);
//! - [`model`]: the model and its files;
//! - [`linalg`]: the two dense solvers this needs.
pub mod build;
pub mod fit;
pub mod linalg;
pub mod model;
