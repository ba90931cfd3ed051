//! Which part of a fitted face the scan saw: the outputs that tell observed surface from the
//! model's completion.
//!
//! A fitted face is a whole face; its scan may be a narrow crop, have holes, or be a partial
//! head. Each vertex of the fitted mesh is *observed* when the scan supports it
//! ([`imface_geometry::support`]: its closest scan point lies inside the scan, not on the
//! outline nor on a rim, or for a point cloud a cloud point lies within its margin) and lies
//! within [`OBSERVED_MM`] of the scan; every other vertex is the model's completion.
//! `imface fit --mesh` writes `support.npy` beside each `mesh.obj` (per vertex: the distance
//! to the scan in mm, and 1 where observed, 0 where completed), and with `--observed` also
//! `observed.obj`, the triangles whose three vertices are observed. `imface render --observed`
//! greys the completed part out.
use super::targets::read_points;
use imface_data::io::npy::{Array2, read_npy, write_npy};
use imface_data::io::{read_mesh, write_mesh};
use imface_data::preprocess::config::PreprocessConfig;
use imface_geometry::TriMesh;
use imface_geometry::support::{Support, sub_mesh};
use imface_run::error::{Result, bail};
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;

/// Per-vertex support of a fitted mesh, beside it: `(V, 2)` float32, distance to the scan (mm)
/// and observed (1) or completed (0).
pub const SUPPORT_FILE: &str = "support.npy";
/// The observed part of a fitted mesh, beside it.
pub const OBSERVED_MESH: &str = "observed.obj";
/// A supported vertex farther than this from the scan is completion all the same (the surface
/// a fit bridges a gap of the scan with, where the scan's own triangles do not reach).
pub const OBSERVED_MM: f64 = 3.0;

/// How much of a fitted mesh the scan saw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ObservedStats {
    /// Vertices of the fitted mesh.
    pub vertices: usize,
    /// Of those, observed.
    pub observed: usize,
}

/// The support of the scan a fit read from `source` (a preprocessed scan directory, whose
/// `mesh.obj` it is, or a point cloud file, read as the fit read it with `preprocess` and,
/// when its face was found, by the landmarks in `fit_dir`'s located record), in the model's
/// normalised frame.
pub fn support_of_source(
    source: &Path,
    preprocess: &PreprocessConfig,
    fit_dir: &Path,
) -> Result<Arc<Support>> {
    if source.is_dir() {
        let mesh = imface_data::mesh_file::in_dir(source);
        if !mesh.is_file() {
            bail!(
                "{}: no {} to tell the observed part of its fit from",
                source.display(),
                imface_data::mesh_file::MESH
            );
        }
        return Ok(Arc::new(Support::of_mesh(&read_mesh(&mesh)?)));
    }
    // The cloud as the fit read it: the support its target was given.
    let located = super::located::LocatedRecord::read(fit_dir)?;
    let cloud = read_points(source, preprocess, located.as_ref())?;
    Ok(cloud
        .support
        .scan
        .expect("a point cloud's target has its support"))
}

/// Each vertex of `mesh` against `support`: its distance in mm (`mm_per_unit`) and whether it
/// is observed.
pub fn observed_vertices(
    mesh: &TriMesh,
    support: &Support,
    mm_per_unit: f64,
) -> (Vec<f64>, Vec<bool>) {
    mesh.vertices
        .par_iter()
        .map(|v| match support.locate(*v) {
            Some(l) => {
                let mm = l.distance * mm_per_unit;
                (mm, l.supported && mm <= OBSERVED_MM)
            }
            None => (f64::INFINITY, false),
        })
        .unzip()
}

/// Writes [`SUPPORT_FILE`] for `<dir>/mesh.obj` and, with `observed_mesh`, [`OBSERVED_MESH`]
/// (each atomically).
pub fn write_observed(
    dir: &Path,
    support: &Support,
    mm_per_unit: f64,
    observed_mesh: bool,
) -> Result<ObservedStats> {
    let mesh = read_mesh(&imface_data::mesh_file::in_dir(dir))?;
    let (mm, observed) = observed_vertices(&mesh, support, mm_per_unit);
    let rows: Vec<f32> = mm
        .iter()
        .zip(&observed)
        .flat_map(|(d, o)| [*d as f32, if *o { 1.0 } else { 0.0 }])
        .collect();
    write_npy(
        &dir.join(SUPPORT_FILE),
        &Array2::new(mesh.vertices.len(), 2, rows),
    )?;
    if observed_mesh {
        write_mesh(&dir.join(OBSERVED_MESH), &sub_mesh(&mesh, &observed))?;
    }
    Ok(ObservedStats {
        vertices: mesh.vertices.len(),
        observed: observed.iter().filter(|o| **o).count(),
    })
}

/// The observed flags of a mesh's vertices from the [`SUPPORT_FILE`] beside `mesh_file`, when
/// there is one with a row per vertex.
pub fn read_observed(mesh_file: &Path, vertices: usize) -> Result<Option<Vec<bool>>> {
    let path = mesh_file.with_file_name(SUPPORT_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    let a = read_npy(&path)?;
    if a.rows != vertices || a.cols != 2 {
        bail!(
            "{}: {} x {} rows, but {} has {vertices} vertices (expected {vertices} x 2): written for another mesh?",
            path.display(),
            a.rows,
            a.cols,
            mesh_file.display()
        );
    }
    Ok(Some((0..a.rows).map(|r| a.row(r)[1] > 0.5).collect()))
}
