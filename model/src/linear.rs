//! A linear layer with ordinary (not generated) weights, applied to plain tensors or to jets.

use crate::init::uniform;
use crate::jet::Jet;
use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor};

/// y = x W + b with W `[in, out]`.
#[derive(Module, Debug)]
pub struct Linear {
    /// W `[in, out]`.
    pub weight: Param<Tensor<2>>,
    /// b `[out]`.
    pub bias: Param<Tensor<1>>,
}

impl Linear {
    /// PyTorch's default: U(+-1/sqrt(fan_in)) for weight and bias.
    pub fn new(inputs: usize, outputs: usize, device: &Device) -> Self {
        let bound = 1.0 / (inputs as f64).sqrt();
        Self::from_tensors(
            uniform([inputs, outputs], bound, device),
            uniform([outputs], bound, device),
        )
    }

    /// A layer of these weights `[in, out]` and bias `[out]`.
    pub fn from_tensors(weight: Tensor<2>, bias: Tensor<1>) -> Self {
        Self {
            weight: Param::from_tensor(weight),
            bias: Param::from_tensor(bias),
        }
    }

    /// Input channels.
    pub fn inputs(&self) -> usize {
        self.weight.dims()[0]
    }

    /// Output channels.
    pub fn outputs(&self) -> usize {
        self.weight.dims()[1]
    }

    /// `[B, in]` to `[B, out]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        x.matmul(self.weight.val()) + self.bias.val().unsqueeze()
    }

    /// A jet `[B, R, N, in]` to `[B, R, N, out]`: one matmul for the value, one for the
    /// derivatives (as broadcast as they come); the bias goes to the value only.
    pub fn forward_jet(&self, x: Jet<4>) -> Jet<4> {
        let out = self.outputs();
        let apply = |t: Tensor<4>| {
            let [a, b, c, d] = t.dims();
            t.reshape([a * b * c, d])
                .matmul(self.weight.val())
                .reshape([a, b, c, out])
        };
        let value = apply(x.value) + self.bias.val().reshape([1, 1, 1, out]);
        Jet::new(value, x.derivatives.map(apply))
    }
}
