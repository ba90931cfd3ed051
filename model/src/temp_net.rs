//! TempNet T: the SDF of the template face, s0 = T(p''; l''), with ordinary weights and the
//! fixed template landmarks l''.

use crate::blend_field::BlendField;
use crate::config::ModelConfig;
use crate::init::{siren_bound, uniform};
use crate::jet::Jet;
use crate::siren::LayerParams;
use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor};

/// One layer of the G template mini-nets: `[1, G, in, out]`, broadcast over the samples.
#[derive(Module, Debug)]
pub struct TempLayer {
    pub weight: Param<Tensor<4>>,
    pub bias: Param<Tensor<4>>,
}

#[derive(Module, Debug)]
pub struct TempNet {
    pub layers: Vec<TempLayer>,
    pub field: BlendField,
}

impl TempNet {
    /// SIREN initialisation, last layer zero (as in the authors' code): the template starts as
    /// the zero level set everywhere and the other terms shape it.
    pub fn new(config: &ModelConfig, device: &Device) -> Self {
        let field = BlendField::new(config, 1, device);
        let spec = field.spec;
        let g = spec.groups();
        let shapes = spec.siren.layers();
        let last = shapes.len() - 1;
        let layers = shapes
            .iter()
            .enumerate()
            .map(|(i, &(fan_in, out))| {
                let (weight, bias) = if i == last {
                    (
                        Tensor::zeros([1, g, fan_in, out], device),
                        Tensor::zeros([1, g, 1, out], device),
                    )
                } else {
                    (
                        uniform(
                            [1, g, fan_in, out],
                            siren_bound(i, fan_in, spec.omega),
                            device,
                        ),
                        uniform([1, g, 1, out], 1.0 / fan_in as f64, device),
                    )
                };
                TempLayer {
                    weight: Param::from_tensor(weight),
                    bias: Param::from_tensor(bias),
                }
            })
            .collect();
        Self { layers, field }
    }

    /// s0 `[B, N, R, 1]` at `p'' [B, N, R, 3]`; `landmarks`: l'' broadcast to `[B, 5, 3]`.
    pub fn forward(&self, template: Jet<4>, landmarks: &Tensor<3>) -> Jet<4> {
        let params: Vec<LayerParams> = self
            .layers
            .iter()
            .map(|l| LayerParams {
                weight: l.weight.val(),
                bias: l.bias.val(),
            })
            .collect();
        self.field.forward(template, landmarks, &params)
    }
}
