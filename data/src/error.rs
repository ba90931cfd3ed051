//! Errors of the data crate. Every variant names the file it is about, so a
//! user with a thousand scans knows which one to look at.
use std::path::PathBuf;

/// What went wrong reading, parsing or writing a data file, with the file's path.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// Reading or writing a file failed.
    // The OS error is in the message and deliberately not a `source`: anyhow's `{:#}` prints
    // the chain, which would say it twice ("File exists (os error 17): File exists ...").
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// A file whose text is malformed at a line.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line of the problem.
        line: usize,
        /// What is wrong there.
        message: String,
    },
    /// A file or directory that cannot be used as it is (bad format, content or shape).
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A command-line setting, named as the user typed it (`--set optim.lr=x`).
    #[error("{given_as}: {message}")]
    Setting {
        /// The flag or `--set` assignment as typed.
        given_as: String,
        /// What is wrong with it.
        message: String,
    },
}

impl DataError {
    /// [`DataError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            error: source,
        }
    }
    /// [`DataError::Parse`] at `line` of `path`.
    pub fn parse(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        Self::Parse {
            path: path.into(),
            line,
            message: message.into(),
        }
    }
    /// [`DataError::Invalid`] for `path`.
    pub fn invalid(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.into(),
            message: message.into(),
        }
    }
}

/// The data crate's result, failing with [`DataError`].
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
