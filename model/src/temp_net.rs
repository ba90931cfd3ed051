//! TempNet T: the SDF of the template face, s0 = T(p''; l''), with ordinary weights and the
//! fixed template landmarks l''.

use crate::blend_field::BlendField;
use crate::config::ModelConfig;
use crate::init::{siren_bound, uniform};
use crate::jet::Jet;
use crate::siren::LayerParams;
use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};

/// One layer of the G template mini-nets: `[1, G, in, out]`, broadcast over the samples.
#[derive(Module, Debug)]
pub struct TempLayer {
    /// `[1, G, in, out]`.
    pub weight: Param<Tensor<4>>,
    /// `[1, G, 1, out]`.
    pub bias: Param<Tensor<4>>,
}

/// TempNet: the template mini-nets' ordinary weights, their blend field and the base sphere.
#[derive(Module, Debug)]
pub struct TempNet {
    /// The layers of the G template mini-nets, first to last.
    pub layers: Vec<TempLayer>,
    /// The blend field of the template SDF (one output).
    pub field: BlendField,
    /// (cx, cy, cz, r) of the template's base sphere (`ModelConfig::template_sphere`): fixed,
    /// fitted to the training surfaces (`ImFace::set_template_sphere`).
    pub sphere: Option<Param<Tensor<1>>>,
}

/// A sphere through the default template landmarks' eye corners and nose tip (centre on the
/// z axis): the base before a training set gives a fitted one.
pub const DEFAULT_SPHERE: [f64; 4] = [0.0, 0.0, -0.239, 0.639];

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
        let sphere = config
            .template_sphere
            .then(|| sphere_param(DEFAULT_SPHERE, device));
        Self {
            layers,
            field,
            sphere,
        }
    }

    /// Replaces the base sphere (no effect without `template_sphere`).
    pub fn set_sphere(mut self, sphere: [f64; 4]) -> Self {
        if let Some(old) = &self.sphere {
            self.sphere = Some(sphere_param(sphere, &old.device()));
        }
        self
    }

    /// The mini-nets' weights as the blend field takes them (ordinary, broadcast over samples).
    pub fn layer_params(&self) -> Vec<LayerParams> {
        self.layers
            .iter()
            .map(|l| LayerParams {
                weight: l.weight.val(),
                bias: l.bias.val(),
            })
            .collect()
    }

    /// s0 `[B, N, R, 1]` at `p'' [B, N, R, 3]`; `landmarks`: l'' broadcast to `[B, 5, 3]`.
    pub fn forward(&self, template: Jet<4>, landmarks: &Tensor<3>) -> Jet<4> {
        let params = self.layer_params();
        let field = self.field.forward(template.clone(), landmarks, &params);
        match &self.sphere {
            Some(sphere) => field + sphere_sdf(template, sphere.val()),
            None => field,
        }
    }
}

fn sphere_param(sphere: [f64; 4], device: &Device) -> Param<Tensor<1>> {
    let t = Tensor::<1>::from_data(TensorData::new(sphere.to_vec(), [4]), device);
    Param::from_tensor(t).set_require_grad(false)
}

/// |p - c| - r as a jet, at points `[.., 3]`, to `[.., 1]`.
fn sphere_sdf(points: Jet<4>, sphere: Tensor<1>) -> Jet<4> {
    let centre = sphere.clone().narrow(0, 0, 3).reshape([1, 1, 1, 3]);
    let radius = sphere.narrow(0, 3, 1).reshape([1, 1, 1, 1]);
    let d = points - Jet::constant(centre);
    let distance = d.clone().dot(d).map(|u| {
        let root = u.add_scalar(1e-12).sqrt();
        (root.clone(), root.recip().mul_scalar(0.5))
    });
    distance - Jet::constant(radius)
}
