//! The training loop as a [`Trainer`]: [`Trainer::open`] (a fresh run, or a resumed one,
//! optionally warm-started from another run ([`crate::warm_start`]); in `trainer/open.rs`),
//! [`Trainer::step`] (one batch of B scans x N points: the loss terms of the paper with exact
//! input gradients, backward, Adam), [`Trainer::end_epoch`] (metrics, plot and checkpoints by
//! the [`CheckpointPolicy`]) and [`Trainer::finish`] (the self-contained run directory).
//! [`train`] runs them all.
//!
//! Run directory:
//! - `config.toml`: the resolved run config (code counts filled in);
//! - `codes.json`: which identity / scan / expression each code row is;
//! - `template_landmarks.json`: l'' (mean neutral landmarks of the training set);
//! - `model.bpk`: the trained network and codes (burnpack), at the end;
//! - `metrics.jsonl`, `loss.png`: per-epoch losses;
//! - `checkpoints/`: see [`crate::checkpoint`];
//! - `summary.json`: steps, seconds, final losses, points/s.
use crate::batcher::Batcher;
use crate::checkpoint::{self, CheckpointPolicy, TrainState};
use crate::dataset::TrainingSet;
use crate::distributed::{Group, flatten, unflatten};
use crate::metrics::{EpochMetrics, TERMS};
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use imface_data::io::atomic;
use imface_model::losses::loss_terms;
use imface_model::parallel::{gradients_across, parts_with};
use imface_run::config::TrainConfig;
use imface_run::error::{Result, bail};
use imface_run::files::{CONFIG, METRICS, MODEL, PLOT, SUMMARY};
use imface_run::trainable::Trainable;
use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};
use std::sync::Mutex;
use std::time::Instant;

mod open;

/// Points per part of a batch: bounds the memory autodiff holds per thread.
const PART_POINTS: usize = 16_384;

/// How a run is started: fresh or resumed, with or without a bar, in which processes.
#[derive(Debug, Clone, Default)]
pub struct TrainOptions {
    /// Continue from the run directory's last checkpoint.
    pub resume: bool,
    /// Show a progress bar.
    pub progress: bool,
    /// The processes of the run ([`crate::distributed`]); the default is one process.
    pub group: Group,
}

/// A finished run's summary (`summary.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainSummary {
    /// Epochs trained, over all sessions of the run.
    pub epochs: usize,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Training time, summed over the epochs.
    pub seconds: f64,
    /// Training points processed per second, over the whole run.
    pub points_per_second: f64,
    /// Training scans.
    pub scans: usize,
    /// Training identities.
    pub identities: usize,
    /// The last epoch's weighted total loss (NaN without epochs).
    pub final_total: f64,
    /// The last epoch's unweighted terms, by name.
    pub final_losses: serde_json::Map<String, serde_json::Value>,
    /// The metrics of every epoch.
    pub history: Vec<EpochMetrics>,
}

/// Trains (or, with `opts.resume`, continues) the run `cfg` describes.
pub fn train(cfg: &TrainConfig, opts: &TrainOptions) -> Result<TrainSummary> {
    let mut trainer = Trainer::open(cfg, opts)?;
    while let Some(epoch) = trainer.next_epoch() {
        let start = Instant::now();
        let mut sums = EpochSums::default();
        for (index, scans) in trainer.epoch_plan(epoch).iter().enumerate() {
            let step = trainer.step(epoch, index, scans)?;
            sums.add(&step);
        }
        trainer.end_epoch(epoch, sums, start.elapsed().as_secs_f64())?;
    }
    trainer.finish()
}

/// What one step measured: its batch's total and unweighted terms (means over its scans).
#[derive(Debug, Clone, Copy)]
pub struct StepLoss {
    /// Scans in the batch.
    pub scans: usize,
    /// Points in the batch (scans x points per scan).
    pub points: usize,
    /// The weighted total loss.
    pub total: f64,
    /// The unweighted terms, in the order of [`TERMS`].
    pub terms: [f64; TERMS.len()],
}

/// An epoch's running sums of its steps, weighted by their scans.
#[derive(Debug, Clone, Copy, Default)]
pub struct EpochSums {
    scans: f64,
    points: usize,
    total: f64,
    terms: [f64; TERMS.len()],
}

impl EpochSums {
    /// Adds a step, weighted by its scans.
    pub fn add(&mut self, step: &StepLoss) {
        let w = step.scans as f64;
        for (s, v) in self.terms.iter_mut().zip(step.terms) {
            *s += w * v;
        }
        self.total += w * step.total;
        self.scans += w;
        self.points += step.points;
    }
}

/// A training run in progress: its data, network, optimiser and progress, on rank 0 also
/// its run directory.
pub struct Trainer {
    cfg: TrainConfig,
    set: TrainingSet,
    group: Group,
    devices: Vec<burn::tensor::Device>,
    plain: burn::tensor::Device,
    /// The network and codes; `None` only inside [`Trainer::step`], while Adam owns them (it
    /// updates the parameters in place when it holds their only reference).
    model: Option<Trainable>,
    optim: ModuleOptimizer,
    state: TrainState,
    /// The core count that decides how batches are cut into parts: rank 0's on every rank.
    partition_threads: usize,
    policy: CheckpointPolicy,
    /// A resumed run's config as it now trains (`--epochs`, `--set`), when it differs from
    /// `config.toml`: written there with the first checkpoint trained under it, so the run
    /// says how it was trained and a failed resume does not rewrite it.
    config_to_record: Option<String>,
    bar: ProgressBar,
}

impl Trainer {
    /// The epoch to train next (0-based), None once the config's epochs are done.
    pub fn next_epoch(&self) -> Option<usize> {
        (self.state.epochs_done < self.cfg.optim.epochs).then_some(self.state.epochs_done)
    }

    fn batcher(&self) -> Batcher<'_> {
        Batcher {
            set: &self.set,
            batch_scans: self.cfg.optim.batch_scans,
            points_per_scan: self.cfg.data.points_per_scan,
            surface_fraction: self.cfg.data.surface_fraction,
            seed: self.cfg.optim.seed,
        }
    }

    /// The batches of `epoch`: the scan indices of each step, in order.
    pub fn epoch_plan(&self, epoch: usize) -> Vec<Vec<usize>> {
        self.batcher().epoch_plan(epoch)
    }

    /// One step of `epoch`: the batch of `scans` (its `index`-th), forward and backward on the
    /// threads and devices (see imface_model::parallel), gradients summed over the ranks,
    /// Adam.
    pub fn step(&mut self, epoch: usize, index: usize, scans: &[usize]) -> Result<StepLoss> {
        let lr = self.cfg.optim.schedule().at(epoch);
        let ib = self.batcher().batch(epoch, index, scans, &self.plain);
        let model = self.model();
        let exp_rows: Vec<usize> = ib
            .scans
            .iter()
            .zip(&ib.expressions)
            .map(|(s, c)| model.codes.expression_index(*s, *c))
            .collect();
        let b = scans.len();
        let (group, devices) = (&self.group, &self.devices);
        // The batch cut into parts as one process would cut it (on rank 0's core count),
        // for the threads and devices; a rank computes every N-th part of N ranks, so the run
        // sums exactly the parts' gradients of a one-process run. `first` counts in the
        // whole batch.
        let points_per_scan = self.cfg.data.points_per_scan;
        let count = parts_with(b, points_per_scan, PART_POINTS, self.partition_threads);
        let parts: Vec<(usize, imface_model::losses::Batch)> = ib
            .batch
            .split(count.max(devices.len()))
            .into_iter()
            .enumerate()
            .filter(|(j, _)| j % group.size() == group.rank())
            .map(|(_, part)| part)
            .collect();
        let term_sums = Mutex::new([0f64; TERMS.len()]);
        let losses = &self.cfg.losses;
        let (grads, total) = if parts.is_empty() {
            (GradientsParams::new(), 0.0)
        } else {
            gradients_across(model, parts, devices, |m, (first, part), dev| {
                let part = part.to_device(dev);
                let rows = first..first + part.neutral.len();
                let (z_exp, z_id) = m
                    .codes
                    .lookup(&exp_rows[rows.clone()], &ib.identities[rows]);
                let terms = loss_terms(&m.net, z_exp, z_id, &part);
                let share = part.neutral.len() as f64 / b as f64;
                let values: Vec<f64> = terms
                    .iter()
                    .map(|(_, v)| v.clone().into_scalar::<f32>() as f64 * share)
                    .collect();
                let mut sums = term_sums.lock().expect("no thread panicked");
                for (sum, value) in sums.iter_mut().zip(values) {
                    *sum += value;
                }
                terms.total(losses).mul_scalar(share)
            })
        };
        let mut terms = term_sums.into_inner().expect("no thread panicked");
        let (grads, total) = if self.group.size() > 1 {
            // Gradients, term sums and the total summed over the ranks: one flat buffer.
            let mut all = flatten(self.model(), &grads);
            let n = all.len();
            all.extend(terms);
            all.push(total);
            self.group.all_reduce_sum(&mut all)?;
            terms.copy_from_slice(&all[n..n + TERMS.len()]);
            (
                unflatten(self.model(), &all[..n], &self.plain),
                all[n + TERMS.len()],
            )
        } else {
            (grads, total)
        };
        if !total.is_finite() {
            bail!(
                "the loss became {total} at epoch {} step {index}; lower optim.lr",
                epoch + 1
            );
        }
        let model = self
            .model
            .take()
            .expect("the model is back after each step");
        let factor = self.cfg.optim.code_lr_factor;
        self.model = Some(if factor == 1.0 {
            self.optim.step(lr, model, grads)
        } else {
            // Two steps of the one optimiser, each over its own parameters (Adam's state is
            // per parameter): the network at lr, the codes at lr * factor.
            let (codes, net) = code_gradients(&model, grads);
            let model = self.optim.step(lr, model, net);
            self.optim.step(lr * factor, model, codes)
        });
        self.state.steps += 1;
        self.bar.inc(1);
        self.bar
            .set_message(format!("epoch {} loss {total:.4e}", epoch + 1));
        Ok(StepLoss {
            scans: b,
            points: b * points_per_scan,
            total,
            terms,
        })
    }

    /// Closes `epoch` (its steps summed in `sums`, `seconds` long): its metrics logged and
    /// recorded, on rank 0 written to `metrics.jsonl`, with a checkpoint and the loss plot
    /// when the policy says so.
    pub fn end_epoch(&mut self, epoch: usize, sums: EpochSums, seconds: f64) -> Result<()> {
        let epochs = self.cfg.optim.epochs;
        let n = sums.scans.max(1.0);
        let m = EpochMetrics {
            epoch: epoch + 1,
            lr: self.cfg.optim.schedule().at(epoch),
            total: sums.total / n,
            terms: sums.terms.iter().map(|s| s / n).collect(),
            seconds,
            points_per_second: sums.points as f64 / seconds,
        };
        // One line per epoch for logs, CI and cluster jobs, where the bar is not drawn.
        let writes = self.writes();
        let state = &mut self.state;
        let mean_epoch = (state.seconds + seconds) / (state.history.len() + 1) as f64;
        let left = mean_epoch * (epochs - epoch - 1) as f64;
        let terms: Vec<String> = TERMS
            .iter()
            .zip(&m.terms)
            .map(|(t, v)| format!("{t}={v:.3e}"))
            .collect();
        // Rank 0's line stands for every rank's (they hold the same numbers).
        self.bar.suspend(|| {
            if !writes {
                return;
            }
            tracing::info!(
                epoch = epoch + 1,
                of = epochs,
                total = %format!("{:.4e}", m.total),
                terms = terms.join(" "),
                points_per_second = %format!("{:.0}", m.points_per_second),
                left = %format!("{:.0}s", left),
                "epoch done"
            )
        });
        state.history.push(m);
        state.epochs_done = epoch + 1;
        state.seconds += seconds;
        if !writes {
            return Ok(());
        }
        let run = self.cfg.output.dir.as_path();
        let lines: String = state.history.iter().map(|m| m.json_line() + "\n").collect();
        atomic::write_bytes(&run.join(METRICS), lines.as_bytes())?;
        if self.policy.due(state.epochs_done, epochs) {
            let model = self
                .model
                .as_ref()
                .expect("the model is back after each step");
            let model_bytes = model.clone().into_record().into_bytes()?;
            let optim_bytes = self.optim.into_bytes()?;
            checkpoint::save(run, &model_bytes, &optim_bytes, state, &self.policy)?;
            crate::plot::write(&run.join(PLOT), &state.history)?;
            if let Some(text) = self.config_to_record.take() {
                atomic::write_bytes(&run.join(CONFIG), text.as_bytes())?;
                tracing::info!("{} now holds the settings this resume trains with", CONFIG);
            }
        }
        Ok(())
    }

    /// The network and codes being trained.
    pub fn model(&self) -> &Trainable {
        self.model
            .as_ref()
            .expect("the model is back after each step")
    }

    /// Only rank 0 reads and writes the run directory.
    fn writes(&self) -> bool {
        self.group.is_coordinator()
    }

    /// Writes the finished run (the model, the loss plot, `summary.json`) on rank 0, and
    /// returns its summary.
    pub fn finish(self) -> Result<TrainSummary> {
        self.bar.finish_and_clear();
        let run = self.cfg.output.dir.as_path();
        let writes = self.writes();
        if writes {
            let bytes = self.model().clone().into_record().into_bytes()?;
            atomic::write_bytes(&run.join(MODEL), &bytes)?;
            crate::plot::write(&run.join(PLOT), &self.state.history)?;
        }
        let state = self.state;
        let last = state.history.last().cloned();
        let total_points: f64 = state
            .history
            .iter()
            .map(|m| m.points_per_second * m.seconds)
            .sum();
        let summary = TrainSummary {
            epochs: state.epochs_done,
            steps: state.steps,
            seconds: state.seconds,
            points_per_second: total_points / state.seconds.max(1e-12),
            scans: self.set.scans.len(),
            identities: self.set.names.identities.len(),
            final_total: last.as_ref().map_or(f64::NAN, |m| m.total),
            final_losses: last
                .as_ref()
                .map(|m| {
                    TERMS
                        .iter()
                        .map(|t| (t.to_string(), m.term(t).into()))
                        .collect()
                })
                .unwrap_or_default(),
            history: state.history,
        };
        if writes {
            atomic::write_json(&run.join(SUMMARY), &summary)?;
        }
        Ok(summary)
    }
}

/// `grads` split into the codes' gradients and the rest (the network's).
fn code_gradients(
    model: &Trainable,
    mut grads: GradientsParams,
) -> (GradientsParams, GradientsParams) {
    let mut codes = GradientsParams::new();
    for id in [model.codes.identity.id, model.codes.expression.id] {
        if let Some(g) = grads.remove::<2>(id) {
            codes.register(id, g);
        }
    }
    (codes, grads)
}
