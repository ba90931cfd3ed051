//! Batches: B scans x N points, drawn with replacement from each scan's
//! surface and free samples. Each epoch visits every scan once in an order
//! shuffled by a generator seeded from (seed, epoch), and each batch's
//! points come from a generator seeded from (seed, epoch, batch): a run
//! resumed at an epoch boundary draws exactly the batches an uninterrupted
//! run would.
use crate::dataset::TrainingSet;
use burn::tensor::{Device, Tensor, TensorData};
use imface_data::seed::mix;
use imface_model::losses::Batch;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Draws the batches of each epoch from a training set, reproducibly from a seed.
pub struct Batcher<'a> {
    /// The scans to draw from.
    pub set: &'a TrainingSet,
    /// B, scans per batch (the last batch of an epoch may have fewer).
    pub batch_scans: usize,
    /// N, points per scan per batch.
    pub points_per_scan: usize,
    /// Share of the N points drawn from the surface samples; the rest are free.
    pub surface_fraction: f64,
    /// Base seed of the epochs' orders and the batches' draws.
    pub seed: u64,
}

/// One batch with the code indices of its scans.
pub struct IndexedBatch {
    /// Points, targets and landmarks `[B, N, ..]`.
    pub batch: Batch,
    /// Row of each scan in the training set (and in the per-scan z_exp table).
    pub scans: Vec<usize>,
    /// z_id row of each scan.
    pub identities: Vec<usize>,
    /// Expression category of each scan.
    pub expressions: Vec<usize>,
}

impl Batcher<'_> {
    /// The scan indices of each batch of `epoch`.
    pub fn epoch_plan(&self, epoch: usize) -> Vec<Vec<usize>> {
        let mut order: Vec<usize> = (0..self.set.scans.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(mix(
            self.seed,
            epoch as u64,
            u64::MAX,
        )));
        order
            .chunks(self.batch_scans)
            .map(<[usize]>::to_vec)
            .collect()
    }

    /// Batch `index` of `epoch`, of the scans `scans` (one entry of [`Batcher::epoch_plan`]),
    /// on `device`.
    pub fn batch(
        &self,
        epoch: usize,
        index: usize,
        scans: &[usize],
        device: &Device,
    ) -> IndexedBatch {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(self.seed, epoch as u64, index as u64));
        let (b, n) = (scans.len(), self.points_per_scan);
        let n_surface = ((n as f64) * self.surface_fraction).round() as usize;
        let mut points = Vec::with_capacity(b * n * 3);
        let mut sdf = Vec::with_capacity(b * n);
        let mut normals = Vec::with_capacity(b * n * 3);
        let mut landmarks = Vec::with_capacity(b * 15);
        let mut neutral_landmarks = Vec::with_capacity(b * 15);
        for &s in scans {
            let scan = &self.set.scans[s];
            for k in 0..n {
                if k < n_surface {
                    let row = scan.surface.row(rng.random_range(0..scan.surface.rows));
                    points.extend_from_slice(&row[..3]);
                    sdf.push(0.0);
                    normals.extend_from_slice(&row[3..6]);
                } else {
                    let row = scan.free.row(rng.random_range(0..scan.free.rows));
                    points.extend_from_slice(&row[..3]);
                    sdf.push(row[3]);
                    normals.extend_from_slice(&row[4..7]);
                }
            }
            landmarks.extend(scan.landmarks.iter().flatten());
            neutral_landmarks.extend(self.set.neutral_landmarks[scan.identity].iter().flatten());
        }
        let t3 = |v: Vec<f32>, d: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, d), device);
        IndexedBatch {
            batch: Batch {
                points: t3(points, [b, n, 3]),
                sdf: Tensor::<2>::from_data(TensorData::new(sdf, [b, n]), device),
                normals: t3(normals, [b, n, 3]),
                landmarks: t3(landmarks, [b, 5, 3]),
                neutral_landmarks: Some(t3(neutral_landmarks, [b, 5, 3])),
                neutral: scans.iter().map(|&s| self.set.scans[s].neutral).collect(),
            },
            scans: scans.to_vec(),
            identities: scans.iter().map(|&s| self.set.scans[s].identity).collect(),
            expressions: scans
                .iter()
                .map(|&s| self.set.scans[s].expression)
                .collect(),
        }
    }
}
