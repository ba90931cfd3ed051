//! The one error type of the geometry crate: what was wrong with the input, in words.
use thiserror::Error;

/// What went wrong in a geometry operation.
#[derive(Debug, Error)]
pub enum GeometryError {
    /// A mesh that has no surface where one is needed (sampling, metrics, heatmaps).
    #[error("the mesh has no surface ({vertices} vertices, {triangles} triangles, area {area})")]
    NoSurface {
        /// Vertices of the mesh.
        vertices: usize,
        /// Triangles of the mesh.
        triangles: usize,
        /// Total triangle area, in mesh units squared.
        area: f64,
    },
    /// An argument out of its range, or inputs that do not fit together.
    #[error("{0}")]
    Invalid(String),
    /// A closure (an SDF) that broke its contract.
    #[error("{0}")]
    Closure(String),
    /// PNG encoding.
    #[error("PNG encoding: {0}")]
    Png(String),
}

/// The geometry crate's result, failing with [`GeometryError`].
pub type Result<T, E = GeometryError> = std::result::Result<T, E>;

/// `Err(GeometryError::Invalid)` with a formatted message unless the condition holds.
macro_rules! ensure {
    ($cond:expr, $($arg:tt)+) => {
        if !$cond {
            return Err($crate::error::GeometryError::Invalid(format!($($arg)+)));
        }
    };
}
pub(crate) use ensure;
