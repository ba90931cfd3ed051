//! The 20 FaceScape expressions and the table that defines each as a mix of
//! ARKit blendshapes (`configs/expressions.toml`, embedded at build time).
use crate::{error::DataError, error::Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// FaceScape's expressions, in its file-number order (1-based on disk).
pub const FACESCAPE_EXPRESSIONS: [&str; 20] = [
    "neutral",
    "smile",
    "mouth_stretch",
    "anger",
    "jaw_left",
    "jaw_right",
    "jaw_forward",
    "mouth_left",
    "mouth_right",
    "dimpler",
    "chin_raiser",
    "lip_puckerer",
    "lip_funneler",
    "sadness",
    "lip_roll",
    "grin",
    "cheek_blowing",
    "eye_closed",
    "brow_raiser",
    "brow_lower",
];

/// The text of `configs/expressions.toml`, embedded at build time.
pub const DEFAULT_TABLE: &str = include_str!("../../configs/expressions.toml");

/// The expression table: every expression as blendshape weights, and how synthesis varies them.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpressionTable {
    /// Multiplicative log-normal jitter of the active weights.
    pub jitter: f64,
    /// Standard deviation of the small activations of all other blendshapes.
    pub spill: f64,
    /// The expressions used for training.
    pub train: Vec<String>,
    /// Every expression, in FaceScape order (`neutral` first).
    #[serde(rename = "expression")]
    pub expressions: Vec<Expression>,
}

/// One expression as a mix of ARKit blendshapes.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expression {
    /// FaceScape name, e.g. `smile`.
    pub name: String,
    /// Blendshape name to weight in [0, 1]; blendshapes not named are 0.
    pub weights: BTreeMap<String, f64>,
}

impl ExpressionTable {
    /// The embedded table (`configs/expressions.toml`).
    pub fn default_table() -> Self {
        Self::parse(DEFAULT_TABLE, Path::new("configs/expressions.toml"))
            .expect("the embedded expression table is valid")
    }

    /// Reads and checks a table file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::parse(&text, path)
    }

    /// Parses and checks a table's TOML text (weights in [0, 1], `train` names known,
    /// `neutral` first); `path` is for messages.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let t: Self = toml::from_str(text).map_err(|e| DataError::invalid(path, e.to_string()))?;
        for e in &t.expressions {
            if let Some((k, w)) = e.weights.iter().find(|(_, w)| !(0.0..=1.0).contains(*w)) {
                return Err(DataError::invalid(
                    path,
                    format!("expression {}: weight {k} = {w} outside [0, 1]", e.name),
                ));
            }
        }
        for name in &t.train {
            if t.get(name).is_none() {
                return Err(DataError::invalid(
                    path,
                    format!("train lists unknown expression '{name}'"),
                ));
            }
        }
        if t.expressions.first().map(|e| e.name.as_str()) != Some("neutral") {
            return Err(DataError::invalid(
                path,
                "the first expression must be 'neutral'",
            ));
        }
        Ok(t)
    }

    /// The expression of this name.
    pub fn get(&self, name: &str) -> Option<&Expression> {
        self.expressions.iter().find(|e| e.name == name)
    }

    /// Checks that every blendshape the table names exists in the kit.
    pub fn check_blendshapes(&self, known: &[String], path: &Path) -> Result<()> {
        for e in &self.expressions {
            for k in e.weights.keys() {
                if !known.iter().any(|n| n == k) {
                    return Err(DataError::invalid(
                        path,
                        format!("expression {}: unknown blendshape '{k}'", e.name),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Resolves `all`, `train` or a comma-separated list of expression names
    /// to (1-based file number, name) pairs in table order.
    pub fn select(&self, spec: &str) -> std::result::Result<Vec<(usize, String)>, String> {
        let all = self
            .expressions
            .iter()
            .enumerate()
            .map(|(i, e)| (i + 1, e.name.clone()));
        match spec.trim() {
            "all" => Ok(all.collect()),
            "train" => Ok(all.filter(|(_, n)| self.train.contains(n)).collect()),
            list => {
                let wanted: Vec<&str> = list.split(',').map(str::trim).collect();
                if let Some(bad) = wanted.iter().find(|w| self.get(w).is_none()) {
                    return Err(format!(
                        "unknown expression '{bad}' (known: all, train, {})",
                        self.expressions
                            .iter()
                            .map(|e| e.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ));
                }
                Ok(all.filter(|(_, n)| wanted.contains(&n.as_str())).collect())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_table_lists_the_20_facescape_expressions_in_order() {
        let t = ExpressionTable::default_table();
        let names: Vec<_> = t.expressions.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, FACESCAPE_EXPRESSIONS);
        assert_eq!(t.train.len(), 15);
        for held_out in [
            "jaw_left",
            "jaw_right",
            "mouth_left",
            "mouth_right",
            "eye_closed",
        ] {
            assert!(!t.train.iter().any(|n| n == held_out));
        }
        assert!(t.get("neutral").unwrap().weights.is_empty());
    }

    #[test]
    fn selection_and_errors() {
        let t = ExpressionTable::default_table();
        assert_eq!(t.select("all").unwrap().len(), 20);
        assert_eq!(
            t.select("smile, neutral").unwrap(),
            vec![(1, "neutral".to_string()), (2, "smile".to_string())]
        );
        assert!(
            t.select("smiel")
                .unwrap_err()
                .contains("unknown expression 'smiel'")
        );
        let bad = DEFAULT_TABLE.replace("jitter = 0.2", "jiter = 0.2");
        let err = ExpressionTable::parse(&bad, Path::new("e.toml")).unwrap_err();
        assert!(err.to_string().contains("jiter"), "{err}");
    }
}
