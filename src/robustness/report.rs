//! The suite's table: per variant and fit, the means of the evaluation's figures, the change of
//! the robust figure within the scan from the full-crop scans', the completion and the shell.
use super::FITS;
use super::measure::ScanExtras;
use imface_data::foreign::Variant;
use imface_eval::report::EvalReport;
use imface_geometry::metrics::Metrics;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// One fit of one variant, its means over the scans.
#[derive(Debug, Clone, Serialize)]
pub struct FitRow {
    /// `codes` or `default`.
    pub fit: String,
    /// Scans measured.
    pub scans: usize,
    /// Scans that failed to be evaluated.
    pub failed: usize,
    /// The authors' protocol (ICP of every sample), all samples.
    pub authors: Option<Metrics>,
    /// The authors' alignment, within the scan.
    pub authors_within_scan: Option<Metrics>,
    /// The robust alignment, all samples.
    pub robust: Option<Metrics>,
    /// The robust alignment, within the scan.
    pub robust_within_scan: Option<Metrics>,
    /// Per scan, the robust Chamfer within the scan (mm) and F-score.
    pub robust_within_by_scan: BTreeMap<String, (f64, f64)>,
    /// Mean completion error (mm) over the scans that lack part of the true face.
    pub completion_mm: Option<f64>,
    /// Mean share of the fitted surface that is shell (%).
    pub shell_percent: f64,
    /// The farthest shell point over the scans (mm).
    pub shell_max_mm: f64,
    /// Change of the mean robust Chamfer within the scan from the full-crop scans' (%).
    pub change_percent: Option<f64>,
    /// The largest per-scan change of it (%).
    pub worst_change_percent: Option<f64>,
    /// Change of the mean robust F-score within the scan from the full-crop scans' (points).
    pub fscore_change: Option<f64>,
    /// The largest per-scan drop of it (points).
    pub worst_fscore_drop: Option<f64>,
}

/// One variant's fits.
#[derive(Debug, Clone, Serialize)]
pub struct VariantRow {
    /// The variant's name.
    pub variant: String,
    /// The variant itself.
    pub settings: Variant,
    /// Its fits, in the order of [`FITS`].
    pub fits: Vec<FitRow>,
}

impl VariantRow {
    /// The row of `variant` from its fits' reports and extras (in the order of [`FITS`]).
    pub fn of(variant: &Variant, reports: &[(EvalReport, Vec<ScanExtras>)]) -> Self {
        let fits = reports
            .iter()
            .zip(FITS)
            .map(|((r, extras), (fit, _))| {
                let completions: Vec<f64> = extras.iter().filter_map(|e| e.completion_mm).collect();
                FitRow {
                    fit: fit.to_string(),
                    scans: r.scans.len(),
                    failed: r.failed.len(),
                    authors: r.mean,
                    authors_within_scan: r.mean_within_scan,
                    robust: r.mean_robust,
                    robust_within_scan: r.mean_robust_within_scan,
                    robust_within_by_scan: r
                        .scans
                        .iter()
                        .map(|s| {
                            let w = s.robust.within_scan;
                            (s.id.clone(), (w.chamfer_mm, w.fscore))
                        })
                        .collect(),
                    completion_mm: (!completions.is_empty())
                        .then(|| completions.iter().sum::<f64>() / completions.len() as f64),
                    shell_percent: extras.iter().map(|e| e.shell_percent).sum::<f64>()
                        / extras.len().max(1) as f64,
                    shell_max_mm: extras.iter().map(|e| e.shell_max_mm).fold(0.0, f64::max),
                    change_percent: None,
                    worst_change_percent: None,
                    fscore_change: None,
                    worst_fscore_drop: None,
                }
            })
            .collect();
        Self {
            variant: variant.name(),
            settings: variant.clone(),
            fits,
        }
    }
}

/// Fills each row's changes from the `full` variant's row of the same fit, scan by scan.
pub fn with_full_crop_changes(rows: &mut [VariantRow]) {
    let Some(full) = rows
        .iter()
        .find(|r| r.variant == Variant::Full.name())
        .cloned()
    else {
        return;
    };
    for row in rows.iter_mut() {
        for (fit, base) in row.fits.iter_mut().zip(&full.fits) {
            if let (Some(w), Some(b)) = (fit.robust_within_scan, base.robust_within_scan) {
                fit.change_percent = Some(100.0 * (w.chamfer_mm / b.chamfer_mm - 1.0));
                fit.fscore_change = Some(w.fscore - b.fscore);
            }
            let pairs: Vec<((f64, f64), (f64, f64))> = fit
                .robust_within_by_scan
                .iter()
                .filter_map(|(id, v)| base.robust_within_by_scan.get(id).map(|b| (*v, *b)))
                .collect();
            if !pairs.is_empty() {
                fit.worst_change_percent = pairs
                    .iter()
                    .map(|((c, _), (bc, _))| 100.0 * (c / bc - 1.0))
                    .reduce(f64::max);
                fit.worst_fscore_drop = pairs
                    .iter()
                    .map(|((_, f), (_, bf))| bf - f)
                    .reduce(f64::max);
            }
        }
    }
}

/// A metric cell: Chamfer / F-score.
fn cell(m: Option<Metrics>) -> String {
    m.map_or("-".into(), |m| {
        format!("{:.3} / {:.2}", m.chamfer_mm, m.fscore)
    })
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:+.digits$}"))
}

/// One line of progress for a finished variant.
pub fn line(r: &VariantRow) -> String {
    let mut s = format!("robustness {}:", r.variant);
    for f in &r.fits {
        let _ = write!(
            s,
            " {} robust within {} (authors' {}), completion {}, shell {:.2} %;",
            f.fit,
            cell(f.robust_within_scan),
            cell(f.authors),
            f.completion_mm.map_or("-".into(), |c| format!("{c:.2} mm")),
            f.shell_percent
        );
    }
    s
}

/// The table as Markdown.
pub fn markdown(rows: &[VariantRow]) -> String {
    let mut s = String::from(
        "Chamfer (mm) / F-score@1mm (%) means per variant. \"Authors\": rigid ICP of every \
         sample, all samples (the paper's protocol). \"Robust\": ICP on the samples over the \
         scan's surface, outliers trimmed, then all samples / within the scan. \"Change\": the \
         robust figure within the scan against the same scans at the full crop (mean; worst \
         scan in brackets), Chamfer in %, F-score in points. \"Completion\": mean distance \
         from the true face where the variant has no data to the fitted surface. \"Shell\": \
         share of the fitted surface more than 10 mm from both the scan and the codes-only \
         fit, and its farthest point.\n\n\
         | variant | fit | scans | authors | robust | robust, within the scan | change (%) | F change (points) | completion (mm) | shell (%) | shell max (mm) |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        for f in &r.fits {
            let _ = writeln!(
                s,
                "| {} | {} | {}{} | {} | {} | {} | {} ({}) | {} ({}) | {} | {:.2} | {:.1} |",
                r.variant,
                f.fit,
                f.scans,
                if f.failed > 0 {
                    format!(" ({} failed)", f.failed)
                } else {
                    String::new()
                },
                cell(f.authors),
                cell(f.robust),
                cell(f.robust_within_scan),
                opt(f.change_percent, 1),
                opt(f.worst_change_percent, 1),
                opt(f.fscore_change, 2),
                opt(f.worst_fscore_drop.map(|d| -d), 2),
                f.completion_mm.map_or("-".into(), |c| format!("{c:.2}")),
                f.shell_percent,
                f.shell_max_mm
            );
        }
    }
    s
}
