//! The error type of the evaluation crate: the typed errors of the layers below (data,
//! geometry, I/O, JSON), a failed check of this crate ([`Error::Invalid`], from [`bail!`],
//! [`ensure!`] and [`err!`]), and what was being done when an error happened ([`Context`], as
//! `anyhow`'s trait of the same name reads, so the messages stay what they were). It mirrors
//! `imface_run::error`, which carries it whole (`imface_run::error::Error::Eval`) for the
//! crates above.
use std::fmt::Display;

/// An error of the evaluation protocol or the PCA baseline.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading, parsing or writing a data file.
    #[error(transparent)]
    Data(#[from] imface_data::error::DataError),
    /// A geometry operation (sampling, alignment, metrics).
    #[error(transparent)]
    Geometry(#[from] imface_geometry::error::GeometryError),
    /// An I/O error.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// JSON encoding or decoding.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A check of this crate that failed, with its message.
    #[error("{0}")]
    Invalid(String),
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

/// Adds what was being done to an error.
pub trait Context<T> {
    /// The error wrapped in [`Error::Context`] with `context`.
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
        let e = fails().context("reading a.json").unwrap_err();
        assert_eq!(e.to_string(), "reading a.json: value 3 is out of range");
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
        let checked = || -> Result<()> {
            ensure!(1 + 1 == 3, "arithmetic is {}", "broken");
            Ok(())
        };
        assert_eq!(checked().unwrap_err().to_string(), "arithmetic is broken");
        assert_eq!(err!("no {}", "rows").to_string(), "no rows");
    }
}
