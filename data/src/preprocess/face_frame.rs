//! Is this a face? Checks of a scan's five landmarks and of what the crop kept, before any
//! samples are drawn, so that a wrong landmark file, a scan in other units or a fragment of a
//! mesh fails with its reason instead of becoming a flipped or empty training scan.
//!
//! The bounds are wide on purpose (they must pass every real face, children's and
//! non-frontal scans included): the reference face of `configs/preprocess.toml` has an
//! outer-eye distance of 89 mm, eyes-to-mouth 70 mm (0.78 of it), a mouth 51 mm wide (0.57)
//! and the nose tip 37 mm (0.41) in front of the other four landmarks.
use super::config::PreprocessConfig;
use crate::landmarks::FIVE_NAMES;
use glam::DVec3;
use imface_geometry::TriMesh;
use imface_geometry::registration::align::fit;

/// Outer-eye distances a metric face can have, in mm (used when scale is not fitted).
const EYE_DISTANCE_MM: std::ops::RangeInclusive<f64> = 50.0..=150.0;
/// Eyes-to-mouth distance over the eye distance.
const EYES_TO_MOUTH: std::ops::RangeInclusive<f64> = 0.3..=1.5;
/// Mouth width over the eye distance.
const MOUTH_WIDTH: std::ops::RangeInclusive<f64> = 0.2..=1.1;
/// Least height of the nose tip in front of the eye-mouth plane, over the eye distance.
const NOSE_HEIGHT: f64 = 0.05;
/// Largest distance of a landmark from the nearest mesh vertex, over the eye distance.
const OFF_SURFACE: f64 = 0.15;
/// Largest RMS distance of the aligned landmarks from the reference, over its eye distance.
const ALIGNMENT_RMS: f64 = 0.3;
/// Least triangles and area (in crop-radius units, the crop disc is pi) a face keeps.
const MIN_TRIANGLES: usize = 100;
const MIN_AREA: f64 = 0.05;

/// Why five raw landmarks (scan units) on `mesh` do not form a plausible face frame.
pub fn check_landmarks(
    five: &[DVec3; 5],
    mesh: &TriMesh,
    cfg: &PreprocessConfig,
) -> Result<(), String> {
    let [right_eye, left_eye, nose, right_mouth, left_mouth] = *five;
    let eyes = left_eye.distance(right_eye);
    if eyes.is_nan() || eyes <= 0.0 {
        return Err("the two outer eye corners are the same point".into());
    }
    if !cfg.align.scale && !EYE_DISTANCE_MM.contains(&eyes) {
        return Err(format!(
            "the outer eye corners are {eyes:.3} units apart, where a face has {}-{} mm \
             (is the scan in mm? set align.scale = true for other units)",
            EYE_DISTANCE_MM.start(),
            EYE_DISTANCE_MM.end()
        ));
    }
    let eye_mid = (left_eye + right_eye) / 2.0;
    let mouth_mid = (left_mouth + right_mouth) / 2.0;
    let ratio = |x: f64| x / eyes;
    let down = ratio(eye_mid.distance(mouth_mid));
    if !EYES_TO_MOUTH.contains(&down) {
        return Err(format!(
            "the mouth is {down:.2} eye distances from the eyes, where a face has {}-{}",
            EYES_TO_MOUTH.start(),
            EYES_TO_MOUTH.end()
        ));
    }
    let mouth = ratio(left_mouth.distance(right_mouth));
    if !MOUTH_WIDTH.contains(&mouth) {
        return Err(format!(
            "the mouth is {mouth:.2} eye distances wide, where a face has {}-{}",
            MOUTH_WIDTH.start(),
            MOUTH_WIDTH.end()
        ));
    }
    // Right-to-left across, mouth-to-eyes up: their cross product points out of the face.
    let front = (left_eye - right_eye)
        .cross(eye_mid - mouth_mid)
        .normalize_or_zero();
    let others = (right_eye + left_eye + right_mouth + left_mouth) / 4.0;
    let height = ratio((nose - others).dot(front));
    if height < NOSE_HEIGHT {
        return Err(format!(
            "the nose tip is {:.2} eye distances {} the plane of the eyes and mouth, where a \
             face has it in front (are left and right, or eyes and mouth, swapped?)",
            height.abs(),
            if height < 0.0 {
                "behind"
            } else {
                "in front of"
            },
        ));
    }
    let reference = cfg.align.reference();
    let reference_eyes = reference[0].distance(reference[1]);
    let align = fit(five, &reference, true);
    let rms = (five
        .iter()
        .zip(&reference)
        .map(|(p, r)| align.apply(*p).distance_squared(*r))
        .sum::<f64>()
        / 5.0)
        .sqrt();
    if rms > ALIGNMENT_RMS * reference_eyes {
        return Err(format!(
            "the landmarks fit the reference face only to {:.2} eye distances RMS \
             (are they in the order {}?)",
            rms / reference_eyes,
            FIVE_NAMES.join(", ")
        ));
    }
    for (p, name) in five.iter().zip(FIVE_NAMES) {
        let nearest = mesh
            .vertices
            .iter()
            .map(|v| v.distance_squared(*p))
            .fold(f64::INFINITY, f64::min)
            .sqrt();
        if nearest > OFF_SURFACE * eyes {
            return Err(format!(
                "landmark {name} is {nearest:.3} units from the nearest vertex of the mesh \
                 ({:.2} eye distances): the landmarks are not on this scan",
                nearest / eyes
            ));
        }
    }
    Ok(())
}

/// Why what the crop kept (normalised units) is not enough of a face to sample.
pub fn check_crop(visible: &TriMesh) -> Result<(), String> {
    let area = visible.area();
    if visible.triangles.len() < MIN_TRIANGLES || area < MIN_AREA {
        return Err(format!(
            "only {} triangles ({:.1}% of the crop disc) are visible after the crop, where a \
             face keeps at least {MIN_TRIANGLES} over {:.0}%: a fragment, or landmarks off the face?",
            visible.triangles.len(),
            100.0 * area / std::f64::consts::PI,
            100.0 * MIN_AREA / std::f64::consts::PI
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference landmarks on a dense grid through them (a stand-in for the face).
    fn face() -> ([DVec3; 5], TriMesh, PreprocessConfig) {
        let cfg = PreprocessConfig::default();
        let five = cfg.align.reference();
        let mut vertices: Vec<DVec3> = five.to_vec();
        for i in -10..=10 {
            for j in -10..=10 {
                vertices.push(DVec3::new(i as f64 * 8.0, j as f64 * 8.0, -40.0));
            }
        }
        (five, TriMesh::new(vertices, vec![[0, 1, 2]]), cfg)
    }

    #[test]
    fn the_reference_face_moved_and_turned_passes() {
        let (five, mesh, cfg) = face();
        assert_eq!(check_landmarks(&five, &mesh, &cfg), Ok(()));
        let turn = glam::DQuat::from_euler(glam::EulerRot::YXZ, 0.7, -0.4, 2.0);
        let moved = five.map(|p| turn * p + DVec3::new(300.0, -20.0, 5.0));
        let mut mesh = mesh;
        mesh.map_vertices(|p| turn * p + DVec3::new(300.0, -20.0, 5.0));
        assert_eq!(check_landmarks(&moved, &mesh, &cfg), Ok(()));
    }

    #[test]
    fn implausible_frames_fail_with_their_reason() {
        let (five, mesh, cfg) = face();
        let fails = |five: [DVec3; 5], mesh: &TriMesh, cfg: &PreprocessConfig, why: &str| {
            let err = check_landmarks(&five, mesh, cfg).expect_err(why);
            assert!(err.contains(why), "{why}: {err}");
        };
        fails([five[2]; 5], &mesh, &cfg, "the same point");
        let small = five.map(|p| p * 1e-3);
        let mut small_mesh = mesh.clone();
        small_mesh.map_vertices(|p| p * 1e-3);
        fails(small, &small_mesh, &cfg, "is the scan in mm?");
        // Other units pass with a fitted scale.
        let mut scaled = cfg.clone();
        scaled.align.scale = true;
        assert_eq!(check_landmarks(&small, &small_mesh, &scaled), Ok(()));
        // Left and right swapped: the nose ends up behind.
        let swapped = [five[1], five[0], five[2], five[4], five[3]];
        fails(swapped, &mesh, &cfg, "behind the plane");
        let mut flat = five;
        flat[2].z = -40.0;
        fails(flat, &mesh, &cfg, "behind the plane");
        let mut low = five;
        low[3].y -= 150.0;
        low[4].y -= 150.0;
        fails(low, &mesh, &cfg, "from the eyes");
        let mut wide = five;
        wide[3].x -= 60.0;
        wide[4].x += 60.0;
        fails(wide, &mesh, &cfg, "wide");
        // Eyes and mouth in the wrong order of the file.
        let order = [five[0], five[3], five[2], five[1], five[4]];
        fails(order, &mesh, &cfg, "");
        // Landmarks of another scan, 60 mm off this one.
        let off = five.map(|p| p + DVec3::new(0.0, 0.0, 60.0));
        fails(
            off,
            &TriMesh::new(mesh.vertices[5..].to_vec(), vec![]),
            &cfg,
            "not on this scan",
        );
    }

    #[test]
    fn a_fragment_is_not_enough_of_a_face() {
        let one = TriMesh::new(vec![DVec3::ZERO, DVec3::X, DVec3::Y], vec![[0, 1, 2]]);
        assert!(check_crop(&one).unwrap_err().contains("only 1 triangles"));
        // A 20 x 20 grid over [-0.5, 0.5]^2: 800 triangles, area 1.
        let n = 21;
        let vertices = (0..n * n)
            .map(|k| {
                DVec3::new(
                    (k % n) as f64 / 20.0 - 0.5,
                    (k / n) as f64 / 20.0 - 0.5,
                    0.0,
                )
            })
            .collect();
        let mut triangles = vec![];
        for i in 0..20u32 {
            for j in 0..20u32 {
                let a = i * n as u32 + j;
                triangles.push([a, a + 1, a + n as u32]);
                triangles.push([a + 1, a + n as u32 + 1, a + n as u32]);
            }
        }
        assert_eq!(check_crop(&TriMesh::new(vertices, triangles)), Ok(()));
    }
}
