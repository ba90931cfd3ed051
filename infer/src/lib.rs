//! What needs a trained network: the loaded model (`trained`), codes files (`codes`),
//! fitting new scans (`fit`), finding the face in a scan without landmarks (`locate`), meshing
//! faces (`face_mesh`), dense correspondence, expression
//! editing, sampling from the learnt code distributions, and the shipped models. The
//! evaluation protocol and the linear PCA baseline, which need no network, are in the
//! Burn-free `imface-eval` below this crate.
#![warn(missing_docs)]
pub mod codes;
pub mod correspond;
pub mod edit;
pub mod face_mesh;
pub mod fit;
pub mod interrupt;
pub mod locate;
pub mod sample;
pub mod shipped;
pub mod trained;
