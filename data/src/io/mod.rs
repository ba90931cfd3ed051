//! File formats: OBJ (read, write), binary PLY (write, read), NumPy `.npy`
//! (write, read), and atomic file replacement for every output.
pub mod atomic;
pub mod npy;
pub mod obj;
pub mod ply;

use crate::{error::DataError, error::Result};
use imface_geometry::TriMesh;
use std::path::Path;

/// Writes a mesh as OBJ or PLY, chosen by the file extension.
pub fn write_mesh(path: &Path, mesh: &TriMesh) -> Result<()> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("obj") => obj::write_obj(path, mesh),
        Some(e) if e.eq_ignore_ascii_case("ply") => ply::write_ply(path, mesh),
        _ => Err(DataError::invalid(
            path,
            "unknown mesh extension (expected .obj or .ply)",
        )),
    }
}

/// Reads a mesh from OBJ or PLY, chosen by the file extension.
pub fn read_mesh(path: &Path) -> Result<TriMesh> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("obj") => obj::read_obj(path),
        Some(e) if e.eq_ignore_ascii_case("ply") => ply::read_ply(path),
        _ => Err(DataError::invalid(
            path,
            "unknown mesh extension (expected .obj or .ply)",
        )),
    }
}
