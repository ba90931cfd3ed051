//! A linear layer with ordinary (not generated) weights, applied to plain tensors or to jets.

use crate::init::uniform;
use crate::jet::Jet;
use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor};

/// y = x W + b with W `[in, out]`.
#[derive(Module, Debug)]
pub struct Linear {
    pub weight: Param<Tensor<2>>,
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

    pub fn from_tensors(weight: Tensor<2>, bias: Tensor<1>) -> Self {
        Self {
            weight: Param::from_tensor(weight),
            bias: Param::from_tensor(bias),
        }
    }

    pub fn inputs(&self) -> usize {
        self.weight.dims()[0]
    }

    pub fn outputs(&self) -> usize {
        self.weight.dims()[1]
    }

    /// `[B, in]` to `[B, out]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        x.matmul(self.weight.val()) + self.bias.val().unsqueeze()
    }

    /// A jet `[B, N, R, in]` to `[B, N, R, out]`: one matmul over all B N R rows (the value
    /// and its derivatives alike); the bias is added to the value row only.
    pub fn forward_jet(&self, x: Jet<4>) -> Jet<4> {
        let [b, n, r, c] = x.dims();
        let out = self.outputs();
        let y = x
            .tensor
            .reshape([b * n * r, c])
            .matmul(self.weight.val())
            .reshape([b, n, r, out]);
        let bias = Jet::constant(self.bias.val().reshape([1, 1, 1, out]), r);
        Jet::new(y + bias.tensor)
    }
}
