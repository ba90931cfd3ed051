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
pub(crate) mod generated;
pub mod landmarks;
pub mod located;
pub mod nearest;
pub mod observed;
pub mod pose;
pub mod refine;
pub mod run;
pub mod support;
pub mod targets;

pub use run::{FitRunOptions, FitRunSummary, fit_run};
pub use targets::{FitTarget, InputKind, load_targets};

use crate::codes::{FaceCodes, Origin};
use crate::sample::{CodeGaussian, CodeSpace};
use crate::trained::{TrainedModel, to_vec};
use burn::module::{Module, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use generated::{GeneratedShift, ShiftSums};
use imface_data::config_file::{self, Override};
use imface_data::seed::mix;
use imface_model::losses::{
    Batch, LossWeights, ScanTerms, TERM_COUNT, TargetWeights, Term, scan_terms,
};
use imface_model::parallel::{gradients, threads};
use imface_run::error::{Context, Result, bail};
use indicatif::ProgressBar;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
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

/// The embedded default, `configs/fit.toml`.
pub const DEFAULT_CONFIG: &str = include_str!("../../../configs/fit.toml");

/// The weights of the fitting terms (the training lambdas by default: the
/// network learnt to be read with them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitWeights {
    /// The SDF term |f(p) - s_gt|.
    pub sdf: f64,
    /// The normal term, where the scan has normals.
    pub normal: f64,
    /// Each of the two eikonal terms (observed and canonical space).
    pub eikonal: f64,
    /// The embedding term (see [`CodePrior`]).
    pub embedding: f64,
    /// L1 between the generated landmarks eta(z) and the scan's.
    pub landmark: f64,
    /// The SDF residual |delta|.
    pub residual: f64,
}

/// Test-time fitting settings (`configs/fit.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitConfig {
    /// Adam steps per scan.
    pub steps: usize,
    /// Adam's initial learning rate.
    pub lr: f64,
    /// The learning rate decays geometrically to `lr * final_lr_fraction` at the last step.
    pub final_lr_fraction: f64,
    /// Over the first `warmup_steps` steps the learning rate rises linearly to its schedule's:
    /// Adam's first steps move every entry of a code by ~lr whatever its gradient, a large
    /// step next to codes whose entries are a few hundredths.
    #[serde(default)]
    pub warmup_steps: usize,
    /// The share of the last steps whose codes are averaged into the result, in [0, 1): 0
    /// returns the last step's codes. Each step draws new points, so Adam's last iterates
    /// scatter around the codes the scan asks for; their mean lies closer (Polyak-Ruppert).
    #[serde(default)]
    pub average_tail: f64,
    /// Points drawn per scan per step.
    pub points_per_scan: usize,
    /// Share of them on the surface (the rest from the free samples, or,
    /// for a point cloud, uniform in the unit ball for the eikonal term).
    pub surface_fraction: f64,
    /// Scans optimised together (bounds memory). Each scan's objective does not depend on it;
    /// its rounding does, and Adam carries that into codes that differ in the last digits
    /// and beyond (`configs/fit.toml`).
    pub scans_per_group: usize,
    /// Where the codes start.
    #[serde(default)]
    pub init: FitStart,
    /// Std of the fresh codes, N(0, std^2) as in training.
    pub init_std: f64,
    /// Base seed of the fresh codes and the drawn points (mixed with each scan's name).
    pub seed: u64,
    /// None: the model's training weights.
    pub weights: Option<FitWeights>,
    /// What the embedding term measures the codes against.
    #[serde(default)]
    pub prior: CodePrior,
    /// With `prior = "codes"`: the share of the isotropic covariance mixed into the codes'
    /// covariance, in (0, 1] (1: isotropic around the codes' mean).
    #[serde(default = "default_prior_shrinkage")]
    pub prior_shrinkage: f64,
    /// The network fine-tuned on each scan, with the codes or after them (`refine.rs`): on in
    /// the embedded `configs/fit.toml` (the generated weights fitted with the codes), off in a
    /// file without the `[refine]` table. Left out of the settings' record while off, so that
    /// codes-only fits made before it existed keep their fingerprints and are not refitted.
    #[serde(default, skip_serializing_if = "refine::RefineConfig::is_off")]
    pub refine: refine::RefineConfig,
    /// What the fit does where the scan has no data (`support.rs`): its free samples there
    /// left out, a refined network anchored to the shared one.
    #[serde(default)]
    pub support: support::SupportConfig,
    /// How faces are found in scans that come without landmarks (`crate::locate`). Left out
    /// of the settings' record while at its defaults, so that fits made before it existed
    /// keep their fingerprints.
    #[serde(
        default,
        skip_serializing_if = "crate::locate::LocateConfig::is_default"
    )]
    pub locate: crate::locate::LocateConfig,
}

/// Where a fit's codes start. The embedded `configs/fit.toml` says `nearest`; a file without
/// the key starts from noise, as every fit did before that default (with its own lr, 1e-2 then).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FitStart {
    /// N(0, init_std^2), as training's codes start (around the codes' mean under
    /// `prior = "codes"`).
    #[default]
    Noise,
    /// The training face nearest the scan's surface (`nearest.rs`): its identity at rest
    /// first, then its scans' expressions.
    Nearest,
}

/// The embedding term of fitting.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CodePrior {
    /// `|z|^2 / d`, as in training (paper eq. 11): codes pulled towards 0.
    #[default]
    Isotropic,
    /// `(z - mean)^T M (z - mean) / d`, the Mahalanobis distance under a Gaussian of the
    /// model's training codes (`CodeGaussian::precision`), on the isotropic term's scale; the
    /// fit also starts from the mean. Directions the training faces never moved along cost
    /// more than those they did.
    Codes,
}

fn default_prior_shrinkage() -> f64 {
    0.1
}

impl FitConfig {
    /// A TOML text (`source` names it in errors) with `key=value` overrides; each mistake
    /// is blamed on the file's line or on the override (see `imface_data::config_file`).
    pub fn parse(text: &str, source: &str, overrides: &[Override]) -> Result<Self> {
        let cfg: FitConfig = config_file::parse(text, source, overrides)?;
        cfg.validate()
            .map_err(|e| config_file::blame(text, source, overrides, &e.to_string()))?;
        Ok(cfg)
    }

    /// The embedded `configs/fit.toml` ([`DEFAULT_CONFIG`]) with `key=value` overrides: what
    /// `imface fit` runs without `--config`.
    pub fn embedded(overrides: &[Override]) -> Result<Self> {
        Self::parse(DEFAULT_CONFIG, "configs/fit.toml", overrides)
    }

    /// [`FitConfig::parse`] of the file at `path`.
    pub fn load(path: &Path, overrides: &[Override]) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        Self::parse(&text, &path.display().to_string(), overrides)
    }

    /// Every setting against its range; each message starts with its key (for blame).
    fn validate(&self) -> Result<()> {
        for (key, n) in [
            ("steps", self.steps),
            ("points_per_scan", self.points_per_scan),
            ("scans_per_group", self.scans_per_group),
        ] {
            if n == 0 {
                bail!("{key} must be at least 1");
            }
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            bail!("lr must be positive and finite, not {}", self.lr);
        }
        let f = self.final_lr_fraction;
        if !(f > 0.0 && f <= 1.0) {
            bail!("final_lr_fraction must be in (0, 1], not {f}");
        }
        if !(0.0..=1.0).contains(&self.surface_fraction) {
            bail!(
                "surface_fraction must be in [0, 1], not {}",
                self.surface_fraction
            );
        }
        if !(0.0..1.0).contains(&self.average_tail) {
            bail!("average_tail must be in [0, 1), not {}", self.average_tail);
        }
        let s = self.prior_shrinkage;
        if !(s > 0.0 && s <= 1.0) {
            bail!("prior_shrinkage must be in (0, 1], not {s}");
        }
        if !(self.init_std.is_finite() && self.init_std >= 0.0) {
            bail!("init_std must be a finite std >= 0, not {}", self.init_std);
        }
        self.refine.validate()?;
        self.support.validate()?;
        self.locate.validate()?;
        if let Some(w) = &self.weights {
            let named = [
                ("sdf", w.sdf),
                ("normal", w.normal),
                ("eikonal", w.eikonal),
                ("embedding", w.embedding),
                ("landmark", w.landmark),
                ("residual", w.residual),
            ];
            if let Some((key, v)) = named.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
                bail!("weights.{key} must be a finite weight >= 0, not {v}");
            }
        }
        Ok(())
    }

    /// The first step whose codes enter the average (`average_tail`); `steps` when none do.
    pub fn average_from(&self) -> usize {
        let tail = (self.steps as f64 * self.average_tail).round() as usize;
        if tail < 2 {
            self.steps
        } else {
            self.steps - tail
        }
    }

    /// The learning rate of step `k`.
    pub fn lr_at(&self, k: usize) -> f64 {
        let t = k as f64 / (self.steps.max(2) - 1) as f64;
        let warmup = ((k + 1) as f64 / self.warmup_steps.max(1) as f64).min(1.0);
        self.lr * self.final_lr_fraction.powf(t) * warmup
    }
}

/// The embedded `configs/fit.toml`: a joint fit (see [`FitOutcome::codes`]).
impl Default for FitConfig {
    fn default() -> Self {
        Self::embedded(&[]).expect("the embedded config is valid")
    }
}

/// The fitting terms of one scan (unweighted) at the last step, by the model's term names
/// (`imface_model::losses::Term`); the terms fitting does not compute are left out.
pub type FitTerms = BTreeMap<String, f64>;

/// One scan's terms as numbers, in the order of [`Term::ALL`] (0 where not computed).
type TermRow = [f32; TERM_COUNT];

/// The terms a fit weighs ([`FitWeights::loss_weights`] maps its weights onto them; the
/// others concern the network, not the codes). Reported even when a weight is set to 0.
const FIT_TERMS: [Term; 7] = [
    Term::Sdf,
    Term::Normal,
    Term::Eikonal,
    Term::EikonalCanonical,
    Term::Embedding,
    Term::LandmarkGeneration,
    Term::Residual,
];

/// The named terms of `row` that fitting weighs.
fn named_terms(row: &TermRow) -> FitTerms {
    FIT_TERMS
        .into_iter()
        .map(|t| (t.name().to_string(), row[t.index()] as f64))
        .collect()
}

/// `sum_i lambda_i L_i` of one scan's row.
fn weighted(row: &TermRow, w: &LossWeights) -> f64 {
    Term::ALL
        .into_iter()
        .map(|t| row[t.index()] as f64 * t.weight(w))
        .sum()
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

/// One step's data for a group, on the plain device: the points and targets in the training
/// losses' layout (no neutral landmarks: a new scan's person has no known neutral scan), with
/// the weights of the targets a scan lacks.
struct StepBatch {
    batch: Batch,
    weights: TargetWeights,
    /// `[S, N]`: 1 at the points the scan does not support (`support.rs`), where a refined
    /// network is anchored to the shared one; 0 elsewhere.
    unsupported: Tensor<2>,
    /// Whether any point of the step is unsupported.
    any_unsupported: bool,
    /// `[S, N]`: the anchor's share of its weight at each unsupported point, by its distance to
    /// the scan (`SupportConfig::ramp`); 0 elsewhere.
    anchor_ramp: Tensor<2>,
}

/// One part of a step, run on its own thread: scans `first..first + len`, points
/// `p0..p0 + plen` of each, its terms weighted by `weight` (its share of the points).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Part {
    first: usize,
    len: usize,
    p0: usize,
    plen: usize,
    weight: f64,
}

/// At least as many parts as threads: by scans when there are enough, else each scan's points
/// split into pieces (one scan alone still uses every core).
fn plan_parts(scans: usize, points: usize, threads: usize) -> Vec<Part> {
    if scans >= threads {
        let mut first = 0;
        return (0..threads)
            .map(|i| {
                let len = scans / threads + usize::from(i < scans % threads);
                let p = Part {
                    first,
                    len,
                    p0: 0,
                    plen: points,
                    weight: 1.0,
                };
                first += len;
                p
            })
            .collect();
    }
    let pieces = (threads / scans.max(1)).clamp(1, points.max(1));
    (0..scans)
        .flat_map(|i| {
            (0..pieces).map(move |k| {
                let p0 = k * points / pieces;
                let plen = (k + 1) * points / pieces - p0;
                Part {
                    first: i,
                    len: 1,
                    p0,
                    plen,
                    weight: plen as f64 / points as f64,
                }
            })
        })
        .collect()
}

impl StepBatch {
    fn part(&self, p: &Part) -> StepBatch {
        let pts = |t: &Tensor<3>| t.clone().narrow(0, p.first, p.len).narrow(1, p.p0, p.plen);
        let per_point = |t: &Tensor<2>| t.clone().narrow(0, p.first, p.len).narrow(1, p.p0, p.plen);
        let (b, w) = (&self.batch, &self.weights);
        StepBatch {
            batch: Batch {
                points: pts(&b.points),
                sdf: per_point(&b.sdf),
                normals: pts(&b.normals),
                landmarks: b.landmarks.clone().narrow(0, p.first, p.len),
                neutral_landmarks: None,
                neutral: b.neutral[p.first..p.first + p.len].to_vec(),
            },
            weights: TargetWeights {
                sdf: per_point(&w.sdf),
                normal: per_point(&w.normal),
                landmarks: w.landmarks.clone().narrow(0, p.first, p.len),
            },
            unsupported: per_point(&self.unsupported),
            any_unsupported: self.any_unsupported,
            anchor_ramp: per_point(&self.anchor_ramp),
        }
    }

    /// Ties the unsupported points to `base` `[S, N]` (the SDF of the network the refinement
    /// started from, at the same codes): their SDF target becomes `base`, weighed `weight` times
    /// their ramp in the SDF term, and their normal target none (the anchor term of `support.rs`).
    fn anchor(&mut self, base: Tensor<2>, weight: f64) {
        let m = self.unsupported.clone();
        let rest = m.clone().neg().add_scalar(1.0);
        self.batch.sdf = self.batch.sdf.clone() * rest.clone() + base * m.clone();
        self.weights.sdf = self.weights.sdf.clone() * rest.clone()
            + m * self.anchor_ramp.clone().mul_scalar(weight);
        self.weights.normal = self.weights.normal.clone() * rest;
    }

    /// [`StepBatch::anchor`] to `net`'s SDF at the codes `z_exp, z_id` `[S, D]` (any device; the
    /// SDF is computed on `plain`, without gradients), when there is anything to anchor.
    fn anchor_to(
        &mut self,
        net: &imface_model::ImFace,
        z_exp: Tensor<2>,
        z_id: Tensor<2>,
        weight: f64,
        plain: &Device,
    ) {
        if !self.any_unsupported || weight == 0.0 {
            return;
        }
        let on_plain = |t: Tensor<2>| Tensor::<2>::from_data(t.into_data(), plain);
        let base = net.sdf(
            self.batch.points.clone(),
            on_plain(z_exp),
            on_plain(z_id),
            &self.batch.neutral,
        );
        self.anchor(base, weight);
    }
}

/// Fresh N(0, std^2) codes of a scan, seeded by its name: the same scan gets
/// the same start whatever group it is fitted in.
fn initial_code(name: &str, which: u64, dim: usize, cfg: &FitConfig) -> Vec<f32> {
    let seed = mix(
        cfg.seed,
        imface_data::fingerprint::fnv1a(name.as_bytes()),
        which,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, cfg.init_std).expect("a valid std");
    (0..dim).map(|_| normal.sample(&mut rng) as f32).collect()
}

/// Draws step `step`'s points for every scan of `group`.
fn draw(group: &[&FitTarget], step: usize, cfg: &FitConfig, device: &Device) -> StepBatch {
    let (s, n) = (group.len(), cfg.points_per_scan);
    let n_surface = ((n as f64) * cfg.surface_fraction).round() as usize;
    let mut points = Vec::with_capacity(s * n * 3);
    let mut sdf = Vec::with_capacity(s * n);
    let mut sdf_w = Vec::with_capacity(s * n);
    let mut normals = Vec::with_capacity(s * n * 3);
    let mut normal_w = Vec::with_capacity(s * n);
    let mut landmarks = Vec::with_capacity(s * 15);
    let mut landmark_w = Vec::with_capacity(s);
    let mut unsupported = Vec::with_capacity(s * n);
    let mut ramp = Vec::with_capacity(s * n);
    for t in group {
        let seed = mix(
            cfg.seed ^ 0x5eed,
            imface_data::fingerprint::fnv1a(t.name.as_bytes()),
            step as u64,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for k in 0..n {
            if k < n_surface && t.surface.rows > 0 {
                let row = t.surface.row(rng.random_range(0..t.surface.rows));
                points.extend_from_slice(&row[..3]);
                sdf.push(0.0);
                sdf_w.push(1.0);
                if t.surface.cols >= 6 {
                    normals.extend_from_slice(&row[3..6]);
                    normal_w.push(1.0);
                } else {
                    normals.extend_from_slice(&[0.0, 0.0, 1.0]);
                    normal_w.push(0.0);
                }
                unsupported.push(0.0);
                ramp.push(0.0);
            } else if let Some(free) = t.free.as_ref().filter(|f| f.rows > 0) {
                let r = rng.random_range(0..free.rows);
                let row = free.row(r);
                // A sample whose closest scan point is on a boundary says nothing of the face.
                let supported = t.support.free_supported(r)
                    || t.support.free_distance(r) < cfg.support.keep_within;
                let w = if supported || !cfg.support.drop_unsupported {
                    1.0
                } else {
                    0.0
                };
                points.extend_from_slice(&row[..3]);
                sdf.push(row[3]);
                sdf_w.push(w);
                normals.extend_from_slice(&row[4..7]);
                normal_w.push(w);
                unsupported.push(if supported { 0.0 } else { 1.0 });
                ramp.push(if supported {
                    0.0
                } else {
                    cfg.support.ramp(t.support.free_distance(r)) as f32
                });
            } else {
                // Uniform in the unit ball: only the eikonal terms see it.
                let p = loop {
                    let p: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                    if p.iter().map(|x| x * x).sum::<f32>() <= 1.0 {
                        break p;
                    }
                };
                points.extend_from_slice(&p);
                sdf.push(0.0);
                sdf_w.push(0.0);
                normals.extend_from_slice(&[0.0, 0.0, 1.0]);
                normal_w.push(0.0);
                let away = t.support.drawn_unsupported(p);
                unsupported.push(if away.is_some() { 1.0 } else { 0.0 });
                ramp.push(away.map_or(0.0, |d| cfg.support.ramp(d) as f32));
            }
        }
        match &t.landmarks {
            Some(lm) => {
                landmarks.extend(lm.iter().flatten());
                landmark_w.push(1.0);
            }
            None => {
                landmarks.extend([0.0; 15]);
                landmark_w.push(0.0);
            }
        }
    }
    let t2 = |v: Vec<f32>, d: [usize; 2]| Tensor::<2>::from_data(TensorData::new(v, d), device);
    let t3 = |v: Vec<f32>, d: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, d), device);
    let any_unsupported = unsupported.iter().any(|&u| u > 0.0);
    StepBatch {
        unsupported: t2(unsupported, [s, n]),
        any_unsupported,
        anchor_ramp: t2(ramp, [s, n]),
        batch: Batch {
            points: t3(points, [s, n, 3]),
            sdf: t2(sdf, [s, n]),
            normals: t3(normals, [s, n, 3]),
            landmarks: t3(landmarks, [s, 5, 3]),
            neutral_landmarks: None,
            neutral: group.iter().map(|t| t.neutral).collect(),
        },
        weights: TargetWeights {
            sdf: t2(sdf_w, [s, n]),
            normal: t2(normal_w, [s, n]),
            landmarks: t2(landmark_w, [s, 1]),
        },
    }
}

/// The training losses' terms of a step per scan (`imface_model::losses::scan_terms`), with the
/// embedding term under the codes' Gaussian `prior` where one is given.
fn fit_terms(
    net: &imface_model::ImFace,
    z_exp: Tensor<2>,
    z_id: Tensor<2>,
    step: &StepBatch,
    prior: Option<&PriorTensors>,
) -> ScanTerms {
    let mut terms = scan_terms(
        net,
        z_exp.clone(),
        z_id.clone(),
        &step.batch,
        Some(&step.weights),
    );
    if let Some(p) = prior {
        terms.set(
            Term::Embedding,
            p.expression.term(z_exp) + p.identity.term(z_id),
        );
    }
    terms
}

/// One code's Gaussian prior on the autodiff device: its mean `[1, d]` and `M` `[d, d]`.
#[derive(Clone)]
struct GaussianTensors {
    /// The mean as numbers, for the fit's start.
    mean_row: Vec<f32>,
    mean: Tensor<2>,
    precision: Tensor<2>,
}

impl GaussianTensors {
    fn new(g: &CodeGaussian, shrinkage: f64, device: &Device) -> Self {
        let d = g.mean.len();
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        Self {
            mean_row: f32s(&g.mean),
            mean: Tensor::from_data(TensorData::new(f32s(&g.mean), [1, d]), device),
            precision: Tensor::from_data(
                TensorData::new(f32s(&g.precision(shrinkage)), [d, d]),
                device,
            ),
        }
    }

    /// `(z - mean)^T M (z - mean) / d` per row of `z` `[S, d]`, as `[S, 1]`.
    fn term(&self, z: Tensor<2>) -> Tensor<2> {
        let v = z - self.mean.clone();
        (v.clone().matmul(self.precision.clone()) * v).mean_dim(1)
    }
}

/// The `codes` prior of both codes (`CodePrior::Codes`).
#[derive(Clone)]
struct PriorTensors {
    expression: GaussianTensors,
    identity: GaussianTensors,
}

impl PriorTensors {
    fn of(model: &TrainedModel, cfg: &FitConfig, device: &Device) -> Result<Option<Self>> {
        if cfg.prior == CodePrior::Isotropic {
            return Ok(None);
        }
        let space = CodeSpace::of(model)?;
        Ok(Some(Self {
            expression: GaussianTensors::new(&space.expression, cfg.prior_shrinkage, device),
            identity: GaussianTensors::new(&space.identity, cfg.prior_shrinkage, device),
        }))
    }
}

impl FitWeights {
    /// As the training losses' weights: the landmark term is the landmark generation term (the
    /// scan's landmarks only); the consistency and neutral terms concern the network, not the
    /// codes, and weigh 0.
    pub fn loss_weights(&self) -> LossWeights {
        LossWeights {
            sdf: self.sdf,
            normal: self.normal,
            eikonal: self.eikonal,
            embedding: self.embedding,
            landmark_generation: self.landmark,
            landmark_consistency: 0.0,
            residual: self.residual,
            neutral_deformation: 0.0,
        }
    }
}

/// The weights in effect: the config's, else the model's training lambdas.
pub fn weights(model: &TrainedModel, cfg: &FitConfig) -> FitWeights {
    cfg.weights.clone().unwrap_or_else(|| {
        let l = &model.config.losses;
        FitWeights {
            sdf: l.sdf,
            normal: l.normal,
            eikonal: l.eikonal,
            embedding: l.embedding,
            landmark: l.landmark_generation,
            residual: l.residual,
        }
    })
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
    parts: &[Part],
    batch: &StepBatch,
    scans: usize,
    w: &LossWeights,
    terms: F,
) -> (GradientsParams, f64, Vec<TermRow>)
where
    M: Module + Send + Sync + Clone,
    F: Fn(&M, &StepBatch, Part) -> ScanTerms + Sync,
{
    let rows = Mutex::new(vec![[0f32; TERM_COUNT]; scans]);
    let (grads, total) = gradients(module, parts.to_vec(), |m: &M, part: Part| {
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

/// A group's fit: every scan fitted, or the scans (group index, loss) whose loss stopped
/// being finite at `step`.
enum GroupFit {
    Done(Vec<FitOutcome>),
    Diverged {
        scans: Vec<(usize, f64)>,
        step: usize,
    },
}

/// A scan's codes (z_exp, z_id) to start from (`init = "nearest"`), or `None` for the
/// configured start.
type Start = Option<(Vec<f32>, Vec<f32>)>;

/// Fits one group of scans that share each step, each from its `starts` entry.
fn fit_group(
    model: &TrainedModel,
    group: &[&FitTarget],
    starts: &[Start],
    cfg: &FitConfig,
    prior: Option<&PriorTensors>,
    bar: &ProgressBar,
) -> Result<GroupFit> {
    let w = weights(model, cfg).loss_weights();
    let plain = model.device.clone();
    let ad = plain.clone().autodiff();
    // Frozen weights: no gradient is computed for them, only through them.
    let net = model.net.clone().no_grad();
    let d = model.code_dim();
    let start = Instant::now();
    let s = group.len();
    let mut codes = initial_codes(group, starts, cfg, d, prior, &ad);
    if cfg.refine.joint {
        codes.shift = Some(GeneratedShift::zeros(&model.net, s, &ad));
    }
    // One optimiser for both: its state is kept per parameter, and each is stepped at its lr.
    let mut optim = AdamConfig::new().init();
    let mut first_loss = vec![f64::NAN; s];
    let mut last_terms: Vec<TermRow> = vec![[0.0; TERM_COUNT]; s];
    let parts = plan_parts(s, cfg.points_per_scan, threads());
    // One evaluation of every scan's terms at `codes` on `batch`: the gradient of the group's
    // objective, its value, and each scan's unweighted terms.
    let evaluate = |codes: &FitCodes, batch: &StepBatch| {
        objective(codes, &parts, batch, s, &w, |m: &FitCodes, b, part| {
            let z_exp = m.z_exp.val().narrow(0, part.first, part.len);
            let z_id = m.z_id.val().narrow(0, part.first, part.len);
            let net = match &m.shift {
                Some(shift) => shift.apply(net.clone().train(), part.first, part.len),
                None => net.clone().train(),
            };
            fit_terms(&net, z_exp, z_id, b, prior)
        })
    };
    // The scans whose loss is not finite, by group index.
    let diverged = |rows: &[TermRow]| -> Vec<(usize, f64)> {
        rows.iter()
            .map(|r| weighted(r, &w))
            .enumerate()
            .filter(|(_, loss)| !loss.is_finite())
            .collect()
    };
    let average_from = cfg.average_from();
    let mut sum = CodeSums::new(s * d);
    let mut batch = None;
    for step in 0..cfg.steps {
        let mut drawn = draw(group, step, cfg, &plain);
        if codes.shift.is_some() {
            // The refined network keeps the shared one's surface where the scan has no data.
            drawn.anchor_to(
                &model.net,
                codes.z_exp.val(),
                codes.z_id.val(),
                cfg.support.anchor,
                &plain,
            );
        }
        let (mut grads, total, rows) = evaluate(&codes, &drawn);
        let scans = diverged(&rows);
        if !scans.is_empty() {
            return Ok(GroupFit::Diverged { scans, step });
        }
        if !total.is_finite() {
            bail!(
                "the fitting loss became {total} at step {step}; lower the fitting lr (--set lr=...)"
            );
        }
        if step == 0 {
            for (f, r) in first_loss.iter_mut().zip(&rows) {
                *f = weighted(r, &w);
            }
        }
        last_terms = rows;
        let shift_grads = codes.shift.as_ref().map(|sh| sh.take_grads(&mut grads));
        codes = optim.step(cfg.lr_at(step), codes, grads);
        if let Some(g) = shift_grads {
            // The generated weights follow the codes' schedule, scaled to their own lr.
            let lr = cfg.lr_at(step) * cfg.refine.lr / cfg.lr;
            let shift = codes.shift.take().expect("a joint fit");
            codes.shift = Some(optim.step(lr, shift, g));
        }
        if step >= average_from {
            sum.add(&codes);
        }
        batch = Some(drawn);
        bar.inc(s as u64);
        bar.set_message(format!("loss {:.4e}", total / s as f64));
    }
    if sum.count > 0 {
        // The result is the average (of the shifts too, in a joint fit); its terms are measured
        // on the last step's points, so the loss reported is that of the codes returned.
        codes = sum.mean(s, d, codes.shift.is_some(), &ad);
        let (_, _, rows) = evaluate(&codes, batch.as_ref().expect("at least one step"));
        let scans = diverged(&rows);
        if !scans.is_empty() {
            return Ok(GroupFit::Diverged {
                scans,
                step: cfg.steps,
            });
        }
        last_terms = rows;
    }
    let seconds = start.elapsed().as_secs_f64() / s as f64;
    let (z_exp, z_id) = (to_vec(codes.z_exp.val()), to_vec(codes.z_id.val()));
    let outcome = |(i, t): (usize, &&FitTarget)| FitOutcome {
        codes: FaceCodes::new(
            model,
            &t.name,
            t.neutral,
            z_exp[i * d..(i + 1) * d].to_vec(),
            z_id[i * d..(i + 1) * d].to_vec(),
            Origin::Fit,
        ),
        loss: weighted(&last_terms[i], &w),
        terms: named_terms(&last_terms[i]),
        initial_loss: first_loss[i],
        seconds,
        generated: codes.shift.as_ref().map(|sh| sh.scan(i, &plain)),
    };
    Ok(GroupFit::Done(
        group.iter().enumerate().map(outcome).collect(),
    ))
}

/// The running sums of a group's codes over the averaged steps (`FitConfig::average_tail`), in
/// f64 so that a long tail adds no rounding of its own; in a joint fit, of the shifts too.
struct CodeSums {
    z_exp: Vec<f64>,
    z_id: Vec<f64>,
    shifts: ShiftSums,
    count: usize,
}

impl CodeSums {
    fn new(len: usize) -> Self {
        Self {
            z_exp: vec![0.0; len],
            z_id: vec![0.0; len],
            shifts: ShiftSums::default(),
            count: 0,
        }
    }

    fn add(&mut self, codes: &FitCodes) {
        for (sum, code) in [
            (&mut self.z_exp, &codes.z_exp),
            (&mut self.z_id, &codes.z_id),
        ] {
            for (a, v) in sum.iter_mut().zip(to_vec(code.val())) {
                *a += v as f64;
            }
        }
        if let Some(shift) = &codes.shift {
            self.shifts.add(shift);
        }
        self.count += 1;
    }

    /// The mean codes `[s, d]` (and shifts, `joint`), fresh parameters on the autodiff device
    /// `ad`.
    fn mean(&self, s: usize, d: usize, joint: bool, ad: &Device) -> FitCodes {
        let mean = |sum: &[f64]| sum.iter().map(|a| (a / self.count as f64) as f32).collect();
        let mut codes = FitCodes::new(mean(&self.z_exp), mean(&self.z_id), s, d, ad);
        codes.shift = joint.then(|| self.shifts.mean(self.count, ad));
        codes
    }
}

/// The starting codes of a group on the autodiff device `ad`: each scan's `start` where it has
/// one (`init = "nearest"`), else its seeded noise ([`initial_code`]), around the training
/// codes' mean face under the codes prior.
fn initial_codes(
    group: &[&FitTarget],
    starts: &[Start],
    cfg: &FitConfig,
    d: usize,
    prior: Option<&PriorTensors>,
    ad: &Device,
) -> FitCodes {
    let s = group.len();
    let init = |which: u64, mean: Option<&GaussianTensors>| -> Vec<f32> {
        group
            .iter()
            .zip(starts)
            .flat_map(|(t, start)| {
                if let Some((z_exp, z_id)) = start {
                    return if which == 0 {
                        z_exp.clone()
                    } else {
                        z_id.clone()
                    };
                }
                let noise = initial_code(&t.name, which, d, cfg);
                match mean {
                    Some(g) => noise.iter().zip(&g.mean_row).map(|(n, m)| n + m).collect(),
                    None => noise,
                }
            })
            .collect()
    };
    FitCodes::new(
        init(0, prior.map(|p| &p.expression)),
        init(1, prior.map(|p| &p.identity)),
        s,
        d,
        ad,
    )
}

#[cfg(test)]
mod tests {
    use super::{FitConfig, FitTarget, StepBatch, draw, fit_terms, plan_parts, weighted};
    use burn::tensor::{Tensor, TensorData};
    use imface_data::io::npy::Array2;
    use imface_model::backend::{BackendKind, Precision, device};
    use imface_model::losses::{Batch, TERM_COUNT, Term, loss_terms};
    use imface_model::{ImFace, ModelConfig};

    /// A scan with every target known: surface points with normals, free-space samples with
    /// their SDF and gradient, landmarks.
    fn target(name: &str, neutral: bool) -> FitTarget {
        let wave = |k: usize, f: f32| ((k as f32) * f).sin() * 0.4;
        let surface: Vec<f32> = (0..40)
            .flat_map(|k| {
                let n = [wave(k, 0.3), wave(k, 0.7), 0.8];
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                [
                    wave(k, 1.1),
                    wave(k, 1.7),
                    wave(k, 2.3),
                    n[0] / len,
                    n[1] / len,
                    n[2] / len,
                ]
            })
            .collect();
        let free: Vec<f32> = (0..40)
            .flat_map(|k| {
                [
                    wave(k, 0.9),
                    wave(k, 1.3),
                    wave(k, 0.5),
                    wave(k, 3.1),
                    0.0,
                    0.6,
                    0.8,
                ]
            })
            .collect();
        FitTarget {
            name: name.into(),
            neutral,
            surface: Array2::new(40, 6, surface),
            free: Some(Array2::new(40, 7, free)),
            landmarks: Some(std::array::from_fn(|i| {
                std::array::from_fn(|c| wave(3 * i + c, 0.8))
            })),
            source: "test".into(),
            support: Default::default(),
            frame: None,
            located: false,
        }
    }

    #[test]
    fn a_fit_step_has_the_training_terms_of_the_same_codes() {
        let dev = device(BackendKind::Flex, Precision::F64).unwrap();
        let net = ImFace::new(&ModelConfig::tiny(), &dev);
        let cfg = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[]).unwrap();
        let targets = [target("a/smile", false), target("a/neutral", true)];
        let group: Vec<&FitTarget> = targets.iter().collect();
        let step: StepBatch = draw(&group, 3, &cfg, &dev);
        let d = net.config.embeddings.dim;
        let code = |k: usize| {
            let v: Vec<f64> = (0..2 * d)
                .map(|i| ((i + k) as f64 * 0.37).sin() * 0.3)
                .collect();
            Tensor::<2>::from_data(TensorData::new(v, [2, d]), &dev)
        };
        let (z_exp, z_id) = (code(0), code(7));
        let fitted = fit_terms(&net, z_exp.clone(), z_id.clone(), &step, None);
        let (names, stacked) = fitted.stacked();
        let values = stacked.try_into_vec_as::<f64>().unwrap();
        // The training losses of each scan alone, on the same points and codes, with no neutral
        // landmarks known (as for any new scan).
        for scan in 0..2 {
            let b = &step.batch;
            let one = Batch {
                points: b.points.clone().narrow(0, scan, 1),
                sdf: b.sdf.clone().narrow(0, scan, 1),
                normals: b.normals.clone().narrow(0, scan, 1),
                landmarks: b.landmarks.clone().narrow(0, scan, 1),
                neutral_landmarks: None,
                neutral: vec![targets[scan].neutral],
            };
            let training = loss_terms(
                &net,
                z_exp.clone().narrow(0, scan, 1),
                z_id.clone().narrow(0, scan, 1),
                &one,
            );
            let mut row = [0f32; TERM_COUNT];
            for (k, term) in names.iter().enumerate() {
                let fit_value = values[scan * names.len() + k];
                let train_value = training.get(*term).clone().into_scalar::<f64>();
                assert!(
                    (fit_value - train_value).abs() <= 1e-12 * train_value.abs().max(1.0),
                    "{}: fit {fit_value} vs training {train_value}",
                    term.name()
                );
                row[term.index()] = fit_value as f32;
            }
            // The fit weighs the terms with the training lambdas it was given: its objective
            // is the training total under those weights.
            let w = cfg.weights.clone().unwrap().loss_weights();
            let train_total = training.total(&w).into_scalar::<f64>();
            let fit_total = weighted(&row, &w);
            assert!(
                (fit_total - train_total).abs() <= 1e-5 * train_total.abs(),
                "{fit_total} vs {train_total}"
            );
        }
        // Every term a fit needs was computed; the consistency term, which needs the person's
        // neutral scan, was not.
        for t in [
            Term::Sdf,
            Term::Normal,
            Term::Eikonal,
            Term::EikonalCanonical,
            Term::Embedding,
        ] {
            assert!(names.contains(&t), "{}", t.name());
        }
        assert!(!names.contains(&Term::LandmarkConsistency));
        // The terms a fit reports are exactly those its weights reach.
        let w = cfg.weights.clone().unwrap().loss_weights();
        for t in Term::ALL {
            let weighed = t.weight(&w) != 0.0;
            assert_eq!(super::FIT_TERMS.contains(&t), weighed, "{}", t.name());
        }
    }

    /// The values of `t` as f64 numbers.
    fn values<const D: usize>(t: &Tensor<D>) -> Vec<f64> {
        t.clone().try_into_vec_as::<f64>().unwrap()
    }

    #[test]
    fn free_samples_the_scan_does_not_support_leave_the_sdf_and_normal_terms() {
        let dev = device(BackendKind::Flex, Precision::F64).unwrap();
        // Every third free sample is over no data (its closest scan point on a boundary).
        let mut t = target("a/smile", false);
        let flags: Vec<bool> = (0..40).map(|r| r % 3 != 0).collect();
        t.support = super::support::ScanSupport {
            free: Some(std::sync::Arc::new(flags.clone())),
            free_distance: None,
            scan: None,
        };
        let cfg = FitConfig::parse(
            super::DEFAULT_CONFIG,
            "fit.toml",
            &["support.keep_within=0.1".into()],
        )
        .unwrap();
        let keep = FitConfig::parse(
            super::DEFAULT_CONFIG,
            "fit.toml",
            &["support.drop_unsupported=false".into()],
        )
        .unwrap();
        let group = [&t];
        let (dropped, kept) = (draw(&group, 5, &cfg, &dev), draw(&group, 5, &keep, &dev));
        // Which row each point came from: the free rows' sdf values are all distinct.
        let free = t.free.as_ref().unwrap();
        let sdf = values(&dropped.batch.sdf);
        let (w, nw, m) = (
            values(&dropped.weights.sdf),
            values(&dropped.weights.normal),
            values(&dropped.unsupported),
        );
        let (kw, knw) = (values(&kept.weights.sdf), values(&kept.weights.normal));
        let mut seen = [0usize; 2];
        let n_surface = (cfg.points_per_scan as f64 * cfg.surface_fraction).round() as usize;
        for k in n_surface..cfg.points_per_scan {
            let row = (0..free.rows)
                .find(|&r| (free.row(r)[3] as f64 - sdf[k]).abs() < 1e-7)
                .expect("a free row");
            let supported = flags[row];
            seen[supported as usize] += 1;
            let want = if supported { 1.0 } else { 0.0 };
            assert_eq!(
                (w[k], nw[k], m[k]),
                (want, want, 1.0 - want),
                "point {k}, row {row}"
            );
            assert_eq!((kw[k], knw[k]), (1.0, 1.0), "kept: point {k}");
        }
        assert!(seen[0] > 10 && seen[1] > 10, "{seen:?}");
        // Within `keep_within` of the scan they count after all: rows under 20 at 0.05 from
        // it, the others at 0.5, against a threshold of 0.1.
        let mut near = t.clone();
        near.support.free_distance = Some(std::sync::Arc::new(
            (0..40).map(|r| if r < 20 { 0.05 } else { 0.5 }).collect(),
        ));
        let near_group = [&near];
        let kept_near = draw(&near_group, 5, &cfg, &dev);
        let kw = values(&kept_near.weights.sdf);
        for k in n_surface..cfg.points_per_scan {
            let row = (0..free.rows)
                .find(|&r| (free.row(r)[3] as f64 - sdf[k]).abs() < 1e-7)
                .unwrap();
            let want = if flags[row] || row < 20 { 1.0 } else { 0.0 };
            assert_eq!(kw[k], want, "near: point {k}, row {row}");
        }
        // The surface points are all supported and weighed.
        assert!(m[..n_surface].iter().all(|&x| x == 0.0));
        assert!(w[..n_surface].iter().all(|&x| x == 1.0));
        assert!(dropped.any_unsupported);
        // The loss sees none of them: the SDF term is the mean over the supported points only,
        // so changing an unsupported sample's target changes nothing.
        let net = ImFace::new(&ModelConfig::tiny(), &dev);
        let d = net.config.embeddings.dim;
        let z = Tensor::<2>::zeros([1, d], &dev);
        let mut moved = draw(&group, 5, &cfg, &dev);
        let unsupported = moved.unsupported.clone();
        moved.batch.sdf = moved.batch.sdf.clone() + unsupported.mul_scalar(0.37);
        let term = |b: &StepBatch| {
            let t = fit_terms(&net, z.clone(), z.clone(), b, None);
            t.get(Term::Sdf).unwrap().clone().into_scalar::<f64>()
        };
        assert_eq!(term(&dropped), term(&moved));
        let mut kept_moved = draw(&group, 5, &keep, &dev);
        kept_moved.batch.sdf =
            kept_moved.batch.sdf.clone() + kept.unsupported.clone().mul_scalar(0.37);
        assert!(term(&kept) != term(&kept_moved));
    }

    #[test]
    fn an_anchored_point_is_tied_to_the_shared_networks_sdf() {
        let dev = device(BackendKind::Flex, Precision::F64).unwrap();
        let net = ImFace::new(&ModelConfig::tiny(), &dev);
        let mut t = target("a/smile", false);
        // Half the free samples over no data, at distances 0, 0.01, ... 0.39 from the scan:
        // the anchor is off within 0.05 and full from 0.2 on (the embedded ramp).
        t.support = super::support::ScanSupport {
            free: Some(std::sync::Arc::new((0..40).map(|r| r % 2 == 0).collect())),
            free_distance: Some(std::sync::Arc::new(
                (0..40).map(|r| r as f32 * 0.01).collect(),
            )),
            scan: None,
        };
        let cfg = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[]).unwrap();
        let group = [&t];
        let mut step = draw(&group, 2, &cfg, &dev);
        let before = (values(&step.batch.sdf), values(&step.weights.sdf));
        let d = net.config.embeddings.dim;
        let code = |f: f64| {
            let v: Vec<f64> = (0..d)
                .map(|i| ((i as f64 + 1.0) * f).sin() * 0.05)
                .collect();
            Tensor::<2>::from_data(TensorData::new(v, [1, d]), &dev)
        };
        let (z_exp, z_id) = (code(0.3), code(0.7));
        step.anchor_to(&net, z_exp.clone(), z_id.clone(), 0.25, &dev);
        let base = values(&net.sdf(step.batch.points.clone(), z_exp, z_id, &[false]));
        let (sdf, w, nw, m) = (
            values(&step.batch.sdf),
            values(&step.weights.sdf),
            values(&step.weights.normal),
            values(&step.unsupported),
        );
        let free = t.free.as_ref().unwrap();
        let (mut anchored, mut ramped) = (0, 0);
        for k in 0..sdf.len() {
            if m[k] == 1.0 {
                anchored += 1;
                let row = (0..free.rows)
                    .find(|&r| (free.row(r)[3] as f64 - before.0[k]).abs() < 1e-7)
                    .expect("a free row");
                // By hand: the ramp from 0.05 to 0.2 at distance row / 100.
                let ramp = ((row as f64 * 0.01 - 0.05) / 0.15).clamp(0.0, 1.0);
                ramped += usize::from(ramp > 0.0 && ramp < 1.0);
                assert!((sdf[k] - base[k]).abs() < 1e-12, "point {k}");
                assert!(
                    (w[k] - 0.25 * ramp).abs() < 1e-6 && nw[k] == 0.0,
                    "point {k}, row {row}: {}",
                    w[k]
                );
            } else {
                assert_eq!((sdf[k], w[k]), (before.0[k], before.1[k]), "point {k}");
            }
        }
        assert!(anchored > 10 && ramped > 3, "{anchored}, {ramped}");
    }

    #[test]
    fn out_of_range_settings_are_errors_that_name_the_key() {
        let parse = |o: &str| {
            FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[o.into()])
                .map(|_| ())
                .map_err(|e| format!("{e:#}"))
        };
        for (o, key) in [
            ("init_std=nan", "init_std"),
            ("init_std=-1", "init_std"),
            ("init_std=inf", "init_std"),
            ("lr=inf", "lr"),
            ("weights.sdf=-1", "weights.sdf"),
            ("weights.embedding=nan", "weights.embedding"),
            ("prior_shrinkage=0", "prior_shrinkage"),
            ("prior_shrinkage=1.5", "prior_shrinkage"),
            ("average_tail=1", "average_tail"),
            ("average_tail=-0.1", "average_tail"),
        ] {
            let err = parse(o).expect_err(o);
            assert!(err.starts_with(&format!("--set {o}: {key} ")), "{o}: {err}");
        }
        let err = parse("prior=gaussian").expect_err("an unknown prior");
        assert!(err.contains("prior") && err.contains("codes"), "{err}");
        for o in [
            "init_std=0",
            "init_std=0.02",
            "weights.normal=0",
            "prior=codes",
            "prior_shrinkage=1",
            "average_tail=0",
            "average_tail=0.5",
        ] {
            parse(o).unwrap_or_else(|e| panic!("{o}: {e}"));
        }
    }

    #[test]
    fn the_learning_rate_warms_up_then_decays() {
        let mut c = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[]).unwrap();
        (c.steps, c.lr, c.final_lr_fraction, c.warmup_steps) = (11, 0.01, 0.25, 4);
        // 0.25^(k / 10): the decay alone, then the warm-up's k+1 of 4 on the first steps.
        let expect = [0.0025, 0.0043528, 0.0056839, 0.0065975, 0.0057435];
        for (k, e) in expect.iter().enumerate() {
            assert!(
                (c.lr_at(k) - e).abs() < 1e-6,
                "step {k}: {} vs {e}",
                c.lr_at(k)
            );
        }
        assert!((c.lr_at(10) - 0.0025).abs() < 1e-12);
        c.warmup_steps = 0;
        assert!((c.lr_at(0) - 0.01).abs() < 1e-12);
    }

    #[test]
    fn the_averaged_tail_is_the_last_share_of_the_steps() {
        let cfg = |steps: usize, tail: f64| {
            let mut c = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[]).unwrap();
            (c.steps, c.average_tail) = (steps, tail);
            c.average_from()
        };
        assert_eq!(cfg(150, 0.5), 75);
        assert_eq!(cfg(150, 0.2), 120);
        assert_eq!(cfg(8, 0.25), 6);
        // No tail, or one too short to average (a single step is the last iterate).
        assert_eq!(cfg(150, 0.0), 150);
        assert_eq!(cfg(150, 0.003), 150);
    }

    #[test]
    fn parts_cover_every_scan_and_point_once() {
        for (scans, points, threads) in [
            (1, 1024, 2),
            (1, 1000, 3),
            (3, 64, 2),
            (5, 10, 8),
            (2, 7, 16),
        ] {
            let parts = plan_parts(scans, points, threads);
            assert!(parts.len() >= threads.min(scans));
            let mut covered = vec![0u32; scans * points];
            for p in &parts {
                for s in p.first..p.first + p.len {
                    for k in p.p0..p.p0 + p.plen {
                        covered[s * points + k] += 1;
                    }
                }
                assert!((p.weight - p.plen as f64 / points as f64).abs() < 1e-12);
            }
            assert!(
                covered.iter().all(|&c| c == 1),
                "{scans} {points} {threads}"
            );
        }
    }
}
