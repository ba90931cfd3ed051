//! Hidden-surface removal: a vertex is hidden when its ray along +z (towards
//! the viewer) hits a triangle that does not contain it. Triangles with a
//! hidden vertex are removed and the test is repeated on what is left until
//! no vertex is hidden, which leaves a surface seen entirely from the front.
use super::config::HiddenConfig;
use glam::DVec3;
use imface_geometry::TriMesh;
use imface_geometry::partitioning::bvh::Bvh;
use rayon::prelude::*;

/// What hidden-surface removal did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HiddenStats {
    /// Remove-and-retest rounds run.
    pub iterations: usize,
    /// Vertices removed over all rounds (hidden, or left in no triangle).
    pub removed_vertices: usize,
}

/// Flags the vertices whose +z ray hits another triangle of the mesh.
pub fn hidden_vertices(mesh: &TriMesh, cfg: &HiddenConfig) -> Vec<bool> {
    let bvh = Bvh::new(mesh);
    (0..mesh.vertices.len() as u32)
        .into_par_iter()
        .map(|v| {
            bvh.ray_hits(
                mesh.vertices[v as usize],
                DVec3::Z,
                cfg.min_distance,
                cfg.barycentric_tolerance,
                |_, tri| !tri.contains(&v),
            )
        })
        .collect()
}

/// Removes hidden surfaces in place.
pub fn remove_hidden(mesh: &mut TriMesh, cfg: &HiddenConfig) -> HiddenStats {
    let mut stats = HiddenStats::default();
    let start = mesh.vertices.len();
    mesh.remove_unused_vertices();
    while stats.iterations < cfg.max_iterations {
        let hidden = hidden_vertices(mesh, cfg);
        stats.iterations += 1;
        if !hidden.contains(&true) {
            break;
        }
        mesh.triangles
            .retain(|t| !t.iter().any(|&v| hidden[v as usize]));
        mesh.remove_unused_vertices();
    }
    stats.removed_vertices = start - mesh.vertices.len();
    stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preprocess::config::PreprocessConfig;

    /// A height field z = 0 on a grid over [-1, 1]^2, plus a flat overhang
    /// (a separate sheet at z = 0.5) over x in [-0.3, 0.3], y in [-0.3, 0.3].
    fn overhang() -> (TriMesh, usize) {
        let mut m = TriMesh::default();
        let n = 20;
        let grid = |m: &mut TriMesh, lo: f64, hi: f64, z: f64, n: usize| {
            let base = m.vertices.len() as u32;
            for j in 0..=n {
                for i in 0..=n {
                    let x = lo + (hi - lo) * i as f64 / n as f64;
                    let y = lo + (hi - lo) * j as f64 / n as f64;
                    m.vertices.push(DVec3::new(x, y, z));
                }
            }
            for j in 0..n as u32 {
                for i in 0..n as u32 {
                    let a = base + j * (n as u32 + 1) + i;
                    let b = a + n as u32 + 1;
                    m.triangles.push([a, a + 1, b + 1]);
                    m.triangles.push([a, b + 1, b]);
                }
            }
        };
        grid(&mut m, -1.0, 1.0, 0.0, n);
        let floor = m.vertices.len();
        grid(&mut m, -0.31, 0.31, 0.5, 4);
        (m, floor)
    }

    #[test]
    fn removes_exactly_the_vertices_under_the_overhang() {
        let (mut m, floor) = overhang();
        let cfg = PreprocessConfig::default().hidden;
        let hidden = hidden_vertices(&m, &cfg);
        for (i, v) in m.vertices.iter().enumerate() {
            let under = i < floor && v.x.abs() <= 0.31 && v.y.abs() <= 0.31;
            assert_eq!(hidden[i], under, "vertex {i} at {v}");
        }
        let expected_hidden = hidden.iter().filter(|h| **h).count();
        assert_eq!(expected_hidden, 7 * 7); // x, y in {-0.3, ..., 0.3} step 0.1
        let stats = remove_hidden(&mut m, &cfg);
        assert_eq!(stats.removed_vertices, expected_hidden);
        assert_eq!(stats.iterations, 2);
        assert!(!hidden_vertices(&m, &cfg).contains(&true));
        // The overhang sheet itself and the open floor stay.
        assert!(m.vertices.iter().any(|v| v.z == 0.5));
        assert_eq!(m.vertices.len(), 21 * 21 - 49 + 25);
    }
}
