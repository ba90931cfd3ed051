//! Long calls off the interpreter: the work runs on a thread of its own while the calling
//! thread, the interpreter released, waits for it in short sleeps; between them it takes the
//! interpreter back to report progress to the caller's callback and to look for a pending
//! Ctrl-C. On one, the work is asked to stop (`imface_infer::interrupt`: a fit stops between
//! two steps, nothing half written) and the caller gets its `KeyboardInterrupt` once the work
//! has ended. Errors of imface become `ValueError` (`OSError` for I/O) with the message the
//! program prints.
use imface_infer::interrupt;
use imface_run::error::Error;
use indicatif::ProgressBar;
use pyo3::exceptions::{PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::time::Duration;

/// How often the waiting thread looks at the work, its progress and the signals.
const POLL: Duration = Duration::from_millis(20);
/// Polls between two looks at progress and signals.
const POLLS_PER_REPORT: usize = 5;

/// An imface error as the Python exception a caller expects.
pub fn to_py_err(e: Error) -> PyErr {
    let text = format!("{e}");
    if interrupt::requested() || text == interrupt::MESSAGE {
        return PyKeyboardInterrupt::new_err(text);
    }
    match e {
        Error::Io(_) => PyOSError::new_err(text),
        _ => PyValueError::new_err(text),
    }
}

/// Runs `job` on a worker thread with the interpreter released, reporting `bar`'s position and
/// length to `on_progress(done, total)` (when given) as they change, and stopping the work on
/// Ctrl-C.
pub fn run_detached<T: Send + 'static>(
    py: Python<'_>,
    bar: Option<&ProgressBar>,
    on_progress: Option<&Bound<'_, PyAny>>,
    job: impl FnOnce() -> Result<T, Error> + Send + 'static,
) -> PyResult<T> {
    interrupt::clear();
    let handle = std::thread::spawn(job);
    let mut reported = None;
    let stop = |handle: std::thread::JoinHandle<Result<T, Error>>, py: Python<'_>| {
        interrupt::request();
        py.detach(|| handle.join().ok());
        interrupt::clear();
    };
    loop {
        let finished = py.detach(|| {
            for _ in 0..POLLS_PER_REPORT {
                if handle.is_finished() {
                    return true;
                }
                std::thread::sleep(POLL);
            }
            handle.is_finished()
        });
        if let (Some(bar), Some(callback)) = (bar, on_progress) {
            let now = (bar.position(), bar.length().unwrap_or(0));
            if reported != Some(now) {
                reported = Some(now);
                if let Err(e) = callback.call1(now) {
                    stop(handle, py);
                    return Err(e);
                }
            }
        }
        if finished {
            break;
        }
        if let Err(e) = py.check_signals() {
            stop(handle, py);
            return Err(e);
        }
    }
    let result = match handle.join() {
        Ok(r) => r,
        Err(panic) => {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            return Err(PyRuntimeError::new_err(format!(
                "imface stopped on an internal error (a bug; please report it): {what}"
            )));
        }
    };
    let result = result.map_err(to_py_err);
    interrupt::clear();
    result
}
