//! Inference-side tools of ImFace that do not need the network: meshing an
//! SDF by marching cubes, the evaluation protocol of the paper (surface
//! sampling, nearest neighbours, rigid ICP, Chamfer and F-score), software
//! rendering with error heatmaps, and the linear PCA baseline.
pub mod baseline;
pub mod colormap;
pub mod eval;
pub mod grid;
pub mod heatmap;
pub mod icp;
pub mod marching_cubes;
pub mod meshing;
pub mod metrics;
pub mod nearest;
pub mod render;
pub mod sampling;

pub use meshing::{MeshOptions, MeshStats, Strategy, mesh_sdf};
