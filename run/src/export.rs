//! A finished run as a self-contained model directory (`imface export`): the files inference
//! reads (weights, config, code names, template landmarks, preprocessing settings, and the
//! model card and loss curves where the run has them), without the checkpoints, metrics or
//! summary, with the network's weights stored at a chosen precision.
//!
//! Half precision halves the file (the paper network's 4.6M weights: 18.6 -> 9.3 MB), which is
//! what a model kept in a repository pays on every clone. The training codes stay f32: they are
//! small, and a training scan's mesh is read from them. Every reader casts the weights back to
//! the module's f32 on load ([`crate::load_trained_from`]), so an exported model computes in
//! f32 with weights rounded once; whether that rounding is measurable is for the model's
//! held-out fits to say (QUALITY.md measured it for the shipped model).
use crate::error::{Context, Result, bail};
use crate::files::{CODES, CONFIG, MODEL, PLOT, PREPROCESS, TEMPLATE_LANDMARKS};
use crate::load::load_trained;
use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{DType, Device, Tensor};
use std::path::Path;

/// The files copied as they are: those a model directory needs, then those it may have.
const REQUIRED: [&str; 3] = [CONFIG, CODES, TEMPLATE_LANDMARKS];
const OPTIONAL: [&str; 3] = [PREPROCESS, PLOT, "model.json"];

/// How the network's weights are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightPrecision {
    /// As trained.
    F32,
    /// IEEE half precision (11 significant bits; SIREN weights are within its range).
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

/// Casts every float parameter of a module to one dtype.
struct CastTo(DType);

impl ModuleMapper for CastTo {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let dtype = self.0;
        param.map(|t| t.cast(dtype))
    }
}

/// Writes the finished run `run` into `out` as a model directory with its network's weights
/// at `precision`. `out` must not exist (nothing finished is overwritten); it is assembled
/// beside itself and renamed into place, so a failure leaves no half-written model.
pub fn export(run: &Path, out: &Path, precision: WeightPrecision, dev: &Device) -> Result<()> {
    if out.exists() {
        bail!(
            "{}: already exists; export writes a new directory",
            out.display()
        );
    }
    for file in REQUIRED.iter().chain([&MODEL]) {
        if !run.join(file).is_file() {
            bail!("{}: no {file}; not a finished training run", run.display());
        }
    }
    let (_, mut trained) = load_trained(run, dev)?;
    if precision == WeightPrecision::F16 {
        trained.net = trained.net.map(&mut CastTo(DType::F16));
    }
    let bytes = trained
        .into_record()
        .into_bytes()
        .with_context(|| format!("cannot encode the weights of {}", run.display()))?;
    let name = out
        .file_name()
        .with_context(|| format!("{}: not a directory name", out.display()))?;
    let partial = out.with_file_name(format!("{}.partial", name.to_string_lossy()));
    if partial.exists() {
        std::fs::remove_dir_all(&partial)
            .with_context(|| format!("cannot remove {}", partial.display()))?;
    }
    std::fs::create_dir_all(&partial)
        .with_context(|| format!("cannot create {}", partial.display()))?;
    std::fs::write(partial.join(MODEL), &bytes[..])
        .with_context(|| format!("cannot write {}", partial.join(MODEL).display()))?;
    let present = OPTIONAL.iter().filter(|f| run.join(f).is_file());
    for file in REQUIRED.iter().chain(present) {
        std::fs::copy(run.join(file), partial.join(file)).with_context(|| {
            format!(
                "cannot copy {} to {}",
                run.join(file).display(),
                partial.display()
            )
        })?;
    }
    std::fs::rename(&partial, out)
        .with_context(|| format!("cannot move {} to {}", partial.display(), out.display()))?;
    Ok(())
}
