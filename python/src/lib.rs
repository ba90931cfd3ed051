//! The native half of the `imface` Python package (`imface._imface`): the project's own Rust
//! code, called in-process on numpy arrays. The Python half (`python/imface/__init__.py`)
//! turns what users pass (numpy arrays of any float or int dtype, `trimesh.Trimesh` objects,
//! dicts of settings) into the contiguous float64 / int64 arrays and strings this module takes,
//! and draws progress with tqdm.
//!
//! What it does is what the `imface` program does, through the same functions: a fit writes the
//! scans to a private directory as raw scans and runs `imface_infer::fit::run::fit_run` on them,
//! so a fit from Python equals `imface fit` of the same scan, and `Fit.save` writes exactly
//! the directory `imface fit` writes. Long calls run on a worker thread with the interpreter
//! released ([`work`]); Ctrl-C stops them between two steps (`imface_infer::interrupt`).
mod arrays;
mod evaluate;
mod fitting;
mod model;
mod preprocess;
mod work;

use pyo3::prelude::*;

/// The native module. Its names are re-exported, documented and typed by the `imface` package.
#[pymodule]
fn _imface(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<model::Model>()?;
    m.add_class::<fitting::Fit>()?;
    m.add_function(wrap_pyfunction!(model::load_model, m)?)?;
    m.add_function(wrap_pyfunction!(model::available_models, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(preprocess::preprocess, m)?)?;
    Ok(())
}
