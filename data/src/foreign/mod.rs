//! Foreign scans: a clean synthetic scan (ICT-FaceKit, millimetres, with its 68 or 5
//! landmarks) turned into the kind of scan a user brings from another rig, so that a
//! robustness suite can fit both with the face model and see what each difference costs.
//!
//! Each [`Variant`] changes one thing: a narrower crop, a mask without forehead, chin and
//! ears, holes, noise along the normals, another (coarser, Delaunay) triangulation,
//! another vertex order, another pose. Every region is defined in the preprocessing's face
//! frame ([`normalising_transform`] of the five landmarks, scaled back to millimetres), so
//! "the right eye" or "85 mm around the crop centre" mean the same on every scan. The
//! landmarks keep their positions (only [`Variant::Pose`] moves them, with the mesh), and
//! one seed fixes every random choice.
//!
//! Each variant's own code is in the file named after it (`crop` holds the mask too, `holes`
//! the eye, cheek and patch balls); `frame` is the face frame they share.
//!
//! [`normalising_transform`]: crate::preprocess::scan::normalising_transform
mod crop;
mod decimate;
mod frame;
mod holes;
mod noise;
mod pose;
mod reorder;
#[cfg(test)]
mod test_face;

pub use holes::HoleSet;

use crate::preprocess::config::PreprocessConfig;
use crate::{error::DataError, error::Result, landmarks::Landmarks};
use crop::keep_triangles_inside;
use decimate::decimated;
use frame::FaceFrame;
use holes::hole_spheres;
use imface_geometry::TriMesh;
use noise::displaced_along_normals;
use pose::{moved, random_rigid_motion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use reorder::reordered;
use std::path::Path;

/// Fewest vertices a foreign scan may keep.
const MIN_VERTICES: usize = 100;

/// One way of making a scan foreign.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Variant {
    /// The scan as it is (the reference row).
    Full,
    /// Only the triangles whose three vertices lie within `radius_mm` of the crop centre (the
    /// normalised frame's origin, 40 mm behind the nose tip), smaller than the preprocessing
    /// crop's 100 mm.
    Crop {
        /// Radius of the kept sphere around the crop centre, mm.
        radius_mm: f64,
    },
    /// Only a mask of eyes, nose, mouth and cheeks: the triangles whose vertices all lie inside
    /// the ellipse (x/70mm)^2 + ((y+5mm)/60mm)^2 <= 1 of the normalised frame's x-y (x, y
    /// relative to the nose tip), i.e. no forehead, chin, ears or jaw line.
    Mask,
    /// Holes punched: triangles with any vertex inside one of the spheres removed.
    Holes {
        /// Which holes.
        which: HoleSet,
    },
    /// Gaussian noise of `sigma_mm` along each vertex normal.
    Noise {
        /// Standard deviation of the displacement, mm.
        sigma_mm: f64,
    },
    /// About `vertices` vertices kept, spread evenly over the surface (farthest-point
    /// thinning of the surface seen from the front), re-triangulated by Delaunay on the face
    /// frame's x-y, keeping only triangles over the original mesh's footprint.
    Decimate {
        /// How many vertices to keep.
        vertices: usize,
    },
    /// The vertices in a random order (triangles remapped, and their own order and each
    /// triangle's corner rotation shuffled too; orientation kept).
    Reorder,
    /// A random rigid motion of mesh and landmarks: any rotation (uniform on SO(3)) and a
    /// translation of up to 500 mm.
    Pose,
}

impl Variant {
    /// A short name for directories and table rows, e.g. "full", "crop85", "mask",
    /// "holes_eye", "noise0.2", "decimate4000", "reorder", "pose".
    pub fn name(&self) -> String {
        match self {
            Variant::Full => "full".into(),
            Variant::Crop { radius_mm } => format!("crop{radius_mm}"),
            Variant::Mask => "mask".into(),
            Variant::Holes { which } => format!("holes_{}", which.name()),
            Variant::Noise { sigma_mm } => format!("noise{sigma_mm}"),
            Variant::Decimate { vertices } => format!("decimate{vertices}"),
            Variant::Reorder => "reorder".into(),
            Variant::Pose => "pose".into(),
        }
    }

    /// The robustness suite's standard list: Full, Crop 85, Crop 70, Mask, Holes Eye, Holes
    /// Cheek, Holes Patches, Noise 0.1, Noise 0.3, Decimate 4000, Reorder, Pose.
    pub fn suite() -> Vec<Variant> {
        vec![
            Variant::Full,
            Variant::Crop { radius_mm: 85.0 },
            Variant::Crop { radius_mm: 70.0 },
            Variant::Mask,
            Variant::Holes {
                which: HoleSet::Eye,
            },
            Variant::Holes {
                which: HoleSet::Cheek,
            },
            Variant::Holes {
                which: HoleSet::Patches,
            },
            Variant::Noise { sigma_mm: 0.1 },
            Variant::Noise { sigma_mm: 0.3 },
            Variant::Decimate { vertices: 4000 },
            Variant::Reorder,
            Variant::Pose,
        ]
    }

    /// Why the variant's parameter cannot be used, if it cannot.
    fn parameter_error(&self) -> Option<String> {
        match *self {
            Variant::Crop { radius_mm } if !(radius_mm.is_finite() && radius_mm > 0.0) => Some(
                format!("crop radius {radius_mm} mm is not a positive length"),
            ),
            Variant::Noise { sigma_mm } if !(sigma_mm.is_finite() && sigma_mm >= 0.0) => {
                Some(format!("noise sigma {sigma_mm} mm is not a length >= 0"))
            }
            _ => None,
        }
    }
}

/// The foreign scan of `mesh` (mm) with `landmarks` (its 5 or 68, mm): the mesh changed as
/// `variant` says, unused vertices dropped, and its landmarks (unchanged positions, except
/// under [`Variant::Pose`], which moves them with the mesh). `seed` fixes every random
/// choice. `source` names the scan in errors. Errors (naming `source`) when the landmarks are
/// neither 5 nor 68, a vertex is not finite, the mesh has no triangles, a parameter is out of
/// range, or the variant leaves no triangle or fewer than 100 vertices.
pub fn make_foreign(
    mesh: &TriMesh,
    landmarks: &Landmarks,
    variant: &Variant,
    seed: u64,
    source: &Path,
) -> Result<(TriMesh, Landmarks)> {
    let fail = |message: String| DataError::invalid(source, message);
    if let Some(message) = variant.parameter_error() {
        return Err(fail(message));
    }
    if let Some(i) = mesh.first_non_finite() {
        return Err(fail(format!("vertex {i} is not finite")));
    }
    if mesh.triangles.is_empty() {
        return Err(fail("the mesh has no triangles".into()));
    }
    let cfg = PreprocessConfig::default();
    let frame = FaceFrame::new(landmarks, &cfg, source)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut moved_landmarks = landmarks.clone();
    let mut out = match variant {
        Variant::Full => mesh.clone(),
        Variant::Crop { radius_mm } => {
            keep_triangles_inside(mesh, |p| frame.to_frame.apply(p).length() <= *radius_mm)
        }
        Variant::Mask => keep_triangles_inside(mesh, |p| frame.in_mask(frame.to_frame.apply(p))),
        Variant::Holes { which } => {
            let holes = hole_spheres(*which, mesh, &frame, &mut rng).map_err(fail)?;
            keep_triangles_inside(mesh, |p| {
                let q = frame.to_frame.apply(p);
                !holes.iter().any(|h| h.contains(q))
            })
        }
        Variant::Noise { sigma_mm } => displaced_along_normals(mesh, *sigma_mm, &mut rng),
        Variant::Decimate { vertices } => {
            decimated(mesh, *vertices, &frame, &cfg, &mut rng).map_err(fail)?
        }
        Variant::Reorder => reordered(mesh, &mut rng),
        Variant::Pose => {
            let motion = random_rigid_motion(&mut rng);
            for p in &mut moved_landmarks.0 {
                *p = motion.apply(*p);
            }
            moved(mesh, &motion)
        }
    };
    out.remove_unused_vertices();
    check_enough_left(&out, variant).map_err(fail)?;
    Ok((out, moved_landmarks))
}

/// Which vertices some triangle uses.
fn used_vertices(mesh: &TriMesh) -> Vec<bool> {
    let mut used = vec![false; mesh.vertices.len()];
    for &v in mesh.triangles.iter().flatten() {
        used[v as usize] = true;
    }
    used
}

/// Why a foreign scan is too little to fit, if it is.
fn check_enough_left(mesh: &TriMesh, variant: &Variant) -> std::result::Result<(), String> {
    let name = variant.name();
    if mesh.triangles.is_empty() {
        return Err(format!("the foreign variant '{name}' leaves no triangle"));
    }
    if mesh.vertices.len() < MIN_VERTICES {
        return Err(format!(
            "the foreign variant '{name}' leaves {} vertices, fewer than {MIN_VERTICES}",
            mesh.vertices.len()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::test_face::{foreign, test_face, used_input};
    use super::*;

    #[test]
    fn names_suite_and_serde_form() {
        let names: Vec<String> = Variant::suite().iter().map(Variant::name).collect();
        assert_eq!(
            names,
            [
                "full",
                "crop85",
                "crop70",
                "mask",
                "holes_eye",
                "holes_cheek",
                "holes_patches",
                "noise0.1",
                "noise0.3",
                "decimate4000",
                "reorder",
                "pose"
            ]
        );
        let holes = Variant::Holes {
            which: HoleSet::Cheek,
        };
        let json = serde_json::to_string(&holes).unwrap();
        assert_eq!(json, r#"{"kind":"holes","which":"cheek"}"#);
        let crop: Variant = serde_json::from_str(r#"{"kind":"crop","radius_mm":85.0}"#).unwrap();
        assert_eq!(crop, Variant::Crop { radius_mm: 85.0 });
    }

    #[test]
    fn full_is_the_scan_without_its_unused_vertices() {
        let (out, landmarks) = foreign(&Variant::Full, 0);
        assert_eq!(out, used_input());
        assert_eq!(landmarks, test_face().1);
    }

    #[test]
    fn same_seed_same_scan_other_seed_other_random_choices() {
        let (mesh, landmarks) = test_face();
        let run =
            |v: &Variant, seed| make_foreign(&mesh, &landmarks, v, seed, Path::new("s")).unwrap();
        for variant in Variant::suite() {
            let a = run(&variant, 3);
            assert_eq!(a, run(&variant, 3), "{}", variant.name());
            let random = matches!(
                variant,
                Variant::Holes {
                    which: HoleSet::Patches
                } | Variant::Noise { .. }
                    | Variant::Decimate { .. }
                    | Variant::Reorder
                    | Variant::Pose
            );
            assert_eq!(a != run(&variant, 4), random, "{}", variant.name());
        }
    }

    #[test]
    fn emptying_variants_and_bad_input_are_errors_naming_the_scan() {
        let (mesh, landmarks) = test_face();
        let source = Path::new("scans/007/smile.obj");
        let message = |v: &Variant, landmarks: &Landmarks| {
            make_foreign(&mesh, landmarks, v, 0, source)
                .unwrap_err()
                .to_string()
        };
        let crop = message(&Variant::Crop { radius_mm: 1.0 }, &landmarks);
        assert!(crop.starts_with("scans/007/smile.obj: "), "{crop}");
        assert!(crop.contains("crop1"), "{crop}");
        let few = message(&Variant::Decimate { vertices: 50 }, &landmarks);
        assert!(few.contains("fewer than 100"), "{few}");
        let negative = message(&Variant::Noise { sigma_mm: -1.0 }, &landmarks);
        assert!(negative.starts_with("scans/007/smile.obj: "), "{negative}");
        let four = Landmarks(landmarks.0[..4].to_vec());
        let wrong = message(&Variant::Full, &four);
        assert!(wrong.contains("expected 5 or 68 landmarks"), "{wrong}");
        let points = TriMesh::new(mesh.vertices.clone(), Vec::new());
        for variant in Variant::suite() {
            let err = make_foreign(&points, &landmarks, &variant, 0, source).unwrap_err();
            assert!(err.to_string().contains("no triangles"), "{err}");
        }
    }
}
