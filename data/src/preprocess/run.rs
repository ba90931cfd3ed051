//! Preprocessing many scans: in parallel over scans (rayon), with a progress
//! bar, skipping scans already finished with the same settings, writing
//! every file atomically, and reporting each failure with its file and
//! reason while the other scans still finish.
//!
//! Output: the layout of [`super::layout`].
use super::config::PreprocessConfig;
use super::layout;
use super::scan::{StageCounts, StageSeconds, preprocess_scan};
use crate::io::{atomic, npy::write_npy, obj::write_obj};
use crate::job::{Counts, finished};
use crate::sources::ScanRecord;
use crate::{error::DataError, error::Result};
use imface_geometry::registration::align::Similarity;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How a preprocessing run goes about its scans.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Worker threads (all cores when `None`).
    pub jobs: Option<usize>,
    /// Redo finished scans.
    pub force: bool,
}

use super::layout::{RunSummary, SCAN_DONE, SUMMARY, ScanSummary};
use crate::job::Status;

/// Directory of a scan's outputs.
pub fn scan_dir(out: &Path, record: &ScanRecord) -> PathBuf {
    record.scan_id().dir(out)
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
        let dir = r.scan_id().dir(Path::new(""));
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

/// The settings fingerprint (FNV-1a of the config's JSON, 16 hex digits).
pub fn config_hash(cfg: &PreprocessConfig) -> String {
    crate::fingerprint::hex(serde_json::to_string(cfg).unwrap_or_default().as_bytes())
}

/// The sample seed of a scan: the configured seed mixed with its name.
pub fn scan_seed(cfg: &PreprocessConfig, record: &ScanRecord) -> u64 {
    cfg.samples.seed ^ crate::fingerprint::fnv1a(record.id().as_bytes())
}

fn process(
    record: &ScanRecord,
    out: &Path,
    cfg: &PreprocessConfig,
    hash: &str,
) -> Result<ScanSummary> {
    let start = Instant::now();
    let t = Instant::now();
    let (mut mesh, mut landmarks) = record.load()?;
    let load = t.elapsed().as_secs_f64();
    // A scan in other units is brought to mm first; its transform then starts from its own
    // units, so that the normalised frame maps back onto the scan as it was given.
    let to_mm = Similarity {
        scale: record.mm_per_unit,
        ..Similarity::IDENTITY
    };
    if record.mm_per_unit != 1.0 {
        mesh.map_vertices(|v| to_mm.apply(v));
        landmarks.0.iter_mut().for_each(|p| *p = to_mm.apply(*p));
    }
    let mut r = preprocess_scan(mesh, &landmarks, cfg, scan_seed(cfg, record), &record.mesh)?;
    r.transform = to_mm.then(&r.transform);
    r.seconds.load = load;
    let t = Instant::now();
    let dir = scan_dir(out, record);
    atomic::remove_stale_temporaries(&dir)?;
    // A stale marker must not outlive a partial rewrite.
    let marker = dir.join(SCAN_DONE);
    if marker.exists() {
        std::fs::remove_file(&marker).map_err(|e| DataError::io(&marker, e))?;
    }
    write_npy(&dir.join(layout::SURFACE), &r.surface)?;
    write_npy(&dir.join(layout::FREE), &r.free)?;
    write_obj(&crate::mesh_file::in_dir(&dir), &r.mesh)?;
    crate::landmarks::Landmarks(r.landmarks5.to_vec()).write(&dir.join(layout::LANDMARKS))?;
    r.landmarks.write(&dir.join(layout::LANDMARKS_ALL))?;
    atomic::write_json(&dir.join(layout::TRANSFORM), &r.transform)?;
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
                let done = finished(&dir.join(SCAN_DONE), &hash).filter(|_| !opts.force);
                let summary = match done {
                    Some(done) => done,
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
    let counts = Counts::of(&scans);
    let summary = RunSummary {
        scans_ok: counts.ok,
        scans_failed: counts.failed,
        scans_skipped: counts.skipped,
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
