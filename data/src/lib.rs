//! Scan data for ImFace: mesh and landmark I/O, the scan sources (ICT-FaceKit
//! synthesis, the FaceScape layout, generic OBJ directories) and the
//! preprocessing pipeline of the paper (Sec. 3.5) that turns a raw scan into
//! SDF samples.
pub mod config_file;
pub mod error;
pub mod expressions;
pub mod fingerprint;
pub mod font;
pub mod ict;
pub mod io;
pub mod landmarks;
pub mod mesh;
pub mod preprocess;
pub mod seed;
pub mod sources;

pub use error::DataError;
pub use landmarks::Landmarks;
pub use mesh::TriMesh;
