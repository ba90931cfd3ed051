//! The training loop as a [`Trainer`]: [`Trainer::open`] (a fresh run, or a resumed one),
//! optionally warm-started from another run ([`crate::warm_start`]),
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
use crate::warm_start::warm_start;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleRecord;
use imface_data::io::atomic;
use imface_model::backend::{Precision, device, device_from_spec};
use imface_model::losses::loss_terms;
use imface_model::parallel::{gradients_across, parts_with};
use imface_model::{Embeddings, ImFace};
use imface_run::config::TrainConfig;
use imface_run::error::{Context, Result, bail};
use imface_run::files::{
    CODES, CONFIG, METRICS, MODEL, PLOT, PREPROCESS, SUMMARY, TEMPLATE_LANDMARKS,
};
use imface_run::load::seeded;
use imface_run::trainable::Trainable;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::sync::Mutex;
use std::time::Instant;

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

/// What a rank starts training from (see [`Trainer::start`]).
struct Start {
    devices: Vec<burn::tensor::Device>,
    model: Trainable,
    optim: ModuleOptimizer,
    state: TrainState,
    config_to_record: Option<String>,
}

impl Trainer {
    /// Opens the run `cfg` describes: a fresh one (warm-started when `optim.init_from` names a
    /// run, its run directory created and its inputs written), or with `opts.resume` the newest usable checkpoint of it; on several ranks,
    /// rank 0's state on every rank.
    pub fn open(cfg: &TrainConfig, opts: &TrainOptions) -> Result<Trainer> {
        // Only rank 0 reads and writes the run directory; the others get its weights through
        // MPI and write nothing.
        let group = opts.group;
        // What each rank does on its own, agreed before the next collective step: a rank
        // that fails there (a missing data directory, a run already there) names itself and
        // its error on every rank, and the job ends cleanly.
        let (set, resolved, fingerprint) = group.agree(Self::load(cfg, opts))?;
        group.check_same(&fingerprint)?;
        let Start {
            devices,
            mut model,
            mut optim,
            mut state,
            config_to_record,
        } = group.agree(Self::start(cfg, opts, &set, &resolved))?;
        let mut partition_threads = imface_model::parallel::threads();
        if group.size() > 1 {
            (partition_threads, model, optim, state) =
                from_rank_zero(&group, partition_threads, model, optim, state)?;
        }
        let mut trainer = Trainer {
            cfg: cfg.clone(),
            set,
            group,
            plain: devices[0].clone(),
            devices,
            model: Some(model),
            optim,
            state,
            partition_threads,
            policy: CheckpointPolicy::every(cfg.optim.checkpoint_every),
            config_to_record,
            bar: ProgressBar::hidden(),
        };
        if opts.progress {
            let epochs_left = cfg.optim.epochs.saturating_sub(trainer.state.epochs_done);
            let steps = epochs_left * trainer.epoch_plan(0).len();
            trainer.bar = ProgressBar::new(steps as u64).with_style(
                ProgressStyle::with_template(
                    "train {bar:30} {pos}/{len} steps {elapsed}/{duration} {msg}",
                )
                .expect("valid template"),
            );
        }
        Ok(trainer)
    }

    /// Rank 0's checks of the run directory, and the training set and resolved config (with
    /// its fingerprint) on every rank.
    fn load(cfg: &TrainConfig, opts: &TrainOptions) -> Result<(TrainingSet, TrainConfig, String)> {
        let run = cfg.output.dir.as_path();
        let writes = opts.group.is_coordinator();
        let has_checkpoint = run.join(checkpoint::DIR).join(checkpoint::LATEST).is_file();
        if writes && !opts.resume && (has_checkpoint || run.join(MODEL).is_file()) {
            bail!(
                "{} already holds a training run; continue it with --resume {0} or choose another --out",
                run.display()
            );
        }
        if writes {
            // A killed run leaves temporaries; a resumed or fresh one starts without them
            // (nothing to do where the directory does not exist yet).
            atomic::remove_stale_temporaries(run)?;
            checkpoint::remove_interrupted(run)?;
        }
        let set = TrainingSet::load(&cfg.data)?;
        let (resolved, fingerprint) = resolve(cfg, &set);
        Ok((set, resolved, fingerprint))
    }

    /// The devices, and the model, optimiser and progress this rank starts from: rank 0's
    /// fresh (warm-started, its inputs written) or resumed ones; the other ranks' fresh ones
    /// are then replaced by rank 0's.
    fn start(
        cfg: &TrainConfig,
        opts: &TrainOptions,
        set: &TrainingSet,
        resolved: &TrainConfig,
    ) -> Result<Start> {
        let run = cfg.output.dir.as_path();
        let writes = opts.group.is_coordinator();
        let model_cfg = &resolved.model;
        imface_model::backend::tune_allocator();
        let devices = devices(cfg)?;
        if devices.len() > 1 {
            let how = if imface_model::parallel::has_native_collective(&devices) {
                "on the GPUs by Burn's collective (NCCL)"
            } else {
                "through host memory on the first"
            };
            tracing::info!(
                devices = devices.len(),
                "each batch split over the devices, gradients summed {how}"
            );
        }
        let plain = devices[0].clone();
        let mut model = fresh_model(model_cfg, set, cfg.optim.seed, &plain);
        let mut optim = AdamConfig::new().init();
        let mut state = TrainState {
            epochs_done: 0,
            steps: 0,
            seconds: 0.0,
            history: vec![],
        };

        let mut config_to_record = None;
        if opts.resume && writes {
            (model, optim, state) = resume(run, model, cfg.optim.epochs)?;
            let text = resolved.to_toml();
            if std::fs::read_to_string(run.join(CONFIG)).ok().as_deref() != Some(text.as_str()) {
                config_to_record = Some(text);
            }
        } else if writes {
            let mut landmarks = set.template_landmarks();
            if let Some(from) = &cfg.optim.init_from {
                let warm;
                (model, warm) =
                    warm_start(model, model_cfg, &set.names, &set.preprocess, from, &plain)?;
                landmarks = warm.template_landmarks;
            }
            write_inputs(run, resolved, set, landmarks)?;
        }
        Ok(Start {
            devices,
            model,
            optim,
            state,
            config_to_record,
        })
    }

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

/// The newest usable checkpoint of `run` restored into `model` (the fresh network of the same
/// config), with its optimiser and progress; refused when it has trained more than
/// `epochs_wanted` epochs already.
fn resume(
    run: &std::path::Path,
    model: Trainable,
    epochs_wanted: usize,
) -> Result<(Trainable, ModuleOptimizer, TrainState)> {
    let (model, optim, state) = checkpoint::restore_newest(run, |ck| {
        let record = ModuleRecord::from_bytes(ck.model)
            .with_context(|| format!("{}: unreadable model.bpk (truncated?)", ck.dir.display()))?;
        let restored = model
            .clone()
            .try_load_record(record)
            .with_context(|| format!("{}: model.bpk does not fit this config", ck.dir.display()))?;
        let optim = AdamConfig::new()
            .init()
            .from_bytes(ck.optim)
            .with_context(|| format!("{}: unreadable optim.bpk (truncated?)", ck.dir.display()))?;
        tracing::info!(
            epochs_done = ck.state.epochs_done,
            "resumed from {}",
            ck.dir.display()
        );
        Ok((restored, optim, ck.state))
    })?;
    if epochs_wanted < state.epochs_done {
        bail!(
            "{} has trained {} epochs already; --epochs {epochs_wanted} cannot shorten it \
             (give more than {1} to extend it)",
            run.display(),
            state.epochs_done
        );
    }
    if epochs_wanted == state.epochs_done {
        tracing::info!(
            "{} has trained its {epochs_wanted} epochs; writing its final outputs only (give --epochs N to extend it)",
            run.display()
        );
    }
    Ok((model, optim, state))
}

/// A fresh run directory's inputs: the resolved config, the code names, the template
/// landmarks the network carries and the training data's preprocessing settings.
fn write_inputs(
    run: &std::path::Path,
    resolved: &TrainConfig,
    set: &TrainingSet,
    template_landmarks: [[f64; 3]; 5],
) -> Result<()> {
    std::fs::create_dir_all(run).with_context(|| format!("cannot create {}", run.display()))?;
    atomic::write_bytes(&run.join(CONFIG), resolved.to_toml().as_bytes())?;
    atomic::write_json(&run.join(CODES), &set.names)?;
    atomic::write_json(&run.join(TEMPLATE_LANDMARKS), &template_landmarks)?;
    let pre = toml::to_string(&set.preprocess).context("preprocessing settings as TOML")?;
    atomic::write_bytes(&run.join(PREPROCESS), pre.as_bytes())?;
    Ok(())
}

/// Rank 0's core count (which decides how batches are cut into parts), weights, optimiser
/// state and progress (fresh or resumed) on every rank; rank 0 sends its own.
fn from_rank_zero(
    group: &Group,
    threads: usize,
    model: Trainable,
    optim: ModuleOptimizer,
    state: TrainState,
) -> Result<(usize, Trainable, ModuleOptimizer, TrainState)> {
    let sends = group.rank() == 0;
    let theirs = group.broadcast((threads as u64).to_le_bytes().to_vec())?;
    let threads = u64::from_le_bytes(
        theirs
            .try_into()
            .map_err(|_| imface_run::err!("rank 0 sent no core count"))?,
    ) as usize;
    let model_bytes = group.broadcast(if sends {
        model.clone().into_record().into_bytes()?.to_vec()
    } else {
        vec![]
    })?;
    let optim_bytes = group.broadcast(if sends {
        optim.into_bytes()?.to_vec()
    } else {
        vec![]
    })?;
    let state_bytes = group.broadcast(if sends {
        serde_json::to_vec(&state)?
    } else {
        vec![]
    })?;
    let record = ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(model_bytes))
        .context("the weights rank 0 sent")?;
    let model = model
        .try_load_record(record)
        .context("the weights rank 0 sent")?;
    let optim = AdamConfig::new()
        .init()
        .from_bytes(burn::tensor::Bytes::from_bytes_vec(optim_bytes))
        .context("the optimiser state rank 0 sent")?;
    let state = serde_json::from_slice(&state_bytes).context("the progress rank 0 sent")?;
    Ok((threads, model, optim, state))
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

/// The devices the config names (`backend.devices`), else one of `backend.kind`.
fn devices(cfg: &TrainConfig) -> Result<Vec<burn::tensor::Device>> {
    if cfg.backend.devices.is_empty() {
        return Ok(vec![device(cfg.backend.kind, Precision::F32)?]);
    }
    Ok(cfg
        .backend
        .devices
        .iter()
        .map(|d| device_from_spec(d, Precision::F32))
        .collect::<Result<_, _>>()?)
}

/// The network and codes of `model_cfg` as `seed` draws them, on the autodiff device of
/// `plain`, with the training set's template landmarks (and sphere).
fn fresh_model(
    model_cfg: &imface_model::ModelConfig,
    set: &TrainingSet,
    seed: u64,
    plain: &burn::tensor::Device,
) -> Trainable {
    let dev = plain.clone().autodiff();
    seeded(plain, seed, || {
        let mut net = ImFace::new(model_cfg, &dev).set_template_landmarks(set.template_landmarks());
        if let Some(sphere) = set.template_sphere() {
            net = net.set_template_sphere(sphere);
        }
        let codes = Embeddings::new(model_cfg, &dev);
        Trainable { net, codes }
    })
    .train()
}

/// `cfg` with the code counts of `set` filled in, and the fingerprint that every rank of a run
/// must share: the same config (its run directory aside) on the same scans.
fn resolve(cfg: &TrainConfig, set: &TrainingSet) -> (TrainConfig, String) {
    let mut resolved = cfg.clone();
    let counts = &mut resolved.model.embeddings;
    counts.identities = set.names.identities.len();
    counts.scans = set.scans.len();
    counts.expressions = set.names.expressions.len();
    let mut same = resolved.clone();
    same.output.dir = Default::default();
    let names = serde_json::to_string(&set.names).unwrap_or_default();
    let fingerprint =
        imface_data::fingerprint::hex(format!("{}{names}", same.to_toml()).as_bytes());
    (resolved, fingerprint)
}
