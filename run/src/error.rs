//! The error type of the crates above the model (this one, `imface-train`, `imface-infer`):
//! the typed errors of the layers below (data, geometry, evaluation, model config, backends,
//! I/O, JSON, records), a failed check of this layer ([`Error::Invalid`], from [`bail!`] and
//! [`ensure!`]), and what was being done when an error happened ([`Context`], as `anyhow`'s
//! trait of the same name reads, so the messages stay what they were). The binary reports
//! them with `anyhow`; the libraries return this type.
use std::fmt::Display;

/// An error of imface's training and inference libraries.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading, parsing or writing a data file.
    #[error(transparent)]
    Data(#[from] imface_data::error::DataError),
    /// A geometry operation (meshing, metrics, pictures).
    #[error(transparent)]
    Geometry(#[from] imface_geometry::error::GeometryError),
    /// The evaluation protocol or the PCA baseline (`imface-eval`).
    #[error(transparent)]
    Eval(#[from] imface_eval::error::Error),
    /// A model config that could not be read.
    #[error(transparent)]
    ModelConfig(#[from] imface_model::config::ConfigError),
    /// A backend or device that could not be had.
    #[error(transparent)]
    Backend(#[from] imface_model::backend::BackendError),
    /// An I/O error.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// JSON encoding or decoding.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A Burn record or optimiser state that could not be encoded or decoded.
    #[error("{0}")]
    Record(String),
    /// A check of this layer that failed, with its message.
    #[error("{0}")]
    Invalid(String),
    /// An error that every process of a multi-process job knows (the failing ranks sent
    /// their messages to all): each process can stop cleanly, without an abort.
    #[error("{0}")]
    KnownToEveryRank(String),
    /// `error`, while doing `context`. The inner error is in the message, not a `source`:
    /// `anyhow`'s `{:#}` prints the chain, which would say it twice.
    #[error("{context}: {error}")]
    Context {
        /// What was being done.
        context: String,
        /// The error it met.
        error: Box<Error>,
    },
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl From<burn::store::RecordError> for Error {
    fn from(e: burn::store::RecordError) -> Self {
        Error::Record(e.to_string())
    }
}

impl From<toml::ser::Error> for Error {
    fn from(e: toml::ser::Error) -> Self {
        Error::Invalid(e.to_string())
    }
}

impl Error {
    /// An [`Error::Invalid`] with `message`.
    pub fn invalid(message: impl Display) -> Self {
        Error::Invalid(message.to_string())
    }

    /// Whether every process of the job knows this error (an [`Error::KnownToEveryRank`],
    /// also under context): the job can end without aborting.
    pub fn is_known_to_every_rank(&self) -> bool {
        match self {
            Error::KnownToEveryRank(_) => true,
            Error::Context { error, .. } => error.is_known_to_every_rank(),
            _ => false,
        }
    }
}

/// Adds what was being done to an error (or to a missing value).
pub trait Context<T> {
    /// The error wrapped in [`Error::Context`] with `context` (for `None`: an
    /// [`Error::Invalid`] of `context`).
    fn context(self, context: impl Display) -> Result<T>;
    /// [`Context::context`] with the context computed only on error.
    fn with_context<C: Display>(self, context: impl FnOnce() -> C) -> Result<T>;
}

impl<T, E: Into<Error>> Context<T> for std::result::Result<T, E> {
    fn context(self, context: impl Display) -> Result<T> {
        self.map_err(|e| Error::Context {
            context: context.to_string(),
            error: Box::new(e.into()),
        })
    }

    fn with_context<C: Display>(self, context: impl FnOnce() -> C) -> Result<T> {
        self.map_err(|e| Error::Context {
            context: context().to_string(),
            error: Box::new(e.into()),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, context: impl Display) -> Result<T> {
        self.ok_or_else(|| Error::Invalid(context.to_string()))
    }

    fn with_context<C: Display>(self, context: impl FnOnce() -> C) -> Result<T> {
        self.ok_or_else(|| Error::Invalid(context().to_string()))
    }
}

/// Returns an [`Error::Invalid`] with a formatted message.
#[macro_export]
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::Error::Invalid(format!($($arg)*)).into())
    };
}

/// Returns an [`Error::Invalid`] with a formatted message unless `cond` holds.
#[macro_export]
macro_rules! ensure {
    ($cond:expr, $($arg:tt)*) => {
        if !$cond {
            $crate::bail!($($arg)*);
        }
    };
}

/// An [`Error::Invalid`] with a formatted message.
#[macro_export]
macro_rules! err {
    ($($arg:tt)*) => {
        $crate::error::Error::Invalid(format!($($arg)*))
    };
}

pub use crate::{bail, ensure, err};

#[cfg(test)]
mod tests {
    use super::*;

    fn fails() -> Result<()> {
        bail!("value {} is out of range", 3)
    }

    #[test]
    fn context_reads_like_anyhow_and_keeps_the_typed_error() {
        let e = fails().context("reading a.toml").unwrap_err();
        assert_eq!(e.to_string(), "reading a.toml: value 3 is out of range");
        let io: std::result::Result<(), std::io::Error> =
            Err(std::io::Error::new(std::io::ErrorKind::NotFound, "gone"));
        let e = io
            .with_context(|| format!("cannot read {}", "x.bin"))
            .unwrap_err();
        assert_eq!(e.to_string(), "cannot read x.bin: gone");
        match e {
            Error::Context { error, .. } => assert!(matches!(*error, Error::Io(_))),
            other => panic!("{other:?}"),
        }
        assert_eq!(
            None::<u8>.context("no rows").unwrap_err().to_string(),
            "no rows"
        );
        let checked = || -> Result<()> {
            ensure!(1 + 1 == 3, "arithmetic is {}", "broken");
            Ok(())
        };
        assert_eq!(checked().unwrap_err().to_string(), "arithmetic is broken");
    }
}
