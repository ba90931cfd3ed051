//! What needs a trained network: the loaded model (`trained`), codes files (`codes`),
//! fitting new scans (`fit`), finding the face in a scan without landmarks (`locate`), meshing
//! faces (`face_mesh`), dense correspondence, expression
//! editing, sampling from the learnt code distributions, and the shipped models; plus the
//! evaluation protocol on files (`eval`) and the linear PCA baseline (`baseline`), which sit
//! on the Burn-free geometry crate (`imface-geometry`: meshes, spatial queries, marching
//! cubes, metrics, pictures) that they share with the network's tools.
#![warn(missing_docs)]
pub mod baseline;
pub mod codes;
pub mod correspond;
pub mod edit;
pub mod eval;
pub mod face_mesh;
pub mod fit;
pub mod locate;
pub mod sample;
pub mod shipped;
pub mod trained;
