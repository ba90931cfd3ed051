//! Points on a mesh surface for the metrics: area-uniform, seeded, the
//! preprocessing crate's sampler (the same one that made the training
//! samples) with its f32 output widened back to f64.
use anyhow::{Result, ensure};
use glam::DVec3;
use imface_data::TriMesh;
use imface_data::preprocess::sampling::sample_surface;

/// Surface samples with the normal of the triangle each lies on (oriented
/// n_z >= 0, which point-to-plane ICP does not mind).
#[derive(Debug, Clone, PartialEq)]
pub struct Samples {
    pub points: Vec<DVec3>,
    pub normals: Vec<DVec3>,
}

/// `n` area-uniform points on `mesh`; an error for a mesh without area.
pub fn sample_points(mesh: &TriMesh, n: usize, seed: u64) -> Result<Vec<DVec3>> {
    Ok(sample_with_normals(mesh, n, seed)?.points)
}

/// [`sample_points`] with normals.
pub fn sample_with_normals(mesh: &TriMesh, n: usize, seed: u64) -> Result<Samples> {
    let area = mesh.area();
    ensure!(
        area.is_finite() && area > 0.0,
        "the mesh has no surface to sample ({} vertices, {} triangles, area {area})",
        mesh.vertices.len(),
        mesh.triangles.len()
    );
    let a = sample_surface(mesh, n, seed);
    let column = |r: usize, c: usize| {
        let p = &a.row(r)[c..c + 3];
        DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    };
    Ok(Samples {
        points: (0..a.rows).map(|r| column(r, 0)).collect(),
        normals: (0..a.rows).map(|r| column(r, 3)).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_lie_on_the_mesh_spread_by_area() {
        // Two triangles of areas 1/2 and 3/2 side by side in z = 0.
        let m = TriMesh::new(
            vec![
                DVec3::ZERO,
                DVec3::X,
                DVec3::Y,
                DVec3::new(2.0, 0.0, 0.0),
                DVec3::new(5.0, 0.0, 0.0),
                DVec3::new(2.0, 1.0, 0.0),
            ],
            vec![[0, 1, 2], [3, 4, 5]],
        );
        let p = sample_points(&m, 20_000, 3).unwrap();
        assert_eq!(p.len(), 20_000);
        assert!(p.iter().all(|p| p.z == 0.0));
        let right = p.iter().filter(|p| p.x >= 2.0).count() as f64 / 20_000.0;
        assert!(
            (right - 0.75).abs() < 0.02,
            "share on the larger triangle {right}"
        );
        assert_eq!(p, sample_points(&m, 20_000, 3).unwrap(), "seeded");
        let s = sample_with_normals(&m, 100, 3).unwrap();
        assert!(s.normals.iter().all(|n| *n == DVec3::Z));
    }

    #[test]
    fn empty_mesh_is_an_error() {
        assert!(sample_points(&TriMesh::default(), 10, 0).is_err());
    }
}
