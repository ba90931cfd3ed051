//! Shapes: the indexed triangle mesh every other module works on.
pub mod trimesh;

pub use trimesh::TriMesh;
