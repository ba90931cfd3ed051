//! Shapes: the indexed triangle mesh every other module works on.
mod trimesh;

pub use trimesh::TriMesh;
