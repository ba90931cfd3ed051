//! The seven training losses of the paper (Sec. 3.4), as functions of the forward outputs.
//!
//! Means over points and scans, as in the authors' code (the paper writes sums; a mean keeps
//! the weights independent of the batch size). The embedding term is the code's mean of squares.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// Keeps norms differentiable at zero.
const NORM_EPS: f64 = 1e-12;

/// The lambdas of the paper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossWeights {
    pub sdf: f64,
    pub normal: f64,
    /// Each of the two eikonal terms.
    pub eikonal: f64,
    pub embedding: f64,
    pub landmark_generation: f64,
    pub landmark_consistency: f64,
    pub residual: f64,
    /// The code's neutral penalty: mean |E(p) - p|^2 over neutral scans (0: off; the code
    /// uses 1e4 with `neutral = "penalty"`; with the bypass the term is exactly zero).
    pub neutral_deformation: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            sdf: 3e3,
            normal: 1e2,
            eikonal: 5e1,
            embedding: 1e6,
            landmark_generation: 1e2,
            landmark_consistency: 1e2,
            residual: 1e2,
            neutral_deformation: 0.0,
        }
    }
}

/// |v| over the last axis, `[.., 3]` to `[.., 1]`.
fn norm<const D: usize>(v: Tensor<D>) -> Tensor<D> {
    v.square().sum_dim(D - 1).add_scalar(NORM_EPS).sqrt()
}

/// mean |f(p) - s_gt|; `[B, N]`.
pub fn sdf(pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    (pred - target).abs().mean()
}

/// mean (1 - cos(grad f, n_gt)); `[B, N, 3]`.
pub fn normal(grad: Tensor<3>, normals: Tensor<3>) -> Tensor<1> {
    let dot = (grad.clone() * normals.clone()).sum_dim(2);
    let cos = dot / (norm(grad) * norm(normals));
    cos.neg().add_scalar(1.0).mean()
}

/// mean | |grad| - 1 |; `[B, N, 3]`. Used for grad_p f and for grad_p' T(I(p')).
pub fn eikonal(grad: Tensor<3>) -> Tensor<1> {
    norm(grad).sub_scalar(1.0).abs().mean()
}

/// mean of squares of the codes `[B, D]`.
pub fn embedding(z_exp: Tensor<2>, z_id: Tensor<2>) -> Tensor<1> {
    z_exp.square().mean() + z_id.square().mean()
}

/// mean L1 between landmarks `[B, 5, 3]`.
pub fn landmark_l1(pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    (pred - target).abs().mean()
}

/// L1(eta, the scan's landmarks) + L1(eta', the person's neutral landmarks).
pub fn landmark_generation(
    eta: Tensor<3>,
    scan: Tensor<3>,
    eta_neutral: Option<Tensor<3>>,
    neutral: Tensor<3>,
) -> Tensor<1> {
    let generated = landmark_l1(eta, scan);
    match eta_neutral {
        Some(eta_neutral) => generated + landmark_l1(eta_neutral, neutral),
        None => generated,
    }
}

/// L1(E(l), neutral landmarks) + L1(I(E(l)), template landmarks), with E(l) and I(E(l)) from
/// `ImFace::warp_points` on the scan's landmarks; `template [B, 5, 3]`.
pub fn landmark_consistency(
    canonical: Tensor<3>,
    neutral: Tensor<3>,
    template: Tensor<3>,
    template_landmarks: Tensor<3>,
) -> Tensor<1> {
    landmark_l1(canonical, neutral) + landmark_l1(template, template_landmarks)
}

/// mean |delta|; `[B, N]`.
pub fn residual(delta: Tensor<2>) -> Tensor<1> {
    delta.abs().mean()
}

/// mean |p' - p|^2 over the points of the neutral scans (`neutral [B]`); zero without any.
pub fn neutral_deformation(canonical: Tensor<3>, points: Tensor<3>, neutral: &[bool]) -> Tensor<1> {
    let [b, n, _] = points.dims();
    let count = neutral.iter().filter(|&&x| x).count();
    let flags: Vec<f32> = neutral.iter().map(|&x| f32::from(u8::from(x))).collect();
    let mask = Tensor::<2>::from_data(
        burn::tensor::TensorData::new(flags, [b, 1]),
        &points.device(),
    );
    let squared: Tensor<2> = (canonical - points).square().sum_dim(2).squeeze_dim(2);
    (squared * mask).sum().div_scalar((count * n).max(1) as f64)
}

/// The weighted terms of one batch.
#[derive(Clone, Debug)]
pub struct LossTerms {
    pub sdf: Tensor<1>,
    pub normal: Tensor<1>,
    pub eikonal: Tensor<1>,
    pub eikonal_canonical: Tensor<1>,
    pub embedding: Tensor<1>,
    pub landmark_generation: Tensor<1>,
    pub landmark_consistency: Tensor<1>,
    pub residual: Tensor<1>,
    pub neutral_deformation: Tensor<1>,
}

impl LossTerms {
    /// sum_i lambda_i L_i.
    pub fn total(&self, w: &LossWeights) -> Tensor<1> {
        self.sdf.clone().mul_scalar(w.sdf)
            + self.normal.clone().mul_scalar(w.normal)
            + (self.eikonal.clone() + self.eikonal_canonical.clone()).mul_scalar(w.eikonal)
            + self.embedding.clone().mul_scalar(w.embedding)
            + self
                .landmark_generation
                .clone()
                .mul_scalar(w.landmark_generation)
            + self
                .landmark_consistency
                .clone()
                .mul_scalar(w.landmark_consistency)
            + self.residual.clone().mul_scalar(w.residual)
            + self
                .neutral_deformation
                .clone()
                .mul_scalar(w.neutral_deformation)
    }
}

/// One batch of B scans: N sampled points with their targets, and the scans' landmarks.
#[derive(Clone, Debug)]
pub struct Batch {
    /// `[B, N, 3]`.
    pub points: Tensor<3>,
    /// Ground-truth SDF `[B, N]` (0 on the surface).
    pub sdf: Tensor<2>,
    /// Ground-truth normals / gradient directions `[B, N, 3]`.
    pub normals: Tensor<3>,
    /// The scans' landmarks `[B, 5, 3]`.
    pub landmarks: Tensor<3>,
    /// The landmarks of each scan's person's neutral scan `[B, 5, 3]`.
    pub neutral_landmarks: Tensor<3>,
    /// Neutral scans (E(p) = p).
    pub neutral: Vec<bool>,
}

impl Batch {
    /// The scans `start..start + len`.
    pub fn scans(&self, start: usize, len: usize) -> Batch {
        Batch {
            points: self.points.clone().narrow(0, start, len),
            sdf: self.sdf.clone().narrow(0, start, len),
            normals: self.normals.clone().narrow(0, start, len),
            landmarks: self.landmarks.clone().narrow(0, start, len),
            neutral_landmarks: self.neutral_landmarks.clone().narrow(0, start, len),
            neutral: self.neutral[start..start + len].to_vec(),
        }
    }

    /// The batch on `device` (copied through host memory when it is another one, possibly of
    /// another backend).
    pub fn to_device(self, device: &burn::tensor::Device) -> Batch {
        if self.points.device() == *device {
            return self;
        }
        fn copy<const D: usize>(t: Tensor<D>, device: &burn::tensor::Device) -> Tensor<D> {
            Tensor::from_data(t.into_data(), device)
        }
        Batch {
            points: copy(self.points, device),
            sdf: copy(self.sdf, device),
            normals: copy(self.normals, device),
            landmarks: copy(self.landmarks, device),
            neutral_landmarks: copy(self.neutral_landmarks, device),
            neutral: self.neutral,
        }
    }

    /// Up to `parts` batches of (nearly) equal numbers of scans, with the index of their
    /// first scan.
    pub fn split(&self, parts: usize) -> Vec<(usize, Batch)> {
        let b = self.neutral.len();
        let parts = parts.clamp(1, b.max(1));
        let mut start = 0;
        (0..parts)
            .map(|i| {
                let len = b / parts + usize::from(i < b % parts);
                let part = (start, self.scans(start, len));
                start += len;
                part
            })
            .collect()
    }
}

/// All seven loss terms of a batch with codes `z_exp, z_id [B, D]`: one forward with Jacobian
/// and one landmark warp.
pub fn loss_terms(
    model: &crate::ImFace,
    z_exp: Tensor<2>,
    z_id: Tensor<2>,
    batch: &Batch,
) -> LossTerms {
    let cond = model.condition(z_exp.clone(), z_id.clone(), &batch.neutral);
    let out = model.forward_conditioned(&cond, batch.points.clone());
    let (canonical, template) = model.warp_points(&cond, batch.landmarks.clone());
    let b = batch.neutral.len();
    let template_landmarks = model
        .template_landmarks
        .val()
        .unsqueeze_dim::<3>(0)
        .repeat_dim(0, b);
    LossTerms {
        sdf: sdf(out.sdf, batch.sdf.clone()),
        normal: normal(out.grad_sdf.clone(), batch.normals.clone()),
        eikonal: eikonal(out.grad_sdf),
        eikonal_canonical: eikonal(out.grad_canonical),
        embedding: embedding(z_exp, z_id),
        landmark_generation: landmark_generation(
            out.landmarks,
            batch.landmarks.clone(),
            out.landmarks_neutral,
            batch.neutral_landmarks.clone(),
        ),
        landmark_consistency: landmark_consistency(
            canonical,
            batch.neutral_landmarks.clone(),
            template,
            template_landmarks,
        ),
        residual: residual(out.delta),
        neutral_deformation: neutral_deformation(
            out.canonical,
            batch.points.clone(),
            &batch.neutral,
        ),
    }
}
