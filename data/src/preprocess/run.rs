//! Preprocessing many scans: in parallel over scans (rayon), with a progress
//! bar, skipping scans already finished with the same settings, writing
//! every file atomically, and reporting each failure with its file and
//! reason while the other scans still finish.
//!
//! Output, per scan, in `<out>/<identity>/<expression>/`:
//! - `surface.npy`: float32 `(N, 6)`, columns x y z nx ny nz (s = 0);
//! - `free.npy`: float32 `(M, 7)`, columns x y z sdf gx gy gz;
//! - `mesh.obj`: the pseudo-watertight mesh, normalised units;
//! - `landmarks.txt`: the five landmarks, normalised (`x y z` lines);
//! - `landmarks_all.txt`: all 5 or 68 landmarks, normalised;
//! - `transform.json`: raw (mm) to normalised, x' = s R x + t;
//! - `scan.json`: this scan's summary, written last: its presence marks the
//!   scan finished.
//!
//! and `<out>/summary.json` over all scans.
use super::config::PreprocessConfig;
use super::scan::{StageCounts, StageSeconds, preprocess_scan};
use crate::io::{atomic, npy::write_npy, obj::write_obj};
use crate::sources::ScanRecord;
use crate::{DataError, error::Result};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub const SCAN_DONE: &str = "scan.json";
pub const SUMMARY: &str = "summary.json";

#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Worker threads (all cores when `None`).
    pub jobs: Option<usize>,
    /// Redo finished scans.
    pub force: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Ok,
    Failed,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanSummary {
    pub id: String,
    pub identity: String,
    pub expression: String,
    pub source: PathBuf,
    pub status: Status,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub error: Option<String>,
    /// True when this run found the scan finished and left it alone.
    #[serde(default)]
    pub skipped: bool,
    /// Settings fingerprint; a finished scan is redone when it changes.
    pub config_hash: String,
    pub counts: StageCounts,
    pub hidden_iterations: usize,
    pub surface_samples: usize,
    pub free_samples: usize,
    pub seconds: f64,
    pub stage_seconds: StageSeconds,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunSummary {
    pub scans_ok: usize,
    pub scans_failed: usize,
    pub scans_skipped: usize,
    pub seconds: f64,
    pub config: PreprocessConfig,
    pub scans: Vec<ScanSummary>,
}

/// The expression name of a person's neutral scan (its ExpNet is bypassed, E(p) = p, and its
/// landmarks are the person's neutral landmarks).
pub const NEUTRAL: &str = "neutral";

/// Directory of a scan's outputs.
pub fn scan_dir(out: &Path, record: &ScanRecord) -> PathBuf {
    scan_dir_of(out, &record.identity, &record.expression)
}

/// Directory of the outputs of scan `identity`/`expression` under `out`: the one place
/// that turns names into directories, for the writer and every reader alike (a name such
/// as `john doe` lives in `john_doe/`).
pub fn scan_dir_of(out: &Path, identity: &str, expression: &str) -> PathBuf {
    out.join(path_component(identity))
        .join(path_component(expression))
}

/// Directory of scan `name` (`identity/expression`, or one name) under `out`, with the
/// same sanitising as [`scan_dir_of`], for outputs keyed by scan name (fits, meshes).
pub fn scan_name_dir(out: &Path, name: &str) -> PathBuf {
    match name.split_once('/') {
        Some((identity, expression)) => scan_dir_of(out, identity, expression),
        None => out.join(path_component(name)),
    }
}

impl ScanSummary {
    /// This scan's directory under the preprocessed-data directory `root`.
    pub fn dir(&self, root: &Path) -> PathBuf {
        scan_dir_of(root, &self.identity, &self.expression)
    }
}

/// Refuses scan lists that would overwrite each other's outputs: a scan named twice, two
/// names that become the same directory (`a b` and `a_b`), and names that cannot be a
/// scan name (empty, or with the `/` that separates identity from expression).
pub fn check_scan_names(records: &[ScanRecord]) -> Result<()> {
    let mut seen: std::collections::HashMap<PathBuf, &ScanRecord> = Default::default();
    for r in records {
        for (what, name) in [("identity", &r.identity), ("expression", &r.expression)] {
            if name.is_empty() || name.contains('/') || name.chars().any(char::is_control) {
                return Err(DataError::invalid(
                    &r.mesh,
                    format!("{what} name {name:?} is empty or has a '/' or control character"),
                ));
            }
        }
        let dir = scan_dir_of(Path::new(""), &r.identity, &r.expression);
        if let Some(first) = seen.insert(dir.clone(), r) {
            let problem = if first.identity == r.identity && first.expression == r.expression {
                format!("scan {} is listed twice", r.id())
            } else {
                format!(
                    "scans {} and {} would both be written to {}",
                    first.id(),
                    r.id(),
                    dir.display()
                )
            };
            return Err(DataError::invalid(
                &r.mesh,
                format!(
                    "{problem} (from {} and {}); rename one",
                    first.mesh.display(),
                    r.mesh.display()
                ),
            ));
        }
    }
    Ok(())
}

/// A name safe as one path component.
fn path_component(s: &str) -> String {
    let c: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    if c.is_empty() || c.chars().all(|c| c == '.') {
        format!("_{c}")
    } else {
        c
    }
}

pub fn config_hash(cfg: &PreprocessConfig) -> String {
    crate::fingerprint::hex(serde_json::to_string(cfg).unwrap_or_default().as_bytes())
}

/// The sample seed of a scan: the configured seed mixed with its name.
pub fn scan_seed(cfg: &PreprocessConfig, record: &ScanRecord) -> u64 {
    cfg.samples.seed ^ crate::fingerprint::fnv1a(record.id().as_bytes())
}

fn finished(dir: &Path, hash: &str) -> Option<ScanSummary> {
    let text = std::fs::read_to_string(dir.join(SCAN_DONE)).ok()?;
    let s: ScanSummary = serde_json::from_str(&text).ok()?;
    (s.status == Status::Ok && s.config_hash == hash).then_some(s)
}

fn process(
    record: &ScanRecord,
    out: &Path,
    cfg: &PreprocessConfig,
    hash: &str,
) -> Result<ScanSummary> {
    let start = Instant::now();
    let t = Instant::now();
    let (mesh, landmarks) = record.load()?;
    let load = t.elapsed().as_secs_f64();
    let mut r = preprocess_scan(mesh, &landmarks, cfg, scan_seed(cfg, record), &record.mesh)?;
    r.seconds.load = load;
    let t = Instant::now();
    let dir = scan_dir(out, record);
    atomic::remove_stale_temporaries(&dir)?;
    // A stale marker must not outlive a partial rewrite.
    let marker = dir.join(SCAN_DONE);
    if marker.exists() {
        std::fs::remove_file(&marker).map_err(|e| DataError::io(&marker, e))?;
    }
    write_npy(&dir.join("surface.npy"), &r.surface)?;
    write_npy(&dir.join("free.npy"), &r.free)?;
    write_obj(&dir.join("mesh.obj"), &r.mesh)?;
    crate::Landmarks(r.landmarks5.to_vec()).write(&dir.join("landmarks.txt"))?;
    r.landmarks.write(&dir.join("landmarks_all.txt"))?;
    atomic::write_json(&dir.join("transform.json"), &r.transform)?;
    r.seconds.write = t.elapsed().as_secs_f64();
    let summary = ScanSummary {
        id: record.id(),
        identity: record.identity.clone(),
        expression: record.expression.clone(),
        source: record.mesh.clone(),
        status: Status::Ok,
        error: None,
        skipped: false,
        config_hash: hash.to_string(),
        counts: r.counts,
        hidden_iterations: r.hidden.iterations,
        surface_samples: r.surface.rows,
        free_samples: r.free.rows,
        seconds: start.elapsed().as_secs_f64(),
        stage_seconds: r.seconds,
    };
    atomic::write_json(&marker, &summary)?;
    Ok(summary)
}

/// Preprocesses `records` into `out` and writes `<out>/summary.json`.
/// Individual failures are recorded, not returned: check `scans_failed`.
pub fn run(
    records: &[ScanRecord],
    out: &Path,
    cfg: &PreprocessConfig,
    opts: &RunOptions,
) -> Result<RunSummary> {
    check_scan_names(records)?;
    std::fs::create_dir_all(out).map_err(|e| DataError::io(out, e))?;
    atomic::remove_stale_temporaries(out)?;
    let start = Instant::now();
    let hash = config_hash(cfg);
    let bar = ProgressBar::new(records.len() as u64).with_style(
        ProgressStyle::with_template(
            "preprocess {bar:30} {pos}/{len} scans {elapsed}/{duration} {msg}",
        )
        .expect("valid template"),
    );
    let work = || {
        records
            .par_iter()
            .map(|record| {
                let dir = scan_dir(out, record);
                let summary = match finished(&dir, &hash).filter(|_| !opts.force) {
                    Some(mut done) => {
                        done.skipped = true;
                        done
                    }
                    None => process(record, out, cfg, &hash).unwrap_or_else(|e| {
                        tracing::warn!(scan = %record.id(), "failed: {e}");
                        bar.println(format!("failed {}: {e}", record.id()));
                        failed(record, &hash, e.to_string())
                    }),
                };
                bar.inc(1);
                summary
            })
            .collect::<Vec<_>>()
    };
    let scans = match opts.jobs {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build()
            .map_err(|e| DataError::invalid(out, format!("cannot start {n} threads: {e}")))?
            .install(work),
        None => work(),
    };
    bar.finish_and_clear();
    let summary = RunSummary {
        scans_ok: scans.iter().filter(|s| s.status == Status::Ok).count(),
        scans_failed: scans.iter().filter(|s| s.status == Status::Failed).count(),
        scans_skipped: scans.iter().filter(|s| s.skipped).count(),
        seconds: start.elapsed().as_secs_f64(),
        config: cfg.clone(),
        scans,
    };
    atomic::write_json(&out.join(SUMMARY), &summary)?;
    tracing::info!(
        ok = summary.scans_ok,
        failed = summary.scans_failed,
        skipped = summary.scans_skipped,
        seconds = summary.seconds,
        "preprocessed"
    );
    Ok(summary)
}

fn failed(record: &ScanRecord, hash: &str, error: String) -> ScanSummary {
    ScanSummary {
        id: record.id(),
        identity: record.identity.clone(),
        expression: record.expression.clone(),
        source: record.mesh.clone(),
        status: Status::Failed,
        error: Some(error),
        skipped: false,
        config_hash: hash.to_string(),
        counts: StageCounts::default(),
        hidden_iterations: 0,
        surface_samples: 0,
        free_samples: 0,
        seconds: 0.0,
        stage_seconds: StageSeconds::default(),
    }
}
