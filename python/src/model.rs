//! A trained model from Python: loading one (a shipped model's name or a training run's
//! directory), fitting scans with it, and its SDF at given codes.
use crate::arrays;
use crate::fitting::{Fit, codes_of, fit_scans, scan_input, sdf_at};
use crate::work::{run_detached, to_py_err};
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use indicatif::ProgressBar;
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::Arc;

/// A trained ImFace model on the CPU.
#[pyclass(module = "imface._imface", frozen)]
pub struct Model {
    inner: Arc<TrainedModel>,
}

/// Loads a model: a shipped model's name (`ict-v5`, the default) or a training run's
/// directory (`imface train --out`), as `imface fit --model` finds it.
#[pyfunction]
#[pyo3(signature = (name_or_path = None))]
pub fn load_model(py: Python<'_>, name_or_path: Option<String>) -> PyResult<Model> {
    let dir = imface_infer::shipped::resolve(name_or_path.as_deref()).map_err(to_py_err)?;
    let inner = run_detached(py, None, None, move || {
        let dev = device(BackendKind::Flex, Precision::F32)?;
        TrainedModel::load(&dir, &dev)
    })?;
    Ok(Model {
        inner: Arc::new(inner),
    })
}

/// The names of the shipped models found where `load_model` looks.
#[pyfunction]
pub fn available_models() -> Vec<String> {
    imface_infer::shipped::available_in(&imface_infer::shipped::search_dirs())
}

/// One scan of `Model._fit`: its name, vertices, faces and landmarks (or none).
type ScanArrays<'py> = (
    String,
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, i64>,
    Option<PyReadonlyArray2<'py, f64>>,
);

#[pymethods]
impl Model {
    /// The model's directory.
    #[getter]
    fn path(&self) -> PathBuf {
        self.inner.run.clone()
    }

    /// The fingerprint of its weights (what codes files name).
    #[getter]
    fn fingerprint(&self) -> &str {
        &self.inner.fingerprint
    }

    /// Entries of each code (z_exp and z_id have as many).
    #[getter]
    fn code_dim(&self) -> usize {
        self.inner.code_dim()
    }

    /// Fits `scans` (name, vertices, faces, landmarks or None) together as `imface fit` does,
    /// with `overrides` (`key=value` as `imface fit --set` takes them), reporting
    /// `on_progress(done, total)` in scan-steps; per scan `(name, Fit or None, error or None)`.
    #[pyo3(signature = (scans, overrides, on_progress = None))]
    #[allow(clippy::type_complexity)]
    fn _fit<'py>(
        &self,
        py: Python<'py>,
        scans: Vec<ScanArrays<'py>>,
        overrides: Vec<String>,
        on_progress: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Vec<(String, Option<Fit>, Option<String>)>> {
        let inputs = scans
            .iter()
            .map(|(name, v, f, l)| scan_input(name, v, f, l.as_ref()))
            .collect::<PyResult<Vec<_>>>()?;
        let bar = ProgressBar::hidden();
        let model = self.inner.clone();
        let worker_bar = bar.clone();
        let fits = run_detached(py, Some(&bar), on_progress, move || {
            fit_scans(model, inputs, overrides, worker_bar)
        })?;
        Ok(fits
            .into_iter()
            .map(|(name, r)| match r {
                Ok(fit) => (name, Some(fit), None),
                Err(e) => (name, None, Some(e)),
            })
            .collect())
    }

    /// The SDF of the face with codes `z_exp`, `z_id` on this (shared) network at `points`
    /// `(N, 3)` of the model's normalised frame, and with `gradients` its gradient.
    #[pyo3(signature = (points, z_exp, z_id, gradients = false))]
    fn _sdf_codes<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        z_exp: PyReadonlyArray1<'py, f32>,
        z_id: PyReadonlyArray1<'py, f32>,
        gradients: bool,
    ) -> PyResult<arrays::SdfArrays<'py>> {
        let p = arrays::points(&points, "points")?;
        let codes = codes_of(
            &self.inner,
            z_exp.as_slice()?.to_vec(),
            z_id.as_slice()?.to_vec(),
        )?;
        let net = self.inner.clone();
        let (d, g) = run_detached(py, None, None, move || {
            Ok::<_, imface_run::error::Error>(sdf_at(&net, &codes, &p, gradients))
        })?;
        Ok(arrays::sdf_to_numpy(
            py,
            &d,
            g.as_deref(),
            1.0,
            glam::DQuat::IDENTITY,
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Model({:?}, fingerprint {})",
            self.inner.run.display().to_string(),
            self.inner.fingerprint
        )
    }
}
