//! The report of an evaluation: every scan's figures, the failed scans and the means
//! ([`EvalReport`]), written as CSV (one row per scan, then the mean), a Markdown table (the
//! mean first, then the failures) and the whole report as JSON.
use crate::error::Result;
use crate::protocol::{EvalOptions, ScanResult};
use imface_data::io::atomic;
use imface_geometry::metrics::{Metrics, mean_metrics};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// The report as CSV, one row per scan and the mean, in the output directory.
pub const CSV: &str = "metrics.csv";
/// The report as a Markdown table.
pub const MARKDOWN: &str = "metrics.md";
/// The whole [`EvalReport`] as JSON.
pub const JSON: &str = "metrics.json";

/// A scan that could not be evaluated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FailedScan {
    /// `<identity>/<expression>`.
    pub id: String,
    /// Why, with its cause chain.
    pub error: String,
}

/// The evaluation of a set of scans (`metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// The settings it ran with.
    pub options: EvalOptions,
    /// Whether the reconstructions were aligned by ICP first.
    pub icp: bool,
    /// Mean over the scans that succeeded.
    pub mean: Option<Metrics>,
    /// Mean of the scans' `openings_excluded`.
    pub mean_openings_excluded: Option<Metrics>,
    /// Mean of the scans' `within_scan`.
    pub mean_within_scan: Option<Metrics>,
    /// Mean of the scans' `normal_error_deg`.
    pub mean_normal_error_deg: Option<f64>,
    /// Mean of the scans' `robust.metrics`.
    pub mean_robust: Option<Metrics>,
    /// Mean of the scans' `robust.within_scan`.
    pub mean_robust_within_scan: Option<Metrics>,
    /// Every scan evaluated, in input order.
    pub scans: Vec<ScanResult>,
    /// The scans that failed.
    pub failed: Vec<FailedScan>,
}

impl EvalReport {
    /// The report of `scans` evaluated with `options` (and of those `failed`), with the means
    /// over the scans.
    pub(crate) fn of(
        options: EvalOptions,
        scans: Vec<ScanResult>,
        failed: Vec<FailedScan>,
    ) -> Self {
        let all: Vec<Metrics> = scans.iter().map(|s| s.metrics).collect();
        let excluded: Vec<Metrics> = scans.iter().map(|s| s.openings_excluded).collect();
        let within: Vec<Metrics> = scans.iter().map(|s| s.within_scan).collect();
        let angles = scans.iter().map(|s| s.normal_error_deg);
        let robust: Vec<Metrics> = scans.iter().map(|s| s.robust.metrics).collect();
        let robust_within: Vec<Metrics> = scans.iter().map(|s| s.robust.within_scan).collect();
        EvalReport {
            options,
            icp: options.icp.is_some(),
            mean: mean_metrics(&all),
            mean_openings_excluded: mean_metrics(&excluded),
            mean_within_scan: mean_metrics(&within),
            mean_normal_error_deg: (!scans.is_empty())
                .then(|| angles.sum::<f64>() / scans.len() as f64),
            mean_robust: mean_metrics(&robust),
            mean_robust_within_scan: mean_metrics(&robust_within),
            scans,
            failed,
        }
    }
}

/// One row of the report: a scan's or the mean's three measures and normal error.
struct Row<'a> {
    id: String,
    all: &'a Metrics,
    openings_excluded: &'a Metrics,
    within_scan: &'a Metrics,
    normal_error_deg: f64,
    robust: &'a Metrics,
    robust_within_scan: &'a Metrics,
    icp_iterations: String,
}

/// The mean's row (when any scan succeeded), then one row per scan.
fn rows(r: &EvalReport) -> (Option<Row<'_>>, Vec<Row<'_>>) {
    let mean = match (
        &r.mean,
        &r.mean_openings_excluded,
        &r.mean_within_scan,
        r.mean_normal_error_deg,
        (&r.mean_robust, &r.mean_robust_within_scan),
    ) {
        (Some(m), Some(x), Some(w), Some(a), (Some(rm), Some(rw))) => Some(Row {
            id: "mean".into(),
            all: m,
            openings_excluded: x,
            within_scan: w,
            normal_error_deg: a,
            robust: rm,
            robust_within_scan: rw,
            icp_iterations: String::new(),
        }),
        _ => None,
    };
    let scans = r
        .scans
        .iter()
        .map(|x| Row {
            id: x.id.clone(),
            all: &x.metrics,
            openings_excluded: &x.openings_excluded,
            within_scan: &x.within_scan,
            normal_error_deg: x.normal_error_deg,
            robust: &x.robust.metrics,
            robust_within_scan: &x.robust.within_scan,
            icp_iterations: x.icp_iterations.to_string(),
        })
        .collect();
    (mean, scans)
}

/// The report as CSV: one row per scan, then `mean`.
pub fn to_csv(r: &EvalReport) -> String {
    let mut s = String::from(
        "id,chamfer_mm,gt_to_rec_mm,rec_to_gt_mm,precision,recall,fscore,icp_iterations,\
         chamfer_openings_excluded_mm,rec_to_gt_openings_excluded_mm,fscore_openings_excluded,\
         chamfer_within_scan_mm,rec_to_gt_within_scan_mm,fscore_within_scan,normal_error_deg,\
         chamfer_robust_mm,fscore_robust,chamfer_robust_within_scan_mm,fscore_robust_within_scan\n",
    );
    let row = |s: &mut String, r: &Row| {
        let (m, x, w) = (r.all, r.openings_excluded, r.within_scan);
        let _ = writeln!(
            s,
            "{},{:.6},{:.6},{:.6},{:.4},{:.4},{:.4},{},{:.6},{:.6},{:.4},{:.6},{:.6},{:.4},{:.4},{:.6},{:.4},{:.6},{:.4}",
            r.id,
            m.chamfer_mm,
            m.gt_to_rec_mm,
            m.rec_to_gt_mm,
            m.precision,
            m.recall,
            m.fscore,
            r.icp_iterations,
            x.chamfer_mm,
            x.rec_to_gt_mm,
            x.fscore,
            w.chamfer_mm,
            w.rec_to_gt_mm,
            w.fscore,
            r.normal_error_deg,
            r.robust.chamfer_mm,
            r.robust.fscore,
            r.robust_within_scan.chamfer_mm,
            r.robust_within_scan.fscore
        );
    };
    let (mean, scans) = rows(r);
    for x in &scans {
        row(&mut s, x);
    }
    if let Some(m) = &mean {
        row(&mut s, m);
    }
    s
}

/// The report as a Markdown table (mean first), then the failures.
pub fn to_markdown(r: &EvalReport) -> String {
    let mut s = format!(
        "Chamfer distance and F-score at {} mm, {} points per mesh, {}.\n\n",
        r.options.threshold_mm,
        r.options.points,
        if r.icp {
            "after rigid ICP"
        } else {
            "without ICP"
        }
    );
    s.push_str(
        "\"Openings excluded\" leaves out the reconstruction's samples over the scan's openings \
         (closest point on the rim of a hole; past the outline still counts), and so does the \
         normal error, the mean angle between the normals of nearest samples; \"within the \
         scan\" leaves out those past the scan's outline too. \"Robust\" aligns the \
         reconstruction on the matches it shares with the scan instead (closest point inside \
         the scan, outliers past three median distances trimmed), so that surface where the \
         scan has none cannot pull the face off it; quote the robust figure within the scan \
         for scans that cover less than the crop sphere.\n\n",
    );
    s.push_str("| scan | Chamfer (mm) | gt->rec (mm) | rec->gt (mm) | precision (%) | recall (%) | F-score (%) | Chamfer, openings excluded (mm) | F-score, openings excluded (%) | Chamfer, within the scan (mm) | F-score, within the scan (%) | normal error (deg) | Chamfer, robust (mm) | F-score, robust (%) | Chamfer, robust within the scan (mm) | F-score, robust within the scan (%) |\n");
    s.push_str(
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let row = |s: &mut String, id: &str, r: &Row| {
        let (m, x, w) = (r.all, r.openings_excluded, r.within_scan);
        let _ = writeln!(
            s,
            "| {id} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {:.2} | {:.3} | {:.2} | {:.3} | {:.2} | {:.2} | {:.3} | {:.2} | {:.3} | {:.2} |",
            m.chamfer_mm,
            m.gt_to_rec_mm,
            m.rec_to_gt_mm,
            m.precision,
            m.recall,
            m.fscore,
            x.chamfer_mm,
            x.fscore,
            w.chamfer_mm,
            w.fscore,
            r.normal_error_deg,
            r.robust.chamfer_mm,
            r.robust.fscore,
            r.robust_within_scan.chamfer_mm,
            r.robust_within_scan.fscore
        );
    };
    let (mean, scans) = rows(r);
    if let Some(m) = &mean {
        row(&mut s, &format!("**mean of {}**", r.scans.len()), m);
    }
    for x in &scans {
        row(&mut s, &x.id, x);
    }
    if !r.failed.is_empty() {
        let _ = writeln!(s, "\n{} scans failed:\n", r.failed.len());
        for f in &r.failed {
            let _ = writeln!(s, "- {}: {}", f.id, f.error);
        }
    }
    s
}

/// Writes `metrics.csv`, `metrics.md` and `metrics.json` into `dir`,
/// atomically.
pub fn write_report(dir: &Path, r: &EvalReport) -> Result<()> {
    atomic::write_bytes(&dir.join(CSV), to_csv(r).as_bytes())?;
    atomic::write_bytes(&dir.join(MARKDOWN), to_markdown(r).as_bytes())?;
    atomic::write_json(&dir.join(JSON), r)?;
    Ok(())
}
