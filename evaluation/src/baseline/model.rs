//! The PCA model and its files. A model directory holds:
//! - `pca.json`: the header ([`Header`]): format tag, vertex and component
//!   counts, the standard deviation of every component, the five landmark
//!   vertices, what it was built from;
//! - `mean.npy`: float32 `(1, 3V)`, the mean face, x y z per vertex;
//! - `identity.npy`: float32 `(K_id, 3V)`, unit-norm identity components;
//! - `expression.npy`: float32 `(K_exp, 3V)`, unit-norm expression
//!   components;
//! - `template.obj`: the mean face as a mesh (its triangles are the model's).
//!
//! Coordinates are in the normalised frame of `imface preprocess`
//! (1 unit = 100 mm). With numpy: `mean + a @ identity + b @ expression`.
use crate::error::{Context, Result, bail, ensure};
use glam::DVec3;
use imface_data::io::npy::{Array2, read_npy, write_npy};
use imface_data::io::{atomic, read_mesh, write_mesh};
use imface_geometry::TriMesh;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The `format` tag of model headers this version reads and writes.
pub const FORMAT: &str = "imface-pca/1";
/// The header file of a model directory.
pub const HEADER: &str = "pca.json";
/// The mean face, float32 `(1, 3V)`.
pub const MEAN: &str = "mean.npy";
/// The identity components, float32 `(K_id, 3V)`.
pub const IDENTITY: &str = "identity.npy";
/// The expression components, float32 `(K_exp, 3V)`.
pub const EXPRESSION: &str = "expression.npy";
/// The mean face as a mesh.
pub const TEMPLATE: &str = "template.obj";

/// `pca.json`: what the arrays of a model directory are and where they came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`FORMAT`].
    pub format: String,
    /// The coordinate frame, in words.
    pub frame: String,
    /// V, the vertices of the topology.
    pub vertices: usize,
    /// K_id, rows of `identity.npy`.
    pub identity_components: usize,
    /// K_exp, rows of `expression.npy`.
    pub expression_components: usize,
    /// Standard deviation of each identity coefficient over the training set.
    pub identity_sigma: Vec<f64>,
    /// Standard deviation of each expression coefficient over the training set.
    pub expression_sigma: Vec<f64>,
    /// Vertices at the five landmarks (eye corners, nose tip, mouth corners).
    pub landmark_vertices: [u32; 5],
    /// Scans the model was built from.
    pub training_scans: usize,
    /// Identities among them.
    pub training_identities: usize,
}

/// The PCA morphable model x(a, b) = mean + U_id a + U_exp b, in the normalised frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PcaModel {
    /// The shared topology's triangles.
    pub triangles: Vec<[u32; 3]>,
    /// 3V coordinates.
    pub mean: Vec<f64>,
    /// Unit-norm rows of 3V.
    pub identity: Vec<Vec<f64>>,
    /// Standard deviation of each identity coefficient.
    pub identity_sigma: Vec<f64>,
    /// Unit-norm rows of 3V.
    pub expression: Vec<Vec<f64>>,
    /// Standard deviation of each expression coefficient.
    pub expression_sigma: Vec<f64>,
    /// Vertices at the five landmarks.
    pub landmark_vertices: [u32; 5],
    /// Scans the model was built from.
    pub training_scans: usize,
    /// Identities among them.
    pub training_identities: usize,
}

impl PcaModel {
    /// V, the vertices of the topology.
    pub fn vertex_count(&self) -> usize {
        self.mean.len() / 3
    }

    /// All components, identity first.
    pub fn basis(&self) -> impl Iterator<Item = (&Vec<f64>, f64)> {
        self.identity
            .iter()
            .zip(self.identity_sigma.iter().copied())
            .chain(
                self.expression
                    .iter()
                    .zip(self.expression_sigma.iter().copied()),
            )
    }

    /// K_id + K_exp, the coefficients of a face.
    pub fn components(&self) -> usize {
        self.identity.len() + self.expression.len()
    }

    /// The vertices for coefficients `c` (identity then expression).
    pub fn shape(&self, c: &[f64]) -> Vec<DVec3> {
        let mut x = self.mean.clone();
        for ((row, _), &ci) in self.basis().zip(c) {
            if ci != 0.0 {
                for (xi, ri) in x.iter_mut().zip(row) {
                    *xi += ci * ri;
                }
            }
        }
        x.chunks(3).map(|p| DVec3::new(p[0], p[1], p[2])).collect()
    }

    /// The mesh for coefficients `c` (identity then expression; missing ones are 0).
    pub fn mesh(&self, c: &[f64]) -> TriMesh {
        TriMesh::new(self.shape(c), self.triangles.clone())
    }

    fn header(&self) -> Header {
        Header {
            format: FORMAT.into(),
            frame: "imface preprocess normalised frame: five-landmark alignment, origin 40 mm behind the nose tip, 1 unit = 100 mm".into(),
            vertices: self.vertex_count(),
            identity_components: self.identity.len(),
            expression_components: self.expression.len(),
            identity_sigma: self.identity_sigma.clone(),
            expression_sigma: self.expression_sigma.clone(),
            landmark_vertices: self.landmark_vertices,
            training_scans: self.training_scans,
            training_identities: self.training_identities,
        }
    }

    /// Writes the model directory (every file atomically, the header last).
    pub fn save(&self, dir: &Path) -> Result<()> {
        let cols = self.mean.len();
        let rows = |r: &[Vec<f64>]| {
            Array2::new(
                r.len(),
                cols,
                r.iter().flatten().map(|v| *v as f32).collect(),
            )
        };
        write_npy(&dir.join(MEAN), &rows(std::slice::from_ref(&self.mean)))?;
        write_npy(&dir.join(IDENTITY), &rows(&self.identity))?;
        write_npy(&dir.join(EXPRESSION), &rows(&self.expression))?;
        write_mesh(&dir.join(TEMPLATE), &self.mesh(&[]))?;
        atomic::write_json(&dir.join(HEADER), &self.header())?;
        Ok(())
    }

    /// Reads a model directory, checking its format and array shapes.
    pub fn load(dir: &Path) -> Result<Self> {
        let hp = dir.join(HEADER);
        let text = std::fs::read_to_string(&hp)
            .with_context(|| format!("{}: cannot read the model header", hp.display()))?;
        let h: Header = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a PCA model header", hp.display()))?;
        if h.format != FORMAT {
            bail!(
                "{}: format {:?}, expected {FORMAT:?}",
                hp.display(),
                h.format
            );
        }
        let cols = 3 * h.vertices;
        let read = |name: &str, rows: usize| -> Result<Vec<Vec<f64>>> {
            let p = dir.join(name);
            let a = read_npy(&p)?;
            ensure!(
                a.rows == rows && a.cols == cols,
                "{}: shape ({}, {}), the header says ({rows}, {cols})",
                p.display(),
                a.rows,
                a.cols
            );
            Ok((0..rows)
                .map(|r| a.row(r).iter().map(|v| *v as f64).collect())
                .collect())
        };
        let mean = read(MEAN, 1)?.remove(0);
        let identity = read(IDENTITY, h.identity_components)?;
        let expression = read(EXPRESSION, h.expression_components)?;
        ensure!(
            h.identity_sigma.len() == identity.len()
                && h.expression_sigma.len() == expression.len(),
            "{}: one sigma per component expected",
            hp.display()
        );
        let tp = dir.join(TEMPLATE);
        let template = read_mesh(&tp)?;
        ensure!(
            template.vertices.len() == h.vertices,
            "{}: {} vertices, the header says {}",
            tp.display(),
            template.vertices.len(),
            h.vertices
        );
        ensure!(
            h.landmark_vertices
                .iter()
                .all(|&v| (v as usize) < h.vertices),
            "{}: landmark vertex out of range",
            hp.display()
        );
        Ok(Self {
            triangles: template.triangles,
            mean,
            identity,
            identity_sigma: h.identity_sigma,
            expression,
            expression_sigma: h.expression_sigma,
            landmark_vertices: h.landmark_vertices,
            training_scans: h.training_scans,
            training_identities: h.training_identities,
        })
    }
}
