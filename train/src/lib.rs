//! Training of ImFace on preprocessed scans: the training set (`dataset`) and its batcher, the
//! [`Trainer`] (open a fresh or resumed run, step, end each epoch, finish), checkpoints that
//! survive a kill and the policy of when to write and how many to keep (`checkpoint`),
//! per-epoch metrics and the loss plot, and training across processes (`distributed`). The run
//! configuration and format are `imface-run`'s (`imface_run::config::TrainConfig`, its files and
//! loaders), used from there.
//!
//! The loop is written here rather than on burn-train's `Learner`: the
//! auto-decoder codes (one z_exp per scan, one z_id per identity) are
//! parameters indexed by the batch, the batches mix two sample pools per
//! scan, and an exactly reproducible resume needs the batcher's random
//! state tied to the epoch. burn-train's data loaders and checkpointer do
//! not give the last one, and its dashboards cost build time on 2 cores.
//! Burn's own optimiser (Adam), its records (burnpack) and its autodiff are
//! used as they are.
#![warn(missing_docs)]
pub mod batcher;
pub mod checkpoint;
pub mod dataset;
pub mod distributed;
pub mod metrics;
pub mod plot;
pub mod trainer;
pub mod warm_start;
