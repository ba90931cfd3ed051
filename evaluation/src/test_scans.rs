//! Meshes and settings the evaluation's tests share.
use crate::protocol::EvalOptions;
use glam::DVec3;
use imface_geometry::TriMesh;

/// A bumpy height-field patch, in normalised units.
pub(crate) fn patch(offset: DVec3) -> TriMesh {
    height_field(40, 40, offset)
}

/// [`patch`] on a grid of `nx` x `ny` cells.
pub(crate) fn height_field(nx: usize, ny: usize, offset: DVec3) -> TriMesh {
    let mut m = TriMesh::height_field([-0.5, -0.5], [0.5, 0.5], [nx, ny], |x, y| {
        0.3 * (-(x * x + 2.0 * y * y) * 6.0).exp() + 0.1 * x * y
    });
    m.map_vertices(|v| v + offset);
    m
}

/// The protocol at 30k points a mesh.
pub(crate) fn opts() -> EvalOptions {
    EvalOptions {
        points: 30_000,
        ..Default::default()
    }
}
