//! The losses of the paper (Sec. 3.4, seven losses; nine terms as they are computed: the
//! eikonal loss in both spaces, and the code's neutral penalty), defined once for training and
//! fitting. [`TERM_TABLE`] declares each term once (its name, its weight's key, whether a fit
//! weighs it, its plot colour); every list of terms elsewhere derives from it, and the tests
//! walk it against each consumer.
//!
//! [`scan_terms`] gives every term per scan (`[B, 1]`, a mean over that scan's points, not yet
//! reduced over the batch, as Burn's `forward_no_reduction`), as [`ScanTerms`]; training
//! reduces them over the batch ([`ScanTerms::reduce`], [`loss_terms`]), fitting keeps them per
//! scan (each scan's loss is its own) and weighs the points whose targets a point cloud lacks
//! ([`TargetWeights`]). Means over points and scans, as in the authors' code (the paper writes
//! sums; a mean keeps the weights independent of the batch size). The embedding term is the
//! code's mean of squares.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// Keeps norms differentiable at zero.
const NORM_EPS: f64 = 1e-12;

/// The lambdas of the paper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossWeights {
    /// The SDF term |f(p) - s_gt|.
    pub sdf: f64,
    /// The normal term 1 - cos(grad_p f, n_gt).
    pub normal: f64,
    /// Each of the two eikonal terms.
    pub eikonal: f64,
    /// The codes' mean of squares.
    pub embedding: f64,
    /// L1 of the generated landmarks against the scan's and the neutral ones.
    pub landmark_generation: f64,
    /// L1 of the warped landmarks against the neutral and template ones.
    pub landmark_consistency: f64,
    /// The SDF residual |delta|.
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

/// The loss terms, in the order they are logged, plotted and stacked.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Term {
    /// |f(p) - s_gt|.
    Sdf,
    /// 1 - cos(grad_p f, n_gt).
    Normal,
    /// | |grad_p f| - 1 |.
    Eikonal,
    /// | |grad_p' T(I(p'))| - 1 |: the template SDF's gradient in the canonical space.
    EikonalCanonical,
    /// The codes' mean of squares.
    Embedding,
    /// L1(eta, the scan's landmarks) + L1(eta', the person's neutral landmarks).
    LandmarkGeneration,
    /// L1(E(l), neutral landmarks) + L1(I(E(l)), template landmarks).
    LandmarkConsistency,
    /// |delta|.
    Residual,
    /// |E(p) - p|^2 on neutral scans.
    NeutralDeformation,
}

/// The number of terms.
pub const TERM_COUNT: usize = 9;

/// What there is to know about a loss term besides its formula.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TermSpec {
    /// The term.
    pub term: Term,
    /// Its name: in `metrics.jsonl`, `fit.json` and the loss plot.
    pub name: &'static str,
    /// The key of its weight, in a train config's `[losses]` (a field of [`LossWeights`]) and,
    /// for the terms a fit weighs, in a fit config's `[weights]`; the two eikonal terms share
    /// one.
    pub weight_key: &'static str,
    /// Whether a fit weighs it (the others concern the network, not the codes: a fit leaves
    /// them out).
    pub fitted: bool,
    /// Its colour in the loss plot (after the total's black; the tab10 palette).
    pub colour: [u8; 3],
}

/// Every term, once, in the order they are logged, plotted and stacked ([`Term::index`]).
pub const TERM_TABLE: [TermSpec; TERM_COUNT] = [
    TermSpec {
        term: Term::Sdf,
        name: "sdf",
        weight_key: "sdf",
        fitted: true,
        colour: [31, 119, 180],
    },
    TermSpec {
        term: Term::Normal,
        name: "normal",
        weight_key: "normal",
        fitted: true,
        colour: [255, 127, 14],
    },
    TermSpec {
        term: Term::Eikonal,
        name: "eikonal",
        weight_key: "eikonal",
        fitted: true,
        colour: [44, 160, 44],
    },
    TermSpec {
        term: Term::EikonalCanonical,
        name: "eikonal_canonical",
        weight_key: "eikonal",
        fitted: true,
        colour: [214, 39, 40],
    },
    TermSpec {
        term: Term::Embedding,
        name: "embedding",
        weight_key: "embedding",
        fitted: true,
        colour: [148, 103, 189],
    },
    TermSpec {
        term: Term::LandmarkGeneration,
        name: "landmark_generation",
        weight_key: "landmark_generation",
        fitted: true,
        colour: [140, 86, 75],
    },
    TermSpec {
        term: Term::LandmarkConsistency,
        name: "landmark_consistency",
        weight_key: "landmark_consistency",
        fitted: false,
        colour: [227, 119, 194],
    },
    TermSpec {
        term: Term::Residual,
        name: "residual",
        weight_key: "residual",
        fitted: true,
        colour: [127, 127, 127],
    },
    TermSpec {
        term: Term::NeutralDeformation,
        name: "neutral_deformation",
        weight_key: "neutral_deformation",
        fitted: false,
        colour: [188, 189, 34],
    },
];

/// The terms' names, in the order of [`Term::ALL`] (the keys of `metrics.jsonl`).
pub const TERM_NAMES: [&str; TERM_COUNT] = {
    let mut names = [""; TERM_COUNT];
    let mut i = 0;
    while i < TERM_COUNT {
        names[i] = TERM_TABLE[i].name;
        i += 1;
    }
    names
};

/// The weight keys, each once, in the table's order.
pub fn weight_keys() -> Vec<&'static str> {
    let mut keys: Vec<&'static str> = vec![];
    for spec in &TERM_TABLE {
        if !keys.contains(&spec.weight_key) {
            keys.push(spec.weight_key);
        }
    }
    keys
}

impl Term {
    /// Every term, in order.
    pub const ALL: [Term; TERM_COUNT] = {
        let mut all = [Term::Sdf; TERM_COUNT];
        let mut i = 0;
        while i < TERM_COUNT {
            all[i] = TERM_TABLE[i].term;
            i += 1;
        }
        all
    };

    /// Its position in [`Term::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Its entry of [`TERM_TABLE`].
    pub fn spec(self) -> &'static TermSpec {
        &TERM_TABLE[self.index()]
    }

    /// Its name (snake case, as in `metrics.jsonl`).
    pub fn name(self) -> &'static str {
        self.spec().name
    }

    /// Its lambda in `w` (both eikonal terms share one).
    pub fn weight(self, w: &LossWeights) -> f64 {
        w.get(self.spec().weight_key)
            .expect("every term's weight key is a field of LossWeights")
    }
}

impl LossWeights {
    /// The weight of key `key` (a [`TermSpec::weight_key`]); `None` for a key it has not.
    pub fn get(&self, key: &str) -> Option<f64> {
        Some(match key {
            "sdf" => self.sdf,
            "normal" => self.normal,
            "eikonal" => self.eikonal,
            "embedding" => self.embedding,
            "landmark_generation" => self.landmark_generation,
            "landmark_consistency" => self.landmark_consistency,
            "residual" => self.residual,
            "neutral_deformation" => self.neutral_deformation,
            _ => return None,
        })
    }

    /// Sets the weight of key `key`; `false` for a key it has not.
    pub fn set(&mut self, key: &str, value: f64) -> bool {
        let field = match key {
            "sdf" => &mut self.sdf,
            "normal" => &mut self.normal,
            "eikonal" => &mut self.eikonal,
            "embedding" => &mut self.embedding,
            "landmark_generation" => &mut self.landmark_generation,
            "landmark_consistency" => &mut self.landmark_consistency,
            "residual" => &mut self.residual,
            "neutral_deformation" => &mut self.neutral_deformation,
            _ => return false,
        };
        *field = value;
        true
    }

    /// Every weight by its key, in the table's order.
    pub fn by_key(&self) -> Vec<(&'static str, f64)> {
        weight_keys()
            .into_iter()
            .map(|k| (k, self.get(k).expect("a field per weight key")))
            .collect()
    }
}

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
    model: &crate::ImFace,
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
    ScanTerms {
        values: [
            Some(sdf(out.sdf, batch.sdf.clone(), weights.map(|w| &w.sdf))),
            Some(normal(
                out.grad_sdf.clone(),
                batch.normals.clone(),
                weights.map(|w| &w.normal),
            )),
            Some(eikonal(out.grad_sdf)),
            Some(eikonal(out.grad_canonical)),
            Some(embedding(z_exp, z_id)),
            Some(generation),
            consistency,
            Some(residual(out.delta)),
            Some(neutral_deformation_per_scan(
                out.canonical,
                batch.points.clone(),
                &batch.neutral,
            )),
        ],
    }
}

/// All seven loss terms of a training batch with codes `z_exp, z_id [B, D]`, reduced over the
/// batch.
pub fn loss_terms(
    model: &crate::ImFace,
    z_exp: Tensor<2>,
    z_id: Tensor<2>,
    batch: &Batch,
) -> LossTerms {
    scan_terms(model, z_exp, z_id, batch, None).reduce(&batch.neutral)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_term_table_is_in_term_order_and_each_entry_its_own() {
        for (i, spec) in TERM_TABLE.iter().enumerate() {
            assert_eq!(spec.term.index(), i, "{} out of order", spec.name);
            assert_eq!(Term::ALL[i], spec.term);
            assert_eq!(TERM_NAMES[i], spec.name);
        }
        let mut names = TERM_NAMES.to_vec();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), TERM_COUNT, "a name per term");
        let mut colours: Vec<[u8; 3]> = TERM_TABLE.iter().map(|s| s.colour).collect();
        colours.push([0, 0, 0]); // the total's
        colours.sort();
        colours.dedup();
        assert_eq!(
            colours.len(),
            TERM_COUNT + 1,
            "a colour per term, none the total's"
        );
    }

    #[test]
    fn every_weight_key_is_a_field_of_the_weights_and_every_field_a_key() {
        let fields = serde_json::to_value(LossWeights::default()).unwrap();
        let mut fields: Vec<String> = fields.as_object().unwrap().keys().cloned().collect();
        let mut keys: Vec<String> = weight_keys().iter().map(|k| k.to_string()).collect();
        fields.sort();
        keys.sort();
        assert_eq!(fields, keys);
        // get and set reach the field of each key, and no other.
        for (n, key) in weight_keys().into_iter().enumerate() {
            let mut w = LossWeights::default();
            assert!(w.set(key, 1000.0 + n as f64));
            for (other, v) in w.by_key() {
                let default = LossWeights::default().get(other).unwrap();
                let expected = if other == key {
                    1000.0 + n as f64
                } else {
                    default
                };
                assert_eq!(v, expected, "{key} set, {other} read");
            }
            let json = serde_json::to_value(&w).unwrap();
            assert_eq!(json[key], 1000.0 + n as f64, "{key} is not its field");
        }
        assert!(!LossWeights::default().set("landmark", 1.0));
        assert_eq!(LossWeights::default().get("landmark"), None);
        // Each term's lambda is its key's weight: both eikonal terms share one.
        let w = LossWeights {
            eikonal: 7.0,
            ..LossWeights::default()
        };
        assert_eq!(Term::Eikonal.weight(&w), 7.0);
        assert_eq!(Term::EikonalCanonical.weight(&w), 7.0);
    }
}
