//! The fitting settings (`configs/fit.toml`, [`FitConfig`]): steps, learning rates, points,
//! groups, the codes' start and prior, the terms' weights ([`FitWeights`], by default the
//! model's training lambdas), and the refinement, support and locate tables.
use super::refine::RefineConfig;
use super::support::SupportConfig;
use crate::trained::TrainedModel;
use imface_data::config_file::{self, Override};
use imface_model::losses::{FITTED_WEIGHT_KEYS, LossWeights};
use imface_run::error::{Context, Result, bail};
use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::collections::BTreeMap;
use std::path::Path;

/// The embedded default, `configs/fit.toml`.
pub const DEFAULT_CONFIG: &str = include_str!("../../../configs/fit.toml");

/// The weights of the fitting terms (the training lambdas by default: the network learnt to be
/// read with them), one per weight key of the terms a fit weighs
/// ([`FITTED_WEIGHT_KEYS`], from the term table `imface_model::losses::TERM_TABLE`), named as
/// in training's `[losses]`. In a config, a table of every one of them by key; `landmark`, the
/// old name of `landmark_generation`, still reads as it (deprecated; a warning says so).
#[derive(Debug, Clone, PartialEq)]
pub struct FitWeights {
    /// As the training weights, the keys a fit does not weigh at 0.
    weights: LossWeights,
}

/// The old name of `weights.landmark_generation`.
const DEPRECATED_LANDMARK_KEY: &str = "landmark";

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
    #[serde(default, skip_serializing_if = "RefineConfig::is_off")]
    pub refine: RefineConfig,
    /// What the fit does where the scan has no data (`support.rs`): its free samples there
    /// left out, a refined network anchored to the shared one.
    #[serde(default)]
    pub support: SupportConfig,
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
    /// The settings scan `t` is fitted with: these, except that in a joint fit a narrow scan
    /// (more of its free samples over no data than `support.narrow_share`) has its codes
    /// fitted alone and its generated weights refined after them, the codes held. Fitted
    /// jointly, the codes of such a scan move with the shift of the generated weights and take
    /// the completion past its outline with them (a hood past a mask); fitted first and held,
    /// they keep the codes-only completion while the refinement sharpens what the scan saw
    /// (QUALITY.md, "Scans as they come").
    pub fn for_scan(&self, t: &super::targets::FitTarget) -> std::borrow::Cow<'_, FitConfig> {
        if self.fits_narrow(t) {
            std::borrow::Cow::Owned(self.narrow_fit())
        } else {
            std::borrow::Cow::Borrowed(self)
        }
    }

    /// Whether [`Self::for_scan`] fits `t` as a narrow scan.
    pub fn fits_narrow(&self, t: &super::targets::FitTarget) -> bool {
        self.refine.joint && self.support.is_narrow(&t.support)
    }

    /// The settings of a narrow scan ([`Self::for_scan`]): the codes alone, then the refinement.
    pub fn narrow_fit(&self) -> FitConfig {
        let mut c = self.clone();
        c.refine.joint = false;
        c.refine.steps = self.support.narrow_steps;
        c.refine.points_per_scan = self.support.narrow_points;
        c
    }

    /// A TOML text (`source` names it in errors) with `key=value` overrides; each mistake
    /// is blamed on the file's line or on the override (see `imface_data::config_file`).
    pub fn parse(text: &str, source: &str, overrides: &[Override]) -> Result<Self> {
        warn_deprecated_keys(text, source, overrides);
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
        if let Some((key, v)) = self
            .weights
            .iter()
            .flat_map(|w| w.by_key())
            .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
        {
            bail!("weights.{key} must be a finite weight >= 0, not {v}");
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

impl FitWeights {
    /// The weight of key `key`, for the terms a fit weighs; `None` for another key.
    pub fn get(&self, key: &str) -> Option<f64> {
        FITTED_WEIGHT_KEYS
            .contains(&key)
            .then(|| self.weights.get(key))
            .flatten()
    }

    /// The weights of `training`'s lambdas for the terms a fit weighs.
    pub fn from_training(training: &LossWeights) -> Self {
        let mut weights = LossWeights::zero();
        for key in FITTED_WEIGHT_KEYS {
            weights.set(
                key,
                training.get(key).expect("a weight key of the term table"),
            );
        }
        Self { weights }
    }

    /// Every weight by its key, in the term table's order.
    pub fn by_key(&self) -> Vec<(&'static str, f64)> {
        FITTED_WEIGHT_KEYS
            .into_iter()
            .map(|k| (k, self.weights.get(k).expect("a weight per fitted key")))
            .collect()
    }

    /// As the training losses' weights: the terms a fit does not weigh (they concern the
    /// network, not the codes) at 0.
    pub fn loss_weights(&self) -> LossWeights {
        self.weights.clone()
    }
}

impl Serialize for FitWeights {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_map(self.by_key())
    }
}

impl<'de> Deserialize<'de> for FitWeights {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let mut given = BTreeMap::<String, f64>::deserialize(d)?;
        if let Some(v) = given.remove(DEPRECATED_LANDMARK_KEY)
            && given.insert("landmark_generation".into(), v).is_some()
        {
            return Err(D::Error::duplicate_field("landmark_generation"));
        }
        let mut weights = LossWeights::zero();
        for (key, value) in &given {
            if !FITTED_WEIGHT_KEYS.contains(&key.as_str()) {
                return Err(D::Error::unknown_field(key, &FITTED_WEIGHT_KEYS));
            }
            weights.set(key, *value);
        }
        if let Some(missing) = FITTED_WEIGHT_KEYS
            .iter()
            .find(|k| !given.contains_key(**k))
            .copied()
        {
            return Err(D::Error::missing_field(missing));
        }
        Ok(Self { weights })
    }
}

/// A warning for each deprecated key in the fit config `text` or the `overrides`.
fn warn_deprecated_keys(text: &str, source: &str, overrides: &[Override]) {
    let in_file = toml::from_str::<toml::Table>(text).ok().is_some_and(|t| {
        t.get("weights")
            .and_then(|w| w.as_table())
            .is_some_and(|w| w.contains_key(DEPRECATED_LANDMARK_KEY))
    });
    let given = overrides.iter().find(|o| {
        o.assignment
            .split_once('=')
            .is_some_and(|(k, _)| k.trim() == format!("weights.{DEPRECATED_LANDMARK_KEY}"))
    });
    let mut whence = given.map(|o| o.given_as.clone());
    if in_file {
        whence = Some(source.to_string());
    }
    if let Some(whence) = whence {
        tracing::warn!(
            "{whence}: weights.{DEPRECATED_LANDMARK_KEY} is deprecated: it is now called \
             weights.landmark_generation, as in training's [losses] (read as that for now)"
        );
    }
}

/// The weights in effect: the config's, else the model's training lambdas.
pub fn weights(model: &TrainedModel, cfg: &FitConfig) -> FitWeights {
    cfg.weights
        .clone()
        .unwrap_or_else(|| FitWeights::from_training(&model.config.losses))
}
