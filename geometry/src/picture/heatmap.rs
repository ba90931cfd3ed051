//! Per-vertex error of a reconstruction against a ground-truth surface, as
//! colours: the distance from each vertex to the closest point of the
//! ground-truth mesh (point to surface, the preprocessing crate's BVH), in
//! mm, after the same rigid ICP as the evaluation so that the picture shows
//! what the numbers measure. Optionally the vertices where the scan has no data (closest point
//! on its outline or on the rim of an opening, [`crate::openings`]) are painted grey and left
//! out of the scale, as `imface eval`'s within-the-scan figure leaves them out; the alignment
//! is then the robust one, on the matches over the scan's surface only.
use crate::TriMesh;
use crate::error::{Result, ensure};
use crate::openings::{Closest, Openings};
use crate::partitioning::bvh::Bvh;
use crate::partitioning::nearest::KdTree;
use crate::picture::colormap::colorize;
use crate::registration::icp::{IcpOptions, ROBUST_MEDIAN_FACTOR, Trim, icp, icp_robust};
use crate::sampling::sample_with_normals;
use glam::DVec3;
use rayon::prelude::*;

/// Scale, colour range and alignment of [`error_heatmap`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeatmapOptions {
    /// Millimetres per mesh unit (100 for preprocessed data).
    pub mm_per_unit: f64,
    /// Top of the colour scale; `None`: the 99th percentile of the errors.
    pub max_mm: Option<f64>,
    /// Align `mesh` to `gt` first (points sampled per mesh for ICP).
    pub icp: Option<IcpOptions>,
    /// Points sampled on each mesh for ICP.
    pub icp_points: usize,
    /// Paint [`NO_DATA`] the vertices whose closest point on the ground truth lies on one of
    /// its boundaries (past the outline, over an opening), their errors NaN.
    pub grey_where_no_data: bool,
}

/// The colour of a vertex where the ground truth has no data (no viridis colour is grey).
pub const NO_DATA: [u8; 3] = [150, 150, 150];

impl Default for HeatmapOptions {
    fn default() -> Self {
        Self {
            mm_per_unit: 100.0,
            max_mm: None,
            icp: Some(IcpOptions::default()),
            icp_points: 50_000,
            grey_where_no_data: false,
        }
    }
}

/// The (aligned) mesh coloured by its error, the per-vertex errors in mm (NaN where the ground
/// truth has no data, with `grey_where_no_data`), and the top of the colour scale.
pub fn error_heatmap(
    mesh: &TriMesh,
    gt: &TriMesh,
    opts: &HeatmapOptions,
) -> Result<(TriMesh, Vec<f64>, f64)> {
    let mut out = mesh.clone();
    if let Some(o) = &opts.icp {
        let src = sample_with_normals(mesh, opts.icp_points, 0)?;
        let dst = sample_with_normals(gt, opts.icp_points, 0)?;
        let tree = KdTree::new(&dst.points);
        // Where only the scan's data counts, the alignment too matches only over it (the
        // robust alignment of `imface eval`): surface past the scan would pull it off.
        let r = if opts.grey_where_no_data {
            let openings = Openings::of(gt);
            let trim = Trim {
                median_factor: ROBUST_MEDIAN_FACTOR,
                floor: 1.0 / opts.mm_per_unit,
            };
            icp_robust(&src.points, &tree, Some(&dst.normals), o, &trim, |p| {
                openings.supports(p)
            })
        } else {
            icp(&src.points, &tree, Some(&dst.normals), o)
        };
        out.map_vertices(|v| r.transform.apply(v));
        if let Some(n) = out.normals.as_mut() {
            for v in n.iter_mut() {
                *v = r.transform.rotation * *v;
            }
        }
    }
    ensure!(
        !gt.triangles.is_empty(),
        "the ground truth has no triangles"
    );
    let to_gt = if opts.grey_where_no_data {
        ToGroundTruth::WhereItHasData(Openings::of(gt))
    } else {
        ToGroundTruth::Everywhere(Bvh::new(gt))
    };
    let errors: Vec<f64> = out
        .vertices
        .par_iter()
        .map(|v| {
            to_gt
                .distance(*v)
                .map_or(f64::NAN, |d| d * opts.mm_per_unit)
        })
        .collect();
    let max = opts
        .max_mm
        .unwrap_or_else(|| percentile(&errors, 0.99))
        .max(1e-6);
    let colors = colorize(&errors, 0.0, max).into_iter().zip(&errors);
    out.colors = Some(
        colors
            .map(|(c, e)| if e.is_nan() { NO_DATA } else { c })
            .collect(),
    );
    Ok((out, errors, max))
}

/// Distances to the ground truth: everywhere, or only where its closest point is inside its
/// surface (the openings' tree answers where and how far in one query).
enum ToGroundTruth {
    Everywhere(Bvh),
    WhereItHasData(Openings),
}

impl ToGroundTruth {
    fn distance(&self, p: DVec3) -> Option<f64> {
        match self {
            Self::Everywhere(bvh) => bvh.closest(p).map(|c| c.distance_squared.sqrt()),
            Self::WhereItHasData(o) => o
                .locate(p)
                .and_then(|(c, d)| (c == Closest::Surface).then_some(d)),
        }
    }
}

/// The `q`-quantile (nearest rank) of the finite values; 0 when none.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::picture::colormap::viridis;
    use glam::DVec3;

    fn square(z: f64) -> TriMesh {
        let v = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]
            .map(|(x, y)| DVec3::new(x, y, z))
            .to_vec();
        TriMesh::new(v, vec![[0, 1, 2], [0, 2, 3]])
    }

    #[test]
    fn shifted_plane_has_uniform_error_in_mm() {
        // Without ICP: 1.5 mm everywhere; colour at the top of a 3 mm scale
        // is the middle of the map.
        let opts = HeatmapOptions {
            icp: None,
            max_mm: Some(3.0),
            ..Default::default()
        };
        let (m, e, max) = error_heatmap(&square(0.015), &square(0.0), &opts).unwrap();
        assert_eq!(max, 3.0);
        assert!(e.iter().all(|e| (e - 1.5).abs() < 1e-9), "{e:?}");
        assert!(m.colors.unwrap().iter().all(|c| *c == viridis(0.5)));
    }

    #[test]
    fn where_the_scan_has_no_data_is_grey_and_off_the_scale() {
        // The scan is the left half of the mesh, 1 mm below it: past its outline (x > 0) the
        // vertices are sqrt(1 + (distance from x = 0)^2) mm away, grey with the option, as
        // are those right over the scan's edges.
        let n = 20;
        let grid = |x_max: f64, z: f64| {
            TriMesh::height_field([-0.5, -0.5], [x_max, 0.5], [n, n], |_, _| z)
        };
        let (mesh, scan) = (grid(0.5, 0.01), grid(0.0, 0.0));
        let plain = HeatmapOptions {
            icp: None,
            ..Default::default()
        };
        let grey = HeatmapOptions {
            grey_where_no_data: true,
            ..plain
        };
        let (_, all, top_all) = error_heatmap(&mesh, &scan, &plain).unwrap();
        let (m, e, top) = error_heatmap(&mesh, &scan, &grey).unwrap();
        let colors = m.colors.unwrap();
        for ((v, e), (c, a)) in mesh.vertices.iter().zip(&e).zip(colors.iter().zip(&all)) {
            // sqrt(1 mm^2 + (100 x mm)^2) past the outline, 1 mm over the scan.
            let by_hand = (1.0 + (100.0 * v.x.max(0.0)).powi(2)).sqrt();
            assert!((a - by_hand).abs() < 1e-9, "{v} {a}");
            // On or past the scan's boundary (its closest point on the outline): no data.
            let on_or_past = v.x > -1e-9 || v.x < -0.5 + 1e-9 || v.y.abs() > 0.5 - 1e-9;
            if on_or_past {
                assert!(e.is_nan() && *c == NO_DATA, "{v} {e} {c:?}");
            } else {
                assert!((e - 1.0).abs() < 1e-9 && *c != NO_DATA, "{v} {e}");
            }
        }
        // The scale comes from the scan's side alone: 1 mm, against ~49 mm with every vertex.
        assert!(
            (top - 1.0).abs() < 1e-9 && top_all > 40.0,
            "{top} {top_all}"
        );
    }

    #[test]
    fn percentile_by_hand() {
        assert_eq!(percentile(&[3.0, 1.0, 2.0, f64::NAN], 1.0), 3.0);
        assert_eq!(percentile(&[3.0, 1.0, 2.0], 0.5), 2.0);
        assert_eq!(percentile(&[], 0.5), 0.0);
    }
}
