//! Loading a finished run's trained module, and the seeded initialisation that loading and
//! training share.
use crate::config::TrainConfig;
use crate::error::{Context, Result, bail};
use crate::files::{CODES, CONFIG, MODEL, REFINED};
use crate::trainable::Trainable;
use burn::module::Module;
use burn::store::ModuleRecord;
use imface_model::{embeddings::Embeddings, imface::ImFace};
use std::path::{Path, PathBuf};

/// Runs `init` right after seeding `device`'s generator, holding the generator's lock
/// (`imface_model::init::seed_exclusively`), so that runs started concurrently in one process
/// (the tests) each get exactly the weights their seed gives.
pub fn seeded<T>(device: &burn::tensor::Device, seed: u64, init: impl FnOnce() -> T) -> T {
    let _guard = imface_model::init::seed_exclusively(device, seed);
    init()
}

/// Refuses `run` unless it is a finished run's directory: its config, code names and final
/// weights present.
pub fn require_finished(run: &Path) -> Result<()> {
    if !run.is_dir() {
        bail!(
            "model {}: no such directory (a run of `imface train`)",
            run.display()
        );
    }
    // A refined model's weights are its base's and its own `generated.bpk` (`crate::refined`).
    let weights = if run.join(REFINED).is_file() {
        REFINED
    } else {
        MODEL
    };
    for file in [CONFIG, CODES, weights] {
        if !run.join(file).is_file() {
            bail!(
                "model {}: no {file}; not a finished training run (train it, or --resume it to the end)",
                run.display()
            );
        }
    }
    Ok(())
}

/// A model directory's config, module and fingerprint.
pub struct LoadedModel {
    /// The training config.
    pub config: TrainConfig,
    /// The network and the training codes.
    pub trained: Trainable,
    /// FNV-1a of the weights' bytes (`model.bpk`; for a refined model, the base's fingerprint
    /// followed by its `generated.bpk`): what codes files are tied to.
    pub fingerprint: String,
    /// The fingerprint of the model it was refined from (`crate::refined`), or its own: two
    /// models with the same base differ in their generated weights alone, so they share the
    /// template space and every weight but those.
    pub base_fingerprint: String,
    /// Where that model is (absolute): a refined model's base as found on load, or `run`
    /// itself. What a model refined from this one records.
    pub base_dir: PathBuf,
}

/// The finished run or model directory `run` on `dev` (a refined one too, `crate::refined`).
pub fn load_model(run: &Path, dev: &burn::tensor::Device) -> Result<LoadedModel> {
    load_model_with_base(run, dev, &|_| None)
}

/// [`load_model`], a refined model's base also looked for where `elsewhere` says when it is
/// neither at its recorded path nor beside the refined directory (`crate::refined`).
pub fn load_model_with_base(
    run: &Path,
    dev: &burn::tensor::Device,
    elsewhere: crate::refined::FindBase,
) -> Result<LoadedModel> {
    if crate::refined::is_refined(run) {
        let (config, trained, material, base) = crate::refined::load_refined(run, dev, elsewhere)?;
        return Ok(LoadedModel {
            config,
            trained,
            fingerprint: imface_data::fingerprint::hex(&material),
            base_fingerprint: base.base_fingerprint,
            base_dir: base.base,
        });
    }
    let path = run.join(MODEL);
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let (config, trained) = load_trained_from(run, bytes.clone(), dev)?;
    let fingerprint = imface_data::fingerprint::hex(&bytes);
    Ok(LoadedModel {
        config,
        trained,
        base_fingerprint: fingerprint.clone(),
        fingerprint,
        base_dir: std::path::absolute(run)
            .with_context(|| format!("cannot resolve {}", run.display()))?,
    })
}

/// The trained module of a finished run, on `dev`.
pub fn load_trained(run: &Path, dev: &burn::tensor::Device) -> Result<(TrainConfig, Trainable)> {
    let m = load_model(run, dev)?;
    Ok((m.config, m.trained))
}

/// [`load_trained`] with the bytes of the run's `model.bpk` already read (by a caller that also
/// fingerprints them).
pub fn load_trained_from(
    run: &Path,
    bytes: Vec<u8>,
    dev: &burn::tensor::Device,
) -> Result<(TrainConfig, Trainable)> {
    let cfg = TrainConfig::load(&run.join(CONFIG), &[])?;
    // The initial draw is overwritten by the record; the lock keeps it from
    // consuming a concurrent run's seeded draws.
    let (net, codes) = seeded(dev, 0, || {
        (
            ImFace::new(&cfg.model, dev),
            Embeddings::new(&cfg.model, dev),
        )
    });
    let path = run.join(MODEL);
    // A model exported at half precision (`crate::export`) is cast to the module's own dtype
    // (f32 on the usual devices), so that a model computes alike whatever it was stored at.
    let record = ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
        .with_context(|| format!("{}: not a model record (truncated?)", path.display()))?
        .cast_to_module_dtype();
    let model = Trainable { net, codes }
        .try_load_record(record)
        .with_context(|| {
            format!(
                "{}: does not fit {}",
                path.display(),
                run.join(CONFIG).display()
            )
        })?;
    Ok((cfg, model))
}
