//! Holes: the right eye region, one cheek, or random patches kept away from the landmarks,
//! each a set of balls in the face frame whose triangles the scan loses.
use super::frame::FaceFrame;
use super::used_vertices;
use glam::DVec3;
use imface_geometry::TriMesh;
use rand_chacha::ChaCha8Rng;

/// Which holes [`Variant::Holes`] punches.
///
/// [`Variant::Holes`]: super::Variant::Holes
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HoleSet {
    /// The right eye region: a sphere of radius 16 mm at the right eye's centre (from the 68
    /// landmarks 36-41 when present, else 15 mm from the outer corner towards the other eye's
    /// outer corner).
    Eye,
    /// One cheek: a sphere of radius 18 mm at the midpoint of the right outer eye corner and
    /// right mouth corner, moved 12 mm outward (away from the face's midline, along the
    /// frame's x).
    Cheek,
    /// Six random patches of radius 7 mm around random vertices of the face (seeded), kept
    /// away from the five landmarks: no removed vertex lies within 20 mm of one.
    Patches,
}

impl HoleSet {
    /// The set's name as in [`Variant::name`] and the serialised form: "eye", "cheek", "patches".
    ///
    /// [`Variant::name`]: super::Variant::name
    pub fn name(self) -> &'static str {
        match self {
            HoleSet::Eye => "eye",
            HoleSet::Cheek => "cheek",
            HoleSet::Patches => "patches",
        }
    }
}

/// The eye hole, and where the eye's centre lies from its outer corner when only five
/// landmarks are known.
const EYE_HOLE_MM: f64 = 16.0;
const EYE_CENTRE_FROM_CORNER_MM: f64 = 15.0;
/// The right eye's six points among the 68 landmarks.
const RIGHT_EYE_OF_68: std::ops::RangeInclusive<usize> = 36..=41;
/// The cheek hole and how far outward of the eye-corner / mouth-corner midpoint it sits.
const CHEEK_HOLE_MM: f64 = 18.0;
const CHEEK_OUTWARD_MM: f64 = 12.0;
/// Random patches: how many, how large, and the least distance of any removed point from the
/// five landmarks.
const PATCHES: usize = 6;
const PATCH_MM: f64 = 7.0;
const PATCH_LANDMARK_CLEARANCE_MM: f64 = 20.0;

impl FaceFrame {
    /// The centre of the right eye: the mean of the 68 landmarks' right-eye contour, else a
    /// fixed distance from its outer corner towards the other eye's.
    fn right_eye_centre(&self) -> DVec3 {
        if self.all.len() == 68 {
            let contour = &self.all[RIGHT_EYE_OF_68];
            return contour.iter().copied().sum::<DVec3>() / contour.len() as f64;
        }
        let [right_outer, left_outer, ..] = self.five;
        right_outer + EYE_CENTRE_FROM_CORNER_MM * (left_outer - right_outer).normalize()
    }

    /// The centre of the cheek hole: between the right eye and mouth corners, moved outward.
    fn right_cheek_centre(&self) -> DVec3 {
        let mid = 0.5 * (self.five[0] + self.five[3]);
        let outward = (mid.x - self.nose_tip().x).signum();
        mid + DVec3::X * (outward * CHEEK_OUTWARD_MM)
    }
}

/// A ball in the face frame (mm).
#[derive(Debug, Clone, Copy)]
pub(super) struct Sphere {
    centre: DVec3,
    radius: f64,
}

impl Sphere {
    pub(super) fn contains(&self, p: DVec3) -> bool {
        p.distance_squared(self.centre) < self.radius * self.radius
    }
}

/// The holes of a [`HoleSet`], in the face frame.
pub(super) fn hole_spheres(
    which: HoleSet,
    mesh: &TriMesh,
    frame: &FaceFrame,
    rng: &mut ChaCha8Rng,
) -> std::result::Result<Vec<Sphere>, String> {
    Ok(match which {
        HoleSet::Eye => vec![Sphere {
            centre: frame.right_eye_centre(),
            radius: EYE_HOLE_MM,
        }],
        HoleSet::Cheek => vec![Sphere {
            centre: frame.right_cheek_centre(),
            radius: CHEEK_HOLE_MM,
        }],
        HoleSet::Patches => random_patches(mesh, frame, rng)?,
    })
}

/// [`PATCHES`] balls around random face vertices (inside the preprocessing crop) far enough
/// from the five landmarks that none of them loses a vertex within the clearance.
fn random_patches(
    mesh: &TriMesh,
    frame: &FaceFrame,
    rng: &mut ChaCha8Rng,
) -> std::result::Result<Vec<Sphere>, String> {
    let least_distance = PATCH_LANDMARK_CLEARANCE_MM + PATCH_MM;
    let used = used_vertices(mesh);
    let candidates: Vec<DVec3> = mesh
        .vertices
        .iter()
        .zip(&used)
        .filter(|(_, used)| **used)
        .map(|(p, _)| frame.to_frame.apply(*p))
        .filter(|p| p.length() <= frame.crop_radius_mm)
        .filter(|p| frame.five.iter().all(|l| l.distance(*p) >= least_distance))
        .collect();
    if candidates.is_empty() {
        return Err(format!(
            "no vertex of the face lies {least_distance} mm from all five landmarks, \
             nowhere to punch a patch"
        ));
    }
    let chosen = rand::seq::index::sample(rng, candidates.len(), PATCHES.min(candidates.len()));
    Ok(chosen
        .iter()
        .map(|i| Sphere {
            centre: candidates[i],
            radius: PATCH_MM,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::super::decimate::position_key;
    use super::super::test_face::{face_z, foreign, frame_of, keys, test_face, used_input};
    use super::super::{Variant, make_foreign};
    use super::*;
    use crate::landmarks::Landmarks;
    use crate::landmarks::NOSE_TIP;
    use imface_geometry::registration::align::Similarity;
    use std::path::Path;

    /// Checks a hole punched around `centre` (frame mm) of `radius`: nothing left inside,
    /// everything 3-5 mm outside kept.
    fn assert_hole(out: &TriMesh, frame: &Similarity, centre: DVec3, radius: f64) {
        let input = used_input();
        let kept = keys(out);
        let distance = |p: &DVec3| frame.apply(*p).distance(centre);
        assert!(out.vertices.iter().all(|p| distance(p) >= radius));
        let removed = input
            .vertices
            .iter()
            .filter(|p| distance(p) < radius)
            .count();
        assert!(removed > 20, "the hole removed {removed} vertices");
        let rim: Vec<&DVec3> = input
            .vertices
            .iter()
            .filter(|p| (radius + 3.0..=radius + 5.0).contains(&distance(p)))
            .collect();
        assert!(rim.len() > 20);
        assert!(rim.iter().all(|p| kept.contains(&position_key(**p))));
    }

    #[test]
    fn eye_hole_from_five_landmarks_is_15_mm_inward_of_the_outer_corner() {
        let (_, landmarks) = test_face();
        let frame = frame_of(&landmarks);
        let (right, left) = (frame.apply(landmarks.0[0]), frame.apply(landmarks.0[1]));
        let centre = right + 15.0 * (left - right).normalize();
        let (out, _) = foreign(
            &Variant::Holes {
                which: HoleSet::Eye,
            },
            0,
        );
        assert_hole(&out, &frame, centre, 16.0);
    }

    #[test]
    fn eye_hole_from_68_landmarks_is_at_the_eye_contours_centre() {
        let (mesh, five) = test_face();
        let on_face = |p: DVec3| DVec3::new(p.x, p.y, face_z(p.x, p.y));
        let mut all = vec![five.0[NOSE_TIP]; 68];
        for (k, &i) in crate::landmarks::FIVE_OF_68.iter().enumerate() {
            all[i] = five.0[k];
        }
        // A contour whose mean is 20 mm inward and 3 mm up of the outer corner.
        let corner = five.0[0];
        for (i, (dx, dy)) in (37..=41).zip([
            (16.0, 7.6),
            (26.0, 7.6),
            (36.0, 3.6),
            (26.0, -0.4),
            (16.0, -0.4),
        ]) {
            all[i] = on_face(corner + DVec3::new(dx, dy, 0.0));
        }
        let landmarks = Landmarks(all);
        let eye = Variant::Holes {
            which: HoleSet::Eye,
        };
        let (out, kept) = make_foreign(&mesh, &landmarks, &eye, 0, Path::new("s")).unwrap();
        assert_eq!(kept, landmarks);
        let frame = frame_of(&landmarks);
        let centre = landmarks.0[36..=41]
            .iter()
            .map(|p| frame.apply(*p))
            .sum::<DVec3>()
            / 6.0;
        let corner_in_frame = frame.apply(corner);
        assert!(
            (centre.x - corner_in_frame.x - 20.0).abs() < 0.1,
            "{centre}"
        );
        assert_hole(&out, &frame, centre, 16.0);
    }

    #[test]
    fn cheek_hole_is_outward_of_the_eye_mouth_midpoint() {
        let (_, landmarks) = test_face();
        let frame = frame_of(&landmarks);
        let mid = 0.5 * (frame.apply(landmarks.0[0]) + frame.apply(landmarks.0[3]));
        assert!(mid.x < -30.0, "the right side is -x: {mid}");
        let centre = mid - DVec3::new(12.0, 0.0, 0.0);
        let (out, _) = foreign(
            &Variant::Holes {
                which: HoleSet::Cheek,
            },
            0,
        );
        assert_hole(&out, &frame, centre, 18.0);
    }

    #[test]
    fn patches_make_holes_that_keep_away_from_the_landmarks() {
        let input = used_input();
        let (_, landmarks) = test_face();
        let patches = Variant::Holes {
            which: HoleSet::Patches,
        };
        for seed in 0..4 {
            let (out, _) = foreign(&patches, seed);
            let kept = keys(&out);
            let lost: Vec<&DVec3> = input
                .vertices
                .iter()
                .filter(|p| !kept.contains(&position_key(**p)))
                .collect();
            // Six discs of 7 mm on 1.25 mm cells: about 6 * 99 vertices, fewer where they overlap.
            assert!(lost.len() > 150, "seed {seed}: {} lost", lost.len());
            assert!(lost.len() < 6 * 130, "seed {seed}: {} lost", lost.len());
            for p in lost {
                for l in &landmarks.0 {
                    assert!(p.distance(*l) >= 20.0 - 1e-9, "{p} lost, near {l}");
                }
            }
            // The lost area is that of about six discs of 7 mm.
            let lost_area = input.area() - out.area();
            assert!(lost_area > 400.0 && lost_area < 6.0 * 200.0, "{lost_area}");
        }
    }
}
