//! ExpNet E: warps an observed point p to the canonical (neutral) face of its person,
//! p' = E(p; z_exp, l), with mini-net weights generated from z_exp.

use crate::blend_field::BlendField;
use crate::config::ModelConfig;
use crate::hypernet::HyperNet;
use crate::jet::Jet;
use crate::se3::warp;
use crate::siren::LayerParams;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// ExpNet: a hypernet on z_exp and the blend field whose mini-nets it parameterises.
#[derive(Module, Debug)]
pub struct ExpNet {
    /// Generates the mini-net parameters from z_exp.
    pub hypernet: HyperNet,
    /// The blend field of the deformation (warp outputs).
    pub field: BlendField,
    /// The model's config (for the warp kind).
    #[module(skip)]
    pub config: ModelConfig,
}

impl ExpNet {
    /// A freshly initialised ExpNet.
    pub fn new(config: &ModelConfig, device: &Device) -> Self {
        let field = BlendField::new(config, config.warp_outputs(), device);
        let spec = field.spec;
        let hypernet = HyperNet::new(
            &config.hypernet,
            spec.groups(),
            config.embeddings.dim,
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

    /// The mini-net parameters of each sample, from `z_exp [B, D]`.
    pub fn generate(&self, z_exp: Tensor<2>) -> Vec<LayerParams> {
        self.hypernet.generate(z_exp)
    }

    /// p' at `p [B, N, R, 3]` with the landmarks l = eta(z_exp, z_id) `[B, 5, 3]`.
    pub fn forward(&self, p: Jet<4>, landmarks: &Tensor<3>, params: &[LayerParams]) -> Jet<4> {
        let field = self.field.forward(p.clone(), landmarks, params);
        warp(self.config.warp, p, field)
    }
}
