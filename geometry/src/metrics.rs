//! The reconstruction metrics of the paper (Table 1), as the authors' code
//! computes them on point samples of both surfaces:
//! - Chamfer distance = (mean nearest distance gt -> rec + mean rec -> gt) / 2;
//! - F-score at a threshold tau = harmonic mean of precision (share of rec
//!   points within tau of gt) and recall (share of gt points within tau of
//!   rec), "within" meaning strictly closer than tau.
//!
//! Distances are measured in the normalised frame and reported in mm
//! (`mm_per_unit` = 100 for the preprocessed data).
//!
//! Beside them, the normal error: the mean angle between a sample's normal and its nearest
//! sample's normal on the other surface, both directions averaged (the angular form of
//! Occupancy Networks' normal consistency). A high-frequency texture over the right shape
//! barely moves the Chamfer distance (bumps of 0.1 mm) but tilts the normals by degrees, so this
//! is the figure that sees it.
use crate::partitioning::nearest::{KdTree, Nearest, distance};
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Chamfer distance (mm) and F-score (percent) of a reconstruction against its ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// (gt_to_rec_mm + rec_to_gt_mm) / 2.
    pub chamfer_mm: f64,
    /// Mean distance from a ground-truth point to the reconstruction.
    pub gt_to_rec_mm: f64,
    /// Mean distance from a reconstruction point to the ground truth.
    pub rec_to_gt_mm: f64,
    /// Percent of reconstruction points within the threshold.
    pub precision: f64,
    /// Percent of ground-truth points within the threshold.
    pub recall: f64,
    /// Harmonic mean of precision and recall, percent (0 when both are 0).
    pub fscore: f64,
}

/// Mean of a slice (NaN when empty).
fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Percent of distances strictly below `threshold`.
pub fn percent_within(distances: &[f64], threshold: f64) -> f64 {
    if distances.is_empty() {
        return 0.0;
    }
    100.0 * distances.iter().filter(|d| **d < threshold).count() as f64 / distances.len() as f64
}

/// Harmonic mean of two percentages, 0 when both are 0.
pub fn harmonic(precision: f64, recall: f64) -> f64 {
    if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    }
}

/// Metrics from the two directions' nearest distances, already in mm.
pub fn from_distances(gt_to_rec_mm: &[f64], rec_to_gt_mm: &[f64], threshold_mm: f64) -> Metrics {
    let (g, r) = (mean(gt_to_rec_mm), mean(rec_to_gt_mm));
    let precision = percent_within(rec_to_gt_mm, threshold_mm);
    let recall = percent_within(gt_to_rec_mm, threshold_mm);
    Metrics {
        chamfer_mm: (g + r) / 2.0,
        gt_to_rec_mm: g,
        rec_to_gt_mm: r,
        precision,
        recall,
        fscore: harmonic(precision, recall),
    }
}

/// Metrics of reconstruction samples `rec` against ground-truth samples
/// `gt` (both in normalised units, already aligned).
pub fn compare(rec: &[DVec3], gt: &[DVec3], mm_per_unit: f64, threshold_mm: f64) -> Metrics {
    compare_with_trees(
        rec,
        &KdTree::new(rec),
        gt,
        &KdTree::new(gt),
        mm_per_unit,
        threshold_mm,
    )
}

/// [`compare`] with the trees already built.
pub fn compare_with_trees(
    rec: &[DVec3],
    rec_tree: &KdTree,
    gt: &[DVec3],
    gt_tree: &KdTree,
    mm_per_unit: f64,
    threshold_mm: f64,
) -> Metrics {
    let g = distances_mm(rec_tree, gt, mm_per_unit);
    let r = distances_mm(gt_tree, rec, mm_per_unit);
    from_distances(&g, &r, threshold_mm)
}

/// Each of `points`' distance to its nearest point in `tree`, in mm.
pub fn distances_mm(tree: &KdTree, points: &[DVec3], mm_per_unit: f64) -> Vec<f64> {
    nearest_distances_mm(&tree.nearest_each(points), mm_per_unit)
}

/// [`distances_mm`] of queries already answered ([`KdTree::nearest_each`]).
pub fn nearest_distances_mm(nearest: &[Option<Nearest>], mm_per_unit: f64) -> Vec<f64> {
    nearest.iter().map(|n| distance(n) * mm_per_unit).collect()
}

/// Each query's normal (`query_normals`) against the normal of its nearest point
/// (`nearest`, from [`KdTree::nearest_each`] over the points whose normals are
/// `tree_normals`, in their order): the angle in degrees between the two lines, in [0, 90]
/// (|cos|: the samples' normals are oriented n_z >= 0, not outwards, so a normal and its
/// opposite are the same surface direction). A query with no nearest point (not finite)
/// counts as 90.
pub fn normal_angles_deg(
    nearest: &[Option<Nearest>],
    tree_normals: &[DVec3],
    query_normals: &[DVec3],
) -> Vec<f64> {
    assert_eq!(nearest.len(), query_normals.len(), "one normal per query");
    nearest
        .par_iter()
        .zip(query_normals)
        .map(|(near, n)| match near {
            Some(near) => {
                let c = tree_normals[near.index]
                    .normalize_or_zero()
                    .dot(n.normalize_or_zero());
                c.abs().min(1.0).acos().to_degrees()
            }
            None => 90.0,
        })
        .collect()
}

/// The normal error (degrees) from the two directions' angles: their means averaged, as the
/// Chamfer distance averages its two directions.
pub fn normal_error_deg(gt_to_rec_deg: &[f64], rec_to_gt_deg: &[f64]) -> f64 {
    (mean(gt_to_rec_deg) + mean(rec_to_gt_deg)) / 2.0
}

/// Component-wise mean over scans.
pub fn mean_metrics(all: &[Metrics]) -> Option<Metrics> {
    if all.is_empty() {
        return None;
    }
    let m = |f: fn(&Metrics) -> f64| all.iter().map(f).sum::<f64>() / all.len() as f64;
    Some(Metrics {
        chamfer_mm: m(|x| x.chamfer_mm),
        gt_to_rec_mm: m(|x| x.gt_to_rec_mm),
        rec_to_gt_mm: m(|x| x.rec_to_gt_mm),
        precision: m(|x| x.precision),
        recall: m(|x| x.recall),
        fscore: m(|x| x.fscore),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TriMesh;
    use crate::sampling::sample_points;

    /// The square [-0.5, 0.5]^2 at height z, two triangles.
    fn square(z: f64) -> TriMesh {
        let v = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]
            .map(|(x, y)| DVec3::new(x, y, z))
            .to_vec();
        TriMesh::new(v, vec![[0, 1, 2], [0, 2, 3]])
    }

    #[test]
    fn a_surface_against_itself_is_perfect() {
        let p = sample_points(&square(0.0), 20_000, 1).unwrap();
        let m = compare(&p, &p, 100.0, 1.0);
        assert_eq!(
            (m.chamfer_mm, m.precision, m.recall, m.fscore),
            (0.0, 100.0, 100.0, 100.0)
        );
    }

    #[test]
    fn a_plane_shifted_by_d_has_chamfer_d() {
        // Independent samples of the two planes: the nearest point is not
        // straight above, which adds about spacing^2 / (2 d) to d; with
        // 150k points on the unit square and d = 3 mm that is ~0.001 mm.
        let d = 0.03;
        let a = sample_points(&square(0.0), 150_000, 1).unwrap();
        let b = sample_points(&square(d), 150_000, 2).unwrap();
        let m = compare(&a, &b, 100.0, 1.0);
        assert!((m.chamfer_mm - 3.0).abs() < 0.01, "{m:?}");
        assert!((m.gt_to_rec_mm - m.rec_to_gt_mm).abs() < 0.01);
        // Everything is 3 mm away: nothing within 1 mm, everything within 5.
        assert_eq!(m.fscore, 0.0);
        assert_eq!(compare(&a, &b, 100.0, 5.0).fscore, 100.0);
    }

    #[test]
    fn fscore_edge_cases_by_hand() {
        // rec -> gt: 2 of 4 within 1 mm (precision 50); gt -> rec: 1 of 2
        // within (recall 50); threshold is strict.
        let m = from_distances(&[0.5, 1.0], &[0.0, 0.99, 1.0, 3.0], 1.0);
        assert_eq!((m.precision, m.recall, m.fscore), (50.0, 50.0, 50.0));
        assert_eq!(m.chamfer_mm, (0.75 + 4.99 / 4.0) / 2.0);
        // Precision 100, recall 25: F = 2 * 100 * 25 / 125 = 40.
        let m = from_distances(&[0.1, 2.0, 2.0, 2.0], &[0.1, 0.2], 1.0);
        assert_eq!((m.precision, m.recall), (100.0, 25.0));
        assert!((m.fscore - 40.0).abs() < 1e-12);
        // Nothing within: F = 0, not NaN.
        assert_eq!(from_distances(&[5.0], &[5.0], 1.0).fscore, 0.0);
        assert_eq!(harmonic(0.0, 0.0), 0.0);
        assert_eq!(percent_within(&[], 1.0), 0.0);
    }

    /// The height field z = amp * sin(k x) over [-0.5, 0.5]^2, `cells` triangle pairs along x.
    fn ripples(amp: f64, k: f64, cells: usize) -> TriMesh {
        TriMesh::height_field([-0.5, -0.5], [0.5, 0.5], [cells, 4], |x, _| {
            amp * (k * x).sin()
        })
    }

    /// [`normal_angles_deg`] of `queries` against the points of `tree`.
    fn angles(
        tree: &KdTree,
        tree_normals: &[DVec3],
        queries: &[DVec3],
        normals: &[DVec3],
    ) -> Vec<f64> {
        normal_angles_deg(&tree.nearest_each(queries), tree_normals, normals)
    }

    fn samples(mesh: &TriMesh, n: usize, seed: u64) -> (Vec<DVec3>, Vec<DVec3>, KdTree) {
        let s = crate::sampling::sample_with_normals(mesh, n, seed).unwrap();
        let tree = KdTree::new(&s.points);
        (s.points, s.normals, tree)
    }

    #[test]
    fn normal_angles_of_planes() {
        let (p, n, tree) = samples(&square(0.0), 20_000, 1);
        let same = angles(&tree, &n, &p, &n);
        assert!(
            same.iter().all(|a| *a < 1e-3),
            "{:?}",
            same.iter().fold(0.0f64, |m, a| m.max(*a))
        );
        // A plane tilted by 10 degrees about y: every pair of normals is 10 degrees apart,
        // whichever points are nearest, and a normal flipped is the same line.
        let tilt = glam::DQuat::from_rotation_y(10f64.to_radians());
        let mut tilted = square(0.0);
        tilted.map_vertices(|v| tilt * v);
        let (tp, tn, ttree) = samples(&tilted, 20_000, 2);
        let flipped: Vec<DVec3> = tn.iter().map(|x| -*x).collect();
        for (g, r) in [
            (angles(&ttree, &tn, &p, &n), angles(&tree, &n, &tp, &tn)),
            (
                angles(&ttree, &flipped, &p, &n),
                angles(&tree, &n, &tp, &flipped),
            ),
        ] {
            let e = normal_error_deg(&g, &r);
            assert!((e - 10.0).abs() < 1e-6, "{e}");
        }
    }

    #[test]
    fn ripples_against_their_plane_match_quadrature() {
        // z = a sin(k x) against the plane z = 0, from the ripples' side: each sample's normal
        // is tilted by atan(a k |cos k x|) from the plane's, and area-uniform samples weight x
        // by the arc length sqrt(1 + (a k cos k x)^2). Three wavelengths of 1 mm amplitude.
        let (amp, k) = (0.01, 6.0 * std::f64::consts::PI);
        let (rp, rn, _) = samples(&ripples(amp, k, 600), 60_000, 3);
        let (_, pn, ptree) = samples(&square(0.0), 60_000, 4);
        let got = mean(&angles(&ptree, &pn, &rp, &rn));
        let (mut num, mut den) = (0.0, 0.0);
        let steps = 100_000;
        for i in 0..steps {
            let x = (i as f64 + 0.5) / steps as f64 - 0.5;
            let slope = amp * k * (k * x).cos();
            let w = (1.0 + slope * slope).sqrt();
            num += slope.abs().atan().to_degrees() * w;
            den += w;
        }
        let want = num / den;
        // ~6.9 degrees for these ripples; the chord facets of 600 cells move it by ~0.01.
        assert!((got - want).abs() < 0.1, "{got} vs {want}");
        assert!(want > 5.0, "{want}");
        // The same ripples at a tenth the amplitude: a tenth the angle, near enough (atan is
        // linear there), where the surface moves by at most 0.1 mm.
        let (sp, sn, _) = samples(&ripples(amp / 10.0, k, 600), 60_000, 5);
        let small = mean(&angles(&ptree, &pn, &sp, &sn));
        assert!(
            (small - want / 10.0).abs() < 0.1,
            "{small} vs {}",
            want / 10.0
        );
    }

    #[test]
    fn mean_over_scans() {
        let a = from_distances(&[1.0], &[1.0], 2.0);
        let b = from_distances(&[3.0], &[3.0], 2.0);
        let m = mean_metrics(&[a, b]).unwrap();
        assert_eq!((m.chamfer_mm, m.fscore), (2.0, 50.0));
        assert!(mean_metrics(&[]).is_none());
    }
}
