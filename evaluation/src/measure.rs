//! What one alignment of a reconstruction measures against its scan: the Chamfer distance and
//! F-score three times, and the normal error.
//!
//! Each scan is measured three times: over all the reconstruction's samples (`metrics`); with
//! the samples over the scan's openings left out of the reconstruction-to-scan direction
//! (`openings_excluded`): those whose closest point on the scan lies on the rim of a hole,
//! the eyes and the mouth ([`imface_geometry::openings`]; past the outline still counts); and
//! with the samples past the scan's outline left out as well (`within_scan`: Turk and Levoy's
//! rule on every boundary, the comparison over the area the scan covers).
//! The paper's ground truth bridges the openings, so its figures compare with the second; the
//! first also charges a model for closing a mouth the scan has no surface in. The third is for
//! scans that end inside the crop sphere: an SDF signed front and back (the samples' sign
//! rule) has a zero set that must cross the whole ball, so its surface goes on from the scan's
//! outline to the sphere whatever the model, and the second charges that strip's distance to
//! the outline (on FaceScape's heads the scans fill the sphere nearly to its rim; the ICT
//! kit's face area ends inside it on many faces, QUALITY.md "The floor and the outline").
//!
//! Each scan also gets its normal error ([`imface_geometry::metrics::normal_error_deg`]), the
//! openings left out the same way: the figure that sees a bumpy texture over the right shape.
use crate::protocol::EvalOptions;
use glam::DVec3;
use imface_geometry::metrics::{
    Metrics, from_distances, nearest_distances_mm, normal_angles_deg, normal_error_deg,
};
use imface_geometry::openings::{Closest, Openings};
use imface_geometry::partitioning::nearest::KdTree;
use rayon::prelude::*;

/// A scan's side of the comparison: its samples, their tree and its openings.
pub(crate) struct GroundTruth<'a> {
    pub(crate) id: &'a str,
    pub(crate) samples: &'a imface_geometry::sampling::Samples,
    pub(crate) tree: &'a KdTree,
    pub(crate) openings: &'a Openings,
}

/// What one alignment of a reconstruction measures (the fields of
/// [`ScanResult`](crate::protocol::ScanResult)).
pub(crate) struct Measured {
    pub(crate) metrics: Metrics,
    pub(crate) openings_excluded: Metrics,
    pub(crate) within_scan: Metrics,
    pub(crate) normal_error_deg: f64,
    pub(crate) excluded_percent: f64,
    pub(crate) past_outline_percent: f64,
}

impl GroundTruth<'_> {
    /// The three figures and the normal error of the reconstruction's samples `rec_points`
    /// (with their normals) where they stand.
    pub(crate) fn measure(
        &self,
        rec_points: &[DVec3],
        rec_normals: &[DVec3],
        opts: &EvalOptions,
    ) -> Measured {
        let gt = self.samples;
        let rec_tree = KdTree::new(rec_points);
        // One search per point and direction: its distance and its nearest point's normal.
        let (nearest_rec, nearest_gt) = (
            rec_tree.nearest_each(&gt.points),
            self.tree.nearest_each(rec_points),
        );
        let gt_to_rec = nearest_distances_mm(&nearest_rec, opts.mm_per_unit);
        let rec_to_gt = nearest_distances_mm(&nearest_gt, opts.mm_per_unit);
        let metrics = from_distances(&gt_to_rec, &rec_to_gt, opts.threshold_mm);
        let closest: Vec<Option<Closest>> = rec_points
            .par_iter()
            .map(|p| self.openings.closest(*p))
            .collect();
        let share = |c: Closest| {
            100.0 * closest.iter().filter(|x| **x == Some(c)).count() as f64
                / rec_points.len() as f64
        };
        let kept = |values: &[f64], leave_out: &[Closest]| -> Vec<f64> {
            values
                .iter()
                .zip(&closest)
                .filter_map(|(d, c)| (!c.is_some_and(|c| leave_out.contains(&c))).then_some(*d))
                .collect()
        };
        let rec_to_gt_angles = normal_angles_deg(&nearest_gt, &gt.normals, rec_normals);
        let (mut rec_to_surface, mut rec_to_surface_angles) = (
            kept(&rec_to_gt, &[Closest::Opening]),
            kept(&rec_to_gt_angles, &[Closest::Opening]),
        );
        if rec_to_surface.is_empty() {
            // A reconstruction entirely over a hole has nothing left to measure: count it all
            // rather than report a mean of nothing.
            tracing::warn!(scan = %self.id, "every sample of the reconstruction lies over an opening of the scan; counting them all");
            rec_to_surface = rec_to_gt.clone();
            rec_to_surface_angles = rec_to_gt_angles;
        }
        let openings_excluded = from_distances(&gt_to_rec, &rec_to_surface, opts.threshold_mm);
        let mut rec_within = kept(&rec_to_gt, &[Closest::Opening, Closest::Outline]);
        if rec_within.is_empty() {
            // As above: count what the openings figure counts rather than a mean of nothing.
            tracing::warn!(scan = %self.id, "every sample of the reconstruction lies past the scan's boundaries; counting those past its outline");
            rec_within = rec_to_surface.clone();
        }
        let within_scan = from_distances(&gt_to_rec, &rec_within, opts.threshold_mm);
        let gt_to_rec_angles = normal_angles_deg(&nearest_rec, rec_normals, &gt.normals);
        Measured {
            metrics,
            openings_excluded,
            within_scan,
            normal_error_deg: normal_error_deg(&gt_to_rec_angles, &rec_to_surface_angles),
            excluded_percent: share(Closest::Opening),
            past_outline_percent: share(Closest::Outline),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pairing::{Pair, pair_up};
    use crate::protocol::{evaluate, evaluate_pair};
    use crate::report::{CSV, EvalReport, write_report};
    use crate::test_scans::{height_field, opts, patch};
    use imface_data::io::write_mesh;
    use imface_geometry::TriMesh;

    /// 60k points a mesh and no ICP: a reconstruction measured where it stands.
    fn unaligned() -> EvalOptions {
        EvalOptions {
            points: 60_000,
            icp: None,
            ..Default::default()
        }
    }

    /// `mesh` with only the triangles whose centroid `keep` accepts (its vertices all kept).
    fn cut(mesh: &TriMesh, keep: impl Fn(DVec3) -> bool) -> TriMesh {
        let mut out = mesh.clone();
        out.triangles
            .retain(|t| keep(t.iter().map(|&v| mesh.vertices[v as usize]).sum::<DVec3>() / 3.0));
        out
    }

    /// One scan `id` evaluated [`unaligned`]: `pred` against `gt`, written under a fresh
    /// directory (returned with the report, so that it lives as long as the caller needs).
    fn evaluate_one(id: &str, gt: &TriMesh, pred: &TriMesh) -> (tempfile::TempDir, EvalReport) {
        let dir = tempfile::tempdir().unwrap();
        let (gt_root, pred_root) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mesh(&gt_root.join(id).join("mesh.obj"), gt).unwrap();
        write_mesh(&pred_root.join(id).join("mesh.obj"), pred).unwrap();
        let r = evaluate(&pair_up(&pred_root, &gt_root, false).unwrap(), &unaligned());
        (dir, r)
    }

    #[test]
    fn a_filled_opening_is_charged_only_where_openings_count() {
        // The scan has a 20 x 20 mm hole in the middle; the reconstruction is the same surface
        // with the hole closed over, as an SDF model closes a mouth.
        let full = patch(DVec3::ZERO);
        let holed = cut(&full, |c| c.x.abs() > 0.1 || c.y.abs() > 0.1);
        let (dir, r) = evaluate_one("a/open", &holed, &full);
        let s = &r.scans[0];
        let (all, open) = (&s.metrics, &s.openings_excluded);
        // The hole is 4 % of the square's footprint (a little more of the bumped surface's
        // area); a square's points lie a/6 = 3.3 mm from its rim on average, so the closed
        // hole adds ~0.04 x 3.3 = 0.13 mm to rec -> gt, and the points more than 1 mm inside
        // the rim (81 % of it) cost ~3.2 % of precision.
        assert!((3.0..8.0).contains(&s.excluded_percent), "{s:?}");
        // The same outline: nothing past it but the samples on the rim's line itself.
        assert!(s.past_outline_percent < 0.5, "{s:?}");
        assert!(all.rec_to_gt_mm - open.rec_to_gt_mm > 0.08, "{s:?}");
        assert!(all.precision < 98.0 && open.precision > 99.5, "{s:?}");
        // What is left is the sampling noise of two independent samplings (60k points on
        // ~1.1 units^2: half the 0.43 mm spacing each way).
        assert!(open.chamfer_mm < 0.3, "{open:?}");
        // Against itself nothing is excluded: the scan's own samples are over its surface.
        let scan = dir.path().join("gt/a/open/mesh.obj");
        let same = evaluate_pair(
            &Pair {
                id: "a/open".into(),
                pred: scan.clone(),
                gt: scan,
            },
            &unaligned(),
        )
        .unwrap();
        assert!(same.excluded_percent < 0.01, "{same:?}");
        assert_eq!(same.openings_excluded.chamfer_mm, 0.0);
    }

    #[test]
    fn a_face_wider_than_its_scan_is_charged_except_within_the_scan() {
        // The scan is the flat square of half-width a = 0.3 in the middle of the
        // reconstruction's, of half-width b = 0.5, as a fitted face goes on where a scan ends
        // inside the crop sphere. A point (x, y) of the reconstruction lies
        // sqrt(max(|x| - a, 0)^2 + max(|y| - a, 0)^2) from the scan; its mean over the big
        // square, with c = b - a: (2 a c^2 / 2 + c^3 K) / b^2, K = (sqrt 2 + ln(1 + sqrt 2)) / 3
        // the mean distance to a corner of the unit square, = 0.0725 units.
        let (a, b) = (0.3, 0.5);
        let plane = TriMesh::height_field([-b, -b], [b, b], [40, 40], |_, _| 0.0);
        let flat = |half: f64| cut(&plane, |c| c.x.abs() < half && c.y.abs() < half);
        let (dir, r) = evaluate_one("a/narrow", &flat(a), &flat(b));
        let s = &r.scans[0];
        let c = b - a;
        let k = (2f64.sqrt() + (1.0 + 2f64.sqrt()).ln()) / 3.0;
        let by_hand_mm = 100.0 * (a * c * c + c.powi(3) * k) / (b * b);
        // The square past the outline is 1 - (a / b)^2 = 64 % of the reconstruction.
        assert!((62.0..66.0).contains(&s.past_outline_percent), "{s:?}");
        assert!(s.excluded_percent < 0.5, "no openings: {s:?}");
        // Past the outline counts in the paper's figure and with the openings excluded...
        for m in [&s.metrics, &s.openings_excluded] {
            assert!((m.rec_to_gt_mm - by_hand_mm).abs() < 0.3, "{m:?}");
            // ...and 36 % + the 1 mm band around the rim (2.4 % of the square) is precise.
            assert!((36.0..41.0).contains(&m.precision), "{m:?}");
        }
        // Within the scan only the sampling noise is left; the scan's side is the same.
        let w = &s.within_scan;
        assert!(w.rec_to_gt_mm < 0.3 && w.precision > 99.0, "{w:?}");
        assert_eq!(w.gt_to_rec_mm, s.metrics.gt_to_rec_mm);
        assert!(s.metrics.gt_to_rec_mm < 0.3, "{s:?}");
        let mean = r.mean_within_scan.unwrap();
        assert_eq!(mean.chamfer_mm, w.chamfer_mm);
        write_report(dir.path(), &r).unwrap();
        let csv = std::fs::read_to_string(dir.path().join(CSV)).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
        let col = header
            .iter()
            .position(|h| *h == "chamfer_within_scan_mm")
            .unwrap();
        assert!((last[col].parse::<f64>().unwrap() - w.chamfer_mm).abs() < 1e-5);
    }

    #[test]
    fn a_rippled_surface_has_a_normal_error_its_chamfer_distance_hides() {
        // The patch with ripples of 0.1 mm amplitude and 10 mm wavelength along x over it, on
        // a grid of 1 mm along x: the surface moves by their mean height, 0.06 mm, while their
        // slope tilts its normals by atan(0.001 * 2 pi / 0.1) = 3.6 degrees at most, 2.3 on
        // average (against the smooth patch's, whose nearest sample's normal is nearly the
        // same anywhere within a sample spacing).
        let fine = |ripple: f64| {
            let mut m = height_field(1000, 40, DVec3::ZERO);
            let k = 2.0 * std::f64::consts::PI / 0.1;
            m.map_vertices(|v| v + DVec3::Z * (ripple * (k * v.x).sin()));
            m
        };
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mesh(&gt.join("a/smooth/mesh.obj"), &fine(0.0)).unwrap();
        write_mesh(&gt.join("a/rippled/mesh.obj"), &fine(0.0)).unwrap();
        write_mesh(&pred.join("a/smooth/mesh.obj"), &fine(0.0)).unwrap();
        write_mesh(&pred.join("a/rippled/mesh.obj"), &fine(0.001)).unwrap();
        let r = evaluate(&pair_up(&pred, &gt, false).unwrap(), &opts());
        let [rippled, smooth] = [&r.scans[0], &r.scans[1]];
        // acos near 1 in f64 leaves ~1e-7 degrees of rounding.
        assert!(smooth.normal_error_deg < 1e-4, "{smooth:?}");
        assert!(rippled.metrics.chamfer_mm < 0.35, "{rippled:?}");
        assert!(
            (1.5..3.0).contains(&rippled.normal_error_deg),
            "{rippled:?}"
        );
        let mean = r.mean_normal_error_deg.unwrap();
        let by_hand = (rippled.normal_error_deg + smooth.normal_error_deg) / 2.0;
        assert!((mean - by_hand).abs() < 1e-12, "{mean} vs {by_hand}");
        write_report(dir.path(), &r).unwrap();
        let csv = std::fs::read_to_string(dir.path().join(CSV)).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
        let col = header
            .iter()
            .position(|h| *h == "normal_error_deg")
            .unwrap();
        assert_eq!(last.len(), header.len());
        assert!((last[col].parse::<f64>().unwrap() - mean).abs() < 1e-4);
    }
}
