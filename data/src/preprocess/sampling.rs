//! SDF samples of a pseudo-watertight mesh:
//! - surface points, area-uniform, with s = 0 and the face normal oriented
//!   n_z >= 0;
//! - free points, uniform in the unit ball, with the distance to the closest
//!   mesh point, signed by the distance vector against +z (positive in
//!   front of the face), and the SDF's gradient direction
//!   sign * (p - closest) / |p - closest|, which always has g_z >= 0.
use crate::io::npy::Array2;
use glam::DVec3;
use imface_geometry::TriMesh;
use imface_geometry::partitioning::bvh::Bvh;
use imface_geometry::sampling::surface_rows;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Columns of the surface array: x y z nx ny nz.
pub const SURFACE_COLUMNS: usize = imface_geometry::sampling::SURFACE_COLUMNS;
/// Columns of the free array: x y z sdf gx gy gz.
pub const FREE_COLUMNS: usize = 7;

/// Area-uniform surface samples; an `n x 6` array (`imface_geometry::sampling`'s rows).
pub fn sample_surface(mesh: &TriMesh, n: usize, seed: u64) -> Array2 {
    Array2::new(n, SURFACE_COLUMNS, surface_rows(mesh, n, seed))
}

/// Signed distance and gradient direction of one point.
pub fn signed_distance(bvh: &Bvh, mesh: &TriMesh, p: DVec3) -> (f64, DVec3) {
    let c = bvh.closest(p).expect("mesh is not empty");
    let offset = p - c.point;
    let d = c.distance_squared.sqrt();
    if d < 1e-12 {
        // On the surface: the gradient is the (upward) face normal.
        let n = mesh.face_normal(c.triangle as usize).normalize_or_zero();
        return (0.0, if n.z < 0.0 { -n } else { n });
    }
    let sign = if offset.z >= 0.0 { 1.0 } else { -1.0 };
    (sign * d, sign * offset / d)
}

/// Points uniform in the unit ball with signed distances; an `n x 7` array.
pub fn sample_free(mesh: &TriMesh, bvh: &Bvh, n: usize, seed: u64) -> Array2 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5A5A_5A5A_5A5A_5A5A);
    let points: Vec<DVec3> =
        std::iter::repeat_with(|| DVec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - 1.0)
            .filter(|p| p.length_squared() <= 1.0)
            .take(n)
            .collect();
    let data: Vec<f32> = points
        .par_iter()
        .flat_map_iter(|&p| {
            let (s, g) = signed_distance(bvh, mesh, p);
            [p.x, p.y, p.z, s, g.x, g.y, g.z].map(|v| v as f32)
        })
        .collect();
    Array2::new(n, FREE_COLUMNS, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plane z = h over [-2, 2]^2 (two triangles).
    fn plane(h: f64) -> TriMesh {
        TriMesh::new(
            vec![
                DVec3::new(-2.0, -2.0, h),
                DVec3::new(2.0, -2.0, h),
                DVec3::new(2.0, 2.0, h),
                DVec3::new(-2.0, 2.0, h),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    /// The cap x^2 + y^2 <= (0.75 r)^2 of the sphere of radius r, lifted
    /// from a fine x-y grid (a height field, as the pipeline makes).
    fn cap(r: f64, n: usize) -> TriMesh {
        let mut m = TriMesh::default();
        let h = 1.5 * r / n as f64;
        for j in 0..=n {
            for i in 0..=n {
                let (x, y) = (-0.75 * r + h * i as f64, -0.75 * r + h * j as f64);
                let z = (r * r - x * x - y * y).max(0.0).sqrt();
                m.vertices.push(DVec3::new(x, y, z));
            }
        }
        let inside = |v: DVec3| v.x * v.x + v.y * v.y <= (0.75 * r).powi(2);
        for j in 0..n as u32 {
            for i in 0..n as u32 {
                let a = j * (n as u32 + 1) + i;
                let b = a + n as u32 + 1;
                for t in [[a, a + 1, b + 1], [a, b + 1, b]] {
                    if t.iter().all(|&v| inside(m.vertices[v as usize])) {
                        m.triangles.push(t);
                    }
                }
            }
        }
        m
    }

    #[test]
    fn plane_distances_signs_and_gradients() {
        let m = plane(0.25);
        let bvh = Bvh::new(&m);
        let free = sample_free(&m, &bvh, 2000, 7);
        for r in 0..free.rows {
            let row = free.row(r);
            let want = row[2] as f64 - 0.25;
            assert!(
                (row[3] as f64 - want).abs() < 1e-6,
                "sdf {} want {want}",
                row[3]
            );
            assert!((row[6] - 1.0).abs() < 1e-6 && row[4].abs() < 1e-6);
            assert!(row[0].powi(2) + row[1].powi(2) + row[2].powi(2) <= 1.0 + 1e-6);
        }
        let surf = sample_surface(&m, 1000, 1);
        for r in 0..surf.rows {
            let row = surf.row(r);
            assert!((row[2] - 0.25).abs() < 1e-7 && row[5] == 1.0);
        }
    }

    #[test]
    fn sphere_cap_distances_match_the_analytic_sphere() {
        let r = 0.6;
        let m = cap(r, 300);
        let bvh = Bvh::new(&m);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..500 {
            // Directions within 30 degrees of +z: the closest sphere point
            // r * p / |p| lies on the cap (which reaches 48.6 degrees).
            let polar = rng.random::<f64>() * 30f64.to_radians();
            let az = rng.random::<f64>() * std::f64::consts::TAU;
            let dir = DVec3::new(polar.sin() * az.cos(), polar.sin() * az.sin(), polar.cos());
            let p = dir * r * (0.4 + 1.1 * rng.random::<f64>());
            let (s, g) = signed_distance(&bvh, &m, p);
            let want = p.length() - r;
            assert!((s - want).abs() < 1e-4, "sdf {s}, analytic {want} at {p}");
            if want.abs() > 0.01 {
                assert!((g - dir).length() < 1e-2, "gradient {g}, analytic {dir}");
            }
        }
    }
}
