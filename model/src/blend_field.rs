//! The Neural Blend-Field shared by ExpNet, IDNet and TempNet:
//! v(x) = sum_n w_n(x) psi_n(x - l_n), n = 1..5.
//!
//! The local fields psi_n are SIRENs whose parameters come from outside (hypernets for ExpNet and
//! IDNet, ordinary weights for TempNet); the blend weights w_n come from the Fusion Network.
//! The `blend = false` ablation replaces all of it with one vanilla SIREN on gamma(x).

use crate::config::{LANDMARKS, MiniNetKind, ModelConfig};
use crate::fusion::Fusion;
use crate::jet::Jet;
use crate::positional_encoding::{encode, encoded_channels};
use crate::siren::{self, LayerParams, SirenShape};
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// How the local fields see the point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Five SIRENs, psi_n on gamma(x - l_n) (the paper).
    PerLandmark,
    /// One SIREN on gamma of the five concatenated offsets, five output heads (the code).
    Shared,
    /// One SIREN on gamma(x), no landmarks, no fusion (the `blend = false` ablation).
    Vanilla,
}

/// Sizes of a blend field that emits `outputs` channels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlendSpec {
    /// How the local fields see the point.
    pub layout: Layout,
    /// Positional-encoding frequencies of gamma (0: no encoding).
    pub pe_frequencies: usize,
    /// omega_0 of the SIRENs' sines.
    pub omega: f64,
    /// Sine activations by the fused op (`ModelConfig::fused_kernels`).
    pub fused: bool,
    /// The shape of one SIREN of the group.
    pub siren: SirenShape,
    /// Channels of v(x).
    pub outputs: usize,
}

impl BlendSpec {
    /// The sizes `config` gives a blend field of `outputs` channels (the vanilla ablation
    /// when `config.blend` is off).
    pub fn new(config: &ModelConfig, outputs: usize) -> Self {
        let s = &config.siren;
        let pe = s.pe_frequencies;
        let blended = |layout| {
            let (inputs, heads) = match layout {
                Layout::Shared => (3 * LANDMARKS, LANDMARKS),
                _ => (3, 1),
            };
            let siren = SirenShape {
                inputs: encoded_channels(inputs, pe),
                width: s.width,
                hidden_layers: s.hidden_layers,
                outputs: heads * outputs,
            };
            Self {
                layout,
                pe_frequencies: pe,
                omega: s.omega,
                fused: config.fused_kernels,
                siren,
                outputs,
            }
        };
        let blend = blended(match config.mininet {
            MiniNetKind::PerLandmark => Layout::PerLandmark,
            MiniNetKind::Shared => Layout::Shared,
        });
        if config.blend {
            return blend;
        }
        // The ablation: one SIREN with about as many (generated or ordinary) parameters as the
        // local fields and the fusion network it replaces.
        let target = blend.groups() * blend.siren.parameters() + Fusion::parameters(&config.fusion);
        let shape = |width| SirenShape {
            inputs: encoded_channels(3, pe),
            width,
            hidden_layers: s.hidden_layers,
            outputs,
        };
        let width = config.vanilla_width.unwrap_or_else(|| {
            (1..=4096usize)
                .min_by_key(|&w| shape(w).parameters().abs_diff(target))
                .expect("non-empty range")
        });
        Self {
            layout: Layout::Vanilla,
            pe_frequencies: pe,
            omega: s.omega,
            fused: config.fused_kernels,
            siren: shape(width),
            outputs,
        }
    }

    /// Mini-nets of the group: one per landmark, or a single one.
    pub fn groups(&self) -> usize {
        match self.layout {
            Layout::PerLandmark => LANDMARKS,
            Layout::Shared | Layout::Vanilla => 1,
        }
    }

    /// Parameters of all mini-nets of the group (generated or ordinary).
    pub fn mininet_parameters(&self) -> usize {
        self.groups() * self.siren.parameters()
    }

    /// Multiply-adds and sines per point of the mini-nets and positional encoding.
    pub fn mininet_cost(&self) -> (usize, usize) {
        let pe_inputs = match self.layout {
            Layout::Shared => 3 * LANDMARKS,
            _ => 3,
        };
        let pe_sines =
            encoded_channels(pe_inputs, self.pe_frequencies) * usize::from(self.pe_frequencies > 0);
        let g = self.groups();
        (
            g * self.siren.multiply_adds(),
            g * (self.siren.sines() + pe_sines),
        )
    }
}

/// The fusion part of a blend field (absent in the vanilla ablation) and its sizes.
#[derive(Module, Debug)]
pub struct BlendField {
    /// The Fusion Network giving the blend weights w_n; `None` in the vanilla ablation.
    pub fusion: Option<Fusion>,
    /// The field's sizes.
    #[module(skip)]
    pub spec: BlendSpec,
}

impl BlendField {
    /// A blend field of `outputs` channels, its fusion network freshly initialised.
    pub fn new(config: &ModelConfig, outputs: usize, device: &Device) -> Self {
        let spec = BlendSpec::new(config, outputs);
        let fusion = (spec.layout != Layout::Vanilla).then(|| Fusion::new(&config.fusion, device));
        Self { fusion, spec }
    }

    /// v(x) `[B, R, N, outputs]` at the points `x [B, R, N, 3]`, with the landmarks `[B, 5, 3]`
    /// and the mini-net parameters `params` (weights `[B or 1, G, in, out]`).
    pub fn forward(&self, x: Jet<4>, landmarks: &Tensor<3>, params: &[LayerParams]) -> Jet<4> {
        let [b, _, n, _] = x.value.dims();
        let k = LANDMARKS;
        let out = self.spec.outputs;
        let pe = self.spec.pe_frequencies;
        let omega = self.spec.omega;
        match self.spec.layout {
            Layout::Vanilla => {
                let input = encode(
                    x.map_parts(|t, _| t.unsqueeze_dim::<5>(1)),
                    pe,
                    self.spec.fused,
                );
                let v = siren::forward(input, params, omega, self.spec.fused);
                v.map_parts(|t, _| t.squeeze_dim::<4>(1))
            }
            Layout::PerLandmark => {
                // x - l_n for every landmark: [B, K, R, N, 3]; landmarks do not depend on x.
                let l = Jet::constant(landmarks.clone().reshape([b, k, 1, 1, 3]));
                let offsets = x.clone().map_parts(|t, _| t.unsqueeze_dim::<5>(1)) - l;
                let psi = siren::forward(
                    encode(offsets, pe, self.spec.fused),
                    params,
                    omega,
                    self.spec.fused,
                );
                // [B, K, R, N, out] -> [B, R, N, K, out]
                self.blend(x, psi.map_parts(|t, _| t.permute([0, 2, 3, 1, 4])))
            }
            Layout::Shared => {
                let l = Jet::constant(landmarks.clone().reshape([b, 1, 1, 3 * k]));
                let offsets = x.clone().map_parts(|t, _| t.repeat_dim(3, k)) - l;
                let input =
                    encode(offsets, pe, self.spec.fused).map_parts(|t, _| t.unsqueeze_dim::<5>(1));
                let psi = siren::forward(input, params, omega, self.spec.fused);
                // Five heads: [B, 1, R, N, K out] -> [B, R, N, K, out].
                self.blend(x, psi.map_parts(|t, r| t.reshape([b, r, n, k, out])))
            }
        }
    }

    /// sum_n w_n(x) psi_n with the product rule; `psi [B, R, N, K, out]`.
    fn blend(&self, x: Jet<4>, psi: Jet<5>) -> Jet<4> {
        let fusion = self
            .fusion
            .as_ref()
            .expect("a blend field has a fusion network");
        // [B, R, N, K] -> [B, R, N, K, 1]
        // A value without derivatives (meshing) goes through the reverse sweep's fused ops.
        let value_only = self.spec.fused && x.derivatives.is_none();
        let w = if value_only && crate::backend::runs_fused_sweep(&x.value.device()) {
            Jet::constant(crate::reverse::fusion::forward(fusion, x.value, true).0)
        } else {
            fusion.forward(x)
        };
        let w = w.map_parts(|t, _| t.unsqueeze_dim::<5>(4));
        (w * psi).sum_dim(3).map_parts(|t, _| t.squeeze_dim::<4>(3))
    }
}
