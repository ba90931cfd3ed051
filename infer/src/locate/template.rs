//! The face a scan is searched for: the model's mean face (the mean of its training scans'
//! identity codes, neutral), meshed coarsely and sampled with its normals, and the landmarks
//! the model's Landmark-Net gives it, all in the model's normalised frame. Only its upper core
//! is kept: within [`CORE_RADIUS`] of the frame's origin (scans are cropped differently at
//! their edges, not there), and above [`UPPER_FACE_BELOW_NOSE`] (the brow, eyes, nose and
//! upper cheeks, which expressions move least: with the mouth and jaw kept, a smiling scan
//! matched the neutral mean face so loosely that the face turned upside down scored nearly
//! as well; QUALITY.md, "Fitting without landmarks").
use crate::codes::{FaceCodes, Origin};
use crate::face_mesh::mesh_face;
use crate::trained::{TrainedModel, to_vec};
use glam::DVec3;
use imface_geometry::meshing::MeshOptions;
use imface_geometry::sampling::sample_with_normals;
use imface_run::error::{Context, Result, bail, err};

/// The template keeps its surface within this radius of the origin (normalised units).
pub const CORE_RADIUS: f64 = 0.8;
/// The template keeps its surface above this height (normalised y; the nose tip is at 0,
/// the mouth corners near -0.4): the upper lip and everything above it.
pub const UPPER_FACE_BELOW_NOSE: f64 = -0.2;
/// Grid resolution of the template's mesh.
const RESOLUTION: u32 = 64;
/// Points sampled on it (before the core is cut out).
const SAMPLES: usize = 3000;
/// The nose region's radius about the nose tip (normalised units).
pub const NOSE_RADIUS: f64 = 0.3;
/// Training people the best poses are scored against besides the mean face.
pub const PEOPLE: usize = 6;

/// The model's mean face, as the global search uses it.
#[derive(Debug, Clone)]
pub struct FaceTemplate {
    /// Surface points of its core (normalised frame).
    pub points: Vec<DVec3>,
    /// Their outward normals.
    pub normals: Vec<DVec3>,
    /// Its five landmarks as the model generates them (normalised frame).
    pub landmarks: [DVec3; 5],
    /// The points within [`NOSE_RADIUS`] of its nose tip: a face's most telling part, which a
    /// ball or a plane cannot match.
    pub nose: Vec<usize>,
    /// Training people at rest, spread over the identity codes: the search's best poses are
    /// scored again against each (`locate_points`), so that a face far from the mean one is
    /// still found, and found upright.
    pub people: Vec<FaceTemplate>,
}

/// The mean of each code over `codes`.
fn mean(codes: &[&FaceCodes], pick: impl Fn(&FaceCodes) -> &Vec<f32>, dim: usize) -> Vec<f32> {
    let mut m = vec![0.0f32; dim];
    for c in codes {
        for (a, b) in m.iter_mut().zip(pick(c)) {
            *a += b / codes.len() as f32;
        }
    }
    m
}

impl FaceTemplate {
    /// The mean face of `model` (on a plain device): the mean identity code of its training
    /// scans and the mean expression code of the neutral ones (of all, without neutral scans;
    /// zero codes for a model without training scans); with [`PEOPLE`] of its training
    /// people at rest as [`FaceTemplate::people`].
    pub fn of_model(model: &TrainedModel) -> Result<Self> {
        let all = model.all_training_codes()?;
        let dim = model.code_dim();
        let every: Vec<&FaceCodes> = all.iter().collect();
        let neutral: Vec<&FaceCodes> = all.iter().filter(|c| c.neutral).collect();
        let expression_of = if neutral.is_empty() { &every } else { &neutral };
        let codes = FaceCodes::new(
            model,
            "mean face",
            true,
            mean(expression_of, |c| &c.z_exp, dim),
            mean(&every, |c| &c.z_id, dim),
            Origin::Fit,
        );
        let mut template = Self::of_codes(model, &codes)?;
        for person in spread(&codes, &neutral, PEOPLE) {
            template.people.push(Self::of_codes(model, person)?);
        }
        Ok(template)
    }

    /// The face of `codes`, meshed coarsely, its upper core sampled.
    pub fn of_codes(model: &TrainedModel, codes: &FaceCodes) -> Result<Self> {
        let opts = MeshOptions {
            resolution: RESOLUTION,
            ..MeshOptions::default()
        };
        let (mesh, _) =
            mesh_face(model, codes, &opts).with_context(|| format!("meshing {}", codes.name))?;
        let samples = sample_with_normals(&mesh, SAMPLES, 0)
            .map_err(|e| err!("{} of the model: {e}", codes.name))?;
        let (points, normals): (Vec<DVec3>, Vec<DVec3>) = samples
            .points
            .into_iter()
            .zip(samples.normals)
            .filter(|(p, _)| p.length() <= CORE_RADIUS && p.y > UPPER_FACE_BELOW_NOSE)
            .unzip();
        if points.len() < SAMPLES / 10 {
            bail!(
                "{}: {} has only {} of {SAMPLES} surface samples within {CORE_RADIUS} of the \
                 origin: not a face model to search scans with",
                model.run.display(),
                codes.name,
                points.len()
            );
        }
        let cond = model.condition(&[codes]);
        let eta = to_vec(cond.landmarks.reshape([1, 15]));
        let landmarks = std::array::from_fn(|i| {
            DVec3::new(
                eta[3 * i] as f64,
                eta[3 * i + 1] as f64,
                eta[3 * i + 2] as f64,
            )
        });
        let nose = (0..points.len())
            .filter(|&i| points[i].distance(landmarks[2]) < NOSE_RADIUS)
            .collect();
        Ok(Self {
            points,
            normals,
            landmarks,
            nose,
            people: vec![],
        })
    }
}

/// `n` of `faces` spread over the identity codes: each the farthest from `from` and those
/// picked before it.
fn spread<'a>(from: &FaceCodes, faces: &[&'a FaceCodes], n: usize) -> Vec<&'a FaceCodes> {
    let d2 = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>();
    let mut nearest: Vec<f32> = faces.iter().map(|f| d2(&f.z_id, &from.z_id)).collect();
    let mut picked = vec![];
    while picked.len() < n.min(faces.len()) {
        let (i, _) = nearest
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("faces left");
        picked.push(faces[i]);
        for (k, f) in faces.iter().enumerate() {
            nearest[k] = nearest[k].min(d2(&f.z_id, &faces[i].z_id));
        }
    }
    picked
}
