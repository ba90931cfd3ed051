//! The geometry of imface, without Burn: it compiles in seconds and serves anyone who only
//! wants the meshes and the measurements. Organised by concept, as dimforge's parry is:
//!
//! - [`shape`]: the triangle mesh;
//! - [`partitioning`]: spatial queries, a BVH (closest points, rays) and a k-d tree (nearest
//!   neighbours);
//! - [`registration`]: the least-squares similarity of point pairs, and rigid ICP;
//! - [`sampling`]: area-uniform points on a surface;
//! - [`meshing`]: marching cubes of an SDF over a sparse grid;
//! - [`metrics`]: Chamfer distance and F-score;
//! - [`openings`]: which points lie over a scan's eye and mouth openings;
//! - [`support`]: where a scan has data (mesh or point cloud), and the observed part of a mesh;
//! - [`picture`]: one image type, one font, colour maps, renders, error heatmaps and plots.
//!
//! Meshing takes a batched SDF closure, so a network plugs in as it is:
//!
//! ```
//! use imface_geometry::meshing::{MeshOptions, mesh_sdf};
//! let mut sphere = |p: &[[f32; 3]]| -> Vec<f32> {
//!     p.iter().map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 0.5).collect()
//! };
//! // A network would also pass its analytic gradient for the normals.
//! let opts = MeshOptions { resolution: 32, ..Default::default() };
//! let (mesh, stats) = mesh_sdf(&opts, &mut sphere, None).unwrap();
//! assert!(mesh.boundary_edges().is_empty());
//! assert!(stats.sdf_evaluations < stats.corners_in_ball);
//! ```
#![warn(missing_docs)]
pub mod components;
pub mod error;
pub mod meshing;
pub mod metrics;
pub mod openings;
pub mod partitioning;
pub mod picture;
pub mod registration;
pub mod sampling;
mod shape;
pub mod support;

pub use shape::TriMesh;
