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
use imface_geometry::MeshOptions;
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

/// The model's mean face, as the global search uses it.
#[derive(Debug, Clone)]
pub struct FaceTemplate {
    /// Surface points of its core (normalised frame).
    pub points: Vec<DVec3>,
    /// Their outward normals.
    pub normals: Vec<DVec3>,
    /// Its five landmarks as the model generates them (normalised frame).
    pub landmarks: [DVec3; 5],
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
    /// zero codes for a model without training scans).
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
        let opts = MeshOptions {
            resolution: RESOLUTION,
            ..MeshOptions::default()
        };
        let (mesh, _) = mesh_face(model, &codes, &opts).context("meshing the mean face")?;
        let samples = sample_with_normals(&mesh, SAMPLES, 0)
            .map_err(|e| err!("the mean face of the model: {e}"))?;
        let (points, normals): (Vec<DVec3>, Vec<DVec3>) = samples
            .points
            .into_iter()
            .zip(samples.normals)
            .filter(|(p, _)| p.length() <= CORE_RADIUS && p.y > UPPER_FACE_BELOW_NOSE)
            .unzip();
        if points.len() < SAMPLES / 10 {
            bail!(
                "{}: the mean face has only {} of {SAMPLES} surface samples within {CORE_RADIUS} \
                 of the origin: not a face model to search scans with",
                model.run.display(),
                points.len()
            );
        }
        let cond = model.condition(&[&codes]);
        let eta = to_vec(cond.landmarks.reshape([1, 15]));
        let landmarks = std::array::from_fn(|i| {
            DVec3::new(
                eta[3 * i] as f64,
                eta[3 * i + 1] as f64,
                eta[3 * i + 2] as f64,
            )
        });
        Ok(Self {
            points,
            normals,
            landmarks,
        })
    }
}
