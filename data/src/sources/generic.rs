//! A generic scan directory: OBJ or PLY meshes with sidecar landmark files
//! (`<stem>.landmarks.txt`, `<stem>.bnd` or `<stem>.lmk.txt`, each `x y z`
//! per line). Identity and expression come from a `manifest.csv`
//! (`mesh,identity,expression[,landmarks]`, paths relative to the directory)
//! or else from the file name by a pattern such as `{identity}_{expression}`.
use super::{LandmarkSource, ScanRecord, read_dir_sorted};
use crate::{error::DataError, error::Result};
use std::path::{Path, PathBuf};

/// The optional manifest in the scan directory (`mesh,identity,expression[,landmarks]`).
pub const MANIFEST: &str = "manifest.csv";
/// Landmark sidecar suffixes tried after a mesh's stem, in this order.
pub const SIDECAR_SUFFIXES: [&str; 3] = [".landmarks.txt", ".bnd", ".lmk.txt"];

/// How to name scans of a directory without a manifest.
pub struct GenericOptions {
    /// File-stem pattern with `{identity}` and `{expression}` placeholders.
    pub pattern: String,
}

impl Default for GenericOptions {
    fn default() -> Self {
        Self {
            pattern: "{identity}_{expression}".into(),
        }
    }
}

/// The scans of `dir`: the manifest's rows if there is one, else every OBJ or PLY file named
/// by `opts.pattern`, in file-name order.
pub fn discover(dir: &Path, opts: &GenericOptions) -> Result<Vec<ScanRecord>> {
    let manifest = dir.join(MANIFEST);
    if manifest.is_file() {
        return read_manifest(dir, &manifest);
    }
    let mut scans = Vec::new();
    for mesh in read_dir_sorted(dir)? {
        let is_mesh = mesh
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("obj") || e.eq_ignore_ascii_case("ply"));
        if !is_mesh {
            continue;
        }
        let stem = mesh.file_stem().unwrap().to_string_lossy().to_string();
        let (identity, expression) = match_pattern(&opts.pattern, &stem).ok_or_else(|| {
            DataError::invalid(
                &mesh,
                format!("file name does not match the pattern '{}'", opts.pattern),
            )
        })?;
        scans.push(ScanRecord {
            identity,
            expression,
            landmarks: find_sidecar(dir, &stem),
            mesh,
            mm_per_unit: 1.0,
        });
    }
    Ok(scans)
}

fn find_sidecar(dir: &Path, stem: &str) -> LandmarkSource {
    SIDECAR_SUFFIXES
        .iter()
        .map(|s| dir.join(format!("{stem}{s}")))
        .find(|p| p.is_file())
        .map(LandmarkSource::Coordinates)
        .unwrap_or_else(|| {
            LandmarkSource::Missing(format!(
                "no sidecar {stem}{{{}}} next to the mesh",
                SIDECAR_SUFFIXES.join(",")
            ))
        })
}

fn read_manifest(dir: &Path, manifest: &Path) -> Result<Vec<ScanRecord>> {
    let text = std::fs::read_to_string(manifest).map_err(|e| DataError::io(manifest, e))?;
    parse_manifest(&text, dir, manifest)
}

/// Parses the text of a `manifest.csv`: mesh and landmark paths are relative to `dir`
/// (each mesh must exist there), `manifest` names the file in errors.
pub fn parse_manifest(text: &str, dir: &Path, manifest: &Path) -> Result<Vec<ScanRecord>> {
    let mut scans = Vec::new();
    // Output directory of each scan so far, and its row: two rows may not share one.
    let mut rows: std::collections::HashMap<PathBuf, (usize, String)> = Default::default();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || (i == 0 && line.starts_with("mesh,")) {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() < 3 || f.len() > 4 {
            return Err(DataError::parse(
                manifest,
                i + 1,
                "expected mesh,identity,expression[,landmarks]",
            ));
        }
        let mesh: PathBuf = dir.join(f[0]);
        if !mesh.is_file() {
            return Err(DataError::parse(
                manifest,
                i + 1,
                format!("mesh {} does not exist", mesh.display()),
            ));
        }
        let id = crate::scan_id::ScanId::new(f[1], f[2]);
        let out_dir = id.dir(Path::new(""));
        let name = id.to_string();
        if let Some((row, other)) = rows.insert(out_dir.clone(), (i + 1, name.clone())) {
            let problem = if other == name {
                format!("scan {name} is listed twice (rows {row} and {})", i + 1)
            } else {
                format!(
                    "scans {other} (row {row}) and {name} would both be written to {}",
                    out_dir.display()
                )
            };
            return Err(DataError::parse(manifest, i + 1, problem));
        }
        let landmarks = match f.get(3) {
            Some(l) => LandmarkSource::Coordinates(dir.join(l)),
            None => find_sidecar(
                mesh.parent().unwrap_or(dir),
                &mesh.file_stem().unwrap().to_string_lossy(),
            ),
        };
        scans.push(ScanRecord {
            identity: f[1].to_string(),
            expression: f[2].to_string(),
            mesh,
            landmarks,
            mm_per_unit: 1.0,
        });
    }
    Ok(scans)
}

/// Matches `{identity}` and `{expression}` placeholders (in either order,
/// separated by literal text) against a file stem.
pub fn match_pattern(pattern: &str, stem: &str) -> Option<(String, String)> {
    let mut identity = None;
    let mut expression = None;
    let mut rest = stem;
    let mut pat = pattern;
    while !pat.is_empty() {
        if let Some(after) = pat.strip_prefix('{') {
            let (name, after) = after.split_once('}')?;
            // The placeholder runs up to the next literal text of the pattern.
            let next_lit = after.split('{').next().unwrap_or("");
            let end = if next_lit.is_empty() {
                rest.len()
            } else {
                rest.find(next_lit)?
            };
            let value = rest[..end].to_string();
            if value.is_empty() {
                return None;
            }
            match name {
                "identity" => identity = Some(value),
                "expression" => expression = Some(value),
                _ => return None,
            }
            rest = &rest[end..];
            pat = after;
        } else {
            let lit_end = pat.find('{').unwrap_or(pat.len());
            rest = rest.strip_prefix(&pat[..lit_end])?;
            pat = &pat[lit_end..];
        }
    }
    if !rest.is_empty() {
        return None;
    }
    Some((identity?, expression?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_split_identity_and_expression() {
        let p = "{identity}_{expression}";
        assert_eq!(
            match_pattern(p, "007_smile"),
            Some(("007".into(), "smile".into()))
        );
        assert_eq!(
            match_pattern("scan-{expression}-of-{identity}", "scan-grin-of-ann"),
            Some(("ann".into(), "grin".into()))
        );
        assert_eq!(match_pattern(p, "nounderscore"), None);
        assert_eq!(match_pattern("{identity}", "x"), None);
    }

    #[test]
    fn sidecars_and_missing_landmarks() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("a_smile.obj"), "v 0 0 0\n").unwrap();
        std::fs::write(dir.path().join("a_smile.bnd"), "0 0 0\n").unwrap();
        std::fs::write(dir.path().join("b_neutral.obj"), "v 0 0 0\n").unwrap();
        let scans = discover(dir.path(), &GenericOptions::default()).unwrap();
        assert_eq!(scans.len(), 2);
        assert_eq!(
            scans[0].landmarks,
            LandmarkSource::Coordinates(dir.path().join("a_smile.bnd"))
        );
        assert!(matches!(scans[1].landmarks, LandmarkSource::Missing(_)));
        std::fs::write(dir.path().join("noname.obj"), "v 0 0 0\n").unwrap();
        let err = discover(dir.path(), &GenericOptions::default()).unwrap_err();
        assert!(
            err.to_string()
                .contains("noname.obj: file name does not match")
        );
    }
}
