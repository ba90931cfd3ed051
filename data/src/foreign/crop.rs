//! Crop and mask: the scan cut down to the triangles whose vertices all lie in a region of
//! the face frame (a ball around the crop centre, an ellipse over eyes, nose, mouth and
//! cheeks). Holes cut with the same tool, keeping what lies outside their balls.
use super::frame::FaceFrame;
use glam::DVec3;
use imface_geometry::TriMesh;

/// Half axes of the mask ellipse on the frame's x-y, and how far below the nose tip its
/// centre lies.
const MASK_HALF_WIDTH_MM: f64 = 70.0;
const MASK_HALF_HEIGHT_MM: f64 = 60.0;
const MASK_CENTRE_BELOW_NOSE_MM: f64 = 5.0;

impl FaceFrame {
    /// Whether a frame point lies over the mask ellipse of [`Variant::Mask`].
    ///
    /// [`Variant::Mask`]: super::Variant::Mask
    pub(super) fn in_mask(&self, p: DVec3) -> bool {
        let x = (p.x - self.nose_tip().x) / MASK_HALF_WIDTH_MM;
        let y = (p.y - self.nose_tip().y + MASK_CENTRE_BELOW_NOSE_MM) / MASK_HALF_HEIGHT_MM;
        x * x + y * y <= 1.0
    }
}

/// The mesh with only the triangles whose three vertices pass `inside` (raw coordinates).
pub(super) fn keep_triangles_inside(mesh: &TriMesh, inside: impl Fn(DVec3) -> bool) -> TriMesh {
    let flags: Vec<bool> = mesh.vertices.iter().map(|p| inside(*p)).collect();
    let mut out = mesh.clone();
    out.triangles
        .retain(|t| t.iter().all(|&v| flags[v as usize]));
    out
}

#[cfg(test)]
mod tests {
    use super::super::Variant;
    use super::super::decimate::position_key;
    use super::super::test_face::{face_z, foreign, frame_of, in_mouth_opening, keys, test_face};
    use crate::landmarks::NOSE_TIP;
    use glam::DVec3;
    use imface_geometry::registration::align::Similarity;

    #[test]
    fn crop_keeps_only_vertices_within_the_radius_of_the_crop_centre() {
        let (input, landmarks) = test_face();
        let centre = Similarity::inverse(&frame_of(&landmarks)).apply(DVec3::ZERO);
        assert!(
            centre.distance(DVec3::new(0.0, 0.0, -40.0)) < 1.0,
            "{centre}"
        );
        let mut triangles = vec![input.triangles.len()];
        for r in [85.0, 70.0] {
            let (out, kept_landmarks) = foreign(&Variant::Crop { radius_mm: r }, 0);
            assert_eq!(kept_landmarks, landmarks);
            assert!(out.vertices.iter().all(|p| p.distance(centre) <= r + 1e-9));
            let kept = keys(&out);
            let just_outside: Vec<&DVec3> = input
                .vertices
                .iter()
                .filter(|p| (r + 4.0..=r + 6.0).contains(&p.distance(centre)))
                .collect();
            assert!(just_outside.len() > 50, "{}", just_outside.len());
            assert!(
                just_outside
                    .iter()
                    .all(|p| !kept.contains(&position_key(**p)))
            );
            // Well inside the sphere nothing is lost.
            let well_inside = input
                .vertices
                .iter()
                .filter(|p| p.distance(centre) < r - 2.0 && !in_mouth_opening(p.x, p.y));
            assert!(
                well_inside
                    .into_iter()
                    .all(|p| kept.contains(&position_key(*p)))
            );
            triangles.push(out.triangles.len());
        }
        assert!(triangles.windows(2).all(|w| w[1] < w[0]), "{triangles:?}");
    }

    #[test]
    fn mask_keeps_the_nose_and_drops_forehead_and_chin() {
        let (out, landmarks) = foreign(&Variant::Mask, 0);
        let kept = keys(&out);
        let at = |x: f64, y: f64| position_key(DVec3::new(x, y, face_z(x, y)));
        assert!(kept.contains(&at(0.0, 0.0)), "nose tip");
        assert!(kept.contains(&at(-50.0, -20.0)), "right cheek");
        assert!(!kept.contains(&at(0.0, 60.0)), "forehead");
        assert!(!kept.contains(&at(0.0, -75.0)), "chin");
        assert!(!kept.contains(&at(-80.0, 0.0)), "right side");
        let frame = frame_of(&landmarks);
        let nose = frame.apply(landmarks.0[NOSE_TIP]);
        for p in &out.vertices {
            let q = frame.apply(*p) - nose;
            let e = (q.x / 70.0).powi(2) + ((q.y + 5.0) / 60.0).powi(2);
            assert!(e <= 1.0 + 1e-12, "{p} outside the mask ({e})");
        }
    }
}
