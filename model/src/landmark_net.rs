//! Landmark-Nets: the five landmarks of a face from its codes, eta(z_exp, z_id) for the observed
//! scan and eta'(z_id) for the person's neutral face. They place the local fields.

use crate::config::{LANDMARKS, LandmarkNetConfig};
use crate::linear::Linear;
use burn::module::Module;
use burn::tensor::{Device, Tensor, activation::leaky_relu};

/// Linear(in, H)-LeakyReLU-Linear(H, H)-LeakyReLU-Linear(H, 15).
#[derive(Module, Debug)]
pub struct LandmarkNet {
    /// The three linear layers.
    pub linears: Vec<Linear>,
    /// Negative slope of the LeakyReLUs.
    #[module(skip)]
    pub leaky_slope: f64,
    /// Outputs are offsets from the template landmarks (`LandmarkNetConfig::around_template`).
    #[module(skip)]
    pub around_template: bool,
}

impl LandmarkNet {
    /// A freshly initialised landmark net on codes of `inputs` channels.
    pub fn new(config: &LandmarkNetConfig, inputs: usize, device: &Device) -> Self {
        let h = config.width;
        let sizes = [(inputs, h), (h, h), (h, 3 * LANDMARKS)];
        Self {
            linears: sizes
                .iter()
                .map(|&(i, o)| Linear::new(i, o, device))
                .collect(),
            leaky_slope: config.leaky_slope,
            around_template: config.around_template,
        }
    }

    /// `code [B, in]` to landmarks `[B, 5, 3]`; `template [B, 5, 3]` is l'', the origin of the
    /// outputs when they are offsets.
    pub fn forward(&self, code: Tensor<2>, template: &Tensor<3>) -> Tensor<3> {
        let b = code.dims()[0];
        let last = self.linears.len() - 1;
        let mut x = code;
        for (i, linear) in self.linears.iter().enumerate() {
            x = linear.forward(x);
            if i < last {
                x = leaky_relu(x, self.leaky_slope);
            }
        }
        let x = x.reshape([b, LANDMARKS, 3]);
        if self.around_template {
            x + template.clone()
        } else {
            x
        }
    }

    /// Parameter count of a landmark net on codes of `inputs` channels.
    pub fn parameters(config: &LandmarkNetConfig, inputs: usize) -> usize {
        let h = config.width;
        (inputs * h + h) + (h * h + h) + (h * 3 * LANDMARKS + 3 * LANDMARKS)
    }
}
