//! The test face of the foreign variants' tests: a face-like height field in millimetres
//! with a mouth opening and the five landmarks of the preprocessing's reference, so that its
//! face frame is the reference's, shifted.
use super::decimate::position_key;
use super::{Variant, make_foreign};
use crate::landmarks::Landmarks;
use crate::preprocess::config::PreprocessConfig;
use crate::preprocess::scan::normalising_transform;
use glam::DVec3;
use imface_geometry::TriMesh;
use imface_geometry::registration::align::Similarity;
use std::collections::HashSet;
use std::path::Path;

/// Curvature and tilt of the test face, chosen so that the surface passes through the
/// reference's eye and mouth corners (z = -44.66 and -28.82 mm there).
const CURVE_X: f64 = -0.005714;
const CURVE_Y: f64 = -0.004;
const TILT_Y: f64 = -0.1532;
/// Grid of the test face: 1.25 mm cells over +-100 mm.
const CELLS: usize = 160;
/// The mouth opening of the test face: |x| < 18, |y + 39.3| < 3 (mm).
pub(super) fn in_mouth_opening(x: f64, y: f64) -> bool {
    x.abs() < 18.0 && (y + 39.3).abs() < 3.0
}

/// A face-like height field (mm): a nose bump of 25 mm at the origin on a surface curving
/// back towards the sides, forehead and chin.
pub(super) fn face_z(x: f64, y: f64) -> f64 {
    let nose = 25.0 * (-(x * x + y * y) / (2.0 * 12.0 * 12.0)).exp();
    nose - 25.0 + CURVE_X * x * x + CURVE_Y * y * y + TILT_Y * y
}

/// The test face and its five landmarks: the reference's x-y, on the surface.
pub(super) fn test_face() -> (TriMesh, Landmarks) {
    let mut mesh = TriMesh::height_field([-100.0; 2], [100.0; 2], [CELLS; 2], face_z);
    let vertices = mesh.vertices.clone();
    mesh.triangles.retain(|t| {
        let c = t.iter().map(|&v| vertices[v as usize]).sum::<DVec3>() / 3.0;
        !in_mouth_opening(c.x, c.y)
    });
    let reference = PreprocessConfig::default().align.reference();
    let five = reference.map(|p| DVec3::new(p.x, p.y, face_z(p.x, p.y)));
    (mesh, Landmarks(five.to_vec()))
}

/// The face frame (mm) of the test face, computed here from the preprocessing's own transform.
pub(super) fn frame_of(landmarks: &Landmarks) -> Similarity {
    let cfg = PreprocessConfig::default();
    let five = landmarks.five(Path::new("t")).unwrap();
    normalising_transform(&five, &cfg).then(&Similarity {
        scale: cfg.crop.radius_mm,
        ..Similarity::IDENTITY
    })
}

pub(super) fn foreign(variant: &Variant, seed: u64) -> (TriMesh, Landmarks) {
    let (mesh, landmarks) = test_face();
    make_foreign(&mesh, &landmarks, variant, seed, Path::new("scan.obj")).unwrap()
}

pub(super) fn keys(mesh: &TriMesh) -> HashSet<[u64; 3]> {
    mesh.vertices.iter().map(|p| position_key(*p)).collect()
}

/// The input's used vertices, as the foreign scans keep them.
pub(super) fn used_input() -> TriMesh {
    let (mut mesh, _) = test_face();
    mesh.remove_unused_vertices();
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::landmarks::NOSE_TIP;
    use glam::DQuat;

    #[test]
    fn the_test_face_frame_is_the_reference_shifted() {
        let (_, landmarks) = test_face();
        let frame = frame_of(&landmarks);
        assert!(frame.rotation.angle_between(DQuat::IDENTITY) < 0.01);
        let nose = frame.apply(landmarks.0[NOSE_TIP]);
        assert!(nose.distance(DVec3::new(0.0, 0.0, 40.0)) < 1e-9, "{nose}");
    }
}
