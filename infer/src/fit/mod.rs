//! Test-time fitting (paper Sec. 3.4): fresh codes (z_exp, z_id) per scan,
//! the network frozen (or, with `refine.joint`, `imface fit`'s default, its
//! generated weights fitted too: `generated.rs`), minimising sdf + eikonal + embedding, plus the
//! normal term where normals are known and the landmark term where landmarks
//! are, with Adam.
//!
//! Scans are fitted in groups that share each step: every scan of a group
//! has its own codes and its own loss, and the group's objective is the sum
//! of the scans' losses, so each scan's gradient (and Adam's per-entry step)
//! is what fitting it alone would give (up to f32 rounding, which differs
//! with the split into parts). The parts of a group run
//! forward and backward on their own threads (`imface_model::parallel`);
//! the network's parameters require no gradient, so backward only runs
//! through the paths that reach the codes. A joint fit (`refine.joint`) also
//! moves each scan's shift of the generated weights (`generated.rs`), whose
//! gradient that backward computes on its way to the codes.
mod batch;
mod config;
pub(crate) mod generated;
mod group;
pub mod landmarks;
pub mod located;
pub mod nearest;
pub mod observed;
pub mod pose;
mod prior;
pub mod refine;
pub mod run;
pub mod support;
pub mod targets;
mod terms;

pub use config::{CodePrior, DEFAULT_CONFIG, FitConfig, FitStart, FitWeights, weights};
pub use terms::FitTerms;

use batch::{StepBatch, draw};
use group::{GroupFit, Start, fit_group};
use imface_model::parallel::ScanPart;
use prior::PriorTensors;
use targets::FitTarget;
use terms::{TermRow, fit_terms, named_terms, weighted};

use crate::codes::FaceCodes;
use crate::trained::TrainedModel;
use burn::module::{Module, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use generated::GeneratedShift;
use imface_model::losses::{LossWeights, ScanTerms, TERM_COUNT};
use imface_model::parallel::gradients;
use imface_run::error::{Context, Result};
use indicatif::ProgressBar;
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

/// The JSON file at `path` read as a `T` (`what` names it in the error), or `None` when there is
/// no such file.
pub(crate) fn read_json_if_there<T: serde::de::DeserializeOwned>(
    path: &Path,
    what: &str,
) -> Result<Option<T>> {
    if !path.is_file() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text)
        .map(Some)
        .with_context(|| format!("{}: not {what}", path.display()))
}

/// One fitted scan.
#[derive(Debug, Clone)]
pub struct FitOutcome {
    /// The fitted codes, under the shared model's fingerprint. After a joint fit (the embedded
    /// `configs/fit.toml`'s default) they belong to the shared network with `generated` added
    /// to its generated-weight biases, not to the shared network alone: `run.rs` writes that
    /// network beside them and the codes under its fingerprint. For codes the shared network
    /// reads alone, fit with `refine.joint = false` (`imface fit --codes-only`).
    pub codes: FaceCodes,
    /// The weighted loss at the last step.
    pub loss: f64,
    /// The unweighted terms at the last step, by name.
    pub terms: FitTerms,
    /// The weighted loss at the first step.
    pub initial_loss: f64,
    /// This scan's share of its group's time.
    pub seconds: f64,
    /// After a joint fit (`refine.joint`), the shift of the network's generated-weight
    /// biases fitted with the codes (`generated.rs`), on the model's plain device.
    pub generated: Option<Vec<Tensor<3>>>,
}

/// The codes being fitted, one row per scan of a group, and in a joint fit the shifts of the
/// generated weights, one per scan.
#[derive(Module, Debug)]
struct FitCodes {
    z_exp: Param<Tensor<2>>,
    z_id: Param<Tensor<2>>,
    shift: Option<GeneratedShift>,
}

impl FitCodes {
    /// Fresh trainable codes on the autodiff device `ad` from rows `[s, d]` of each code.
    fn new(z_exp: Vec<f32>, z_id: Vec<f32>, s: usize, d: usize, ad: &Device) -> Self {
        let param = |data: Vec<f32>| {
            Param::from_tensor(Tensor::<2>::from_data(TensorData::new(data, [s, d]), ad))
        };
        Self {
            z_exp: param(z_exp),
            z_id: param(z_id),
            shift: None,
        }
        .train()
    }
}

/// Fits every target; `model` on a plain (non-autodiff) device. `bar`
/// advances one tick per scan per step. Each target's result is its fit, or why it failed:
/// a scan whose loss stops being finite is reported by name and step, and its group is
/// fitted again without it (a scan's objective does not depend on its group), so one
/// diverging scan costs no other.
pub fn fit(
    model: &TrainedModel,
    targets: &[FitTarget],
    cfg: &FitConfig,
    bar: &ProgressBar,
) -> Result<Vec<std::result::Result<FitOutcome, String>>> {
    let mut out = Vec::with_capacity(targets.len());
    let prior = PriorTensors::of(model, cfg, &model.device.clone().autodiff())?;
    let candidates = match cfg.init {
        FitStart::Noise => None,
        FitStart::Nearest => Some(nearest::Candidates::of(model)?),
    };
    for group in targets.chunks(cfg.scans_per_group) {
        // Scored once per group: a group fitted again without a diverged scan keeps them.
        let scoring = Instant::now();
        let starts: Vec<Start> = group
            .iter()
            .map(|t| {
                candidates
                    .as_ref()
                    .and_then(|c| c.nearest(model, t, cfg.seed))
            })
            .collect();
        let scoring = scoring.elapsed().as_secs_f64() / group.len() as f64;
        let mut results: Vec<Option<std::result::Result<FitOutcome, String>>> =
            vec![None; group.len()];
        loop {
            let left: Vec<usize> = (0..group.len()).filter(|&i| results[i].is_none()).collect();
            if left.is_empty() {
                break;
            }
            let members: Vec<&FitTarget> = left.iter().map(|&i| &group[i]).collect();
            let member_starts: Vec<Start> = left.iter().map(|&i| starts[i].clone()).collect();
            match fit_group(model, &members, &member_starts, cfg, prior.as_ref(), bar)? {
                GroupFit::Done(outcomes) => {
                    for (i, o) in left.into_iter().zip(outcomes) {
                        // A scan's time includes the scoring of its start.
                        let seconds = o.seconds + scoring;
                        results[i] = Some(Ok(FitOutcome { seconds, ..o }));
                    }
                }
                GroupFit::Diverged { scans, step } => {
                    for (k, value) in scans {
                        let t = members[k];
                        tracing::warn!(scan = %t.name, step, "the fitting loss became {value}");
                        bar.println(format!(
                            "failed {}: the fitting loss became {value} at step {step}",
                            t.name
                        ));
                        results[left[k]] = Some(Err(format!(
                            "the fitting loss became {value} at step {step}; check the scan's \
                             samples and landmarks, or lower the fitting lr (--set lr=...)"
                        )));
                    }
                }
            }
        }
        out.extend(
            results
                .into_iter()
                .map(|r| r.expect("every scan has a result")),
        );
    }
    Ok(out)
}

/// The gradient of `sum_i lambda_i L_i` over the `scans` scans of `batch` at `module`, its
/// value, and each scan's unweighted terms: each part's `terms` (given its slice of the batch)
/// forward and backward on its own thread, weighted by its share of the points.
fn objective<M, F>(
    module: &M,
    parts: &[ScanPart],
    batch: &StepBatch,
    scans: usize,
    w: &LossWeights,
    terms: F,
) -> (GradientsParams, f64, Vec<TermRow>)
where
    M: Module + Send + Sync + Clone,
    F: Fn(&M, &StepBatch, ScanPart) -> ScanTerms + Sync,
{
    let rows = Mutex::new(vec![[0f32; TERM_COUNT]; scans]);
    let (grads, total) = gradients(module, parts.to_vec(), |m: &M, part: ScanPart| {
        let t = terms(m, &batch.part(&part), part);
        let (names, stacked) = t.stacked();
        let values = stacked.try_into_vec_as::<f32>().expect("float data");
        let mut rows = rows.lock().expect("no thread panicked");
        for (i, r) in values.chunks(names.len()).enumerate() {
            for (term, v) in names.iter().zip(r) {
                rows[part.first + i][term.index()] += part.weight as f32 * v;
            }
        }
        t.weighted(w).sum().mul_scalar(part.weight)
    });
    (grads, total, rows.into_inner().expect("no thread panicked"))
}

#[cfg(test)]
mod tests;
