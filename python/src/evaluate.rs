//! `imface.evaluate`: the evaluation protocol of `imface eval` (`imface_eval`) on two meshes
//! given as arrays. Both are written as the program writes OBJ files and measured by the
//! function behind `imface eval`, so the figures are the program's.
use crate::arrays;
use crate::work::run_detached;
use imface_data::io::write_mesh;
use imface_eval::pairing::Pair;
use imface_eval::protocol::{EvalOptions, evaluate_pair};
use imface_geometry::registration::icp::IcpOptions;
use imface_run::error::{Context, Error};
use numpy::PyReadonlyArray2;
use pyo3::prelude::*;

/// Measures the reconstruction `pred` against the ground truth `gt` (Chamfer distance,
/// F-score, both alignments, within the scan, normal error); `mm_per_unit` says how long one
/// unit of the meshes is (1 for meshes in mm, 100 for the model's normalised frame). The
/// result as JSON text, with the keys of `imface eval`'s metrics.json.
#[pyfunction]
#[pyo3(signature = (pred_vertices, pred_faces, gt_vertices, gt_faces, *, points = 150_000, seed = 0, threshold_mm = 1.0, mm_per_unit = 1.0, icp = true))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    py: Python<'_>,
    pred_vertices: PyReadonlyArray2<'_, f64>,
    pred_faces: PyReadonlyArray2<'_, i64>,
    gt_vertices: PyReadonlyArray2<'_, f64>,
    gt_faces: PyReadonlyArray2<'_, i64>,
    points: usize,
    seed: u64,
    threshold_mm: f64,
    mm_per_unit: f64,
    icp: bool,
) -> PyResult<String> {
    let pred = arrays::mesh(&pred_vertices, &pred_faces, "the reconstruction")?;
    let gt = arrays::mesh(&gt_vertices, &gt_faces, "the ground truth")?;
    if !(mm_per_unit.is_finite() && mm_per_unit > 0.0) {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "mm_per_unit must be a positive length, not {mm_per_unit}"
        )));
    }
    run_detached(py, None, None, move || {
        let dir = tempfile::Builder::new()
            .prefix("imface-eval-")
            .tempdir()
            .context("cannot create a directory for the meshes")?;
        let pair = Pair {
            id: "scan".into(),
            pred: dir.path().join("pred.obj"),
            gt: dir.path().join("gt.obj"),
        };
        write_mesh(&pair.pred, &pred)?;
        write_mesh(&pair.gt, &gt)?;
        let opts = EvalOptions {
            points,
            seed,
            threshold_mm,
            mm_per_unit,
            icp: icp.then(IcpOptions::default),
            ..EvalOptions::default()
        };
        let result = evaluate_pair(&pair, &opts).map_err(Error::from)?;
        Ok(serde_json::to_string(&result)?)
    })
}
