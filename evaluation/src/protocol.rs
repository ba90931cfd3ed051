//! The evaluation protocol of the paper over directories of meshes:
//! for each scan, 150,000 points sampled on the reconstruction and on the
//! preprocessed ground truth, rigid ICP of the reconstruction's samples
//! onto the ground truth's (point to plane, see [`imface_geometry::registration::icp`]), then the
//! [`imface_geometry::metrics`] in mm; per scan and the mean, as CSV, Markdown and
//! JSON ([`crate::report`]).
//!
//! Each scan is measured three ways after that alignment, with its normal error
//! ([`crate::measure`]), and the same again after a second, robust alignment
//! ([`crate::robust`]). The pairs come from two directories in the layout of the
//! preprocessed data ([`crate::pairing`]); a scan whose mesh cannot be read or sampled is
//! reported as failed, naming the file, and the others still finish.
use crate::error::{Context, Result, bail};
use crate::measure::GroundTruth;
use crate::pairing::Pair;
use crate::report::{EvalReport, FailedScan};
use crate::robust::{self, RobustResult};
use glam::DVec3;
use imface_data::io::read_mesh;
use imface_geometry::metrics::Metrics;
use imface_geometry::openings::Openings;
use imface_geometry::partitioning::nearest::KdTree;
use imface_geometry::registration::icp::{IcpOptions, IcpResult, ROBUST_MEDIAN_FACTOR, icp};
use imface_geometry::sampling::sample_with_normals;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The evaluation protocol's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EvalOptions {
    /// Points sampled on each mesh.
    pub points: usize,
    /// Seed of the surface samples (the same for prediction and ground truth).
    pub seed: u64,
    /// F-score threshold.
    pub threshold_mm: f64,
    /// Length of one normalised unit (100 mm for the preprocessed data).
    pub mm_per_unit: f64,
    /// Rigid ICP before measuring (`None`: measure as given; the robust figures then too).
    #[serde(skip)]
    pub icp: Option<IcpOptions>,
    /// The robust alignment's outlier rule: matches beyond this many times the round's
    /// median distance are left out of its fit (never those within `threshold_mm`).
    pub robust_median_factor: f64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            points: 150_000,
            seed: 0,
            threshold_mm: 1.0,
            mm_per_unit: 100.0,
            icp: Some(IcpOptions::default()),
            robust_median_factor: ROBUST_MEDIAN_FACTOR,
        }
    }
}

/// One scan's evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScanResult {
    /// `<identity>/<expression>`.
    pub id: String,
    /// The reconstruction's mesh file.
    pub pred: PathBuf,
    /// The ground truth's mesh file.
    pub gt: PathBuf,
    /// Chamfer distance and F-score (after ICP, when enabled).
    #[serde(flatten)]
    pub metrics: Metrics,
    /// The same with the reconstruction's samples over the scan's openings (closest point on
    /// the rim of a hole) left out of rec -> gt and the precision.
    pub openings_excluded: Metrics,
    /// The same with the samples past the scan's outline (closest point on the outline) left
    /// out too: the reconstruction measured over the area the scan covers.
    pub within_scan: Metrics,
    /// Mean angle (degrees) between the normals of nearest samples, both directions averaged,
    /// the reconstruction's samples over the openings left out as in `openings_excluded`.
    pub normal_error_deg: f64,
    /// Percent of the reconstruction's samples left out of `openings_excluded`.
    pub excluded_percent: f64,
    /// Percent of the reconstruction's samples past the scan's outline (closest point on
    /// it; counted in `metrics` and `openings_excluded`, left out of `within_scan`): a face
    /// wider or taller than the scan.
    pub past_outline_percent: f64,
    /// The reconstruction aligned robustly (on the matches it shares with the scan) instead.
    pub robust: RobustResult,
    /// ICP iterations run (0 without ICP).
    pub icp_iterations: usize,
    /// RMS nearest distance of the ICP subsample before and after, mm.
    pub icp_rms_before_mm: f64,
    /// RMS nearest distance of the ICP subsample after ICP, mm (NaN without ICP).
    pub icp_rms_after_mm: f64,
    /// Wall time of the scan's evaluation.
    pub seconds: f64,
}

/// Vertices farther than this from the origin (normalised units: 100 km) are errors.
const MAX_COORDINATE: f64 = 1e6;

/// Evaluates one pair.
pub fn evaluate_pair(pair: &Pair, opts: &EvalOptions) -> Result<ScanResult> {
    let t = Instant::now();
    let load = |p: &Path, seed: u64| -> Result<_> {
        let mesh = read_mesh(p)?;
        // Readers reject non-finite coordinates; a finite but absurd one (1e39) would still
        // turn areas, ICP and distances into inf and NaN.
        if let Some((i, v)) = mesh
            .vertices
            .iter()
            .enumerate()
            .find(|(_, v)| v.abs().max_element() > MAX_COORDINATE)
        {
            bail!(
                "{}: vertex {} at ({}, {}, {}) is more than {MAX_COORDINATE:e} units from the origin: not a face in the scans' frame",
                p.display(),
                i + 1,
                v.x,
                v.y,
                v.z
            );
        }
        let samples = sample_with_normals(&mesh, opts.points, seed)
            .with_context(|| format!("{}", p.display()))?;
        Ok((mesh, samples))
    };
    let (_, rec) = load(&pair.pred, opts.seed)?;
    // The same seed on both: identical meshes get identical samples and
    // score exactly 0 mm / 100 %; different meshes get unrelated samples
    // anyway. (Independent samples of one surface score about half the
    // sample spacing, the protocol's floor: a face meshed from its scan's
    // exact SDF at 256^3, the same surface to ~0.01 mm, measures 0.28 mm
    // against the scan at 150k points and 0.145 at 600k; QUALITY.md.)
    let (gt_mesh, gt) = load(&pair.gt, opts.seed)?;
    let gt_tree = KdTree::new(&gt.points);
    let openings = Openings::of(&gt_mesh);
    let gt_side = GroundTruth {
        id: &pair.id,
        samples: &gt,
        tree: &gt_tree,
        openings: &openings,
    };
    let aligned = |r: Option<IcpResult>| -> (Vec<DVec3>, Vec<DVec3>) {
        match r {
            Some(r) => (
                rec.points.iter().map(|p| r.transform.apply(*p)).collect(),
                rec.normals
                    .iter()
                    .map(|n| r.transform.rotation * *n)
                    .collect(),
            ),
            None => (rec.points.clone(), rec.normals.clone()),
        }
    };
    let authors = opts
        .icp
        .as_ref()
        .map(|o| icp(&rec.points, &gt_tree, Some(&gt.normals), o));
    let (points, normals) = aligned(authors);
    let m = gt_side.measure(&points, &normals, opts);
    let robust_icp = opts
        .icp
        .as_ref()
        .map(|o| robust::align(&rec.points, &gt_side, o, opts));
    let (points, normals) = aligned(robust_icp);
    let r = gt_side.measure(&points, &normals, opts);
    let (it, before, after) = authors.map_or((0, f64::NAN, f64::NAN), |r| {
        (r.iterations, r.rms_before, r.rms_after)
    });
    Ok(ScanResult {
        id: pair.id.clone(),
        pred: pair.pred.clone(),
        gt: pair.gt.clone(),
        metrics: m.metrics,
        openings_excluded: m.openings_excluded,
        within_scan: m.within_scan,
        normal_error_deg: m.normal_error_deg,
        excluded_percent: m.excluded_percent,
        past_outline_percent: m.past_outline_percent,
        robust: RobustResult {
            metrics: r.metrics,
            within_scan: r.within_scan,
            icp_iterations: robust_icp.map_or(0, |r| r.iterations),
            icp_rms_after_mm: robust_icp.map_or(f64::NAN, |r| r.rms_after * opts.mm_per_unit),
        },
        icp_iterations: it,
        icp_rms_before_mm: before * opts.mm_per_unit,
        icp_rms_after_mm: after * opts.mm_per_unit,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// Evaluates all pairs (in parallel, with a progress bar).
pub fn evaluate(pairs: &[Pair], opts: &EvalOptions) -> EvalReport {
    let bar = ProgressBar::new(pairs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("eval {bar:40} {pos}/{len} scans [{elapsed_precise} < {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let results: Vec<(String, Result<ScanResult>)> = pairs
        .par_iter()
        .map(|p| {
            let r = evaluate_pair(p, opts);
            match &r {
                Ok(s) => tracing::debug!(id = %s.id, chamfer_mm = s.metrics.chamfer_mm, fscore = s.metrics.fscore, "evaluated"),
                Err(e) => tracing::warn!("{}: {e:#}", p.id),
            }
            bar.inc(1);
            (p.id.clone(), r)
        })
        .collect();
    bar.finish_and_clear();
    let mut scans = Vec::new();
    let mut failed = Vec::new();
    for (id, r) in results {
        match r {
            Ok(s) => scans.push(s),
            Err(e) => failed.push(FailedScan {
                id,
                error: format!("{e:#}"),
            }),
        }
    }
    EvalReport::of(*opts, scans, failed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pairing::pair_up;
    use crate::report::{CSV, JSON, MARKDOWN, write_report};
    use crate::test_scans::{opts, patch};
    use imface_data::io::write_mesh;

    #[test]
    fn a_mesh_with_a_far_vertex_fails_alone() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        for id in ["a/neutral", "b/smile"] {
            write_mesh(&gt.join(id).join("mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        }
        write_mesh(&pred.join("a/neutral/mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        // Typed into the file: finite as f64, far beyond any face.
        let text = imface_data::io::obj::obj_text(&patch(DVec3::ZERO));
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let v = lines.iter().position(|l| l.starts_with("v ")).unwrap() + 7;
        lines[v] = "v 1e39 0 0".into();
        std::fs::create_dir_all(pred.join("b/smile")).unwrap();
        std::fs::write(pred.join("b/smile/mesh.obj"), lines.join("\n") + "\n").unwrap();
        let pairs = pair_up(&pred, &gt, false).unwrap();
        let r = evaluate(&pairs, &opts());
        assert_eq!(r.scans.len(), 1, "{:?}", r.failed);
        assert_eq!(r.failed.len(), 1);
        assert_eq!(r.failed[0].id, "b/smile");
        assert!(
            r.failed[0].error.contains("b/smile/mesh.obj")
                && r.failed[0]
                    .error
                    .contains("vertex 8 at (1000000000000000000000000000000000000000, 0, 0)"),
            "{}",
            r.failed[0].error
        );
    }

    #[test]
    fn pairs_an_identical_and_a_shifted_reconstruction() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mesh(&gt.join("a/neutral/mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        write_mesh(&gt.join("b/smile/mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        write_mesh(&pred.join("a/neutral/mesh.ply"), &patch(DVec3::ZERO)).unwrap();
        // Shifted by 2 mm along z: ICP undoes it, no ICP measures it.
        write_mesh(
            &pred.join("b/smile/mesh.obj"),
            &patch(DVec3::new(0.0, 0.0, 0.02)),
        )
        .unwrap();
        let pairs = pair_up(&pred, &gt, false).unwrap();
        assert_eq!(
            pairs.iter().map(|p| p.id.as_str()).collect::<Vec<_>>(),
            ["a/neutral", "b/smile"]
        );
        let r = evaluate(&pairs, &opts());
        assert!(r.failed.is_empty());
        for s in &r.scans {
            // Independent samples of the same surface: sampling noise only.
            assert!(
                s.metrics.chamfer_mm < 0.2 && s.metrics.fscore > 99.0,
                "{s:?}"
            );
        }
        let raw = evaluate(
            &pairs,
            &EvalOptions {
                icp: None,
                ..opts()
            },
        );
        let b = &raw.scans[1].metrics;
        assert!((b.chamfer_mm - 2.0).abs() < 0.25 && b.fscore < 5.0, "{b:?}");
        write_report(dir.path(), &r).unwrap();
        let csv = std::fs::read_to_string(dir.path().join(CSV)).unwrap();
        assert_eq!(csv.lines().count(), 4, "{csv}");
        assert!(csv.lines().last().unwrap().starts_with("mean,"));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(JSON)).unwrap()).unwrap();
        assert!(json["mean"]["chamfer_mm"].as_f64().unwrap() < 0.2);
        assert!(
            std::fs::read_to_string(dir.path().join(MARKDOWN))
                .unwrap()
                .contains("| b/smile |")
        );
    }
}
