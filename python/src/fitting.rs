//! Fitting from Python: the scans are written to a private directory as a raw scan directory
//! (OBJ meshes, landmark sidecars where given, a `manifest.csv` naming them) and fitted there by
//! `imface_infer::fit::run::fit_run`, the function behind `imface fit`, with the settings
//! `imface fit` would use for the same flags. So a fit from Python is `imface fit` of the same
//! scan, digit for digit, and [`Fit::save`] writes what `imface fit` writes. (Meshes are
//! written as the program writes OBJ files, coordinates at f32, as its OBJ reader reads them.)
use crate::arrays;
use crate::work::run_detached;
use glam::DVec3;
use imface_data::config_file::Override;
use imface_data::io::write_mesh;
use imface_data::job::Status;
use imface_data::landmarks::Landmarks;
use imface_data::scan_id::ScanId;
use imface_geometry::registration::align::Similarity;
use imface_geometry::{TriMesh, meshing::MeshOptions};
use imface_infer::codes::{CODES_FILE, FaceCodes, Origin};
use imface_infer::face_mesh::mesh_face;
use imface_infer::fit::refine::refined_model_in;
use imface_infer::fit::run::{FIT_FILE, FitRunOptions, PREPROCESSED, fit_run};
use imface_infer::fit::{FitConfig, targets::InputKind};
use imface_infer::trained::TrainedModel;
use imface_run::error::{Context, Error, Result, bail};
use indicatif::ProgressBar;
use numpy::{PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One scan handed to a fit.
pub struct ScanInput {
    /// `<identity>/<expression>`.
    pub id: ScanId,
    pub mesh: TriMesh,
    pub landmarks: Option<Vec<DVec3>>,
}

/// A fitted scan: its codes, the network they belong to (its own, refined, or the shared
/// model's), its landmarks and its frame, and the fit's output directory.
#[pyclass(module = "imface._imface", frozen)]
pub struct Fit {
    name: String,
    /// The fitting run's output directory (removed when the last fit of the run is dropped).
    run: Arc<tempfile::TempDir>,
    /// The network the codes belong to.
    net: Arc<TrainedModel>,
    codes: FaceCodes,
    /// The scan's raw frame to the model's normalised one.
    frame: Similarity,
    /// The fit's landmarks in the scan's frame.
    landmarks: Vec<DVec3>,
    /// Its `fit.json`.
    record: String,
}

/// Fits `scans` with `model` under the `imface fit` settings that `overrides` (`key=value`,
/// as `--set` takes them, applied over the embedded `configs/fit.toml`) make, counting the
/// scan-steps on `bar`; per scan its fit or why it failed, in the order given.
pub fn fit_scans(
    model: Arc<TrainedModel>,
    scans: Vec<ScanInput>,
    overrides: Vec<String>,
    bar: ProgressBar,
) -> Result<Vec<(String, std::result::Result<Fit, String>)>> {
    let overrides: Vec<Override> = overrides.iter().map(|s| s.as_str().into()).collect();
    let cfg = FitConfig::embedded(&overrides)?;
    let run = Arc::new(
        tempfile::Builder::new()
            .prefix("imface-fit-")
            .tempdir()
            .context("cannot create a directory for the fit")?,
    );
    let input = run.path().join("input");
    let out = run.path().join("fit");
    std::fs::create_dir_all(&input).context("cannot create the fit's input directory")?;
    let mut manifest = String::from("mesh,identity,expression\n");
    let mut seen = std::collections::HashSet::new();
    for (k, s) in scans.iter().enumerate() {
        if !seen.insert(s.id.to_string()) {
            bail!("scan {} is given twice; name each scan once", s.id);
        }
        let (mesh, landmarks) = files_of(&input, k);
        write_mesh(&mesh, &s.mesh)?;
        if let Some(l) = &s.landmarks {
            Landmarks(l.clone()).write(&landmarks)?;
        }
        let file = mesh.file_name().expect("a file name").to_string_lossy();
        manifest += &format!("{file},{},{}\n", s.id.identity, s.id.expression);
    }
    std::fs::write(input.join("manifest.csv"), manifest).context("cannot write the manifest")?;
    let summary = fit_run(
        &model,
        &input,
        &out,
        &cfg,
        &FitRunOptions {
            kind: InputKind::Raw,
            bar: Some(bar),
            ..Default::default()
        },
    )?;
    let mut fits = vec![];
    for (k, s) in scans.iter().enumerate() {
        let name = s.id.to_string();
        let Some(done) = summary.scans.iter().find(|f| f.name == name) else {
            fits.push((name, Err("the fit did not reach this scan".to_string())));
            continue;
        };
        if done.status == Status::Failed {
            // The files are this module's, not the caller's: the message names the arrays.
            let (mesh, landmarks) = files_of(&input, k);
            let error = done
                .error
                .clone()
                .unwrap_or_default()
                .replace(&mesh.display().to_string(), "the mesh")
                .replace(&landmarks.display().to_string(), "the landmarks");
            fits.push((name, Err(error)));
            continue;
        }
        let fit = read_fit(&model, &run, &out, &name)?;
        fits.push((name, Ok(fit)));
    }
    Ok(fits)
}

/// The mesh and landmark files of the `k`-th scan in the fit's input directory `input`.
fn files_of(input: &Path, k: usize) -> (PathBuf, PathBuf) {
    (
        input.join(format!("scan{k}.obj")),
        input.join(format!("scan{k}.landmarks.txt")),
    )
}

/// The fit of scan `name` as `fit_run` wrote it under `out`.
fn read_fit(
    model: &Arc<TrainedModel>,
    run: &Arc<tempfile::TempDir>,
    out: &Path,
    name: &str,
) -> Result<Fit> {
    let dir = ScanId::dir_of_name(out, name);
    let net = match refined_model_in(&dir) {
        Some(own) => Arc::new(TrainedModel::load(&own, &model.device)?),
        None => model.clone(),
    };
    let codes = FaceCodes::read(&dir.join(CODES_FILE), &net)?;
    let transform = ScanId::dir_of_name(&out.join(PREPROCESSED), name)
        .join(imface_data::preprocess::layout::TRANSFORM);
    let frame: Similarity = serde_json::from_str(
        &std::fs::read_to_string(&transform)
            .with_context(|| format!("cannot read {}", transform.display()))?,
    )?;
    let landmarks = Landmarks::read_coordinates(&dir.join("landmarks.txt"))?.0;
    let record = std::fs::read_to_string(dir.join(FIT_FILE))
        .with_context(|| format!("cannot read {}", dir.join(FIT_FILE).display()))?;
    Ok(Fit {
        name: name.to_string(),
        run: run.clone(),
        net,
        codes,
        frame,
        landmarks,
        record,
    })
}

/// Which frame points and meshes are in.
fn in_scan_frame(frame: &str) -> PyResult<bool> {
    match frame {
        "scan" => Ok(true),
        "model" => Ok(false),
        other => Err(PyValueError::new_err(format!(
            "frame must be \"scan\" (the scan's own frame and units) or \"model\" (the model's \
             normalised frame), not {other:?}"
        ))),
    }
}

/// The SDF (and its gradient) of `codes` on `net` at `points` of the model's frame.
pub fn sdf_at(
    net: &TrainedModel,
    codes: &FaceCodes,
    points: &[DVec3],
    gradients: bool,
) -> (Vec<f32>, Option<Vec<[f32; 3]>>) {
    let p: Vec<[f32; 3]> = points.iter().map(|p| p.as_vec3().to_array()).collect();
    imface_infer::face_mesh::sdf_at(net, codes, &p, gradients)
}

#[pymethods]
impl Fit {
    /// `<identity>/<expression>`.
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// The expression code z_exp.
    #[getter]
    fn z_exp<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, &self.codes.z_exp)
    }

    /// The identity code z_id.
    #[getter]
    fn z_id<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, &self.codes.z_id)
    }

    /// Whether the scan was fitted as a neutral one (its expression named `neutral`).
    #[getter]
    fn neutral(&self) -> bool {
        self.codes.neutral
    }

    /// The five landmarks of the fit (the model's, through its template space) in the scan's
    /// frame and units, `(5, 3)`.
    #[getter]
    fn landmarks<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        arrays::to_numpy(py, &self.landmarks)
    }

    /// The scan's frame to the model's normalised one: `(rotation quaternion x y z w,
    /// translation, scale)`, normalised = scale * R p + t.
    #[getter]
    fn frame(&self) -> ([f64; 4], [f64; 3], f64) {
        (
            self.frame.rotation.to_array(),
            self.frame.translation.to_array(),
            self.frame.scale,
        )
    }

    /// The scan's `fit.json` as text (losses, terms, refinement, landmarks).
    #[getter]
    fn record_json(&self) -> &str {
        &self.record
    }

    /// Whether the codes belong to a network refined on this scan (the default fit).
    #[getter]
    fn refined(&self) -> bool {
        refined_model_in(&self.scan_dir()).is_some()
    }

    /// The fitted face's surface: `(vertices (V, 3), faces (F, 3))`, by sparse marching cubes
    /// at `resolution` (as `imface fit --mesh` and `imface mesh`), in the scan's frame and units
    /// (`frame="scan"`) or the model's normalised frame (`frame="model"`, as `imface` writes
    /// its meshes).
    #[pyo3(signature = (resolution = 256, frame = "scan"))]
    fn mesh<'py>(
        &self,
        py: Python<'py>,
        resolution: u32,
        frame: &str,
    ) -> PyResult<arrays::MeshArrays<'py>> {
        let scan = in_scan_frame(frame)?;
        let (net, codes, back) = (self.net.clone(), self.codes.clone(), self.frame.inverse());
        let mesh = run_detached(py, None, None, move || {
            let opts = MeshOptions {
                resolution,
                ..MeshOptions::default()
            };
            let (mut mesh, _) = mesh_face(&net, &codes, &opts)?;
            if mesh.triangles.is_empty() {
                bail!(
                    "{}: the SDF has no zero crossing in the unit sphere",
                    codes.name
                );
            }
            if scan {
                mesh.map_vertices(|v| back.apply(v));
            }
            Ok(mesh)
        })?;
        Ok(arrays::mesh_to_numpy(py, &mesh))
    }

    /// The scan as the fit saw it, `(vertices, faces)`: aligned, cropped and re-triangulated
    /// by the preprocessing (what `imface eval` measures a fit against), in the scan's frame
    /// and units or the model's normalised frame.
    #[pyo3(signature = (frame = "scan"))]
    fn scan<'py>(&self, py: Python<'py>, frame: &str) -> PyResult<arrays::MeshArrays<'py>> {
        let scan = in_scan_frame(frame)?;
        let file = imface_data::mesh_file::in_dir(&ScanId::dir_of_name(
            &self.run.path().join("fit").join(PREPROCESSED),
            &self.name,
        ));
        let back = self.frame.inverse();
        let mesh = run_detached(py, None, None, move || {
            let mut mesh = imface_data::io::read_mesh(&file)?;
            if scan {
                mesh.map_vertices(|v| back.apply(v));
            }
            Ok(mesh)
        })?;
        Ok(arrays::mesh_to_numpy(py, &mesh))
    }

    /// The fitted face's signed distance at `points` `(N, 3)`, and with `gradients` its
    /// gradient (the surface normal on the surface), in the scan's frame and units or the
    /// model's normalised frame.
    #[pyo3(signature = (points, gradients = false, frame = "scan"))]
    fn sdf<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        gradients: bool,
        frame: &str,
    ) -> PyResult<arrays::SdfArrays<'py>> {
        let scan = in_scan_frame(frame)?;
        let mut p = arrays::points(&points, "points")?;
        let f = self.frame;
        if scan {
            p.iter_mut().for_each(|q| *q = f.apply(*q));
        }
        let (net, codes) = (self.net.clone(), self.codes.clone());
        let (d, g) = run_detached(py, None, None, move || {
            Ok::<_, Error>(sdf_at(&net, &codes, &p, gradients))
        })?;
        // f_scan(x) = f_model(s R x + t) / s; its gradient is R^T grad f_model.
        let (scale, turn) = if scan {
            (f.scale, f.rotation.inverse())
        } else {
            (1.0, glam::DQuat::IDENTITY)
        };
        Ok(arrays::sdf_to_numpy(py, &d, g.as_deref(), scale, turn))
    }

    /// Writes what `imface fit` writes for this scan into `dir` (which must not exist, or be
    /// empty): `<identity>/<expression>/` (codes.json, fit.json, landmarks.txt, its network
    /// model/), `preprocessed/<identity>/<expression>/` and the run's summary.json, so that
    /// `imface mesh`, `edit` and `correspond` read it. Written beside `dir` first and renamed
    /// into place: an interrupted save leaves nothing at `dir`.
    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<()> {
        let (run, name) = (self.run.clone(), self.name.clone());
        run_detached(py, None, None, move || save_fit(run.path(), &name, &dir))
    }

    fn __repr__(&self) -> String {
        format!(
            "Fit({:?}, {} network, codes {} + {})",
            self.name,
            if self.refined() {
                "its own"
            } else {
                "the shared"
            },
            self.codes.z_exp.len(),
            self.codes.z_id.len()
        )
    }
}

impl Fit {
    /// The scan's directory in the fit's output.
    fn scan_dir(&self) -> PathBuf {
        ScanId::dir_of_name(&self.run.path().join("fit"), &self.name)
    }
}

/// Copies the fit of `name` from the run directory `run` into `dir`.
fn save_fit(run: &Path, name: &str, dir: &Path) -> Result<()> {
    if dir.exists()
        && std::fs::read_dir(dir)
            .with_context(|| format!("cannot list {}", dir.display()))?
            .next()
            .is_some()
    {
        bail!(
            "{}: already holds files; save into a new or empty directory",
            dir.display()
        );
    }
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    let staged = tempfile::Builder::new()
        .prefix(".imface-save-")
        .tempdir_in(parent)
        .with_context(|| format!("cannot create a directory in {}", parent.display()))?;
    let fit = run.join("fit");
    for part in [PathBuf::new(), PathBuf::from(PREPROCESSED)] {
        let from = ScanId::dir_of_name(&fit.join(&part), name);
        if from.is_dir() {
            copy_tree(
                &from,
                &ScanId::dir_of_name(&staged.path().join(&part), name),
            )?;
        }
    }
    for file in ["summary.json", "preprocessed/summary.json"] {
        let from = fit.join(file);
        if from.is_file() {
            std::fs::copy(&from, staged.path().join(file))
                .with_context(|| format!("cannot copy {}", from.display()))?;
        }
    }
    if dir.exists() {
        std::fs::remove_dir(dir).with_context(|| format!("cannot replace {}", dir.display()))?;
    }
    let staged = staged.keep();
    std::fs::rename(&staged, dir).with_context(|| format!("cannot write {}", dir.display()))?;
    Ok(())
}

/// Copies the directory tree `from` to `to`.
fn copy_tree(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("cannot create {}", to.display()))?;
    for entry in
        std::fs::read_dir(from).with_context(|| format!("cannot list {}", from.display()))?
    {
        let entry = entry?;
        let target = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_tree(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), &target)
                .with_context(|| format!("cannot copy {}", entry.path().display()))?;
        }
    }
    Ok(())
}

/// A scan of a `fit` call: its name and arrays.
pub fn scan_input(
    name: &str,
    vertices: &PyReadonlyArray2<'_, f64>,
    faces: &PyReadonlyArray2<'_, i64>,
    landmarks: Option<&PyReadonlyArray2<'_, f64>>,
) -> PyResult<ScanInput> {
    let id = ScanId::parse(name).ok_or_else(|| {
        PyValueError::new_err(format!(
            "scan name {name:?}: expected \"<identity>/<expression>\" (an expression named \
             \"neutral\" is fitted as a neutral scan)"
        ))
    })?;
    let mesh = arrays::mesh(vertices, faces, name)?;
    let landmarks = landmarks.map(arrays::landmarks).transpose()?;
    Ok(ScanInput {
        id,
        mesh,
        landmarks,
    })
}

/// Codes given as arrays, for the model's SDF.
pub fn codes_of(model: &TrainedModel, z_exp: Vec<f32>, z_id: Vec<f32>) -> PyResult<FaceCodes> {
    let d = model.code_dim();
    if z_exp.len() != d || z_id.len() != d {
        return Err(PyValueError::new_err(format!(
            "codes: this model's codes have {d} entries each, got z_exp {} and z_id {}",
            z_exp.len(),
            z_id.len()
        )));
    }
    if z_exp.iter().chain(&z_id).any(|x| !x.is_finite()) {
        return Err(PyValueError::new_err("codes: not finite"));
    }
    Ok(FaceCodes::new(
        model,
        "codes",
        false,
        z_exp,
        z_id,
        Origin::Fit,
    ))
}
