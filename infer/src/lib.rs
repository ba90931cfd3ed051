//! Inference-side tools of ImFace that do not need the network: meshing an
//! SDF by marching cubes, the evaluation protocol of the paper (surface
//! sampling, nearest neighbours, rigid ICP, Chamfer and F-score), software
//! rendering with error heatmaps, and the linear PCA baseline.
//!
//! Meshing takes a batched SDF closure, so a network plugs in as it is:
//!
//! ```
//! use imface_infer::{MeshOptions, mesh_sdf};
//! let mut sphere = |p: &[[f32; 3]]| -> Vec<f32> {
//!     p.iter().map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 0.5).collect()
//! };
//! // A network would also pass its analytic gradient for the normals.
//! let opts = MeshOptions { resolution: 32, ..Default::default() };
//! let (mesh, stats) = mesh_sdf(&opts, &mut sphere, None).unwrap();
//! assert!(mesh.boundary_edges().is_empty());
//! assert!(stats.sdf_evaluations < stats.corners_in_ball);
//! ```
pub mod baseline;
pub mod codes;
pub mod colormap;
pub mod correspond;
pub mod edit;
pub mod eval;
pub mod face_mesh;
pub mod fit;
pub mod grid;
pub mod heatmap;
pub mod icp;
pub mod marching_cubes;
pub mod meshing;
pub mod metrics;
pub mod nearest;
pub mod render;
pub mod sample;
pub mod sampling;
pub mod shipped;
pub mod trained;

pub use meshing::{MeshOptions, MeshStats, Strategy, mesh_sdf};
