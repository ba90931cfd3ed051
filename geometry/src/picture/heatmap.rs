//! Per-vertex error of a reconstruction against a ground-truth surface, as
//! colours: the distance from each vertex to the closest point of the
//! ground-truth mesh (point to surface, the preprocessing crate's BVH), in
//! mm, after the same rigid ICP as the evaluation so that the picture shows
//! what the numbers measure.
use crate::TriMesh;
use crate::error::{Result, ensure};
use crate::partitioning::bvh::Bvh;
use crate::partitioning::nearest::KdTree;
use crate::picture::colormap::colorize;
use crate::registration::icp::{IcpOptions, icp};
use crate::sampling::sample_with_normals;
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
}

impl Default for HeatmapOptions {
    fn default() -> Self {
        Self {
            mm_per_unit: 100.0,
            max_mm: None,
            icp: Some(IcpOptions::default()),
            icp_points: 50_000,
        }
    }
}

/// The (aligned) mesh coloured by its error, the per-vertex errors in mm,
/// and the top of the colour scale.
pub fn error_heatmap(
    mesh: &TriMesh,
    gt: &TriMesh,
    opts: &HeatmapOptions,
) -> Result<(TriMesh, Vec<f64>, f64)> {
    let mut out = mesh.clone();
    if let Some(o) = &opts.icp {
        let src = sample_with_normals(mesh, opts.icp_points, 0)?;
        let dst = sample_with_normals(gt, opts.icp_points, 0)?;
        let r = icp(
            &src.points,
            &KdTree::new(&dst.points),
            Some(&dst.normals),
            o,
        );
        out.map_vertices(|v| r.transform.apply(v));
        if let Some(n) = out.normals.as_mut() {
            for v in n.iter_mut() {
                *v = r.transform.rotation * *v;
            }
        }
    }
    let bvh = Bvh::new(gt);
    ensure!(!bvh.is_empty(), "the ground truth has no triangles");
    let errors: Vec<f64> = out
        .vertices
        .par_iter()
        .map(|v| {
            bvh.closest(*v)
                .map_or(f64::NAN, |c| c.distance_squared.sqrt() * opts.mm_per_unit)
        })
        .collect();
    let max = opts
        .max_mm
        .unwrap_or_else(|| percentile(&errors, 0.99))
        .max(1e-6);
    out.colors = Some(colorize(&errors, 0.0, max));
    Ok((out, errors, max))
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
    fn percentile_by_hand() {
        assert_eq!(percentile(&[3.0, 1.0, 2.0, f64::NAN], 1.0), 3.0);
        assert_eq!(percentile(&[3.0, 1.0, 2.0], 0.5), 2.0);
        assert_eq!(percentile(&[], 0.5), 0.0);
    }
}
