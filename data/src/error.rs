//! Errors of the data crate. Every variant names the file it is about, so a
//! user with a thousand scans knows which one to look at.
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    // The OS error is in the message and deliberately not a `source`: anyhow's `{:#}` prints
    // the chain, which would say it twice ("File exists (os error 17): File exists ...").
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    /// A command-line setting, named as the user typed it (`--set optim.lr=x`).
    #[error("{given_as}: {message}")]
    Setting { given_as: String, message: String },
}

impl DataError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            error: source,
        }
    }
    pub fn parse(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        Self::Parse {
            path: path.into(),
            line,
            message: message.into(),
        }
    }
    pub fn invalid(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.into(),
            message: message.into(),
        }
    }
}

pub type Result<T> = std::result::Result<T, DataError>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_os_error_is_said_once_in_the_chain() {
        let e = DataError::io("out/x", std::io::Error::from_raw_os_error(17));
        let chain = format!("{:#}", anyhow::Error::from(e));
        assert_eq!(chain.matches("os error 17").count(), 1, "{chain}");
        assert!(chain.starts_with("out/x: "), "{chain}");
    }
}
