//! Fitting the PCA model to a preprocessed scan: its five landmarks and its
//! surface. ICP-style alternation: closest points on the target for a
//! subset of model vertices (the preprocessing crate's BVH), then the
//! coefficients minimising
//!
//!   (1/N) sum_v |x_v(c) - q_v|^2 + (w_l/5) sum_l |x_l(c) - L_l|^2
//!     + reg * sum_k (c_k / sigma_k)^2,
//!
//! a linear least squares (x is linear in c) solved by its normal
//! equations. Pairs farther than `max_distance` or outside the unit sphere
//! are dropped (the model covers more of the head than the cropped scan).
//! The first solve uses the landmarks alone, which puts the model close
//! enough for the closest points to mean something.
use super::linalg::cholesky_solve;
use super::model::PcaModel;
use crate::error::{Result, ensure, err};
use glam::DVec3;
use imface_data::preprocess::crop::crop_to_sphere;
use imface_data::scan_id::ScanId;
use imface_geometry::TriMesh;
use imface_geometry::partitioning::bvh::Bvh;
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;

/// How [`fit_scan`] fits the PCA model and what mesh it returns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FitOptions {
    /// Closest-point iterations after the landmark-only start.
    pub iterations: usize,
    /// Model vertices used for the surface term (evenly strided).
    pub vertices: usize,
    /// w_l, the weight of the landmark term against the surface term.
    pub landmark_weight: f64,
    /// reg, the weight of the coefficient prior sum_k (c_k / sigma_k)^2.
    pub regularisation: f64,
    /// Pairs farther apart are ignored (normalised units; 0.05 = 5 mm) in
    /// the last iterations; the first allow 4x this, shrinking geometrically
    /// over the first half (far pairs pull a poor start in, near ones then
    /// keep the scan's borders and holes from dragging the fit).
    pub max_distance: f64,
    /// Crop the fitted mesh to the sphere of this radius (the ground
    /// truth's crop), `None` to keep it whole.
    pub crop_radius: Option<f64>,
    /// Then make it the height field the ground truth is (the hidden-surface
    /// removal and x-y re-triangulation of `imface preprocess`, default
    /// settings): otherwise eye sockets, nostrils and lip insides the
    /// preprocessed truth does not have count as error, about 0.8 mm
    /// Chamfer on a perfectly fitted ICT face.
    pub height_field: bool,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            iterations: 20,
            vertices: 3000,
            landmark_weight: 1.0,
            regularisation: 1e-6,
            max_distance: 0.05,
            crop_radius: Some(1.0),
            height_field: true,
        }
    }
}

/// A fitted scan: coefficients, mesh and residuals.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitResult {
    /// Identity coefficients, then expression coefficients.
    pub coefficients: Vec<f64>,
    /// The fitted mesh (cropped and made a height field as the options say).
    #[serde(skip)]
    pub mesh: TriMesh,
    /// Closest-point iterations run (after the landmark-only start).
    pub iterations: usize,
    /// RMS distance of the paired vertices to the target, mm (x 100).
    pub surface_rms: f64,
    /// RMS distance of the five model landmarks to the scan's, mm (x 100).
    pub landmark_rms: f64,
    /// Model vertices paired with a target point in the last iteration.
    pub paired_vertices: usize,
}

/// The basis rows (3 per vertex, one value per component) of some vertices.
struct Rows {
    vertices: Vec<usize>,
    /// 3 * vertices.len() rows of `k` values.
    basis: Vec<f64>,
    mean: Vec<f64>,
    k: usize,
}

impl Rows {
    fn new(model: &PcaModel, vertices: Vec<usize>) -> Self {
        let k = model.components();
        let mut basis = vec![0.0; vertices.len() * 3 * k];
        let mut mean = Vec::with_capacity(vertices.len() * 3);
        for (i, &v) in vertices.iter().enumerate() {
            for j in 0..3 {
                mean.push(model.mean[3 * v + j]);
                for (c, (row, _)) in model.basis().enumerate() {
                    basis[(3 * i + j) * k + c] = row[3 * v + j];
                }
            }
        }
        Self {
            vertices,
            basis,
            mean,
            k,
        }
    }

    fn row(&self, r: usize) -> &[f64] {
        &self.basis[r * self.k..(r + 1) * self.k]
    }

    fn position(&self, i: usize, c: &[f64]) -> DVec3 {
        let p = |j: usize| {
            self.mean[3 * i + j]
                + self
                    .row(3 * i + j)
                    .iter()
                    .zip(c)
                    .map(|(a, b)| a * b)
                    .sum::<f64>()
        };
        DVec3::new(p(0), p(1), p(2))
    }

    /// Adds w * sum over the vertices' rows of b b^T to `a` and
    /// w * b (t - m) to `rhs`, for the vertices with a target.
    fn accumulate(&self, targets: &[Option<DVec3>], w: f64, a: &mut [f64], rhs: &mut [f64]) {
        let k = self.k;
        let (pa, pr) = (0..self.vertices.len())
            .into_par_iter()
            .fold(
                || (vec![0.0; k * k], vec![0.0; k]),
                |(mut a, mut r), i| {
                    if let Some(t) = targets[i] {
                        for j in 0..3 {
                            let b = self.row(3 * i + j);
                            let res = t[j] - self.mean[3 * i + j];
                            for (p, bp) in b.iter().enumerate() {
                                r[p] += bp * res;
                                let row = &mut a[p * k..(p + 1) * k];
                                for (x, bq) in row.iter_mut().zip(b) {
                                    *x += bp * bq;
                                }
                            }
                        }
                    }
                    (a, r)
                },
            )
            .reduce(
                || (vec![0.0; k * k], vec![0.0; k]),
                |(mut a, mut r), (b, s)| {
                    a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                    r.iter_mut().zip(s).for_each(|(x, y)| *x += y);
                    (a, r)
                },
            );
        a.iter_mut().zip(pa).for_each(|(x, y)| *x += w * y);
        rhs.iter_mut().zip(pr).for_each(|(x, y)| *x += w * y);
    }
}

/// Fits the model to a target surface and its five landmarks (both in the
/// normalised frame).
pub fn fit_scan(
    model: &PcaModel,
    target: &TriMesh,
    five: &[DVec3; 5],
    opts: &FitOptions,
) -> Result<FitResult> {
    ensure!(
        !target.triangles.is_empty(),
        "the target mesh has no triangles"
    );
    let k = model.components();
    let nv = model.vertex_count();
    let stride = nv.div_ceil(opts.vertices.max(1)).max(1);
    let surface = Rows::new(model, (0..nv).step_by(stride).collect());
    let landmarks = Rows::new(
        model,
        model
            .landmark_vertices
            .iter()
            .map(|&v| v as usize)
            .collect(),
    );
    let bvh = Bvh::new(target);
    let prior: Vec<f64> = model
        .basis()
        .map(|(_, s)| opts.regularisation / (s * s).max(1e-300))
        .collect();
    let lm_targets: Vec<Option<DVec3>> = five.iter().map(|l| Some(*l)).collect();
    let mut c = vec![0.0; k];
    let mut result = FitResult {
        coefficients: c.clone(),
        mesh: TriMesh::default(),
        iterations: 0,
        surface_rms: f64::NAN,
        landmark_rms: f64::NAN,
        paired_vertices: 0,
    };
    for it in 0..=opts.iterations {
        let mut a = vec![0.0; k * k];
        let mut rhs = vec![0.0; k];
        landmarks.accumulate(&lm_targets, opts.landmark_weight / 5.0, &mut a, &mut rhs);
        if it > 0 {
            let half = (opts.iterations / 2).max(1) as f64;
            let shrink = ((it - 1) as f64 / half).min(1.0);
            let max_distance = opts.max_distance * 4f64.powf(1.0 - shrink);
            let targets = closest_targets(&surface, &c, &bvh, max_distance);
            let paired = targets.iter().filter(|t| t.is_some()).count();
            result.surface_rms = surface_rms(&surface, &c, &targets);
            result.paired_vertices = paired;
            if paired > 0 {
                surface.accumulate(&targets, 1.0 / paired as f64, &mut a, &mut rhs);
            }
        }
        for (p, w) in prior.iter().enumerate() {
            a[p * k + p] += w;
        }
        if k > 0 {
            c = cholesky_solve(&a, &rhs, k)
                .ok_or_else(|| err!("the fitting system is singular"))?;
        }
        result.iterations = it;
    }
    let lm_sq: f64 = (0..5)
        .map(|i| landmarks.position(i, &c).distance_squared(five[i]))
        .sum();
    result.landmark_rms = 100.0 * (lm_sq / 5.0).sqrt();
    result.mesh = fitted_mesh(model, &c, opts)?;
    result.coefficients = c;
    Ok(result)
}

/// The closest target point of each surface vertex of the model at `c`, where it is within
/// `max_distance` and the vertex inside the unit ball.
fn closest_targets(surface: &Rows, c: &[f64], bvh: &Bvh, max_distance: f64) -> Vec<Option<DVec3>> {
    (0..surface.vertices.len())
        .into_par_iter()
        .map(|i| {
            let x = surface.position(i, c);
            let q = bvh.closest(x)?;
            (q.distance_squared <= max_distance * max_distance && x.length() <= 1.0)
                .then_some(q.point)
        })
        .collect()
}

/// The RMS distance (mm) of the paired surface vertices to their targets.
fn surface_rms(surface: &Rows, c: &[f64], targets: &[Option<DVec3>]) -> f64 {
    let paired = targets.iter().filter(|t| t.is_some()).count();
    let sq: f64 = targets
        .iter()
        .enumerate()
        .filter_map(|(i, t)| Some(surface.position(i, c).distance_squared((*t)?)))
        .sum();
    100.0 * (sq / paired.max(1) as f64).sqrt()
}

/// The model's mesh at `c`, cropped (and made a height field) as the scans were.
fn fitted_mesh(model: &PcaModel, c: &[f64], opts: &FitOptions) -> Result<TriMesh> {
    let mut mesh = model.mesh(c);
    if let Some(r) = opts.crop_radius {
        mesh = crop_to_sphere(&mesh, r);
        mesh.remove_unused_vertices();
        if opts.height_field {
            let cfg = imface_data::preprocess::config::PreprocessConfig::default();
            let mut visible = mesh.clone();
            imface_data::preprocess::hidden::remove_hidden(&mut visible, &cfg.hidden);
            let (watertight, _) = imface_data::preprocess::retriangulate::retriangulate(
                &visible,
                &mesh,
                &cfg.retriangulate,
            )
            .map_err(|e| err!("re-triangulating the fitted mesh: {e}"))?;
            mesh = watertight;
        }
    }
    Ok(mesh)
}

/// Fits every preprocessed scan under `gt` (`<id>/<expr>/mesh.obj` with its
/// `landmarks.txt`; only `identities` when not empty), in parallel with a
/// progress bar, writing `<out>/<id>/<expr>/mesh.obj` and `fit.json`.
/// Returns each scan's id and result (an error names its file).
pub fn fit_directory(
    model: &PcaModel,
    gt: &Path,
    out: &Path,
    identities: &[String],
    opts: &FitOptions,
) -> Result<Vec<(String, Result<FitResult>)>> {
    let scans: Vec<(String, std::path::PathBuf)> = crate::pairing::scan_meshes(gt)?
        .into_iter()
        .filter(|(id, _)| {
            identities.is_empty()
                || identities
                    .iter()
                    .any(|i| ScanId::identity_of(id) == i.as_str())
        })
        .collect();
    ensure!(
        !scans.is_empty(),
        "{}: no preprocessed scans to fit",
        gt.display()
    );
    let bar = indicatif::ProgressBar::new(scans.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "fit {bar:40} {pos}/{len} scans [{elapsed_precise} < {eta}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let fit_one = |mesh_path: &Path, dir: &Path| -> Result<FitResult> {
        let target = imface_data::io::read_mesh(mesh_path)?;
        let lm_path = mesh_path.with_file_name(imface_data::preprocess::layout::LANDMARKS);
        let five = imface_data::landmarks::Landmarks::read_coordinates(&lm_path)?.five(&lm_path)?;
        let r = fit_scan(model, &target, &five, opts)
            .map_err(|e| err!("{}: {e:#}", mesh_path.display()))?;
        imface_data::io::write_mesh(&imface_data::mesh_file::in_dir(dir), &r.mesh)?;
        imface_data::io::atomic::write_json(&dir.join("fit.json"), &r)?;
        Ok(r)
    };
    let results = scans
        .par_iter()
        .map(|(id, path)| {
            let r = fit_one(path, &out.join(id));
            match &r {
                Ok(f) => tracing::debug!(%id, surface_rms_mm = f.surface_rms, "fitted"),
                Err(e) => tracing::warn!("{id}: {e:#}"),
            }
            bar.inc(1);
            (id.clone(), r)
        })
        .collect();
    bar.finish_and_clear();
    Ok(results)
}
