//! Pseudo-watertight re-triangulation: the vertices that survive
//! hidden-surface removal are Delaunay-triangulated on x-y (spade), giving a
//! height field, injective in z, whose triangles all face +z.
//!
//! Delaunay fills the convex hull, so it also bridges what is not face:
//! the eye and mouth openings and the concave parts of the outline. A
//! triangle is kept only when (a) its centroid and its three edge midpoints
//! (each pulled 5% towards the centroid, so a triangle along the outline is
//! judged by its inside) lie over the x-y footprint of the cropped scan,
//! tested by a vertical ray against the scan's triangles, and (b) none of
//! its x-y edges is longer than `max_edge_factor` median edges of the
//! visible mesh (this catches slivers across narrow openings whose test
//! points happen to land on the far side). The footprint is that of the
//! cropped scan, not of the visible part, so the gaps hidden-surface removal
//! leaves under overhangs (the nose, the chin) are bridged, as they must be.
use super::config::RetriangulateConfig;
use glam::{DVec2, DVec3};
use imface_geometry::TriMesh;
use imface_geometry::partitioning::bvh::Bvh;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

struct Site {
    position: Point2<f64>,
    index: u32,
}

impl HasPosition for Site {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.position
    }
}

/// What retriangulation made and dropped.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RetriangulateStats {
    /// Triangles of the x-y Delaunay triangulation, before dropping any.
    pub delaunay_triangles: usize,
    /// Triangles dropped for not lying over the scan's footprint.
    pub dropped_off_footprint: usize,
    /// Triangles dropped for an x-y edge over `max_edge_factor` median edges.
    pub dropped_long_edge: usize,
    /// Vertices sharing an x-y position with an earlier one (dropped).
    pub duplicate_sites: usize,
}

/// Re-triangulates `visible` on x-y, keeping triangles over the footprint of
/// `footprint` (a mesh covering the scan, openings excluded).
pub fn retriangulate(
    visible: &TriMesh,
    footprint: &TriMesh,
    cfg: &RetriangulateConfig,
) -> Result<(TriMesh, RetriangulateStats), String> {
    let sites: Vec<Site> = visible
        .vertices
        .iter()
        .enumerate()
        .map(|(i, v)| Site {
            position: Point2::new(v.x, v.y),
            index: i as u32,
        })
        .collect();
    // bulk_load_stable keeps the first of points sharing an x-y position.
    let dt = DelaunayTriangulation::<Site>::bulk_load_stable(sites)
        .map_err(|e| format!("Delaunay triangulation failed: {e:?}"))?;
    let mut stats = RetriangulateStats {
        duplicate_sites: visible.vertices.len() - dt.num_vertices(),
        ..Default::default()
    };
    let max_edge = cfg.max_edge_factor * median_xy_edge(visible);
    let bvh = Bvh::new(footprint);
    let over_footprint =
        |p: DVec2| bvh.ray_hits(DVec3::new(p.x, p.y, -1e3), DVec3::Z, 0.0, 1e-9, |_, _| true);
    let mut out = TriMesh::new(visible.vertices.clone(), Vec::new());
    for face in dt.inner_faces() {
        stats.delaunay_triangles += 1;
        let idx = face.vertices().map(|v| v.data().index);
        let p = idx.map(|i| visible.vertices[i as usize].truncate());
        let longest = (0..3)
            .map(|k| (p[k] - p[(k + 1) % 3]).length())
            .fold(0.0, f64::max);
        if longest > max_edge {
            stats.dropped_long_edge += 1;
            continue;
        }
        let c = (p[0] + p[1] + p[2]) / 3.0;
        let covered = over_footprint(c)
            && (0..3).all(|k| {
                let mid = 0.5 * (p[k] + p[(k + 1) % 3]);
                over_footprint(mid + 0.05 * (c - mid))
            });
        if !covered {
            stats.dropped_off_footprint += 1;
            continue;
        }
        out.triangles.push(idx);
    }
    out.remove_unused_vertices();
    Ok((out, stats))
}

fn median_xy_edge(mesh: &TriMesh) -> f64 {
    let mut lengths: Vec<f64> = mesh
        .triangles
        .iter()
        .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
        .map(|(a, b)| {
            (mesh.vertices[a as usize].truncate() - mesh.vertices[b as usize].truncate()).length()
        })
        .collect();
    if lengths.is_empty() {
        return f64::INFINITY;
    }
    let mid = lengths.len() / 2;
    *lengths.select_nth_unstable_by(mid, f64::total_cmp).1
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A height-field grid over [-1, 1]^2 with the square hole |x|, |y| < 0.3
    /// and the triangles of one diagonal strip under an "overhang" removed.
    fn holed_grid() -> TriMesh {
        let n = 20;
        let mut m = TriMesh::default();
        for j in 0..=n {
            for i in 0..=n {
                let x = -1.0 + 2.0 * i as f64 / n as f64;
                let y = -1.0 + 2.0 * j as f64 / n as f64;
                m.vertices.push(DVec3::new(x, y, 0.1 * x * y));
            }
        }
        for j in 0..n as u32 {
            for i in 0..n as u32 {
                let a = j * (n as u32 + 1) + i;
                let b = a + n as u32 + 1;
                let c = m.vertices[a as usize] + m.vertices[b as usize + 1];
                if (c.x / 2.0).abs() < 0.3 && (c.y / 2.0).abs() < 0.3 {
                    continue;
                }
                m.triangles.push([a, a + 1, b + 1]);
                m.triangles.push([a, b + 1, b]);
            }
        }
        m
    }

    #[test]
    fn fills_hidden_gaps_keeps_holes_and_faces_up() {
        let scan = holed_grid();
        // The visible part lost a few triangles (as under an overhang).
        let mut visible = scan.clone();
        visible.triangles.retain(|t| {
            let c = visible.vertices[t[0] as usize];
            !(c.x > 0.55 && c.x < 0.75)
        });
        let cfg = RetriangulateConfig {
            max_edge_factor: 6.0,
        };
        let (out, stats) = retriangulate(&visible, &scan, &cfg).unwrap();
        // Area: the grid minus the hole, gap bridged.
        let expected = 4.0 - 0.6 * 0.6;
        let xy_area: f64 = (0..out.triangles.len())
            .map(|t| 0.5 * out.face_normal(t).z)
            .sum();
        assert!((xy_area - expected).abs() < 1e-9, "x-y area {xy_area}");
        assert!(stats.dropped_off_footprint > 0);
        for t in 0..out.triangles.len() {
            assert!(out.face_normal(t).z > 0.0);
        }
        // Nothing over the hole.
        for t in 0..out.triangles.len() {
            let [a, b, c] = out.corners(t);
            let m = (a + b + c) / 3.0;
            assert!(!(m.x.abs() < 0.3 && m.y.abs() < 0.3));
        }
    }
}
