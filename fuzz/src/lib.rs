//! Shared helpers of the fuzz targets. Each target in `src/bin/` feeds the fuzz input to one
//! parser of user files; the parser must return a value or an error, never panic, hang or
//! allocate without bound. Where a parser returns a mesh or an array, the target also checks
//! the invariants the rest of the pipeline relies on (indices in range, shapes consistent),
//! so a parser that accepts an inconsistent file is a crash too.
use imface_geometry::TriMesh;

/// The name parsers see in their error messages.
pub const PATH: &str = "fuzz-input";

/// Panics unless every triangle indexes an existing vertex and the per-vertex attributes
/// have one entry per vertex.
pub fn check_mesh(m: &TriMesh) {
    let n = m.vertices.len();
    assert!(
        m.triangles.iter().flatten().all(|&i| (i as usize) < n),
        "triangle index out of range"
    );
    assert!(
        m.vertices.iter().all(|v| v.is_finite()),
        "non-finite vertex"
    );
    if let Some(c) = &m.normals {
        assert_eq!(c.len(), n, "normals per vertex");
    }
    if let Some(c) = &m.colors {
        assert_eq!(c.len(), n, "colours per vertex");
    }
}
