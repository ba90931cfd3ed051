//! The paper's learning-rate schedule: constant, then multiplied by
//! `factor` every `every` epochs after `start` (paper: 1e-4, x0.95 every 10
//! epochs after epoch 200).
use serde::{Deserialize, Serialize};

/// A constant learning rate, then a step decay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepDecay {
    /// The learning rate before the first decay.
    pub lr: f64,
    /// Epoch (0-based) of the first decay.
    pub start: usize,
    /// Epochs between decays (0: never decays).
    pub every: usize,
    /// Factor applied at each decay.
    pub factor: f64,
}

impl StepDecay {
    /// The learning rate of 0-based `epoch`.
    pub fn at(&self, epoch: usize) -> f64 {
        if epoch < self.start || self.every == 0 {
            return self.lr;
        }
        let steps = (epoch - self.start) / self.every + 1;
        self.lr * self.factor.powi(steps as i32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decays_by_factor_every_period_after_start() {
        let s = StepDecay {
            lr: 1e-4,
            start: 200,
            every: 10,
            factor: 0.95,
        };
        assert_eq!(s.at(0), 1e-4);
        assert_eq!(s.at(199), 1e-4);
        assert!((s.at(200) - 0.95e-4).abs() < 1e-18);
        assert!((s.at(209) - 0.95e-4).abs() < 1e-18);
        assert!((s.at(210) - 0.95f64.powi(2) * 1e-4).abs() < 1e-18);
        assert!((s.at(1499) - 0.95f64.powi(130) * 1e-4).abs() < 1e-18);
    }
}
