//! The preprocessed-data directory that [`super::run`] writes, and its one reader, used by
//! training, fitting and the baseline alike:
//!
//! - `<dir>/summary.json`: the run's [`RunSummary`] (every scan, its status, the settings);
//! - `<dir>/<identity>/<expression>/` (a [`ScanId::dir`]) per scan: `surface.npy` (float32
//!   `(N, 6)`: x y z nx ny nz, s = 0), `free.npy` (float32 `(M, 7)`: x y z sdf gx gy gz),
//!   `mesh.obj` (the pseudo-watertight mesh), `landmarks.txt` (the five landmarks),
//!   `landmarks_all.txt`, `transform.json` (raw mm to normalised) and `scan.json` (its
//!   summary, written last: its presence marks the scan finished).
use super::config::PreprocessConfig;
use super::scan::{StageCounts, StageSeconds};
use crate::io::npy::{Array2, read_samples};
use crate::job::JobRecord;
use crate::{error::DataError, error::Result, landmarks::Landmarks, scan_id::ScanId};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Surface samples of a scan (x y z nx ny nz rows).
pub const SURFACE: &str = "surface.npy";
/// Free-space samples of a scan (x y z sdf gx gy gz rows).
pub const FREE: &str = "free.npy";
/// The five landmarks, normalised.
pub const LANDMARKS: &str = "landmarks.txt";
/// Every landmark the scan came with (5 or 68), normalised.
pub const LANDMARKS_ALL: &str = "landmarks_all.txt";
/// The similarity from raw mm to the normalised frame.
pub const TRANSFORM: &str = "transform.json";
/// Columns of `surface.npy` (x y z nx ny nz).
pub const SURFACE_COLUMNS: usize = 6;
/// Columns of `free.npy`.
pub const FREE_COLUMNS: usize = 7;

/// A scan's [`ScanSummary`], written last in its directory: it marks the scan finished.
pub const SCAN_DONE: &str = "scan.json";
/// The run's [`RunSummary`], at the top of the output directory.
pub const SUMMARY: &str = "summary.json";

use crate::job::Status;

/// One scan's record (`scan.json`): where it came from, how it ended, and what each stage did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanSummary {
    /// The scan's name, `<identity>/<expression>`.
    pub id: String,
    /// The person.
    pub identity: String,
    /// The expression.
    pub expression: String,
    /// The raw mesh file it was made from.
    pub source: PathBuf,
    /// Whether it finished or failed.
    pub status: Status,
    /// Why it failed, when it did.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub error: Option<String>,
    /// True when this run found the scan finished and left it alone.
    #[serde(default)]
    pub skipped: bool,
    /// Settings fingerprint; a finished scan is redone when it changes.
    pub config_hash: String,
    /// Mesh size after each stage.
    pub counts: StageCounts,
    /// Rounds of hidden-surface removal.
    pub hidden_iterations: usize,
    /// Rows written to `surface.npy`.
    pub surface_samples: usize,
    /// Rows written to `free.npy`.
    pub free_samples: usize,
    /// Wall time of the whole scan.
    pub seconds: f64,
    /// Wall time per stage.
    pub stage_seconds: StageSeconds,
}

/// The run's record (`summary.json`): the totals, the settings and every scan.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunSummary {
    /// Scans finished, by this run or an earlier one.
    pub scans_ok: usize,
    /// Scans that failed (each with its error in `scans`).
    pub scans_failed: usize,
    /// Of the finished scans, those an earlier run finished.
    pub scans_skipped: usize,
    /// Wall time of the run.
    pub seconds: f64,
    /// The settings every scan was made with.
    pub config: PreprocessConfig,
    /// Every scan's record, in input order.
    pub scans: Vec<ScanSummary>,
}

impl JobRecord for ScanSummary {
    fn status(&self) -> Status {
        self.status
    }
    fn fingerprint(&self) -> &str {
        &self.config_hash
    }
    fn skipped(&self) -> bool {
        self.skipped
    }
    fn set_skipped(&mut self) {
        self.skipped = true;
    }
}

impl ScanSummary {
    /// This scan's directory under the preprocessed-data directory `root`.
    pub fn dir(&self, root: &Path) -> PathBuf {
        ScanId::new(&self.identity, &self.expression).dir(root)
    }
}

/// One preprocessed scan, as read back.
#[derive(Debug, Clone)]
pub struct ScanSamples {
    /// `(N, 6)`, N > 0.
    pub surface: Array2,
    /// `(M, 7)`.
    pub free: Array2,
    /// The five landmarks, normalised; None when the directory has none.
    pub landmarks: Option<[[f32; 3]; 5]>,
    /// The scan's directory.
    pub dir: PathBuf,
}

/// The summary of the preprocessed-data directory `dir`.
pub fn read_summary(dir: &Path) -> Result<RunSummary> {
    let path = dir.join(SUMMARY);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            DataError::invalid(
                &path,
                "missing: is the directory an `imface preprocess` output?",
            )
        } else {
            DataError::io(&path, e)
        }
    })?;
    serde_json::from_str(&text)
        .map_err(|e| DataError::invalid(&path, format!("not a preprocessing summary: {e}")))
}

/// Whether `dir` is one preprocessed scan's directory.
pub fn is_scan_dir(dir: &Path) -> bool {
    dir.join(SURFACE).is_file()
}

/// The five landmarks of a `landmarks.txt` (5 or 68 lines), as f32.
pub fn read_five_landmarks(path: &Path) -> Result<[[f32; 3]; 5]> {
    let five = Landmarks::read_coordinates(path)?.five(path)?;
    Ok(five.map(|p| [p.x as f32, p.y as f32, p.z as f32]))
}

/// The samples and landmarks of the scan directory `dir`, their shapes checked.
pub fn read_scan(dir: &Path) -> Result<ScanSamples> {
    let surface = read_samples(&dir.join(SURFACE))?;
    let free = read_samples(&dir.join(FREE))?;
    let shape = |a: &Array2| format!("({}, {})", a.rows, a.cols);
    if surface.cols != SURFACE_COLUMNS || surface.rows == 0 {
        return Err(DataError::invalid(
            dir.join(SURFACE),
            format!("shape {} is not (N > 0, 6)", shape(&surface)),
        ));
    }
    if free.cols != FREE_COLUMNS {
        return Err(DataError::invalid(
            dir.join(FREE),
            format!("shape {} is not (M, 7)", shape(&free)),
        ));
    }
    let lm = dir.join(LANDMARKS);
    let landmarks = if lm.is_file() {
        Some(read_five_landmarks(&lm)?)
    } else {
        None
    };
    Ok(ScanSamples {
        surface,
        free,
        landmarks,
        dir: dir.to_path_buf(),
    })
}

/// The id of a scan directory `<...>/<identity>/<expression>` from its last two components.
pub fn scan_id_of_dir(dir: &Path) -> ScanId {
    let name = |p: Option<&Path>| {
        p.and_then(Path::file_name)
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    ScanId::new(name(dir.parent()), name(Some(dir)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::npy::write_npy;

    #[test]
    fn a_scan_directory_reads_back_and_bad_shapes_name_the_file() {
        let dir =
            std::env::temp_dir().join(format!("imface-layout-{}/007/smile", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_npy(&dir.join(SURFACE), &Array2::new(2, 6, vec![0.5; 12])).unwrap();
        write_npy(&dir.join(FREE), &Array2::new(1, 7, vec![0.25; 7])).unwrap();
        let scan = read_scan(&dir).unwrap();
        assert_eq!((scan.surface.rows, scan.free.rows), (2, 1));
        assert!(scan.landmarks.is_none());
        assert!(is_scan_dir(&dir));
        assert_eq!(scan_id_of_dir(&dir), ScanId::new("007", "smile"));
        write_npy(&dir.join(FREE), &Array2::new(1, 6, vec![0.25; 6])).unwrap();
        let err = read_scan(&dir).unwrap_err().to_string();
        assert!(err.contains("free.npy") && err.contains("(1, 6)"), "{err}");
        let root = dir.parent().unwrap().parent().unwrap();
        let err = read_summary(root).unwrap_err().to_string();
        assert!(
            err.contains("summary.json") && err.contains("imface preprocess"),
            "{err}"
        );
        std::fs::remove_dir_all(root).ok();
    }
}
