//! IDNet I: warps a canonical point p' to the template space and corrects the template's SDF,
//! (p'', delta) = I(p'; z_id, l'), with mini-net weights generated from z_id.
//!
//! In the `disentangle = false` ablation it is the only deformation field: it then sees the
//! observed point directly and its hypernets read concat(z_exp, z_id).

use crate::blend_field::BlendField;
use crate::config::ModelConfig;
use crate::hypernet::HyperNet;
use crate::jet::Jet;
use crate::se3::warp;
use crate::siren::LayerParams;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// IDNet: a hypernet on z_id (or concat(z_exp, z_id)) and the blend field it parameterises.
#[derive(Module, Debug)]
pub struct IdNet {
    /// Generates the mini-net parameters from the code.
    pub hypernet: HyperNet,
    /// The blend field of the deformation and delta (warp outputs + 1).
    pub field: BlendField,
    /// The model's config (for the warp kind).
    #[module(skip)]
    pub config: ModelConfig,
}

impl IdNet {
    /// A freshly initialised IDNet.
    pub fn new(config: &ModelConfig, device: &Device) -> Self {
        // The warp's channels, then delta.
        let field = BlendField::new(config, config.warp_outputs() + 1, device);
        let spec = field.spec;
        let code = if config.disentangle { 1 } else { 2 } * config.embeddings.dim;
        let hypernet = HyperNet::new(
            &config.hypernet,
            spec.groups(),
            code,
            spec.siren,
            spec.omega,
            device,
        );
        Self {
            hypernet,
            field,
            config: config.clone(),
        }
    }

    /// The mini-net parameters of each sample, from its code `[B, D]` (`[B, 2D]` when the
    /// fields are not disentangled).
    pub fn generate(&self, code: Tensor<2>) -> Vec<LayerParams> {
        self.hypernet.generate(code)
    }

    /// (p'', delta) at `p' [B, N, R, 3]` with the landmarks l' `[B, 5, 3]`.
    pub fn forward(
        &self,
        canonical: Jet<4>,
        landmarks: &Tensor<3>,
        params: &[LayerParams],
    ) -> (Jet<4>, Jet<4>) {
        let field = self.field.forward(canonical.clone(), landmarks, params);
        let n = self.config.warp_outputs();
        let delta = field.channels(n, 1);
        (warp(self.config.warp, canonical, field), delta)
    }
}
