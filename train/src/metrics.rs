//! Per-epoch metrics: the mean of every loss term (unweighted), the
//! weighted total, the learning rate and the throughput. Written as JSON
//! lines (`metrics.jsonl`, one epoch a line) and plotted (`loss.png`).
use serde::{Deserialize, Serialize};

/// The loss terms in the order they are logged (the model's [`imface_model::losses::Term`]s).
pub const TERMS: [&str; imface_model::losses::TERM_COUNT] = imface_model::losses::TERM_NAMES;

/// One epoch's line of `metrics.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpochMetrics {
    /// The epoch, 1-based.
    pub epoch: usize,
    /// The learning rate it trained with.
    pub lr: f64,
    /// Mean weighted total loss per scan.
    pub total: f64,
    /// Unweighted means, in the order of [`TERMS`].
    pub terms: Vec<f64>,
    /// Wall time of the epoch.
    pub seconds: f64,
    /// Training points (scans x points per scan) processed per second.
    pub points_per_second: f64,
}

impl EpochMetrics {
    /// The mean of the term `name` (one of [`TERMS`]; panics on another).
    pub fn term(&self, name: &str) -> f64 {
        self.terms[TERMS.iter().position(|t| *t == name).expect("known term")]
    }

    /// One JSON line with the terms by name.
    pub fn json_line(&self) -> String {
        let mut m = serde_json::Map::new();
        m.insert("epoch".into(), self.epoch.into());
        m.insert("lr".into(), self.lr.into());
        m.insert("total".into(), self.total.into());
        for (t, v) in TERMS.iter().zip(&self.terms) {
            m.insert((*t).into(), (*v).into());
        }
        m.insert("seconds".into(), self.seconds.into());
        m.insert("points_per_second".into(), self.points_per_second.into());
        serde_json::Value::Object(m).to_string()
    }
}
