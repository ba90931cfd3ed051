//! Pose: mesh and landmarks moved by one random rigid motion, as a scan arrives in its
//! rig's coordinates rather than facing the camera at the origin.
use glam::{DQuat, DVec3};
use imface_geometry::TriMesh;
use imface_geometry::registration::align::Similarity;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Longest translation of a random pose.
const MAX_TRANSLATION_MM: f64 = 500.0;

/// A rotation uniform on SO(3) (a normalised 4-D Gaussian quaternion) and a translation
/// uniform in the ball of [`MAX_TRANSLATION_MM`].
pub(super) fn random_rigid_motion(rng: &mut ChaCha8Rng) -> Similarity {
    let rotation = loop {
        let mut gauss = || -> f64 { rng.sample(StandardNormal) };
        let q = DQuat::from_xyzw(gauss(), gauss(), gauss(), gauss());
        if q.length_squared() > 1e-12 {
            break q.normalize();
        }
    };
    let translation = loop {
        let mut uniform = || 2.0 * rng.random::<f64>() - 1.0;
        let t = DVec3::new(uniform(), uniform(), uniform());
        if t.length_squared() <= 1.0 {
            break t * MAX_TRANSLATION_MM;
        }
    };
    Similarity {
        rotation,
        translation,
        scale: 1.0,
    }
}

/// The mesh moved rigidly, stored normals turned with it.
pub(super) fn moved(mesh: &TriMesh, motion: &Similarity) -> TriMesh {
    let mut out = mesh.clone();
    out.map_vertices(|p| motion.apply(p));
    if let Some(normals) = &mut out.normals {
        for n in normals {
            *n = motion.rotation * *n;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::Variant;
    use super::super::test_face::{foreign, test_face, used_input};
    use super::*;
    use crate::preprocess::config::PreprocessConfig;
    use crate::preprocess::scan::normalising_transform;
    use std::path::Path;

    #[test]
    fn pose_moves_mesh_and_landmarks_rigidly_and_normalising_undoes_it() {
        let input = used_input();
        let (_, landmarks) = test_face();
        let cfg = PreprocessConfig::default();
        let original = normalising_transform(&landmarks.five(Path::new("t")).unwrap(), &cfg);
        let mut angles = Vec::new();
        for seed in 0..3 {
            let (out, moved_landmarks) = foreign(&Variant::Pose, seed);
            assert_eq!(out.triangles, input.triangles);
            for (i, (p, q)) in moved_landmarks.0.iter().zip(&landmarks.0).enumerate() {
                for (p2, q2) in moved_landmarks.0[i + 1..].iter().zip(&landmarks.0[i + 1..]) {
                    assert!((p.distance(*p2) - q.distance(*q2)).abs() < 1e-9);
                }
            }
            let n = input.vertices.len();
            for i in (0..n).step_by(7) {
                let j = (i * 7919 + 13) % n;
                let (d_out, d_in) = (
                    out.vertices[i].distance(out.vertices[j]),
                    input.vertices[i].distance(input.vertices[j]),
                );
                assert!((d_out - d_in).abs() < 1e-9, "{i}-{j}: {d_out} vs {d_in}");
            }
            let shift = out.vertices[0].distance(input.vertices[0]);
            assert!(
                shift > 1.0 && shift < 500.0 + 2.0 * 150.0,
                "moved {shift} mm"
            );
            let back = normalising_transform(&moved_landmarks.five(Path::new("t")).unwrap(), &cfg);
            for (p, q) in out.vertices.iter().zip(&input.vertices) {
                assert!(back.apply(*p).distance(original.apply(*q)) < 1e-6);
            }
            angles.push(fit_rotation_angle(&input, &out));
        }
        // Three random rotations: not all small, not all the same.
        assert!(angles.iter().any(|a| *a > 0.5), "{angles:?}");
        assert!((angles[0] - angles[1]).abs() > 1e-6, "{angles:?}");
    }

    /// The angle of the rotation taking the input's vertices onto the output's.
    fn fit_rotation_angle(input: &TriMesh, out: &TriMesh) -> f64 {
        let m = imface_geometry::registration::align::fit(&input.vertices, &out.vertices, false);
        m.rotation.angle_between(DQuat::IDENTITY)
    }
}
