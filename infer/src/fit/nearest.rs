//! The `init = "nearest"` start of a fit: the training face whose surface passes closest to
//! the scan's points, instead of codes drawn around zero (the mean face).
//!
//! Two rounds, each one batched forward pass of the frozen network (no gradient): every
//! training identity at rest (its neutral scan's codes, else its first scan's), scored by the
//! mean |f(p)| over surface points of the scan; then the winner's identity code with the
//! expression code of each of its training scans. Scoring all identity x expression pairs
//! would cost a hundred times more for a start that Adam refines anyway.
use crate::codes::FaceCodes;
use crate::fit::targets::FitTarget;
use crate::trained::{TrainedModel, to_vec};
use burn::tensor::{Tensor, TensorData};
use imface_data::scan_id::ScanId;
use imface_data::seed::mix;
use imface_run::error::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Surface points a candidate is scored on: enough to rank faces a millimetre apart, few
/// enough that a hundred candidates cost less than one fitting step.
pub const SCORE_POINTS: usize = 256;

/// A model's training codes, grouped by identity in `codes.json` order.
pub struct Candidates {
    by_identity: Vec<Vec<FaceCodes>>,
    /// Candidates scored in one forward pass.
    batch: usize,
}

impl Candidates {
    /// Every training scan's codes of `model`.
    pub fn of(model: &TrainedModel) -> Result<Self> {
        let mut by_identity: Vec<(String, Vec<FaceCodes>)> = vec![];
        for c in model.all_training_codes()? {
            let id = ScanId::identity_of(&c.name).to_string();
            match by_identity.iter_mut().find(|(i, _)| *i == id) {
                Some((_, v)) => v.push(c),
                None => by_identity.push((id, vec![c])),
            }
        }
        Ok(Self {
            by_identity: by_identity.into_iter().map(|(_, v)| v).collect(),
            batch: BATCH,
        })
    }

    /// The same candidates, scored `batch` to a forward pass instead of [`BATCH`]: the choice
    /// does not depend on it (up to f32 rounding between batch shapes), only the memory does.
    pub fn in_batches_of(self, batch: usize) -> Self {
        Self {
            batch: batch.max(1),
            ..self
        }
    }

    /// The codes (z_exp, z_id) of the training face nearest `target`'s surface; `None` when
    /// the target has no surface points or the model no training scans.
    pub fn nearest(
        &self,
        model: &TrainedModel,
        target: &FitTarget,
        seed: u64,
    ) -> Option<(Vec<f32>, Vec<f32>)> {
        if target.surface.rows == 0 {
            return None;
        }
        let start = self.nearest_to(model, &score_points(target, seed), target.neutral)?;
        tracing::debug!(scan = %target.name, start = %start.name, "nearest training face");
        Some((start.z_exp, start.z_id))
    }

    /// The training face nearest `points` (the scan's surface, normalised frame): its codes,
    /// named by the scan whose expression code it has. `neutral`: the scan's flag, with which
    /// the network is read (`ImFace::condition`).
    pub fn nearest_to(
        &self,
        model: &TrainedModel,
        points: &[[f32; 3]],
        neutral: bool,
    ) -> Option<FaceCodes> {
        if self.by_identity.is_empty() || points.is_empty() {
            return None;
        }
        let at_rest: Vec<(&[f32], &[f32])> = self
            .by_identity
            .iter()
            .map(|scans| {
                let rest = scans.iter().find(|c| c.neutral).unwrap_or(&scans[0]);
                (&rest.z_exp[..], &rest.z_id[..])
            })
            .collect();
        let identity = argmin(&scores(model, &at_rest, points, neutral, self.batch));
        let z_id = at_rest[identity].1;
        let expressions: Vec<(&[f32], &[f32])> = self.by_identity[identity]
            .iter()
            .map(|c| (&c.z_exp[..], z_id))
            .collect();
        let expression = argmin(&scores(model, &expressions, points, neutral, self.batch));
        // An identity's scans share its z_id: the pair is this training scan's codes.
        Some(self.by_identity[identity][expression].clone())
    }
}

/// [`SCORE_POINTS`] surface points of `target`, drawn with a seed of its name.
fn score_points(target: &FitTarget, seed: u64) -> Vec<[f32; 3]> {
    let name = imface_data::fingerprint::fnv1a(target.name.as_bytes());
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed ^ 0x57a7, name, 0));
    (0..SCORE_POINTS)
        .map(|_| {
            let row = target.surface.row(rng.random_range(0..target.surface.rows));
            [row[0], row[1], row[2]]
        })
        .collect()
}

/// Candidates scored in one batch by default: a FaceScape-sized model (847 identities) is scored in a
/// few batches whose activations stay in the tens of megabytes.
const BATCH: usize = 128;

/// Mean |f(p)| of each candidate (z_exp, z_id) over `points`, `batch` candidates a pass.
fn scores(
    model: &TrainedModel,
    candidates: &[(&[f32], &[f32])],
    points: &[[f32; 3]],
    neutral: bool,
    batch: usize,
) -> Vec<f64> {
    candidates
        .chunks(batch)
        .flat_map(|batch| batch_scores(model, batch, points, neutral))
        .collect()
}

/// [`scores`] of one batch.
fn batch_scores(
    model: &TrainedModel,
    candidates: &[(&[f32], &[f32])],
    points: &[[f32; 3]],
    neutral: bool,
) -> Vec<f64> {
    let (c, d, n) = (candidates.len(), model.code_dim(), points.len());
    let dev = &model.device;
    let rows = |identity: bool| {
        let data: Vec<f32> = candidates
            .iter()
            .flat_map(|&(z_exp, z_id)| if identity { z_id } else { z_exp })
            .copied()
            .collect();
        Tensor::<2>::from_data(TensorData::new(data, [c, d]), dev)
    };
    let cond = model
        .net
        .condition(rows(false), rows(true), &vec![neutral; c]);
    let repeated: Vec<f32> = (0..c)
        .flat_map(|_| points.iter().flatten().copied())
        .collect();
    let p = Tensor::<3>::from_data(TensorData::new(repeated, [c, n, 3]), dev);
    let f = to_vec(model.net.sdf_conditioned(&cond, p));
    f.chunks(n)
        .map(|row| row.iter().map(|v| v.abs() as f64).sum::<f64>() / n as f64)
        .collect()
}

/// The index of the smallest score (the first of ties; NaN never wins).
fn argmin(scores: &[f64]) -> usize {
    let mut best = 0;
    for (i, &s) in scores.iter().enumerate() {
        if s < scores[best] || scores[best].is_nan() {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::argmin;

    #[test]
    fn argmin_takes_the_first_smallest_and_skips_nan() {
        assert_eq!(argmin(&[3.0, 1.0, 2.0, 1.0]), 1);
        assert_eq!(argmin(&[f64::NAN, 2.0, 5.0]), 1);
        assert_eq!(argmin(&[4.0]), 0);
    }
}
