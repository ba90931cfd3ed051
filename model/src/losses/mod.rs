//! The losses of the paper (Sec. 3.4, seven losses; nine terms as they are computed: the
//! eikonal loss in both spaces, and the code's neutral penalty), defined once for training and
//! fitting. [`TERM_TABLE`] declares each term once (its name, its weight's key and default
//! lambda, whether a fit weighs it, its plot colour); every list of terms and the weights
//! derive from it, and the tests walk it against each consumer.
//!
//! [`scan_terms`] gives every term per scan (`[B, 1]`, a mean over that scan's points, not yet
//! reduced over the batch, as Burn's `forward_no_reduction`), as [`ScanTerms`]; training
//! reduces them over the batch ([`ScanTerms::reduce`], [`loss_terms`]), fitting keeps them per
//! scan (each scan's loss is its own) and weighs the points whose targets a point cloud lacks
//! ([`TargetWeights`]). Means over points and scans, as in the authors' code (the paper writes
//! sums; a mean keeps the weights independent of the batch size). The embedding term is the
//! code's mean of squares.

use burn::tensor::Tensor;

/// Keeps norms differentiable at zero.
const NORM_EPS: f64 = 1e-12;

mod terms;
pub use terms::{
    FITTED_WEIGHT_KEY_COUNT, FITTED_WEIGHT_KEYS, LossWeights, TERM_COUNT, TERM_NAMES, TERM_TABLE,
    Term, TermSpec, WEIGHT_KEY_COUNT, WEIGHT_KEYS,
};

/// |v| over the last axis, `[.., 3]` to `[.., 1]`.
fn norm<const D: usize>(v: Tensor<D>) -> Tensor<D> {
    v.square().sum_dim(D - 1).add_scalar(NORM_EPS).sqrt()
}

/// Per scan, the mean of `v [B, N]` over its points, or with `w [B, N]` the weighted mean
/// `sum(v w) / max(sum w, 1)` (a scan without any weighted point contributes 0); `[B, 1]`.
fn point_mean(v: Tensor<2>, w: Option<&Tensor<2>>) -> Tensor<2> {
    match w {
        None => v.mean_dim(1),
        Some(w) => (v * w.clone()).sum_dim(1) / w.clone().sum_dim(1).clamp_min(1.0),
    }
}

/// `[B, N, 1]` to `[B, N]`.
fn squeeze(v: Tensor<3>) -> Tensor<2> {
    v.squeeze_dim(2)
}

/// |f(p) - s_gt| per scan; `pred, target [B, N]`.
pub fn sdf(pred: Tensor<2>, target: Tensor<2>, w: Option<&Tensor<2>>) -> Tensor<2> {
    point_mean((pred - target).abs(), w)
}

/// 1 - cos(grad f, n_gt) per scan; `grad, normals [B, N, 3]`.
pub fn normal(grad: Tensor<3>, normals: Tensor<3>, w: Option<&Tensor<2>>) -> Tensor<2> {
    let dot = (grad.clone() * normals.clone()).sum_dim(2);
    let cos = squeeze(dot / (norm(grad) * norm(normals)));
    point_mean(cos.neg().add_scalar(1.0), w)
}

/// | |grad| - 1 | per scan; `grad [B, N, 3]`. Used for grad_p f and for grad_p' T(I(p')).
pub fn eikonal(grad: Tensor<3>) -> Tensor<2> {
    squeeze(norm(grad)).sub_scalar(1.0).abs().mean_dim(1)
}

/// The codes' mean of squares per scan; `z_exp, z_id [B, D]`.
pub fn embedding(z_exp: Tensor<2>, z_id: Tensor<2>) -> Tensor<2> {
    z_exp.square().mean_dim(1) + z_id.square().mean_dim(1)
}

/// Mean L1 between landmarks `[B, 5, 3]`, per scan.
pub fn landmark_l1(pred: Tensor<3>, target: Tensor<3>) -> Tensor<2> {
    let [b, k, c] = pred.dims();
    (pred - target).abs().reshape([b, k * c]).mean_dim(1)
}

/// L1(eta, the scan's landmarks) + L1(eta', the person's neutral landmarks) per scan; the second
/// where the model has eta' and the neutral landmarks are known.
pub fn landmark_generation(
    eta: Tensor<3>,
    scan: Tensor<3>,
    eta_neutral: Option<Tensor<3>>,
    neutral: Option<Tensor<3>>,
) -> Tensor<2> {
    let generated = landmark_l1(eta, scan);
    match (eta_neutral, neutral) {
        (Some(eta_neutral), Some(neutral)) => generated + landmark_l1(eta_neutral, neutral),
        _ => generated,
    }
}

/// L1(E(l), neutral landmarks) + L1(I(E(l)), template landmarks) per scan, with E(l) and
/// I(E(l)) from `ImFace::warp_points` on the scan's landmarks; `template [B, 5, 3]`.
pub fn landmark_consistency(
    canonical: Tensor<3>,
    neutral: Tensor<3>,
    template: Tensor<3>,
    template_landmarks: Tensor<3>,
) -> Tensor<2> {
    landmark_l1(canonical, neutral) + landmark_l1(template, template_landmarks)
}

/// |delta| per scan; `delta [B, N]`.
pub fn residual(delta: Tensor<2>) -> Tensor<2> {
    delta.abs().mean_dim(1)
}

/// |p' - p|^2 per scan, 0 for the scans that are not neutral (`neutral [B]`).
pub fn neutral_deformation_per_scan(
    canonical: Tensor<3>,
    points: Tensor<3>,
    neutral: &[bool],
) -> Tensor<2> {
    let b = neutral.len();
    let flags: Vec<f32> = neutral.iter().map(|&x| f32::from(u8::from(x))).collect();
    let mask = Tensor::<2>::from_data(
        burn::tensor::TensorData::new(flags, [b, 1]),
        &points.device(),
    );
    squeeze((canonical - points).square().sum_dim(2)).mean_dim(1) * mask
}

/// mean |p' - p|^2 over the points of the neutral scans (`neutral [B]`); zero without any.
pub fn neutral_deformation(canonical: Tensor<3>, points: Tensor<3>, neutral: &[bool]) -> Tensor<1> {
    let count = neutral.iter().filter(|&&x| x).count();
    neutral_deformation_per_scan(canonical, points, neutral)
        .sum()
        .div_scalar(count.max(1) as f64)
}

/// The weights of targets a batch does not know everywhere, for fitting: a point cloud has no
/// SDF off its surface and no normals, a scan may lack landmarks. Training knows every target.
#[derive(Clone, Debug)]
pub struct TargetWeights {
    /// `[B, N]`: 1 where the point's SDF target is known.
    pub sdf: Tensor<2>,
    /// `[B, N]`: 1 where the point's normal is known.
    pub normal: Tensor<2>,
    /// `[B, 1]`: 1 where the scan's landmarks are known.
    pub landmarks: Tensor<2>,
}

impl TargetWeights {
    /// The scans `start..start + len`.
    pub fn scans(&self, start: usize, len: usize) -> TargetWeights {
        TargetWeights {
            sdf: self.sdf.clone().narrow(0, start, len),
            normal: self.normal.clone().narrow(0, start, len),
            landmarks: self.landmarks.clone().narrow(0, start, len),
        }
    }
}

/// Every term of a batch per scan (`[B, 1]` each); a term that was not computed (the landmark
/// consistency without neutral landmarks) is absent.
#[derive(Clone, Debug)]
pub struct ScanTerms {
    values: [Option<Tensor<2>>; TERM_COUNT],
}

impl ScanTerms {
    /// The per-scan values of `term`, `[B, 1]`.
    pub fn get(&self, term: Term) -> Option<&Tensor<2>> {
        self.values[term.index()].as_ref()
    }

    /// Replaces a term (fitting's Gaussian prior replaces the isotropic embedding term).
    pub fn set(&mut self, term: Term, value: Tensor<2>) {
        self.values[term.index()] = Some(value);
    }

    /// The computed terms, in order.
    pub fn iter(&self) -> impl Iterator<Item = (Term, &Tensor<2>)> {
        Term::ALL
            .into_iter()
            .filter_map(|t| self.get(t).map(|v| (t, v)))
    }

    /// sum_i lambda_i L_i per scan, `[B, 1]`.
    pub fn weighted(&self, w: &LossWeights) -> Tensor<2> {
        let mut terms = self.iter();
        let (t, v) = terms.next().expect("the SDF term is always computed");
        terms.fold(v.clone().mul_scalar(t.weight(w)), |acc, (t, v)| {
            acc + v.clone().mul_scalar(t.weight(w))
        })
    }

    /// The computed terms side by side, `[B, K]` in the order of [`ScanTerms::iter`], for one
    /// read to the host.
    pub fn stacked(&self) -> (Vec<Term>, Tensor<2>) {
        let (terms, values): (Vec<Term>, Vec<Tensor<2>>) =
            self.iter().map(|(t, v)| (t, v.clone())).unzip();
        (terms, Tensor::cat(values, 1))
    }

    /// The batch's terms: each the mean over its scans, except the neutral deformation, the
    /// mean over the neutral scans (`neutral [B]`); a term not computed is 0.
    pub fn reduce(&self, neutral: &[bool]) -> LossTerms {
        let count = neutral.iter().filter(|&&x| x).count();
        let sdf = self
            .get(Term::Sdf)
            .expect("the SDF term is always computed");
        let values = Term::ALL.map(|t| match (t, self.get(t)) {
            (Term::NeutralDeformation, Some(v)) => v.clone().sum().div_scalar(count.max(1) as f64),
            (_, Some(v)) => v.clone().mean(),
            (_, None) => sdf.clone().sum().mul_scalar(0.0),
        });
        LossTerms { values }
    }
}

/// The terms of one batch, each reduced to `[1]`.
#[derive(Clone, Debug)]
pub struct LossTerms {
    values: [Tensor<1>; TERM_COUNT],
}

impl LossTerms {
    /// The value of `term`, `[1]`.
    pub fn get(&self, term: Term) -> &Tensor<1> {
        &self.values[term.index()]
    }

    /// Every term, in order.
    pub fn iter(&self) -> impl Iterator<Item = (Term, &Tensor<1>)> {
        Term::ALL.into_iter().zip(&self.values)
    }

    /// sum_i lambda_i L_i.
    pub fn total(&self, w: &LossWeights) -> Tensor<1> {
        let mut terms = self.iter();
        let (t, v) = terms.next().expect("there are terms");
        terms.fold(v.clone().mul_scalar(t.weight(w)), |acc, (t, v)| {
            acc + v.clone().mul_scalar(t.weight(w))
        })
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
    /// The landmarks of each scan's person's neutral scan `[B, 5, 3]`; None where they are not
    /// known (fitting a new scan): the landmark terms then compare the generated landmarks with
    /// the scan's only, and the consistency term is not computed.
    pub neutral_landmarks: Option<Tensor<3>>,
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
            neutral_landmarks: self
                .neutral_landmarks
                .as_ref()
                .map(|t| t.clone().narrow(0, start, len)),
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
            neutral_landmarks: self.neutral_landmarks.map(|t| copy(t, device)),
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

/// Every term of a batch with codes `z_exp, z_id [B, D]`, per scan: one forward with Jacobian
/// and, where the neutral landmarks are known, one landmark warp. `weights` (fitting) weigh the
/// points and landmarks whose targets are known.
pub fn scan_terms(
    model: &crate::imface::ImFace,
    z_exp: Tensor<2>,
    z_id: Tensor<2>,
    batch: &Batch,
    weights: Option<&TargetWeights>,
) -> ScanTerms {
    let cond = model.condition(z_exp.clone(), z_id.clone(), &batch.neutral);
    let out = model.forward_conditioned(&cond, batch.points.clone());
    let consistency = batch.neutral_landmarks.as_ref().map(|neutral| {
        let (canonical, template) = model.warp_points(&cond, batch.landmarks.clone());
        let b = batch.neutral.len();
        let template_landmarks = model
            .template_landmarks
            .val()
            .unsqueeze_dim::<3>(0)
            .repeat_dim(0, b);
        landmark_consistency(canonical, neutral.clone(), template, template_landmarks)
    });
    let generation = landmark_generation(
        out.landmarks,
        batch.landmarks.clone(),
        out.landmarks_neutral,
        batch.neutral_landmarks.clone(),
    );
    let generation = match weights {
        Some(w) => generation * w.landmarks.clone(),
        None => generation,
    };
    // Each term's formula, by term: a term added to the table without one does not compile.
    let values = Term::ALL.map(|term| match term {
        Term::Sdf => Some(sdf(
            out.sdf.clone(),
            batch.sdf.clone(),
            weights.map(|w| &w.sdf),
        )),
        Term::Normal => Some(normal(
            out.grad_sdf.clone(),
            batch.normals.clone(),
            weights.map(|w| &w.normal),
        )),
        Term::Eikonal => Some(eikonal(out.grad_sdf.clone())),
        Term::EikonalCanonical => Some(eikonal(out.grad_canonical.clone())),
        Term::Embedding => Some(embedding(z_exp.clone(), z_id.clone())),
        Term::LandmarkGeneration => Some(generation.clone()),
        Term::LandmarkConsistency => consistency.clone(),
        Term::Residual => Some(residual(out.delta.clone())),
        Term::NeutralDeformation => Some(neutral_deformation_per_scan(
            out.canonical.clone(),
            batch.points.clone(),
            &batch.neutral,
        )),
    });
    ScanTerms { values }
}

/// Every loss term of a training batch with codes `z_exp, z_id [B, D]`, reduced over the
/// batch.
pub fn loss_terms(
    model: &crate::imface::ImFace,
    z_exp: Tensor<2>,
    z_id: Tensor<2>,
    batch: &Batch,
) -> LossTerms {
    scan_terms(model, z_exp, z_id, batch, None).reduce(&batch.neutral)
}
