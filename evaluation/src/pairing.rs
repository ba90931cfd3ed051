//! Pairing reconstructions with their ground truth by scan id. Both directories use the
//! layout of the preprocessed data, `<root>/<identity>/<expression>/mesh.obj` (or
//! `mesh.ply`); the sets must match unless the caller allows scans missing on one side.
use crate::error::{Context, Result, bail};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A reconstruction and its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Pair {
    /// `<identity>/<expression>`.
    pub id: String,
    /// The reconstruction's mesh file.
    pub pred: PathBuf,
    /// The ground truth's mesh file.
    pub gt: PathBuf,
}

/// The scan meshes under `root`: `<identity>/<expression>` -> mesh file.
pub fn scan_meshes(root: &Path) -> Result<BTreeMap<String, PathBuf>> {
    if !root.is_dir() {
        bail!("{}: not a directory", root.display());
    }
    let mut out = BTreeMap::new();
    for identity in sorted_dirs(root)? {
        for expression in sorted_dirs(&identity)? {
            if let Some(mesh) = imface_data::mesh_file::find_in(&expression) {
                let name = |p: &Path| {
                    p.file_name()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .into_owned()
                };
                let id = imface_data::scan_id::ScanId::new(name(&identity), name(&expression));
                out.insert(id.to_string(), mesh);
            }
        }
    }
    Ok(out)
}

/// The directories in `dir` (symlinks to directories included), sorted.
pub fn sorted_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot list", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

/// Matches reconstructions to ground truths by scan id. Unless
/// `allow_missing`, both sets must be equal; the error lists the
/// differences.
pub fn pair_up(pred: &Path, gt: &Path, allow_missing: bool) -> Result<Vec<Pair>> {
    let p = scan_meshes(pred)?;
    let g = scan_meshes(gt)?;
    if g.is_empty() {
        bail!(
            "{}: no ground-truth meshes (expected <identity>/<expression>/mesh.obj or mesh.ply)",
            gt.display()
        );
    }
    let no_pred: Vec<&String> = g.keys().filter(|k| !p.contains_key(*k)).collect();
    let no_gt: Vec<&String> = p.keys().filter(|k| !g.contains_key(*k)).collect();
    let list = |v: &[&String]| {
        let mut s = v
            .iter()
            .take(10)
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join(", ");
        if v.len() > 10 {
            let _ = write!(s, " and {} more", v.len() - 10);
        }
        s
    };
    if !allow_missing && (!no_pred.is_empty() || !no_gt.is_empty()) {
        let mut msg = String::from("the reconstructions and the ground truth do not match");
        if !no_pred.is_empty() {
            let _ = write!(
                msg,
                "; {} scans have no reconstruction in {}: {}",
                no_pred.len(),
                pred.display(),
                list(&no_pred)
            );
        }
        if !no_gt.is_empty() {
            let _ = write!(
                msg,
                "; {} reconstructions have no ground truth in {}: {}",
                no_gt.len(),
                gt.display(),
                list(&no_gt)
            );
        }
        bail!("{msg} (--allow-missing evaluates the scans present in both)");
    }
    if !no_pred.is_empty() {
        tracing::warn!(
            "{} scans have no reconstruction: {}",
            no_pred.len(),
            list(&no_pred)
        );
    }
    let pairs: Vec<Pair> = g
        .into_iter()
        .filter_map(|(id, gt)| {
            let pred = p.get(&id)?.clone();
            Some(Pair { id, pred, gt })
        })
        .collect();
    if pairs.is_empty() {
        bail!(
            "no scan has both a reconstruction in {} and a ground truth in {}",
            pred.display(),
            gt.display()
        );
    }
    Ok(pairs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::evaluate;
    use crate::test_scans::{opts, patch};
    use glam::DVec3;
    use imface_data::io::write_mesh;

    #[test]
    fn mismatched_sets_and_bad_meshes_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mesh(&gt.join("a/neutral/mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        write_mesh(&gt.join("a/smile/mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        std::fs::create_dir_all(pred.join("a/neutral")).unwrap();
        std::fs::write(pred.join("a/neutral/mesh.obj"), "v 0 0 0\nf 1 2 3\n").unwrap();
        let e = pair_up(&pred, &gt, false).unwrap_err().to_string();
        assert!(
            e.contains("a/smile") && e.contains("no reconstruction"),
            "{e}"
        );
        let pairs = pair_up(&pred, &gt, true).unwrap();
        assert_eq!(pairs.len(), 1);
        let r = evaluate(&pairs, &opts());
        assert_eq!(r.failed.len(), 1);
        assert!(
            r.failed[0].error.contains("mesh.obj"),
            "{}",
            r.failed[0].error
        );
        assert!(r.mean.is_none());
        let e = pair_up(&dir.path().join("nope"), &gt, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope"), "{e}");
    }
}
