//! `imface.preprocess`: the preprocessing of `imface preprocess` (align by the five landmarks,
//! crop, hidden-surface removal, the x-y re-triangulation, SDF samples) on one scan given as
//! arrays, for users who train.
use crate::arrays;
use crate::work::run_detached;
use imface_data::landmarks::Landmarks;
use imface_data::preprocess::config::PreprocessConfig;
use imface_data::preprocess::scan::preprocess_scan;
use numpy::PyReadonlyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};

/// Preprocesses one scan (`vertices` in mm, `faces`, 5 or 68 `landmarks`) with the settings of
/// `config` (a preprocessing TOML file; default: the embedded `configs/preprocess.toml`) and
/// the sampling `seed`: a dict of `surface` (N, 6: x y z and the normal), `free` (M, 7: x y
/// z, the signed distance and its gradient), the pseudo-watertight mesh `vertices`, `faces`,
/// the five `landmarks`, all in the normalised frame, and the `frame` (rotation quaternion x y
/// z w, translation, scale) that maps the scan there.
#[pyfunction]
#[pyo3(signature = (vertices, faces, landmarks, *, config = None, seed = 0))]
pub fn preprocess<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
    landmarks: PyReadonlyArray2<'py, f64>,
    config: Option<PathBuf>,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let mesh = arrays::mesh(&vertices, &faces, "the scan")?;
    let landmarks = Landmarks(arrays::landmarks(&landmarks)?);
    let out = run_detached(py, None, None, move || {
        let cfg = match &config {
            Some(p) => PreprocessConfig::load(p)?,
            None => PreprocessConfig::default(),
        };
        Ok(preprocess_scan(
            mesh,
            &landmarks,
            &cfg,
            seed,
            Path::new("the scan"),
        )?)
    })?;
    let d = PyDict::new(py);
    d.set_item("surface", arrays::rows_to_numpy(py, &out.surface.data, 6))?;
    d.set_item("free", arrays::rows_to_numpy(py, &out.free.data, 7))?;
    d.set_item("vertices", arrays::to_numpy(py, &out.mesh.vertices))?;
    d.set_item("faces", arrays::faces_to_numpy(py, &out.mesh.triangles))?;
    d.set_item("landmarks", arrays::to_numpy(py, &out.landmarks5))?;
    d.set_item(
        "frame",
        (
            out.transform.rotation.to_array(),
            out.transform.translation.to_array(),
            out.transform.scale,
        ),
    )?;
    Ok(d)
}
