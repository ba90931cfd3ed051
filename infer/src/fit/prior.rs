//! The codes' Gaussian prior on the autodiff device (`prior = "gaussian"`): each code's mean
//! and the matrix of its squared Mahalanobis term, for the embedding term and the fit's start.
use super::{CodePrior, FitConfig};
use crate::sample::{CodeGaussian, CodeSpace};
use crate::trained::TrainedModel;
use burn::tensor::{Device, Tensor, TensorData};
use imface_run::error::Result;

/// One code's Gaussian prior on the autodiff device: its mean `[1, d]` and `M` `[d, d]`.
#[derive(Clone)]
pub(super) struct GaussianTensors {
    /// The mean as numbers, for the fit's start.
    pub(super) mean_row: Vec<f32>,
    pub(super) mean: Tensor<2>,
    pub(super) precision: Tensor<2>,
}

impl GaussianTensors {
    pub(super) fn new(g: &CodeGaussian, shrinkage: f64, device: &Device) -> Self {
        let d = g.mean.len();
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        Self {
            mean_row: f32s(&g.mean),
            mean: Tensor::from_data(TensorData::new(f32s(&g.mean), [1, d]), device),
            precision: Tensor::from_data(
                TensorData::new(f32s(&g.precision(shrinkage)), [d, d]),
                device,
            ),
        }
    }

    /// `(z - mean)^T M (z - mean) / d` per row of `z` `[S, d]`, as `[S, 1]`.
    pub(super) fn term(&self, z: Tensor<2>) -> Tensor<2> {
        let v = z - self.mean.clone();
        (v.clone().matmul(self.precision.clone()) * v).mean_dim(1)
    }
}

/// The `codes` prior of both codes (`CodePrior::Codes`).
#[derive(Clone)]
pub(super) struct PriorTensors {
    pub(super) expression: GaussianTensors,
    pub(super) identity: GaussianTensors,
}

impl PriorTensors {
    pub(super) fn of(
        model: &TrainedModel,
        cfg: &FitConfig,
        device: &Device,
    ) -> Result<Option<Self>> {
        if cfg.prior == CodePrior::Isotropic {
            return Ok(None);
        }
        let space = CodeSpace::of(model)?;
        Ok(Some(Self {
            expression: GaussianTensors::new(&space.expression, cfg.prior_shrinkage, device),
            identity: GaussianTensors::new(&space.identity, cfg.prior_shrinkage, device),
        }))
    }
}
