//! The training loop: per epoch, batches of B scans x N points, the seven
//! losses of the paper with exact input gradients, backward, Adam; metrics,
//! plot and checkpoints at epoch boundaries; the self-contained run
//! directory at the end.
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
use crate::checkpoint::{self, TrainState};
use crate::config::TrainConfig;
use crate::dataset::TrainingSet;
use crate::distributed::{Group, NodeSpec, flatten, unflatten};
use crate::metrics::{EpochMetrics, TERMS};
use crate::trainable::Trainable;
use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::optim::AdamConfig;
use burn::store::ModuleRecord;
use imface_data::io::atomic;
use imface_model::backend::{BackendKind, Precision, device, device_from_spec};
use imface_model::losses::loss_terms;
use imface_model::parallel::{gradients_across, parts_with};
use imface_model::{Embeddings, ImFace};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::sync::Mutex;
use std::time::Instant;

pub use imface_run::files::{
    CODES, CONFIG, METRICS, MODEL, PLOT, PREPROCESS, SUMMARY, TEMPLATE_LANDMARKS,
};
pub use imface_run::load::{load_trained, load_trained_from, seeded};
/// Points per part of a batch: bounds the memory autodiff holds per thread.
const PART_POINTS: usize = 16_384;

#[derive(Debug, Clone, Default)]
pub struct TrainOptions {
    /// Continue from the run directory's last checkpoint.
    pub resume: bool,
    /// Show a progress bar.
    pub progress: bool,
    /// This process's place in a run over several processes ([`crate::distributed`]);
    /// `None` for a run of one process.
    pub node: Option<NodeSpec>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainSummary {
    pub epochs: usize,
    pub steps: usize,
    pub seconds: f64,
    pub points_per_second: f64,
    pub scans: usize,
    pub identities: usize,
    pub final_total: f64,
    pub final_losses: serde_json::Map<String, serde_json::Value>,
    pub history: Vec<EpochMetrics>,
}

/// Trains (or, with `opts.resume`, continues) the run `cfg` describes.
pub fn train(cfg: &TrainConfig, opts: &TrainOptions) -> Result<TrainSummary> {
    let run = cfg.output.dir.as_path();
    let epochs_wanted = cfg.optim.epochs;
    let node = opts.node.clone().unwrap_or(NodeSpec {
        nodes: 1,
        rank: 0,
        coordinator: String::new(),
        timeout: std::time::Duration::from_secs(300),
    });
    node.validate()?;
    // Only rank 0 reads and writes the run directory; the others get its weights over the
    // network and write nothing.
    let writes = node.rank == 0;
    let has_checkpoint = run.join(checkpoint::DIR).join(checkpoint::LATEST).is_file();
    if writes && !opts.resume && (has_checkpoint || run.join(MODEL).is_file()) {
        bail!(
            "{} already holds a training run; continue it with --resume {0} or choose another --out",
            run.display()
        );
    }
    let set = TrainingSet::load(&cfg.data)?;
    let mut model_cfg = cfg.model.clone();
    model_cfg.embeddings.identities = set.names.identities.len();
    model_cfg.embeddings.scans = set.scans.len();
    model_cfg.embeddings.expressions = set.names.expressions.len();
    let mut resolved = cfg.clone();
    resolved.model = model_cfg.clone();
    // Every node must train the same config (its run directory aside) on the same scans.
    let fingerprint = {
        let mut same = resolved.clone();
        same.output.dir = Default::default();
        let names = serde_json::to_string(&set.names).unwrap_or_default();
        imface_data::fingerprint::hex(format!("{}{names}", same.to_toml()).as_bytes())
    };
    let mut group = Group::connect(&node, &fingerprint)?;

    imface_model::backend::tune_allocator();
    let kind: BackendKind = cfg.backend.kind.parse()?;
    let devices: Vec<burn::tensor::Device> = if cfg.backend.devices.is_empty() {
        vec![device(kind, Precision::F32)?]
    } else {
        cfg.backend
            .devices
            .iter()
            .map(|d| device_from_spec(d, Precision::F32))
            .collect::<Result<_, _>>()?
    };
    let plain = devices[0].clone();
    let dev = plain.clone().autodiff();
    let mut model = seeded(&plain, cfg.optim.seed, || {
        let mut net =
            ImFace::new(&model_cfg, &dev).set_template_landmarks(set.template_landmarks());
        if let Some(sphere) = set.template_sphere() {
            net = net.set_template_sphere(sphere);
        }
        let codes = Embeddings::new(&model_cfg, &dev);
        Trainable { net, codes }
    })
    .train();
    let mut optim = AdamConfig::new().init();
    let mut state = TrainState {
        epochs_done: 0,
        steps: 0,
        seconds: 0.0,
        history: vec![],
    };

    if opts.resume && writes {
        (model, optim, state) = checkpoint::restore_newest(run, |ck| {
            let record = ModuleRecord::from_bytes(ck.model).with_context(|| {
                format!("{}: unreadable model.bpk (truncated?)", ck.dir.display())
            })?;
            let restored = model.clone().try_load_record(record).with_context(|| {
                format!("{}: model.bpk does not fit this config", ck.dir.display())
            })?;
            let optim = AdamConfig::new()
                .init()
                .from_bytes(ck.optim)
                .with_context(|| {
                    format!("{}: unreadable optim.bpk (truncated?)", ck.dir.display())
                })?;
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
    } else if writes {
        std::fs::create_dir_all(run).with_context(|| format!("cannot create {}", run.display()))?;
        atomic::remove_stale_temporaries(run)?;
        atomic::write_bytes(&run.join(CONFIG), resolved.to_toml().as_bytes())?;
        atomic::write_json(&run.join(CODES), &set.names)?;
        atomic::write_json(&run.join(TEMPLATE_LANDMARKS), &set.template_landmarks())?;
        let pre = toml::to_string(&set.preprocess).context("preprocessing settings as TOML")?;
        atomic::write_bytes(&run.join(PREPROCESS), pre.as_bytes())?;
    }
    // The core count that decides how batches are cut into parts: rank 0's on every node.
    let mut partition_threads = imface_model::parallel::threads();
    if node.nodes > 1 {
        let theirs = group.broadcast((partition_threads as u64).to_le_bytes().to_vec())?;
        partition_threads = u64::from_le_bytes(
            theirs
                .try_into()
                .map_err(|_| anyhow::anyhow!("rank 0 sent no core count"))?,
        ) as usize;
        // Rank 0's weights, optimiser state and progress (fresh or resumed) on every node.
        let model_bytes = group.broadcast(if writes {
            model.clone().into_record().into_bytes()?.to_vec()
        } else {
            vec![]
        })?;
        let optim_bytes = group.broadcast(if writes {
            optim.into_bytes()?.to_vec()
        } else {
            vec![]
        })?;
        let state_bytes = group.broadcast(if writes {
            serde_json::to_vec(&state)?
        } else {
            vec![]
        })?;
        let record = ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(model_bytes))
            .context("the weights rank 0 sent")?;
        model = model
            .try_load_record(record)
            .context("the weights rank 0 sent")?;
        optim = AdamConfig::new()
            .init()
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(optim_bytes))
            .context("the optimiser state rank 0 sent")?;
        state = serde_json::from_slice(&state_bytes).context("the progress rank 0 sent")?;
    }

    let batcher = Batcher {
        set: &set,
        batch_scans: cfg.optim.batch_scans,
        points_per_scan: cfg.data.points_per_scan,
        surface_fraction: cfg.data.surface_fraction,
        seed: cfg.optim.seed,
    };
    let schedule = cfg.optim.schedule();
    let epochs = cfg.optim.epochs;
    let steps_per_epoch = batcher.epoch_plan(0).len();
    let bar = if opts.progress {
        ProgressBar::new((epochs.saturating_sub(state.epochs_done) * steps_per_epoch) as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("train {bar:30} {pos}/{len} steps {elapsed}/{duration} {msg}")
            .expect("valid template"),
    );
    for epoch in state.epochs_done..epochs {
        let start = Instant::now();
        let lr = schedule.at(epoch);
        let mut sums = [0f64; TERMS.len()];
        let mut total_sum = 0.0;
        let mut points = 0usize;
        for (index, scans) in batcher.epoch_plan(epoch).iter().enumerate() {
            // Batch data on the plain device; the parts of the batch run forward and
            // backward on their own threads (see imface_model::parallel).
            let ib = batcher.batch(epoch, index, scans, &plain);
            let exp_rows: Vec<usize> = ib
                .scans
                .iter()
                .zip(&ib.expressions)
                .map(|(s, c)| model.codes.expression_index(*s, *c))
                .collect();
            let b = scans.len();
            // The batch cut into parts as one process would cut it (on rank 0's core count),
            // for the threads and devices; a node computes every `nodes`-th part, so the run
            // sums exactly the parts' gradients of a one-process run. `first` counts in the
            // whole batch.
            let parts: Vec<(usize, imface_model::losses::Batch)> = ib
                .batch
                .split(
                    parts_with(b, cfg.data.points_per_scan, PART_POINTS, partition_threads)
                        .max(devices.len()),
                )
                .into_iter()
                .enumerate()
                .filter(|(j, _)| j % node.nodes == node.rank)
                .map(|(_, part)| part)
                .collect();
            let term_sums = Mutex::new([0f64; TERMS.len()]);
            let (grads, total_value) = if parts.is_empty() {
                (burn::optim::GradientsParams::new(), 0.0)
            } else {
                gradients_across(&model, parts, &devices, |m, (first, part), dev| {
                    let part = part.to_device(dev);
                    let rows = first..first + part.neutral.len();
                    let (z_exp, z_id) = m
                        .codes
                        .lookup(&exp_rows[rows.clone()], &ib.identities[rows]);
                    let terms = loss_terms(&m.net, z_exp, z_id, &part);
                    let share = part.neutral.len() as f64 / b as f64;
                    let values = [
                        &terms.sdf,
                        &terms.normal,
                        &terms.eikonal,
                        &terms.eikonal_canonical,
                        &terms.embedding,
                        &terms.landmark_generation,
                        &terms.landmark_consistency,
                        &terms.residual,
                        &terms.neutral_deformation,
                    ]
                    .map(|t| t.clone().into_scalar::<f32>() as f64 * share);
                    let mut sums = term_sums.lock().expect("no thread panicked");
                    for (s, v) in sums.iter_mut().zip(values) {
                        *s += v;
                    }
                    terms.total(&cfg.losses).mul_scalar(share)
                })
            };
            let mut term_sums = term_sums.into_inner().expect("no thread panicked");
            let (grads, total_value) = if node.nodes > 1 {
                // Gradients, term sums and the total summed over the nodes.
                let mut all = flatten(&model, &grads);
                let n = all.len();
                all.extend(term_sums);
                all.push(total_value);
                group.all_reduce_sum(&mut all)?;
                term_sums.copy_from_slice(&all[n..n + TERMS.len()]);
                (unflatten(&model, &all[..n], &plain), all[n + TERMS.len()])
            } else {
                (grads, total_value)
            };
            if !total_value.is_finite() {
                bail!(
                    "the loss became {total_value} at epoch {} step {index}; lower optim.lr",
                    epoch + 1
                );
            }
            let w = b as f64;
            for (s, v) in sums.iter_mut().zip(term_sums) {
                *s += w * v;
            }
            total_sum += w * total_value;
            points += b * cfg.data.points_per_scan;
            model = optim.step(lr, model, grads);
            state.steps += 1;
            bar.inc(1);
            bar.set_message(format!("epoch {} loss {total_value:.4e}", epoch + 1));
        }
        let seconds = start.elapsed().as_secs_f64();
        let n = set.scans.len() as f64;
        let m = EpochMetrics {
            epoch: epoch + 1,
            lr,
            total: total_sum / n,
            terms: sums.iter().map(|s| s / n).collect(),
            seconds,
            points_per_second: points as f64 / seconds,
        };
        // One line per epoch for logs, CI and cluster jobs, where the bar is not drawn.
        let mean_epoch = (state.seconds + seconds) / (state.history.len() + 1) as f64;
        let left = mean_epoch * (epochs - epoch - 1) as f64;
        let terms: Vec<String> = TERMS
            .iter()
            .zip(&m.terms)
            .map(|(t, v)| format!("{t}={v:.3e}"))
            .collect();
        bar.suspend(|| {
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
            continue;
        }
        let lines: String = state.history.iter().map(|m| m.json_line() + "\n").collect();
        atomic::write_bytes(&run.join(METRICS), lines.as_bytes())?;
        if state.epochs_done.is_multiple_of(cfg.optim.checkpoint_every)
            || state.epochs_done == epochs
        {
            let model_bytes = model.clone().into_record().into_bytes()?;
            let optim_bytes = optim.into_bytes()?;
            checkpoint::save(run, &model_bytes, &optim_bytes, &state)?;
            crate::plot::write(&run.join(PLOT), &state.history)?;
        }
    }
    bar.finish_and_clear();
    if writes {
        let bytes = model.clone().into_record().into_bytes()?;
        atomic::write_bytes(&run.join(MODEL), &bytes)?;
        crate::plot::write(&run.join(PLOT), &state.history)?;
    }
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
        scans: set.scans.len(),
        identities: set.names.identities.len(),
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
