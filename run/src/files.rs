//! The files of a run directory (`imface train --out`), by name.

/// The resolved training config (`TrainConfig::to_toml`).
pub const CONFIG: &str = "config.toml";
/// The names of the code tables' rows (`CodeNames`).
pub const CODES: &str = "codes.json";
/// The template's five landmarks, initialised from the training scans.
pub const TEMPLATE_LANDMARKS: &str = "template_landmarks.json";
/// The final weights and codes (burnpack), written at the end of training.
pub const MODEL: &str = "model.bpk";
/// In a model refined from another (`crate::refined`), in place of `model.bpk`: the base model
/// it was refined from.
pub const REFINED: &str = "refined.json";
/// Beside `refined.json`: the refined generated-weight biases (burnpack).
pub const GENERATED: &str = "generated.bpk";
/// One JSON line of loss terms per epoch.
pub const METRICS: &str = "metrics.jsonl";
/// The loss curves.
pub const PLOT: &str = "loss.png";
/// The training summary (`TrainSummary`).
pub const SUMMARY: &str = "summary.json";
/// The preprocessing settings of the training data, so that fitting a raw scan prepares it
/// the same way even where the data directory is gone (a shipped model).
pub const PREPROCESS: &str = "preprocess.toml";
/// Checkpoints, `checkpoints/epoch-NNNNNN/` and `checkpoints/latest.json`.
pub const CHECKPOINTS: &str = "checkpoints";
