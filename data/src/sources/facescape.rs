//! The FaceScape layout: `<root>/<id>/models_reg/<k>_<expression>.obj`, the
//! registered TU models of one shared topology, landmarks given once as a
//! vertex-index file (5 or 68 indices; `<root>/landmark_indices.txt` unless
//! named). `imface synth` writes this layout too.
use super::{LandmarkSource, ScanRecord, read_dir_sorted};
use crate::{error::Result, landmarks::Landmarks};
use std::path::Path;

/// The landmark vertex-index file under the root, unless another is named.
pub const LANDMARK_INDEX_FILE: &str = "landmark_indices.txt";

/// True when some sub-directory of `root` has a `models_reg` folder.
pub fn looks_like(root: &Path) -> bool {
    read_dir_sorted(root)
        .map(|d| d.iter().any(|p| p.join("models_reg").is_dir()))
        .unwrap_or(false)
}

/// Lists the scans; `landmark_file` overrides `<root>/landmark_indices.txt`.
pub fn discover(root: &Path, landmark_file: Option<&Path>) -> Result<Vec<ScanRecord>> {
    let file = landmark_file
        .map(Path::to_path_buf)
        .unwrap_or_else(|| root.join(LANDMARK_INDEX_FILE));
    let landmarks = if file.is_file() {
        LandmarkSource::Vertices {
            indices: Landmarks::read_indices(&file)?,
            file: file.clone(),
        }
    } else {
        LandmarkSource::Missing(format!("no landmark index file {}", file.display()))
    };
    let mut scans = Vec::new();
    for id_dir in read_dir_sorted(root)? {
        let reg = id_dir.join("models_reg");
        if !reg.is_dir() {
            continue;
        }
        let identity = id_dir.file_name().unwrap().to_string_lossy().to_string();
        for mesh in read_dir_sorted(&reg)? {
            let Some(stem) = mesh
                .extension()
                .filter(|e| e.eq_ignore_ascii_case("obj"))
                .and(mesh.file_stem())
                .map(|s| s.to_string_lossy().to_string())
            else {
                continue;
            };
            // `<k>_<expression>`: the number orders the files, the rest names them.
            let expression = match stem.split_once('_') {
                Some((k, name)) if k.chars().all(|c| c.is_ascii_digit()) => name.to_string(),
                _ => stem.clone(),
            };
            scans.push(ScanRecord {
                identity: identity.clone(),
                expression,
                mesh,
                landmarks: landmarks.clone(),
                mm_per_unit: 1.0,
            });
        }
    }
    Ok(scans)
}
