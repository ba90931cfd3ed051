//! The one name of a face's mesh in a directory, whoever writes it: a preprocessed scan's
//! pseudo-watertight mesh, a fit's mesh, the linear baseline's, a ground-truth directory for
//! `imface eval`. imface writes OBJ; readers of a directory also take a PLY of the same stem.
use std::path::{Path, PathBuf};

/// The mesh imface writes in a scan's or a fit's directory.
pub const MESH: &str = "mesh.obj";

/// The names a reader looks for in a directory, in this order.
pub const READ: [&str; 2] = [MESH, "mesh.ply"];

/// The mesh imface writes in `dir`.
pub fn in_dir(dir: &Path) -> PathBuf {
    dir.join(MESH)
}

/// The first mesh of [`READ`] that exists in `dir`.
pub fn find_in(dir: &Path) -> Option<PathBuf> {
    READ.iter().map(|n| dir.join(n)).find(|p| p.is_file())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_obj_comes_first_and_a_ply_is_found_alone() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(find_in(dir.path()), None);
        std::fs::write(dir.path().join("mesh.ply"), "").unwrap();
        assert_eq!(find_in(dir.path()), Some(dir.path().join("mesh.ply")));
        std::fs::write(in_dir(dir.path()), "").unwrap();
        assert_eq!(find_in(dir.path()), Some(dir.path().join("mesh.obj")));
    }
}
