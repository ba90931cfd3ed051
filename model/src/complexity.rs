//! Parameter counts per part and arithmetic per point: what `imface model-info` reports.

use crate::blend_field::{BlendField, BlendSpec};
use crate::config::ModelConfig;
use crate::embeddings::Embeddings;
use crate::fusion::Fusion;
use crate::imface::ImFace;
use burn::module::Module;
use serde::Serialize;

/// Parameters of a model and its code tables, by part.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ParameterCounts {
    /// The hypernets of ExpNet and IDNet.
    pub hypernets: usize,
    /// TempNet's mini-nets (the only mini-nets with ordinary weights).
    pub mininets: usize,
    /// The Fusion Networks of the three blocks.
    pub fusion: usize,
    /// eta and eta'.
    pub landmark_nets: usize,
    /// z_id and z_exp tables.
    pub embeddings: usize,
    /// The template landmarks l'' (fixed, not trained).
    pub fixed: usize,
    /// Everything above.
    pub total: usize,
    /// Mini-net parameters the hypernets generate for one sample (ExpNet + IDNet).
    pub generated_per_sample: usize,
}

impl ParameterCounts {
    /// The counts of `model` with the code tables `codes`.
    pub fn of(model: &ImFace, codes: &Embeddings) -> Self {
        let fusion_of = |f: &BlendField| f.fusion.as_ref().map_or(0, |f| f.num_params());
        let exp = model.exp_net.as_ref();
        let hypernets =
            exp.map_or(0, |e| e.hypernet.num_params()) + model.id_net.hypernet.num_params();
        let mininets = model.temp_net.layers.iter().map(|l| l.num_params()).sum();
        let fusion = exp.map_or(0, |e| fusion_of(&e.field))
            + fusion_of(&model.id_net.field)
            + fusion_of(&model.temp_net.field);
        let landmark_nets = model.landmark_net.num_params()
            + model
                .neutral_landmark_net
                .as_ref()
                .map_or(0, |n| n.num_params());
        let embeddings = codes.num_params();
        let fixed = model.template_landmarks.num_params();
        let generated_per_sample = exp.map_or(0, |e| e.field.spec.mininet_parameters())
            + model.id_net.field.spec.mininet_parameters();
        Self {
            hypernets,
            mininets,
            fusion,
            landmark_nets,
            embeddings,
            fixed,
            total: hypernets + mininets + fusion + landmark_nets + embeddings + fixed,
            generated_per_sample,
        }
    }
}

/// Arithmetic of one SDF evaluation (no Jacobian) per point.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct PointCost {
    /// 2 x multiply-adds of all linear layers (mini-nets and fusion networks).
    pub flops: usize,
    /// Sine and cosine evaluations (SIREN activations and positional encodings).
    pub sines: usize,
}

impl PointCost {
    /// The cost per point of the model `config` describes.
    pub fn of(config: &ModelConfig) -> Self {
        let mut blocks = vec![
            BlendSpec::new(config, config.warp_outputs() + 1),
            BlendSpec::new(config, 1),
        ];
        if config.disentangle {
            blocks.push(BlendSpec::new(config, config.warp_outputs()));
        }
        let (mut macs, mut sines) = (0, 0);
        for spec in blocks {
            let (m, s) = spec.mininet_cost();
            macs += m;
            sines += s;
            if config.blend {
                macs += Fusion::multiply_adds(&config.fusion);
            }
        }
        Self {
            flops: 2 * macs,
            sines,
        }
    }
}
