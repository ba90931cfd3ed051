//! The robust alignment. Each scan is also aligned a second way, robustly (`robust`): ICP on
//! the matches the reconstruction shares with the scan only (a reconstruction sample is matched
//! where its closest point on the scan lies inside the surface, not on the outline nor on a
//! rim, and matches beyond three times the round's median distance are trimmed:
//! [`imface_geometry::registration::icp::icp_robust`]), then measured over all its samples and
//! within the scan. The authors' ICP aligns every sample, so surface a model puts where a
//! narrower scan has none (a brim past its outline) rotates a well-fitted face off its scan;
//! the robust figure within the scan is the one that measures the face the scan saw.
use crate::measure::GroundTruth;
use crate::protocol::EvalOptions;
use glam::DVec3;
use imface_geometry::metrics::Metrics;
use imface_geometry::registration::icp::{IcpOptions, IcpResult, Trim, icp_robust};
use serde::Serialize;

/// A scan measured after the robust alignment ([`icp_robust`], see the module comment).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RobustResult {
    /// Over all the reconstruction's samples, as `ScanResult::metrics`.
    pub metrics: Metrics,
    /// Within the scan, as `ScanResult::within_scan`: the figure to quote for a scan that
    /// covers less than the crop sphere.
    pub within_scan: Metrics,
    /// Rounds of the robust ICP (0 without ICP).
    pub icp_iterations: usize,
    /// RMS distance of the matches it kept after its last round, mm (NaN without ICP).
    pub icp_rms_after_mm: f64,
}

/// The reconstruction's samples `rec_points` aligned onto the scan robustly: ICP on the matches
/// over the scan's surface ([`Openings::supports`](imface_geometry::openings::Openings::supports)),
/// the outliers trimmed by `opts.robust_median_factor` but never those within
/// `opts.threshold_mm`.
pub(crate) fn align(
    rec_points: &[DVec3],
    gt: &GroundTruth,
    icp_opts: &IcpOptions,
    opts: &EvalOptions,
) -> IcpResult {
    let trim = Trim {
        median_factor: opts.robust_median_factor,
        floor: opts.threshold_mm / opts.mm_per_unit,
    };
    icp_robust(
        rec_points,
        gt.tree,
        Some(&gt.samples.normals),
        icp_opts,
        &trim,
        |p| gt.openings.supports(p),
    )
}

#[cfg(test)]
mod tests {
    use crate::pairing::pair_up;
    use crate::protocol::{EvalOptions, evaluate};
    use crate::report::{CSV, MARKDOWN, write_report};
    use imface_data::io::write_mesh;
    use imface_geometry::TriMesh;

    #[test]
    fn a_shell_past_the_scan_drags_the_authors_alignment_but_not_the_robust_one() {
        // The scan is a bumpy square of half-width 0.3; the reconstruction is that surface
        // exactly, plus, on one side only, a shell past the outline that curls away from the
        // scan's plane (up to 0.6 x 0.2^2 / 0.2 = 2.4 cm over 2 cm): what a fit draws past a
        // narrow crop. ICP on every sample turns the face to bring the shell nearer the
        // outline; the robust alignment matches only samples over the scan's surface.
        let bump = |x: f64, y: f64| 0.05 * (-(x * x + 2.0 * y * y) * 20.0).exp() + 0.02 * x * y;
        let face = TriMesh::height_field([-0.3, -0.3], [0.3, 0.3], [60, 60], bump);
        let shelled = TriMesh::height_field([-0.3, -0.3], [0.5, 0.3], [80, 60], |x, y| {
            bump(x, y)
                + if x > 0.3 {
                    0.6 * (x - 0.3).powi(2) / 0.2
                } else {
                    0.0
                }
        });
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mesh(&gt.join("a/perfect/mesh.obj"), &face).unwrap();
        write_mesh(&gt.join("a/shelled/mesh.obj"), &face).unwrap();
        write_mesh(&pred.join("a/perfect/mesh.obj"), &face).unwrap();
        write_mesh(&pred.join("a/shelled/mesh.obj"), &shelled).unwrap();
        let opts = EvalOptions {
            points: 100_000,
            ..Default::default()
        };
        let r = evaluate(&pair_up(&pred, &gt, false).unwrap(), &opts);
        assert!(r.failed.is_empty(), "{:?}", r.failed);
        let [perfect, shelled] = [&r.scans[0], &r.scans[1]];
        // The same surface: identical samples, 0 mm however aligned.
        assert_eq!(perfect.robust.within_scan.chamfer_mm, 0.0, "{perfect:?}");
        assert_eq!(perfect.within_scan.chamfer_mm, 0.0, "{perfect:?}");
        // With the shell, the authors' alignment tilts the face off its scan...
        assert!(
            shelled.within_scan.chamfer_mm > 0.3 && shelled.within_scan.fscore < 97.0,
            "{shelled:?}"
        );
        // ...the robust one leaves it where it is: within the scan, only the sampling noise
        // of two different samplings of the same surface (the scan's 100k points spaced
        // 0.19 mm apart, the reconstruction's 0.25: about half of that each way).
        let w = &shelled.robust.within_scan;
        assert!(w.chamfer_mm < 0.15 && w.fscore > 99.9, "{shelled:?}");
        assert!(
            shelled.robust.icp_rms_after_mm < 0.2,
            "the kept matches fit: {shelled:?}"
        );
        // Over all samples the shell still counts, after either alignment.
        assert!(shelled.robust.metrics.rec_to_gt_mm > 1.0, "{shelled:?}");
        let mean = r.mean_robust_within_scan.unwrap();
        assert!((mean.chamfer_mm - w.chamfer_mm / 2.0).abs() < 1e-12);
        write_report(dir.path(), &r).unwrap();
        let csv = std::fs::read_to_string(dir.path().join(CSV)).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let row: Vec<&str> = csv.lines().nth(2).unwrap().split(',').collect();
        let col = header
            .iter()
            .position(|h| *h == "chamfer_robust_within_scan_mm")
            .unwrap();
        assert_eq!(row.len(), header.len());
        assert!((row[col].parse::<f64>().unwrap() - w.chamfer_mm).abs() < 1e-5);
        let md = std::fs::read_to_string(dir.path().join(MARKDOWN)).unwrap();
        assert!(md.contains("Chamfer, robust within the scan (mm)"), "{md}");
    }
}
