//! Opening a training run ([`Trainer::open`]): rank 0's checks of the run directory, the
//! training set and resolved config agreed by every rank, the devices, and the model,
//! optimiser and progress the run starts from (fresh, warm-started or resumed from its newest
//! usable checkpoint, a fresh run's inputs written), on several ranks rank 0's on every rank.
//! Apart from the loop ([`super`]): it runs once, before the first step, and is where the run
//! directory, the data, the devices and the ranks are checked and made to agree.
use super::{TrainOptions, Trainer};
use crate::checkpoint::{self, CheckpointPolicy, TrainState};
use crate::dataset::TrainingSet;
use crate::distributed::Group;
use crate::warm_start::warm_start;
use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::store::ModuleRecord;
use imface_data::io::atomic;
use imface_model::backend::{Precision, device, device_from_spec};
use imface_model::{embeddings::Embeddings, imface::ImFace};
use imface_run::config::TrainConfig;
use imface_run::error::{Context, Result, bail};
use imface_run::files::{CODES, CONFIG, MODEL, PREPROCESS, TEMPLATE_LANDMARKS};
use imface_run::load::seeded;
use imface_run::trainable::Trainable;
use indicatif::{ProgressBar, ProgressStyle};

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
    model_cfg: &imface_model::config::ModelConfig,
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
