//! The demo's comparison report: the model it trained, the shipped model (by its codes, and
//! refined on each scan) and the linear PCA
//! baseline on the same held-out scans, per expression and overall, as Markdown
//! (`report.md`) and JSON (`metrics.json`).
use imface_eval::report::EvalReport;
use imface_geometry::metrics::{Metrics, mean_metrics};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Mean metrics per expression (the part of a scan id after the `/`).
pub fn per_expression(report: &EvalReport) -> BTreeMap<String, Metrics> {
    let mut groups: BTreeMap<String, Vec<Metrics>> = BTreeMap::new();
    for s in &report.scans {
        let expr = imface_data::scan_id::ScanId::expression_of(&s.id);
        groups.entry(expr.to_string()).or_default().push(s.metrics);
    }
    groups
        .into_iter()
        .filter_map(|(k, v)| mean_metrics(&v).map(|m| (k, m)))
        .collect()
}

/// What the report says besides the numbers.
pub struct ReportContext {
    /// (stage, seconds).
    pub timings: Vec<(String, f64)>,
    /// (caption, relative path of a PNG).
    pub pictures: Vec<(String, String)>,
    /// Lines of facts about the run (data, model, budget).
    pub facts: Vec<String>,
    /// The target mean Chamfer, mm.
    pub target_chamfer_mm: f64,
}

fn cell(m: Option<&Metrics>) -> String {
    m.map_or("- | -".into(), |m| {
        format!("{:.3} | {:.2}", m.chamfer_mm, m.fscore)
    })
}

/// One column pair of the report: a method's evaluation on the held-out scans.
pub struct Method<'a> {
    /// Key in `metrics.json` (`imface`, `shipped`, `shipped_refined`, `pca`).
    pub key: &'a str,
    /// Column heading.
    pub label: &'a str,
    /// The method's evaluation.
    pub report: &'a EvalReport,
}

/// `report.md`. The first method is the one the targets judge, the last the baseline
/// ("below the PCA baseline").
pub fn markdown(methods: &[Method], ctx: &ReportContext) -> String {
    let mut s = String::from("# imface demo report\n\n");
    for f in &ctx.facts {
        let _ = writeln!(s, "- {f}");
    }
    let labels: Vec<&str> = methods.iter().map(|m| m.label).collect();
    let _ = write!(s, "\n## Held-out scans: {}\n\n", labels.join(" vs "));
    s.push_str("Chamfer in mm (lower is better), F-score at 1 mm in % (higher is better); the authors' protocol (`imface eval`).\n\n| expression |");
    for m in methods {
        let _ = write!(s, " {0} Chamfer | {0} F@1mm |", m.label);
    }
    s.push_str("\n|---|");
    s.push_str(&"---:|---:|".repeat(methods.len()));
    s.push('\n');
    let groups: Vec<BTreeMap<String, Metrics>> =
        methods.iter().map(|m| per_expression(m.report)).collect();
    let mut keys: Vec<&String> = groups.iter().flat_map(|g| g.keys()).collect();
    keys.sort();
    keys.dedup();
    for k in keys {
        let cells: Vec<String> = groups.iter().map(|g| cell(g.get(k))).collect();
        let _ = writeln!(s, "| {k} | {} |", cells.join(" | "));
    }
    let counts: Vec<String> = methods
        .iter()
        .map(|m| m.report.scans.len().to_string())
        .collect();
    let means: Vec<String> = methods
        .iter()
        .map(|m| cell(m.report.mean.as_ref()))
        .collect();
    let _ = writeln!(
        s,
        "| **mean** ({} scans) | {} |",
        counts.join(" / "),
        means.join(" | ")
    );
    let excluded: Vec<String> = methods
        .iter()
        .map(|m| cell(m.report.mean_openings_excluded.as_ref()))
        .collect();
    let within: Vec<String> = methods
        .iter()
        .map(|m| cell(m.report.mean_within_scan.as_ref()))
        .collect();
    let robust: Vec<String> = methods
        .iter()
        .map(|m| cell(m.report.mean_robust.as_ref()))
        .collect();
    let robust_within: Vec<String> = methods
        .iter()
        .map(|m| cell(m.report.mean_robust_within_scan.as_ref()))
        .collect();
    let _ = writeln!(
        s,
        "| mean, openings excluded | {} |\n| mean, within the scan | {} |\n| mean, robust alignment | {} |\n| mean, robust alignment, within the scan | {} |\n\nThe first three rows align each reconstruction as the authors' protocol does (rigid ICP of all its points). \"Openings excluded\" leaves out the reconstructions' points over the scans' eye and mouth openings (where the scan has no surface; the paper's ground truth bridges the openings, so its figures compare with this row); \"within the scan\" also those past the scan's outline (a face that goes on where the scan ends inside the crop sphere; QUALITY.md, \"The floor and the outline\"). The last two rows align robustly instead, on the points whose closest scan point lies inside the scan, outliers trimmed (`imface eval`), so that surface where a scan has none cannot pull the face off it: the figure to quote for scans narrower than the crop.",
        excluded.join(" | "),
        within.join(" | "),
        robust.join(" | "),
        robust_within.join(" | ")
    );
    if let (Some(first), Some(last)) = (methods.first(), methods.last())
        && let (Some(i), Some(p)) = (&first.report.mean, &last.report.mean)
    {
        let verdict = |ok: bool| if ok { "met" } else { "not met" };
        let _ = writeln!(
            s,
            "\nTargets ({}): mean Chamfer <= {:.2} mm: **{}** ({:.3} mm); below the {} baseline: **{}** ({:.3} vs {:.3} mm).",
            first.label,
            ctx.target_chamfer_mm,
            verdict(i.chamfer_mm <= ctx.target_chamfer_mm),
            i.chamfer_mm,
            last.label,
            verdict(i.chamfer_mm < p.chamfer_mm),
            i.chamfer_mm,
            p.chamfer_mm
        );
    }
    for m in methods {
        for f in &m.report.failed {
            let _ = writeln!(
                s,
                "\n{} could not be evaluated on {}: {}",
                m.label, f.id, f.error
            );
        }
    }
    if !ctx.pictures.is_empty() {
        s.push_str("\n## Pictures\n\n");
        for (caption, path) in &ctx.pictures {
            let _ = writeln!(s, "{caption}\n\n![{caption}]({path})\n");
        }
    }
    s.push_str("## Timings\n\nWall time of each stage in this invocation (a stage found finished takes ~0 s).\n\n| stage | seconds |\n|---|---:|\n");
    for (stage, secs) in &ctx.timings {
        let _ = writeln!(s, "| {stage} | {secs:.1} |");
    }
    let total: f64 = ctx.timings.iter().map(|(_, t)| t).sum();
    let _ = writeln!(s, "| **total** | {total:.1} |");
    s
}

/// `metrics.json`: per method key `chamfer_mm`, `fscore`, the counts and the means per
/// expression, and the timings.
pub fn metrics_json(methods: &[Method], ctx: &ReportContext) -> Value {
    let mut out = serde_json::Map::new();
    for m in methods {
        let r = m.report;
        out.insert(
            m.key.to_string(),
            json!({
                "label": m.label,
                "chamfer_mm": r.mean.map(|m| m.chamfer_mm),
                "fscore": r.mean.map(|m| m.fscore),
                "chamfer_openings_excluded_mm": r.mean_openings_excluded.map(|m| m.chamfer_mm),
                "fscore_openings_excluded": r.mean_openings_excluded.map(|m| m.fscore),
                "chamfer_within_scan_mm": r.mean_within_scan.map(|m| m.chamfer_mm),
                "fscore_within_scan": r.mean_within_scan.map(|m| m.fscore),
                "chamfer_robust_mm": r.mean_robust.map(|m| m.chamfer_mm),
                "fscore_robust": r.mean_robust.map(|m| m.fscore),
                "chamfer_robust_within_scan_mm": r.mean_robust_within_scan.map(|m| m.chamfer_mm),
                "fscore_robust_within_scan": r.mean_robust_within_scan.map(|m| m.fscore),
                "scans": r.scans.len(),
                "failed": r.failed.len(),
                "per_expression": per_expression(r),
            }),
        );
    }
    out.insert("target_chamfer_mm".into(), json!(ctx.target_chamfer_mm));
    out.insert(
        "timings_s".into(),
        ctx.timings
            .iter()
            .map(|(k, v)| (k.clone(), json!(v)))
            .collect::<serde_json::Map<_, _>>()
            .into(),
    );
    out.insert(
        "total_s".into(),
        json!(ctx.timings.iter().map(|(_, t)| t).sum::<f64>()),
    );
    Value::Object(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use imface_eval::protocol::{EvalOptions, ScanResult};
    use std::path::PathBuf;

    fn scan(id: &str, chamfer: f64, fscore: f64) -> ScanResult {
        let metrics = |chamfer_mm: f64, fscore: f64| Metrics {
            chamfer_mm,
            gt_to_rec_mm: chamfer_mm,
            rec_to_gt_mm: chamfer_mm,
            precision: fscore,
            recall: fscore,
            fscore,
        };
        ScanResult {
            id: id.into(),
            pred: PathBuf::new(),
            gt: PathBuf::new(),
            metrics: metrics(chamfer, fscore),
            // Openings excluded: half the error.
            openings_excluded: metrics(chamfer / 2.0, (100.0 + fscore) / 2.0),
            within_scan: metrics(chamfer / 3.0, (200.0 + fscore) / 3.0),
            normal_error_deg: 1.0,
            excluded_percent: 1.0,
            past_outline_percent: 0.0,
            robust: imface_eval::robust::RobustResult {
                metrics: metrics(chamfer * 0.9, fscore),
                within_scan: metrics(chamfer / 4.0, (300.0 + fscore) / 4.0),
                icp_iterations: 0,
                icp_rms_after_mm: 0.0,
            },
            icp_iterations: 0,
            icp_rms_before_mm: 0.0,
            icp_rms_after_mm: 0.0,
            seconds: 0.0,
        }
    }

    fn report(scans: Vec<ScanResult>) -> EvalReport {
        let mean = mean_metrics(&scans.iter().map(|s| s.metrics).collect::<Vec<_>>());
        let mean_openings_excluded = mean_metrics(
            &scans
                .iter()
                .map(|s| s.openings_excluded)
                .collect::<Vec<_>>(),
        );
        EvalReport {
            options: EvalOptions::default(),
            icp: true,
            mean,
            mean_openings_excluded,
            mean_within_scan: mean_metrics(
                &scans.iter().map(|s| s.within_scan).collect::<Vec<_>>(),
            ),
            mean_normal_error_deg: None,
            mean_robust: mean_metrics(&scans.iter().map(|s| s.robust.metrics).collect::<Vec<_>>()),
            mean_robust_within_scan: mean_metrics(
                &scans
                    .iter()
                    .map(|s| s.robust.within_scan)
                    .collect::<Vec<_>>(),
            ),
            scans,
            failed: vec![],
        }
    }

    #[test]
    fn groups_by_expression_and_judges_the_targets() {
        let imface = report(vec![
            scan("a/smile", 0.5, 90.0),
            scan("b/smile", 0.7, 80.0),
            scan("a/neutral", 0.9, 70.0),
        ]);
        let pca = report(vec![
            scan("a/smile", 1.0, 60.0),
            scan("a/neutral", 2.0, 50.0),
        ]);
        let g = per_expression(&imface);
        assert!((g["smile"].chamfer_mm - 0.6).abs() < 1e-12);
        assert!((g["smile"].fscore - 85.0).abs() < 1e-12);
        let ctx = ReportContext {
            timings: vec![("fit".into(), 1.5), ("train".into(), 2.0)],
            pictures: vec![],
            facts: vec![],
            target_chamfer_mm: 1.0,
        };
        let shipped = report(vec![scan("b/smile", 0.4, 95.0)]);
        let methods = [
            Method {
                key: "imface",
                label: "ImFace",
                report: &imface,
            },
            Method {
                key: "shipped",
                label: "ict-v5",
                report: &shipped,
            },
            Method {
                key: "pca",
                label: "PCA",
                report: &pca,
            },
        ];
        let md = markdown(&methods, &ctx);
        assert!(
            md.contains("| smile | 0.600 | 85.00 | 0.400 | 95.00 | 1.000 | 60.00 |"),
            "{md}"
        );
        // A method without the expression gets dashes, not a shifted row.
        assert!(
            md.contains("| neutral | 0.900 | 70.00 | - | - | 2.000 | 50.00 |"),
            "{md}"
        );
        assert!(md.contains("| **mean** (3 / 1 / 2 scans) |"), "{md}");
        assert!(
            md.contains(
                "| mean, openings excluded | 0.350 | 90.00 | 0.200 | 97.50 | 0.750 | 77.50 |"
            ),
            "{md}"
        );
        // A third of the error within the scan: (0.5 + 0.7 + 0.9) / 9, (290 + 280 + 270) / 9.
        assert!(
            md.contains(
                "| mean, within the scan | 0.233 | 93.33 | 0.133 | 98.33 | 0.500 | 85.00 |"
            ),
            "{md}"
        );
        // A quarter of the error after the robust alignment within the scan: 0.7 / 4, and
        // F (300 + 80) / 4 for ImFace, whose scans' F-score within the scan (200 + F) / 3 is 93.33.
        assert!(
            md.contains(
                "| mean, robust alignment, within the scan | 0.175 | 95.00 | 0.100 | 98.75 | 0.375 | 88.75 |"
            ),
            "{md}"
        );
        assert!(
            md.contains("Targets (ImFace): mean Chamfer <= 1.00 mm: **met** (0.700 mm)"),
            "{md}"
        );
        assert!(md.contains("below the PCA baseline: **met**"), "{md}");
        assert!(md.contains("| **total** | 3.5 |"));
        let j = metrics_json(&methods, &ctx);
        assert!((j["imface"]["chamfer_mm"].as_f64().unwrap() - 0.7).abs() < 1e-12);
        assert!((j["pca"]["fscore"].as_f64().unwrap() - 55.0).abs() < 1e-12);
        assert!((j["shipped"]["chamfer_mm"].as_f64().unwrap() - 0.4).abs() < 1e-12);
        assert_eq!(j["total_s"].as_f64(), Some(3.5));
        let x = j["pca"]["chamfer_openings_excluded_mm"].as_f64().unwrap();
        assert!((x - 0.75).abs() < 1e-12, "{x}");
        let w = j["pca"]["chamfer_within_scan_mm"].as_f64().unwrap();
        assert!((w - 0.5).abs() < 1e-12, "{w}");
    }
}
