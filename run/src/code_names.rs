//! The names of the code tables' rows (`codes.json`): which identity, scan and expression
//! each row of the embeddings belongs to.
use serde::{Deserialize, Serialize};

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
