//! Model configuration: serde (TOML), paper defaults, and the authors' code as a preset.
//!
//! Every struct denies unknown fields, so a typo in a config file is an error that names the key
//! instead of a silently ignored setting.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Number of facial landmarks that anchor the local fields (outer eye corners, nose tip, mouth
/// corners). Fixed by the method: the landmark nets, the fusion softmax and the template all use it.
pub const LANDMARKS: usize = 5;

/// How the five local fields psi_n are built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MiniNetKind {
    /// The paper: one SIREN per landmark on gamma(x - l_n).
    PerLandmark,
    /// The authors' code: one SIREN over the five concatenated offsets, with five output heads.
    Shared,
}

/// The deformation a warping block applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WarpKind {
    /// x' = exp(omega) x + t(omega, v): the paper.
    Se3,
    /// x' = x + v: the ablation.
    Translation,
}

/// How neutral scans meet ExpNet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NeutralMode {
    /// E(p) = p exactly: ExpNet is skipped (the paper).
    Bypass,
    /// ExpNet runs on neutral scans too, and a loss term (`neutral_deformation`) pulls their
    /// deformation |E(p) - p|^2 towards zero (the authors' code, weight 1e4).
    Penalty,
}

/// How the input gradients grad_p f and grad_p' T(I(p')) that the normal and eikonal losses
/// need are computed. Both are exact and give the same numbers (tested to 1e-10 in f64).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputGradients {
    /// A hand-written backward sweep (vector-Jacobian products as tensor ops) after a plain
    /// forward: one cotangent row through TempNet and ExpNet, two through IDNet, where the
    /// forward jets push three. The default: measured faster (BENCHMARKS.md). On wgpu the jets
    /// run instead: there the sweep's values disagree with the CPU backends' (under
    /// investigation, see `ImFace::forward_conditioned`).
    Reverse,
    /// Forward-mode jets (`jet`): three derivative rows through every layer. The reference the
    /// reverse sweep is tested against.
    Forward,
}

/// A sine network (SIREN) for the local fields psi_n.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SirenConfig {
    /// Width of the hidden layers.
    pub width: usize,
    /// Hidden-to-hidden layers, SIREN's convention: `hidden_layers + 1` sine layers in all.
    pub hidden_layers: usize,
    /// omega_0 of sin(omega_0 (W x + b)).
    pub omega: f64,
    /// Frequencies L of the positional encoding gamma; 0 switches it off (raw offsets).
    pub pe_frequencies: usize,
}

impl Default for SirenConfig {
    fn default() -> Self {
        Self {
            width: 32,
            hidden_layers: 3,
            omega: 30.0,
            pe_frequencies: 6,
        }
    }
}

/// The Fusion Network: a 3-layer MLP on the absolute coordinate, softmax over the landmarks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// Width of its two hidden layers (the paper does not say; the code uses 128).
    pub width: usize,
    /// Negative slope of its LeakyReLUs.
    pub leaky_slope: f64,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            width: 128,
            leaky_slope: 0.01,
        }
    }
}

/// The hypernets that generate the ExpNet and IDNet mini-net parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HyperNetConfig {
    /// Width of the hidden layers (paper 64, code 128).
    pub width: usize,
    /// Hidden layers; 2 gives the paper's 3-layer MLP.
    pub hidden_layers: usize,
    /// Scale of the last layer's Kaiming-normal weights (code: 1/100), so that at z = 0 the
    /// generated parameters are the last layer's bias: a SIREN initialisation.
    pub last_layer_scale: f64,
}

impl Default for HyperNetConfig {
    fn default() -> Self {
        Self {
            width: 64,
            hidden_layers: 2,
            last_layer_scale: 0.01,
        }
    }
}

/// The Landmark-Nets eta(z_exp, z_id) and eta'(z_id).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LandmarkNetConfig {
    /// Width of the two hidden layers (paper 128, code 256).
    pub width: usize,
    /// Negative slope of the LeakyReLUs between them.
    pub leaky_slope: f64,
    /// Predict offsets from the template landmarks l'' instead of absolute positions: the same
    /// functions, but training starts with every local field where a face's landmarks are
    /// instead of at the origin (the absolute form needs hundreds of Adam steps just to move
    /// its outputs 40 mm).
    pub around_template: bool,
}

impl Default for LandmarkNetConfig {
    fn default() -> Self {
        Self {
            width: 128,
            leaky_slope: 0.01,
            around_template: true,
        }
    }
}

/// The auto-decoder codes: their size and how many there are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmbeddingConfig {
    /// Dimension of z_exp and of z_id.
    pub dim: usize,
    /// Standard deviation of their normal initialisation.
    pub init_std: f64,
    /// Training identities (one z_id each).
    pub identities: usize,
    /// Training scans (one z_exp each when `extended_expressions`).
    pub scans: usize,
    /// Expression categories (one z_exp each without `extended_expressions`).
    pub expressions: usize,
}

impl Default for EmbeddingConfig {
    fn default() -> Self {
        // FaceScape as the paper uses it: 355 identities, 5,323 scans of 15 expressions.
        Self {
            dim: 128,
            init_std: 0.01,
            identities: 355,
            scans: 5323,
            expressions: 15,
        }
    }
}

/// The whole network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// How the five local fields are built (per landmark, or one shared SIREN).
    pub mininet: MiniNetKind,
    /// The deformation of ExpNet and IDNet (SE(3), or translation in the ablation).
    pub warp: WarpKind,
    /// Neural Blend-Field (true) or, the ablation, one vanilla SIREN per block.
    pub blend: bool,
    /// Separate ExpNet and IDNet (true) or, the ablation, one deformation field on
    /// concat(z_exp, z_id).
    pub disentangle: bool,
    /// One z_exp per scan (true) or, the ablation, one per expression category.
    pub extended_expressions: bool,
    /// The template SDF is a sphere fitted to the training surfaces plus the template field
    /// (true), or the field alone, which starts at zero everywhere (false). The field can
    /// represent the same shapes either way; the sphere gives the first steps a surface with
    /// the right orientation and |grad| = 1, where the zero start gives the normal and eikonal
    /// terms nothing to work with (a short run never recovers from it).
    pub template_sphere: bool,
    /// Neutral scans: ExpNet bypassed (paper) or penalised (code).
    pub neutral: NeutralMode,
    /// Reverse sweep (default) or forward jets for the input gradients: the same function,
    /// two ways of computing its derivative.
    pub input_gradients: InputGradients,
    /// The SIREN activations by the fused sin/cos op ([`crate::sine`]: vectorised and
    /// threaded on flex, the backward reusing the forward's values), or by Burn's `sin` and
    /// `cos` (false). The same function; f32 results differ by rounding only.
    pub fused_kernels: bool,
    /// Hidden width of the vanilla SIREN of `blend = false`; absent: chosen so that it has about
    /// as many parameters as the blend field it replaces.
    pub vanilla_width: Option<usize>,
    /// The local fields' SIRENs.
    pub siren: SirenConfig,
    /// The Fusion Networks that give the blend weights.
    pub fusion: FusionConfig,
    /// The hypernets that generate ExpNet's and IDNet's mini-net parameters.
    pub hypernet: HyperNetConfig,
    /// The landmark nets eta and eta'.
    pub landmark_net: LandmarkNetConfig,
    /// The code tables z_exp and z_id.
    pub embeddings: EmbeddingConfig,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self::paper()
    }
}

/// A config that could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    // Not a `source`: the message already says it, and a chain would say it twice.
    #[error("cannot read model config {path}: {error}")]
    Io {
        /// The config file.
        path: String,
        /// The OS error.
        error: std::io::Error,
    },
    /// The file is not a model config (bad TOML, an unknown key, a wrong type).
    #[error("invalid model config {path}: {message}")]
    Parse {
        /// The config file.
        path: String,
        /// What is wrong, as the parser says it.
        message: String,
    },
    /// The config parses but a value is out of its range.
    #[error("invalid model config {path}: {message}")]
    Invalid {
        /// The config file.
        path: String,
        /// Which setting is wrong and why.
        message: String,
    },
}

impl ModelConfig {
    /// The paper's network (Sec. 4.1 and supplement).
    pub fn paper() -> Self {
        Self {
            mininet: MiniNetKind::PerLandmark,
            warp: WarpKind::Se3,
            blend: true,
            disentangle: true,
            extended_expressions: true,
            template_sphere: true,
            neutral: NeutralMode::Bypass,
            input_gradients: InputGradients::Reverse,
            fused_kernels: true,
            vanilla_width: None,
            siren: SirenConfig::default(),
            fusion: FusionConfig::default(),
            hypernet: HyperNetConfig::default(),
            landmark_net: LandmarkNetConfig::default(),
            embeddings: EmbeddingConfig::default(),
        }
    }

    /// The authors' public code: one shared SIREN of width 128 without positional encoding,
    /// hypernets of width 128, landmark nets of width 256.
    pub fn code() -> Self {
        Self {
            mininet: MiniNetKind::Shared,
            siren: SirenConfig {
                width: 128,
                hidden_layers: 3,
                omega: 30.0,
                pe_frequencies: 0,
            },
            hypernet: HyperNetConfig {
                width: 128,
                ..HyperNetConfig::default()
            },
            landmark_net: LandmarkNetConfig {
                width: 256,
                ..LandmarkNetConfig::default()
            },
            ..Self::paper()
        }
    }

    /// A small network for tests: every code path, few parameters.
    pub fn tiny() -> Self {
        Self {
            siren: SirenConfig {
                width: 8,
                hidden_layers: 1,
                omega: 30.0,
                pe_frequencies: 2,
            },
            fusion: FusionConfig {
                width: 8,
                leaky_slope: 0.01,
            },
            hypernet: HyperNetConfig {
                width: 8,
                hidden_layers: 1,
                last_layer_scale: 0.01,
            },
            landmark_net: LandmarkNetConfig {
                width: 8,
                ..LandmarkNetConfig::default()
            },
            embeddings: EmbeddingConfig {
                dim: 4,
                init_std: 0.01,
                identities: 3,
                scans: 6,
                expressions: 2,
            },
            ..Self::paper()
        }
    }

    /// Parses TOML. A file may hold the model config at its top level or in a `[model]` table
    /// (the rest of such a file belongs to other parts of the project and is not read here).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let parse_err = |message: String| ConfigError::Parse {
            path: origin.to_string(),
            message,
        };
        let value: toml::Table = toml::from_str(text).map_err(|e| parse_err(e.to_string()))?;
        let config: Self = match value.get("model") {
            Some(toml::Value::Table(model)) => model
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| parse_err(format!("in [model]: {}", e.message())))?,
            _ => toml::from_str(text).map_err(|e| parse_err(e.to_string()))?,
        };
        config.validate().map_err(|message| ConfigError::Invalid {
            path: origin.to_string(),
            message,
        })?;
        Ok(config)
    }

    /// Reads a TOML file; errors name the file and the offending key.
    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Io {
            path: shown.clone(),
            error,
        })?;
        Self::from_toml_str(&text, &shown)
    }

    /// The config as TOML (round-trips through `from_toml_str`).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a model config always serialises")
    }

    /// Checks the values serde cannot.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("siren.width", self.siren.width),
            ("fusion.width", self.fusion.width),
            ("hypernet.width", self.hypernet.width),
            ("landmark_net.width", self.landmark_net.width),
            ("embeddings.dim", self.embeddings.dim),
        ];
        for (key, value) in positive {
            if value == 0 {
                return Err(format!("`{key}` must be positive"));
            }
        }
        if self.vanilla_width == Some(0) {
            return Err("`vanilla_width` must be positive".into());
        }
        if !(self.siren.omega.is_finite() && self.siren.omega > 0.0) {
            return Err("`siren.omega` must be a positive number".into());
        }
        if self.siren.pe_frequencies > 20 {
            return Err("`siren.pe_frequencies` above 20 overflows f32 (2^L pi x)".into());
        }
        Ok(())
    }

    /// Outputs of a warping block: the SE(3) twist (6) or a translation (3).
    pub fn warp_outputs(&self) -> usize {
        match self.warp {
            WarpKind::Se3 => 6,
            WarpKind::Translation => 3,
        }
    }

    /// Number of z_exp codes the embedding table holds.
    pub fn expression_codes(&self) -> usize {
        if self.extended_expressions {
            self.embeddings.scans
        } else {
            self.embeddings.expressions
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_round_trip_through_toml() {
        for config in [
            ModelConfig::paper(),
            ModelConfig::code(),
            ModelConfig::tiny(),
        ] {
            let text = config.to_toml();
            assert_eq!(ModelConfig::from_toml_str(&text, "test").unwrap(), config);
        }
    }

    #[test]
    fn shipped_config_files_are_the_presets() {
        let paper = include_str!("../configs/paper.toml");
        let code = include_str!("../configs/code.toml");
        assert_eq!(
            ModelConfig::from_toml_str(paper, "paper.toml").unwrap(),
            ModelConfig::paper()
        );
        assert_eq!(
            ModelConfig::from_toml_str(code, "code.toml").unwrap(),
            ModelConfig::code()
        );
    }

    #[test]
    fn a_typo_names_the_key_and_the_file() {
        let err = ModelConfig::from_toml_str("[siren]\nwidht = 3\n", "configs/x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("configs/x.toml"), "{err}");
        assert!(err.contains("widht"), "{err}");
    }

    #[test]
    fn a_typo_inside_a_model_table_is_reported() {
        let err = ModelConfig::from_toml_str("[train]\nlr = 1\n[model]\nblnd = false\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("blnd") && err.contains("f.toml"), "{err}");
    }

    #[test]
    fn partial_config_keeps_paper_defaults() {
        let config = ModelConfig::from_toml_str("warp = \"translation\"\n", "t").unwrap();
        assert_eq!(config.warp, WarpKind::Translation);
        assert_eq!(config.siren, SirenConfig::default());
    }

    #[test]
    fn bad_values_are_rejected() {
        let err = ModelConfig::from_toml_str("[siren]\nwidth = 0\n", "t").unwrap_err();
        assert!(err.to_string().contains("siren.width"), "{err}");
    }
}
