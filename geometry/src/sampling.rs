//! Points on a mesh surface: area-uniform and seeded. One sampler serves the training
//! samples (`imface-data` stores its f32 rows) and the metrics (the same rows widened back to
//! f64, so that evaluation draws exactly the points it always drew).
use crate::TriMesh;
use crate::error::{GeometryError, Result};
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Columns of a surface sample row: x y z nx ny nz.
pub const SURFACE_COLUMNS: usize = 6;

/// `n` area-uniform surface samples as rows of [`SURFACE_COLUMNS`] f32 (x y z nx ny nz), the
/// face normal oriented n_z >= 0; the same stream for the same seed (the training samples and
/// the metrics' points come from it).
pub fn surface_rows(mesh: &TriMesh, n: usize, seed: u64) -> Vec<f32> {
    let mut cdf = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0;
    for t in 0..mesh.triangles.len() {
        total += mesh.face_normal(t).length();
        cdf.push(total);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = Vec::with_capacity(n * SURFACE_COLUMNS);
    for _ in 0..n {
        let pick = rng.random::<f64>() * total;
        let t = cdf.partition_point(|c| *c <= pick).min(cdf.len() - 1);
        let [a, b, c] = mesh.corners(t);
        // Uniform barycentric coordinates by the square-root map.
        let (r1, r2) = (rng.random::<f64>().sqrt(), rng.random::<f64>());
        let p = a * (1.0 - r1) + b * (r1 * (1.0 - r2)) + c * (r1 * r2);
        let mut normal = mesh.face_normal(t).normalize_or_zero();
        if normal.z < 0.0 {
            normal = -normal;
        }
        data.extend(
            p.to_array()
                .iter()
                .chain(&normal.to_array())
                .map(|v| *v as f32),
        );
    }
    data
}

/// Surface samples with the normal of the triangle each lies on (oriented
/// n_z >= 0, which point-to-plane ICP does not mind).
#[derive(Debug, Clone, PartialEq)]
pub struct Samples {
    /// The sample positions on the surface.
    pub points: Vec<DVec3>,
    /// Unit normal of each point's triangle, one per point.
    pub normals: Vec<DVec3>,
}

/// `n` area-uniform points on `mesh`; an error for a mesh without area.
pub fn sample_points(mesh: &TriMesh, n: usize, seed: u64) -> Result<Vec<DVec3>> {
    Ok(sample_with_normals(mesh, n, seed)?.points)
}

/// [`sample_points`] with normals.
pub fn sample_with_normals(mesh: &TriMesh, n: usize, seed: u64) -> Result<Samples> {
    let area = mesh.area();
    if !(area.is_finite() && area > 0.0) {
        return Err(GeometryError::NoSurface {
            vertices: mesh.vertices.len(),
            triangles: mesh.triangles.len(),
            area,
        });
    }
    let rows = surface_rows(mesh, n, seed);
    let column = |r: usize, c: usize| {
        let p = &rows[r * SURFACE_COLUMNS + c..r * SURFACE_COLUMNS + c + 3];
        DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    };
    Ok(Samples {
        points: (0..n).map(|r| column(r, 0)).collect(),
        normals: (0..n).map(|r| column(r, 3)).collect(),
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
