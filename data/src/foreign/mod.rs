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
use crate::landmarks::NOSE_TIP;
use crate::preprocess::config::PreprocessConfig;
use crate::preprocess::hidden::hidden_vertices;
use crate::preprocess::retriangulate::retriangulate;
use crate::preprocess::scan::normalising_transform;
use crate::{DataError, Landmarks, error::Result};
use glam::{DQuat, DVec3};
use imface_geometry::TriMesh;
use imface_geometry::registration::align::Similarity;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::collections::HashMap;
use std::path::Path;

/// Fewest vertices a foreign scan may keep.
const MIN_VERTICES: usize = 100;
/// Half axes of the mask ellipse on the frame's x-y, and how far below the nose tip its
/// centre lies.
const MASK_HALF_WIDTH_MM: f64 = 70.0;
const MASK_HALF_HEIGHT_MM: f64 = 60.0;
const MASK_CENTRE_BELOW_NOSE_MM: f64 = 5.0;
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
/// Longest translation of a random pose.
const MAX_TRANSLATION_MM: f64 = 500.0;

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

/// Which holes [`Variant::Holes`] punches.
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
    pub fn name(self) -> &'static str {
        match self {
            HoleSet::Eye => "eye",
            HoleSet::Cheek => "cheek",
            HoleSet::Patches => "patches",
        }
    }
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

/// The preprocessing's face frame in millimetres: the crop centre (40 mm behind the nose
/// tip) at the origin, +y up, +z towards the viewer, +x the face's left side.
struct FaceFrame {
    /// Raw scan (mm) to the frame: the normalising transform times the crop radius.
    to_frame: Similarity,
    /// Raw scan (mm) to the normalised frame (1 unit = the crop radius).
    to_normalised: Similarity,
    /// The five landmarks in the frame.
    five: [DVec3; 5],
    /// Every landmark (5 or 68) in the frame.
    all: Vec<DVec3>,
    /// The preprocessing crop's radius.
    crop_radius_mm: f64,
}

impl FaceFrame {
    fn new(landmarks: &Landmarks, cfg: &PreprocessConfig, source: &Path) -> Result<Self> {
        let raw_five = landmarks.five(source)?;
        let to_normalised = normalising_transform(&raw_five, cfg);
        let to_frame = to_normalised.then(&Similarity {
            scale: cfg.crop.radius_mm,
            ..Similarity::IDENTITY
        });
        Ok(Self {
            to_frame,
            to_normalised,
            five: raw_five.map(|p| to_frame.apply(p)),
            all: landmarks.0.iter().map(|p| to_frame.apply(*p)).collect(),
            crop_radius_mm: cfg.crop.radius_mm,
        })
    }

    fn nose_tip(&self) -> DVec3 {
        self.five[NOSE_TIP]
    }

    /// Whether a frame point lies over the mask ellipse of [`Variant::Mask`].
    fn in_mask(&self, p: DVec3) -> bool {
        let x = (p.x - self.nose_tip().x) / MASK_HALF_WIDTH_MM;
        let y = (p.y - self.nose_tip().y + MASK_CENTRE_BELOW_NOSE_MM) / MASK_HALF_HEIGHT_MM;
        x * x + y * y <= 1.0
    }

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
struct Sphere {
    centre: DVec3,
    radius: f64,
}

impl Sphere {
    fn contains(&self, p: DVec3) -> bool {
        p.distance_squared(self.centre) < self.radius * self.radius
    }
}

/// The holes of a [`HoleSet`], in the face frame.
fn hole_spheres(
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

/// Which vertices some triangle uses.
fn used_vertices(mesh: &TriMesh) -> Vec<bool> {
    let mut used = vec![false; mesh.vertices.len()];
    for &v in mesh.triangles.iter().flatten() {
        used[v as usize] = true;
    }
    used
}

/// The mesh with only the triangles whose three vertices pass `inside` (raw coordinates).
fn keep_triangles_inside(mesh: &TriMesh, inside: impl Fn(DVec3) -> bool) -> TriMesh {
    let flags: Vec<bool> = mesh.vertices.iter().map(|p| inside(*p)).collect();
    let mut out = mesh.clone();
    out.triangles
        .retain(|t| t.iter().all(|&v| flags[v as usize]));
    out
}

/// Every vertex moved along its area-weighted normal by N(0, sigma^2); stored normals, if
/// any, recomputed.
fn displaced_along_normals(mesh: &TriMesh, sigma_mm: f64, rng: &mut ChaCha8Rng) -> TriMesh {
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

/// About `target` of the input's own vertices, spread evenly over the surface seen from the
/// front, re-triangulated on the normalised frame's x-y over the input's footprint. The
/// result keeps the input's vertex list (and attributes); only its triangles are new.
fn decimated(
    mesh: &TriMesh,
    target: usize,
    frame: &FaceFrame,
    cfg: &PreprocessConfig,
    rng: &mut ChaCha8Rng,
) -> std::result::Result<TriMesh, String> {
    let mut normalised = mesh.clone();
    normalised.map_vertices(|p| frame.to_normalised.apply(p));
    let candidates = front_facing_vertices(&normalised, cfg);
    let kept = farthest_point_thinning(&mesh.vertices, &candidates, target, rng);
    let sites = TriMesh::new(
        kept.iter().map(|&i| normalised.vertices[i]).collect(),
        Vec::new(),
    );
    // The first pass has no edges to measure, so its long-edge test is off; the second
    // measures the first's median edge and drops the slivers across openings.
    let (first, _) = retriangulate(&sites, &normalised, &cfg.retriangulate)?;
    let (second, _) = retriangulate(&first, &normalised, &cfg.retriangulate)?;
    let input_index: HashMap<[u64; 3], u32> = kept
        .iter()
        .map(|&i| (position_key(normalised.vertices[i]), i as u32))
        .collect();
    let mut out = mesh.clone();
    out.triangles = second
        .triangles
        .iter()
        .map(|t| t.map(|v| input_index[&position_key(second.vertices[v as usize])]))
        .collect();
    Ok(out)
}

/// The used vertices that no other part of the surface hides from +z (the surface a
/// frontal rig sees), as indices.
fn front_facing_vertices(normalised: &TriMesh, cfg: &PreprocessConfig) -> Vec<usize> {
    let hidden = hidden_vertices(normalised, &cfg.hidden);
    used_vertices(normalised)
        .iter()
        .zip(&hidden)
        .enumerate()
        .filter(|(_, (used, hidden))| **used && !**hidden)
        .map(|(i, _)| i)
        .collect()
}

/// A point's exact bit pattern, to find a copied vertex again.
fn position_key(p: DVec3) -> [u64; 3] {
    p.to_array().map(f64::to_bits)
}

/// `target` of the `candidates` (indices into `points`), each in turn the one farthest from
/// those already taken, starting from a random one: an even spread, denser nowhere.
fn farthest_point_thinning(
    points: &[DVec3],
    candidates: &[usize],
    target: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<usize> {
    if target >= candidates.len() {
        return candidates.to_vec();
    }
    let mut nearest_taken = vec![f64::INFINITY; candidates.len()];
    let mut kept = Vec::with_capacity(target);
    let mut next = rng.random_range(0..candidates.len());
    while kept.len() < target {
        let taken = points[candidates[next]];
        kept.push(candidates[next]);
        let mut farthest = (next, -1.0);
        for (k, (&c, nearest)) in candidates.iter().zip(&mut nearest_taken).enumerate() {
            *nearest = nearest.min(points[c].distance_squared(taken));
            if *nearest > farthest.1 {
                farthest = (k, *nearest);
            }
        }
        next = farthest.0;
    }
    kept
}

/// The same surface with the vertices in a random order, the triangles in a random order and
/// each triangle's corners rotated at random (so its orientation stays).
fn reordered(mesh: &TriMesh, rng: &mut ChaCha8Rng) -> TriMesh {
    let mut new_of_old: Vec<u32> = (0..mesh.vertices.len() as u32).collect();
    new_of_old.shuffle(rng);
    let mut triangles: Vec<[u32; 3]> = mesh
        .triangles
        .iter()
        .map(|t| {
            let t = t.map(|v| new_of_old[v as usize]);
            let r = rng.random_range(0..3);
            [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
        })
        .collect();
    triangles.shuffle(rng);
    TriMesh {
        vertices: permuted(&mesh.vertices, &new_of_old),
        triangles,
        normals: mesh.normals.as_deref().map(|n| permuted(n, &new_of_old)),
        colors: mesh.colors.as_deref().map(|c| permuted(c, &new_of_old)),
    }
}

/// `items` with item `i` moved to position `new_of_old[i]`.
fn permuted<T: Copy>(items: &[T], new_of_old: &[u32]) -> Vec<T> {
    let mut out = items.to_vec();
    for (item, &new) in items.iter().zip(new_of_old) {
        out[new as usize] = *item;
    }
    out
}

/// A rotation uniform on SO(3) (a normalised 4-D Gaussian quaternion) and a translation
/// uniform in the ball of [`MAX_TRANSLATION_MM`].
fn random_rigid_motion(rng: &mut ChaCha8Rng) -> Similarity {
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
fn moved(mesh: &TriMesh, motion: &Similarity) -> TriMesh {
    let mut out = mesh.clone();
    out.map_vertices(|p| motion.apply(p));
    if let Some(normals) = &mut out.normals {
        for n in normals {
            *n = motion.rotation * *n;
        }
    }
    out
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
    use super::*;
    use std::collections::HashSet;

    /// Curvature and tilt of the test face, chosen so that the surface passes through the
    /// reference's eye and mouth corners (z = -44.66 and -28.82 mm there).
    const CURVE_X: f64 = -0.005714;
    const CURVE_Y: f64 = -0.004;
    const TILT_Y: f64 = -0.1532;
    /// Grid of the test face: 1.25 mm cells over +-100 mm.
    const CELLS: usize = 160;
    /// The mouth opening of the test face: |x| < 18, |y + 39.3| < 3 (mm).
    fn in_mouth_opening(x: f64, y: f64) -> bool {
        x.abs() < 18.0 && (y + 39.3).abs() < 3.0
    }

    /// A face-like height field (mm): a nose bump of 25 mm at the origin on a surface curving
    /// back towards the sides, forehead and chin.
    fn face_z(x: f64, y: f64) -> f64 {
        let nose = 25.0 * (-(x * x + y * y) / (2.0 * 12.0 * 12.0)).exp();
        nose - 25.0 + CURVE_X * x * x + CURVE_Y * y * y + TILT_Y * y
    }

    /// The test face and its five landmarks: the reference's x-y, on the surface.
    fn test_face() -> (TriMesh, Landmarks) {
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
    fn frame_of(landmarks: &Landmarks) -> Similarity {
        let cfg = PreprocessConfig::default();
        let five = landmarks.five(Path::new("t")).unwrap();
        normalising_transform(&five, &cfg).then(&Similarity {
            scale: cfg.crop.radius_mm,
            ..Similarity::IDENTITY
        })
    }

    fn foreign(variant: &Variant, seed: u64) -> (TriMesh, Landmarks) {
        let (mesh, landmarks) = test_face();
        make_foreign(&mesh, &landmarks, variant, seed, Path::new("scan.obj")).unwrap()
    }

    fn keys(mesh: &TriMesh) -> HashSet<[u64; 3]> {
        mesh.vertices.iter().map(|p| position_key(*p)).collect()
    }

    /// The input's used vertices, as the foreign scans keep them.
    fn used_input() -> TriMesh {
        let (mut mesh, _) = test_face();
        mesh.remove_unused_vertices();
        mesh
    }

    #[test]
    fn the_test_face_frame_is_the_reference_shifted() {
        let (_, landmarks) = test_face();
        let frame = frame_of(&landmarks);
        assert!(frame.rotation.angle_between(DQuat::IDENTITY) < 0.01);
        let nose = frame.apply(landmarks.0[NOSE_TIP]);
        assert!(nose.distance(DVec3::new(0.0, 0.0, 40.0)) < 1e-9, "{nose}");
    }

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

    #[test]
    fn decimate_thins_only_the_surface_seen_from_the_front() {
        // A sheet 30 mm under the right cheek, hidden by it from +z.
        let (face, landmarks) = test_face();
        let under = TriMesh::height_field([-60.0, -30.0], [-20.0, 10.0], [32; 2], |x, y| {
            face_z(x, y) - 30.0
        });
        let offset = face.vertices.len() as u32;
        let mut mesh = face.clone();
        mesh.vertices.extend(&under.vertices);
        mesh.triangles
            .extend(under.triangles.iter().map(|t| t.map(|v| v + offset)));
        let variant = Variant::Decimate { vertices: 4000 };
        let (out, _) = make_foreign(&mesh, &landmarks, &variant, 0, Path::new("s")).unwrap();
        let face_keys = keys(&face);
        assert!(
            out.vertices
                .iter()
                .all(|p| face_keys.contains(&position_key(*p)))
        );
        let n = out.vertices.len() as f64;
        assert!((n / 4000.0 - 1.0).abs() < 0.15, "{n} vertices");
    }

    #[test]
    fn decimate_keeps_about_the_target_of_the_input_vertices_over_its_footprint() {
        let input = used_input();
        let target = 4000;
        let (out, _) = foreign(&Variant::Decimate { vertices: target }, 1);
        let n = out.vertices.len() as f64;
        assert!((n / target as f64 - 1.0).abs() < 0.15, "{n} vertices");
        let input_keys = keys(&input);
        assert!(
            out.vertices
                .iter()
                .all(|p| input_keys.contains(&position_key(*p)))
        );
        for t in 0..out.triangles.len() {
            let c = out.corners(t).iter().sum::<DVec3>() / 3.0;
            assert!(
                !in_mouth_opening(c.x, c.y),
                "triangle {t} over the mouth at {c}"
            );
            assert!(
                (c.z - face_z(c.x, c.y)).abs() < 1.0,
                "triangle {t} off the surface at {c}"
            );
            assert!(out.face_normal(t).z > 0.0, "triangle {t} faces away");
        }
        let covered = out.area() / input.area();
        assert!(covered > 0.9 && covered <= 1.0, "covers {covered}");
        // Evenly spread: no two kept vertices closer than half the spacing of an even grid.
        let spacing = (input.area() / target as f64).sqrt();
        let closest = out
            .vertices
            .iter()
            .enumerate()
            .flat_map(|(i, p)| out.vertices[i + 1..].iter().map(move |q| p.distance(*q)))
            .fold(f64::INFINITY, f64::min);
        assert!(
            closest > 0.5 * spacing,
            "closest pair {closest} mm, spacing {spacing}"
        );
    }

    /// Triangles by their corner positions, rotated to start at the smallest: equal lists mean
    /// the same oriented triangles whatever the labels.
    fn oriented_triangles(mesh: &TriMesh) -> Vec<[[u64; 3]; 3]> {
        let mut all: Vec<[[u64; 3]; 3]> = (0..mesh.triangles.len())
            .map(|t| {
                let k = mesh.corners(t).map(position_key);
                let first = (0..3).min_by_key(|&i| k[i]).unwrap();
                [k[first], k[(first + 1) % 3], k[(first + 2) % 3]]
            })
            .collect();
        all.sort_unstable();
        all
    }

    #[test]
    fn reorder_relabels_the_same_oriented_surface() {
        let input = used_input();
        let (out, _) = foreign(&Variant::Reorder, 2);
        let mut a: Vec<[u64; 3]> = input.vertices.iter().map(|p| position_key(*p)).collect();
        let mut b: Vec<[u64; 3]> = out.vertices.iter().map(|p| position_key(*p)).collect();
        let moved = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        assert!(moved > a.len() * 9 / 10, "only {moved} vertices moved");
        a.sort_unstable();
        b.sort_unstable();
        assert_eq!(a, b);
        assert_eq!(oriented_triangles(&out), oriented_triangles(&input));
        assert!((out.area() - input.area()).abs() < 1e-9 * input.area());
        let rotated = (0..out.triangles.len())
            .filter(|&t| out.corners(t)[0] != input.corners(t)[0])
            .count();
        assert!(rotated > out.triangles.len() / 2);
        let up = (0..out.triangles.len()).all(|t| out.face_normal(t).z > 0.0);
        assert!(up, "a triangle turned over");
    }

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
