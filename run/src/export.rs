//! A finished run as a self-contained model directory (`imface export`): the files inference
//! reads (weights, config, code names, template landmarks, preprocessing settings and loss
//! curves; the model card too where the weights stay as they were, since its fingerprint and
//! figures are theirs), without the checkpoints, metrics or summary, with the network's
//! weights stored at a chosen precision.
//!
//! Half precision halves the file (the paper network's 4.6M weights: 18.6 -> 9.3 MB), which is
//! what a model kept in a repository pays on every clone. The training codes stay f32: they are
//! small, and a training scan's mesh is read from them. Every reader casts the weights back to
//! the module's f32 on load ([`crate::load::load_trained_from`]), so an exported model computes in
//! f32 with weights rounded once; whether that rounding is measurable is for the model's
//! held-out fits to say (QUALITY.md measured it for the shipped model).
use crate::error::{Context, Result, bail};
use crate::files::{CODES, CONFIG, MODEL, PLOT, PREPROCESS, TEMPLATE_LANDMARKS};
use crate::load::{load_trained_from, require_finished};
use crate::trainable::Trainable;
use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{DType, Device, Tensor};
use std::path::Path;

/// The files copied as they are: those a model directory needs, then those it may have.
const REQUIRED: [&str; 3] = [CONFIG, CODES, TEMPLATE_LANDMARKS];
const OPTIONAL: [&str; 2] = [PREPROCESS, PLOT];
/// A shipped model's card (`scripts/quality-study ship`): its fingerprint and figures are those
/// of the weights it was measured with, so it goes along only with those weights unchanged.
const CARD: &str = "model.json";

/// How the network's weights are stored (spelt "f32" or "f16", on the command line and in
/// config files alike).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WeightPrecision {
    /// As trained: `model.bpk` copied byte for byte.
    F32,
    /// IEEE half precision (11 significant bits; the trained weights are far inside its range).
    F16,
}

impl std::str::FromStr for WeightPrecision {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "f32" => Ok(Self::F32),
            "f16" => Ok(Self::F16),
            other => Err(format!("unknown precision `{other}` (expected f32 or f16)")),
        }
    }
}

/// Casts every float parameter of a module to one dtype: for the network, its weights and
/// biases, LayerNorm gains and the template landmarks alike (`template_landmarks.json` keeps
/// the f32 values the template was initialised from; the network reads its own).
pub(crate) struct CastTo(pub(crate) DType);

impl ModuleMapper for CastTo {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let dtype = self.0;
        param.map(|t| t.cast(dtype))
    }
}

/// Writes the finished run `run` into `out` as a model directory with its network's weights
/// at `precision`. `out` must not exist (nothing finished is overwritten); the directory is
/// assembled under a temporary name beside it, every file synced, and renamed into place, so
/// a failure or a crash leaves no half-written model (and a failure no temporary either). A
/// refined model's base is looked for where `elsewhere` says too (`crate::refined`).
pub fn export(
    run: &Path,
    out: &Path,
    precision: WeightPrecision,
    dev: &Device,
    elsewhere: crate::refined::FindBase,
) -> Result<()> {
    if out.exists() {
        bail!(
            "{}: already exists; export writes a new directory",
            out.display()
        );
    }
    require_finished(run)?;
    if crate::refined::is_refined(run) {
        // A refined model exported stands alone: its base's weights with its own biases.
        let model = crate::load::load_model_with_base(run, dev, elsewhere)?;
        let weights = encode(model.trained, precision, run)?;
        return place(stage_with(run, &[(MODEL, &weights)], out)?, out);
    }
    let bytes = read(&run.join(MODEL))?;
    // Loaded either way: a run whose weights do not load is refused, not passed on.
    let (_, trained) = load_trained_from(run, bytes.clone(), dev)?;
    let weights = match precision {
        WeightPrecision::F32 => bytes,
        WeightPrecision::F16 => encode(trained, precision, run)?,
    };
    let mut files: Vec<(&str, &[u8])> = vec![(MODEL, &weights)];
    let card_bytes;
    if precision == WeightPrecision::F32 && run.join(CARD).is_file() {
        card_bytes = read(&run.join(CARD))?;
        files.push((CARD, &card_bytes));
    }
    place(stage_with(run, &files, out)?, out)
}

/// Writes `trained` (a network and codes of the shape of the model directory `like`'s) into
/// `out` as a model directory of its own, with `like`'s config, code names, template
/// landmarks and preprocessing settings, its weights at `precision`; the model card stays
/// behind (its figures are `like`'s weights'). An existing `out` is replaced only once the
/// new directory is complete beside it, by two renames, so a failure leaves the old one as it
/// was.
pub fn write_model_like(
    like: &Path,
    trained: Trainable,
    precision: WeightPrecision,
    out: &Path,
) -> Result<()> {
    let weights = encode(trained, precision, like)?;
    replace_with(stage_with(like, &[(MODEL, &weights)], out)?, out)
}

/// Puts the [`stage_with`]d directory `staged` at `out`, replacing an existing `out` only once
/// the new one is complete beside it, by two renames, so a failure leaves the old one as it was.
pub(crate) fn replace_with(staged: tempfile::TempDir, out: &Path) -> Result<()> {
    if !out.exists() {
        return place(staged, out);
    }
    // Removed with the old model once the new one is in place.
    let old = temp_dir_beside(out, ".imface-replaced-")?;
    let aside = old.path().join("model");
    std::fs::rename(out, &aside)
        .with_context(|| format!("cannot move the old {} aside", out.display()))?;
    if let Err(e) = place(staged, out) {
        // The old model back in its place: the failure loses nothing.
        let _ = std::fs::rename(&aside, out);
        return Err(e);
    }
    Ok(())
}

/// `trained`'s record as burnpack bytes, the network cast to `precision`.
fn encode(mut trained: Trainable, precision: WeightPrecision, source: &Path) -> Result<Vec<u8>> {
    if precision == WeightPrecision::F16 {
        trained.net = trained.net.map(&mut CastTo(DType::F16));
    }
    Ok(trained
        .into_record()
        .into_bytes()
        .with_context(|| format!("cannot encode the weights of {}", source.display()))?
        .to_vec())
}

/// The directory `out` goes in ("." for a bare name).
fn parent_of(out: &Path) -> &Path {
    match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// A temporary directory named `prefix...` beside `out` (its parent created if need be),
/// removed when dropped.
fn temp_dir_beside(out: &Path, prefix: &str) -> Result<tempfile::TempDir> {
    let parent = parent_of(out);
    std::fs::create_dir_all(parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    tempfile::Builder::new()
        .prefix(prefix)
        .tempdir_in(parent)
        .with_context(|| {
            format!(
                "cannot create a temporary directory in {}",
                parent.display()
            )
        })
}

/// A complete model directory from `files` (the weights: name and bytes) and `source`'s
/// other files, under a temporary name beside `out` (removed if dropped before [`place`]).
pub(crate) fn stage_with(
    source: &Path,
    files: &[(&str, &[u8])],
    out: &Path,
) -> Result<tempfile::TempDir> {
    let tmp = temp_dir_beside(out, imface_data::io::atomic::STAGED_DIR_PREFIX)?;
    for (name, bytes) in files {
        imface_data::io::atomic::write_bytes(&tmp.path().join(name), bytes)?;
    }
    let present = OPTIONAL
        .iter()
        .copied()
        .filter(|f| source.join(f).is_file());
    for file in REQUIRED.iter().copied().chain(present) {
        imface_data::io::atomic::write_bytes(&tmp.path().join(file), &read(&source.join(file))?)?;
    }
    Ok(tmp)
}

/// Renames a [`stage_with`]d directory to `out` (which must not exist) and makes the rename
/// durable (the files were synced as they were written).
fn place(staged: tempfile::TempDir, out: &Path) -> Result<()> {
    let done = staged.keep();
    if let Err(e) = std::fs::rename(&done, out) {
        let _ = std::fs::remove_dir_all(&done);
        return Err(e).with_context(|| format!("cannot move the export into {}", out.display()));
    }
    if let Ok(dir) = std::fs::File::open(parent_of(out)) {
        let _ = dir.sync_all();
    }
    Ok(())
}

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))
}
