//! Noise: every vertex moved along its normal by a seeded Gaussian, as a scanner's depth
//! error moves it.
use imface_geometry::TriMesh;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Every vertex moved along its area-weighted normal by N(0, sigma^2); stored normals, if
/// any, recomputed.
pub(super) fn displaced_along_normals(
    mesh: &TriMesh,
    sigma_mm: f64,
    rng: &mut ChaCha8Rng,
) -> TriMesh {
    let normals = mesh.vertex_normals();
    let mut out = mesh.clone();
    for (p, n) in out.vertices.iter_mut().zip(&normals) {
        let g: f64 = rng.sample(StandardNormal);
        *p += *n * (sigma_mm * g);
    }
    if out.normals.is_some() {
        out.normals = Some(out.vertex_normals());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::Variant;
    use super::super::test_face::{foreign, used_input};

    #[test]
    fn noise_moves_each_vertex_along_its_normal_by_sigma() {
        let input = used_input();
        let normals = input.vertex_normals();
        for sigma in [0.1, 0.3] {
            let (out, _) = foreign(&Variant::Noise { sigma_mm: sigma }, 5);
            assert_eq!(out.vertices.len(), input.vertices.len());
            assert_eq!(out.triangles, input.triangles);
            let along: Vec<f64> = out
                .vertices
                .iter()
                .zip(&input.vertices)
                .zip(&normals)
                .map(|((p, q), n)| {
                    let d = *p - *q;
                    let s = d.dot(*n);
                    assert!((d - s * *n).length() < 1e-12, "off the normal: {d}");
                    s
                })
                .collect();
            let n = along.len() as f64;
            let mean = along.iter().sum::<f64>() / n;
            let sd = (along.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / n).sqrt();
            assert!(mean.abs() < 0.03 * sigma, "mean {mean}");
            assert!((sd / sigma - 1.0).abs() < 0.1, "sd {sd} for sigma {sigma}");
        }
    }
}
