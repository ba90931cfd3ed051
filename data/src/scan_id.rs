//! The name of a scan: its person and its expression, written `<identity>/<expression>` in
//! code names, summaries and reports, and stored under `<identity>/<expression>/` with each
//! part made path-safe (a person called `john doe` lives in `john_doe/`). This module is the
//! one place that joins, splits and sanitises scan names, for the writer (preprocessing) and
//! every reader (training, fitting, the baseline, evaluation) alike.
use std::fmt;
use std::path::{Path, PathBuf};

/// The expression name of a person's neutral scan (its ExpNet is bypassed, E(p) = p, and its
/// landmarks are the person's neutral landmarks).
pub const NEUTRAL: &str = "neutral";

/// A scan's person and expression.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ScanId {
    /// The person, as named by the source (not yet path-safe).
    pub identity: String,
    /// The expression, as named by the source (not yet path-safe).
    pub expression: String,
}

impl ScanId {
    /// The id of this person's scan with this expression.
    pub fn new(identity: impl Into<String>, expression: impl Into<String>) -> Self {
        Self {
            identity: identity.into(),
            expression: expression.into(),
        }
    }

    /// `<identity>/<expression>`; None for a name of another form (a point cloud's file stem).
    pub fn parse(name: &str) -> Option<ScanId> {
        let (identity, expression) = name.split_once('/')?;
        (!identity.is_empty() && !expression.is_empty() && !expression.contains('/'))
            .then(|| ScanId::new(identity, expression))
    }

    /// The identity of a scan name, or the whole name when it has none.
    pub fn identity_of(name: &str) -> &str {
        name.split_once('/').map_or(name, |(identity, _)| identity)
    }

    /// The expression of a scan name, or the whole name when it has none.
    pub fn expression_of(name: &str) -> &str {
        name.split_once('/')
            .map_or(name, |(_, expression)| expression)
    }

    /// Whether this is a person's neutral scan.
    pub fn is_neutral(&self) -> bool {
        self.expression == NEUTRAL
    }

    /// The directory of its outputs under `root`.
    pub fn dir(&self, root: &Path) -> PathBuf {
        root.join(path_component(&self.identity))
            .join(path_component(&self.expression))
    }

    /// The directory of the outputs of scan `name` under `root`: [`ScanId::dir`] for an
    /// `<identity>/<expression>` name, else one path-safe component (fits of point clouds).
    pub fn dir_of_name(root: &Path, name: &str) -> PathBuf {
        match ScanId::parse(name) {
            Some(id) => id.dir(root),
            None => root.join(path_component(name)),
        }
    }
}

impl fmt::Display for ScanId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.identity, self.expression)
    }
}

/// A name safe as one path component: ASCII letters, digits and `-_.` kept, anything else `_`;
/// an empty name or one of dots only gets a leading `_` (never `.` or `..`).
pub fn path_component(s: &str) -> String {
    let c: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    if c.is_empty() || c.chars().all(|c| c == '.') {
        format!("_{c}")
    } else {
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_print_and_become_safe_directories() {
        let id = ScanId::parse("john doe/big smile").unwrap();
        assert_eq!(id, ScanId::new("john doe", "big smile"));
        assert_eq!(id.to_string(), "john doe/big smile");
        assert_eq!(
            id.dir(Path::new("out")),
            Path::new("out/john_doe/big_smile")
        );
        assert!(!id.is_neutral() && ScanId::new("a", NEUTRAL).is_neutral());
        for bad in ["plain", "/smile", "a/", "a/b/c"] {
            assert_eq!(ScanId::parse(bad), None, "{bad}");
        }
        assert_eq!(ScanId::identity_of("001/smile"), "001");
        assert_eq!(ScanId::expression_of("001/smile"), "smile");
        assert_eq!(ScanId::identity_of("cloud"), "cloud");
        assert_eq!(
            ScanId::dir_of_name(Path::new("o"), "my cloud"),
            Path::new("o/my_cloud")
        );
        assert_eq!(path_component(".."), "_..");
        assert_eq!(path_component(""), "_");
        assert_eq!(path_component("é-1.x"), "_-1.x");
    }
}
