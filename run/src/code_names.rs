//! The names of the code tables' rows (`codes.json`): which identity, scan and expression
//! each row of the embeddings belongs to.
use crate::error::{Context, Result};
use crate::files::CODES;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Names of what the codes belong to, saved with the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CodeNames {
    /// Row i of the identity table belongs to identities[i].
    pub identities: Vec<String>,
    /// Row i of the per-scan expression table belongs to scans[i]
    /// (`<identity>/<expression>`).
    pub scans: Vec<String>,
    /// Expression categories (the table rows without extended expressions).
    pub expressions: Vec<String>,
}

impl CodeNames {
    /// The code names of the run (or shipped model) in `run`: its `codes.json`.
    pub fn read(run: &Path) -> Result<CodeNames> {
        let path = run.join(CODES);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{}: not a code table", path.display()))
    }
}
