//! One TOML file describes a training run (`configs/*.toml`): data, model,
//! losses, optimisation, output and backend. Unknown keys are errors that
//! name the key and the file; `--set section.key=value` overrides any key.
use crate::error::{Context, Result};
use crate::schedule::StepDecay;
use imface_data::config_file;
use imface_data::config_file::Override;
use imface_model::config::ModelConfig;
use imface_model::losses::LossWeights;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `configs/demo.toml`, embedded so that `imface demo` runs from any directory.
pub const DEMO_CONFIG: &str = include_str!("../../configs/demo.toml");

/// A training run's config (`config.toml`), one section per concern.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// `[data]`: the training scans and how each batch samples them.
    pub data: DataConfig,
    /// `[model]`: the network (paper defaults when absent).
    #[serde(default)]
    pub model: ModelConfig,
    /// `[losses]`: the loss weights (paper defaults when absent).
    #[serde(default)]
    pub losses: LossWeights,
    /// `[optim]`: learning rate, schedule, epochs, batch size, seed.
    pub optim: OptimConfig,
    /// `[output]`: the run directory.
    pub output: OutputConfig,
    /// `[backend]`: the backend and devices (flex when absent).
    #[serde(default)]
    pub backend: BackendConfig,
}

/// `[data]`: which preprocessed scans to train on and how batches sample their points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// A directory written by `imface preprocess`.
    pub dir: PathBuf,
    /// Identities to train on (empty: all).
    #[serde(default)]
    pub identities: Vec<String>,
    /// Expressions to train on (empty: all).
    #[serde(default)]
    pub expressions: Vec<String>,
    /// Points drawn (with replacement) from each scan per batch.
    pub points_per_scan: usize,
    /// Share of those drawn from the surface samples; the rest are free.
    pub surface_fraction: f64,
    /// Keep at most this many surface samples per scan in memory (0: all).
    #[serde(default)]
    pub max_surface_per_scan: usize,
}

/// `[optim]`: Adam's learning rate and its step decay, the epochs and batches, the seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimConfig {
    /// Initial learning rate (paper: 1e-4).
    pub lr: f64,
    /// Epoch (0-based) of the first decay.
    pub decay_start: usize,
    /// Epochs between decays (0: no decay).
    pub decay_every: usize,
    /// Factor the learning rate is multiplied by at each decay.
    pub decay_factor: f64,
    /// Epochs to train.
    pub epochs: usize,
    /// Scans per batch.
    pub batch_scans: usize,
    /// Seed of the initialisation and of the batches' shuffling and point draws.
    pub seed: u64,
    /// Save a checkpoint every this many epochs (and at the end).
    pub checkpoint_every: usize,
    /// Warm start: a finished run or shipped model whose network, and whose codes of the
    /// identities and scans this run shares by name, a fresh run starts from instead of the
    /// seed's draw (`imface train --init-from`). The network must be the same (`[model]`, the
    /// code counts aside). Absent: a cold start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<PathBuf>,
    /// The codes' learning rate as a multiple of `lr` (the network's). The paper trains both
    /// at 1e-4 for 1,500 epochs; an epoch updates each scan's code once, so a short run moves
    /// the codes far less than the network, and a larger factor lets them keep up (DeepSDF
    /// trains its codes at twice its decoder's rate). 1: one rate for all (the paper). 10 on
    /// the demo made the codes overshoot under the 1e6 embedding prior (QUALITY.md).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub code_lr_factor: f64,
}

fn one() -> f64 {
    1.0
}

fn is_one(x: &f64) -> bool {
    *x == 1.0
}

impl OptimConfig {
    /// The learning-rate schedule of these settings.
    pub fn schedule(&self) -> StepDecay {
        StepDecay {
            lr: self.lr,
            start: self.decay_start,
            every: self.decay_every,
            factor: self.decay_factor,
        }
    }
}

/// `[output]`: where the run is written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// The run directory.
    pub dir: PathBuf,
}

/// `[backend]`: which Burn backend trains, on which devices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BackendConfig {
    /// `flex`, `wgpu` or `cuda`.
    pub kind: imface_model::backend::BackendKind,
    /// Data parallelism over several devices (`wgpu:0`, `wgpu:1`, ...; the CPU backends are one
    /// device each and thread inside it): each batch's parts are spread over them and their
    /// gradients summed on the first. Empty: the one device of `kind`.
    pub devices: Vec<String>,
}

impl Default for BackendConfig {
    fn default() -> Self {
        Self {
            kind: imface_model::backend::BackendKind::Flex,
            devices: vec![],
        }
    }
}

impl TrainConfig {
    /// Reads `path` and applies `overrides` (`section.key=value`, the value
    /// in TOML syntax, bare words taken as strings).
    pub fn load(path: &Path, overrides: &[Override]) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read config {}", path.display()))?;
        Self::parse(&text, &path.display().to_string(), overrides)
    }

    /// A config text (`origin` names it in errors); each mistake is blamed on the file's
    /// line or on the override the user typed (see `imface_data::config_file`).
    pub fn parse(text: &str, origin: &str, overrides: &[Override]) -> Result<Self> {
        let config: Self = config_file::parse(text, origin, overrides)?;
        config
            .model
            .validate()
            .map_err(|m| crate::err!("invalid config {origin}: [model] {m}"))?;
        config
            .check()
            .map_err(|m| config_file::blame(text, origin, overrides, &m))?;
        Ok(config)
    }

    fn check(&self) -> std::result::Result<(), String> {
        // Backend names are checked here, before any data is loaded.
        for d in &self.backend.devices {
            let kind = d.split_once(':').map_or(d.as_str(), |(k, _)| k);
            if let Err(e) = kind.trim().parse::<imface_model::backend::BackendKind>() {
                return Err(format!("backend.devices: {d:?}: {e}"));
            }
        }
        if self.data.points_per_scan == 0 {
            return Err("data.points_per_scan must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.data.surface_fraction) {
            return Err("data.surface_fraction must be in [0, 1]".into());
        }
        if self.optim.batch_scans == 0 {
            return Err("optim.batch_scans must be at least 1".into());
        }
        if self.optim.checkpoint_every == 0 {
            return Err("optim.checkpoint_every must be at least 1".into());
        }
        if !(self.optim.lr.is_finite() && self.optim.lr > 0.0) {
            return Err(format!("optim.lr must be positive, not {}", self.optim.lr));
        }
        if self.optim.epochs == 0 {
            return Err(
                "optim.epochs must be at least 1 (0 would write an untrained model)".into(),
            );
        }
        let f = self.optim.decay_factor;
        if !(f.is_finite() && f > 0.0 && f <= 1.0) {
            return Err(format!(
                "optim.decay_factor must be in (0, 1], not {f} (the learning rate is multiplied by it)"
            ));
        }
        let named = self.losses.by_key();
        if let Some((key, v)) = named.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(format!(
                "losses.{key} must be a finite weight >= 0, not {v}"
            ));
        }
        Ok(())
    }

    /// The config as TOML text (what a run's `config.toml` holds).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a train config always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"
[data]
dir = "x"
points_per_scan = 16
surface_fraction = 0.5
[optim]
lr = 1e-4
decay_start = 200
decay_every = 10
decay_factor = 0.95
epochs = 3
batch_scans = 2
seed = 0
checkpoint_every = 1
[output]
dir = "run"
"#;

    #[test]
    fn every_loss_weight_is_checked_by_its_key() {
        for key in imface_model::losses::WEIGHT_KEYS {
            let text = format!("{MIN}\n[losses]\n{key} = -1.0\n");
            let e = TrainConfig::parse(&text, "t.toml", &[])
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("losses.{key} must be a finite weight >= 0")),
                "{key}: {e}"
            );
        }
    }

    #[test]
    fn out_of_range_numbers_name_their_key() {
        for (o, key) in [
            ("optim.epochs=0", "optim.epochs"),
            ("optim.decay_factor=-0.5", "optim.decay_factor"),
            ("optim.decay_factor=0", "optim.decay_factor"),
            ("optim.lr=inf", "optim.lr"),
            ("losses.sdf=-1", "losses.sdf"),
            ("losses.normal=nan", "losses.normal"),
            ("losses.residual=-1e-3", "losses.residual"),
        ] {
            let err = TrainConfig::parse(MIN, "t.toml", &[o.into()]).expect_err(o);
            let msg = format!("{err:#}");
            assert!(msg.starts_with(&format!("--set {o}: {key} ")), "{o}: {msg}");
        }
        // The same mistakes in the file are blamed on their line.
        let text = MIN.replace("epochs = 3", "epochs = 0");
        let msg = format!(
            "{:#}",
            TrainConfig::parse(&text, "t.toml", &[]).unwrap_err()
        );
        assert!(
            msg.starts_with("t.toml:11: optim.epochs must be at least 1"),
            "{msg}"
        );
        let text = MIN.replace("epochs = 3", "epochs = \"ten\"");
        let msg = format!(
            "{:#}",
            TrainConfig::parse(&text, "t.toml", &[]).unwrap_err()
        );
        assert_eq!(
            msg,
            "t.toml:11: optim.epochs: invalid type: string \"ten\", expected usize"
        );
        let err = TrainConfig::parse(MIN, "t.toml", &["backend.kind=wgpuu".into()]).unwrap_err();
        assert!(
            format!("{err:#}")
                .starts_with("--set backend.kind=wgpuu: backend.kind: unknown backend `wgpuu`"),
            "{err:#}"
        );
        for o in [
            "optim.decay_factor=1",
            "losses.residual=0",
            "optim.epochs=1",
        ] {
            TrainConfig::parse(MIN, "t.toml", &[o.into()]).unwrap_or_else(|e| panic!("{o}: {e:#}"));
        }
    }

    #[test]
    fn overrides_and_typos() {
        let c = TrainConfig::parse(
            MIN,
            "t.toml",
            &["optim.epochs=7".into(), "data.dir=elsewhere".into()],
        )
        .unwrap();
        assert_eq!(c.optim.epochs, 7);
        assert_eq!(c.data.dir, PathBuf::from("elsewhere"));
        assert_eq!(c.model, ModelConfig::paper());
        let err = TrainConfig::parse(&MIN.replace("batch_scans", "batch_scan"), "t.toml", &[])
            .unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("t.toml") && msg.contains("batch_scan"),
            "{msg}"
        );
        let err = TrainConfig::parse(MIN, "t.toml", &["model.siren.widht=3".into()]).unwrap_err();
        assert!(format!("{err:#}").contains("widht"), "{err:#}");
        let back = TrainConfig::parse(&c.to_toml(), "again", &[]).unwrap();
        assert_eq!(back, c);
    }
}
