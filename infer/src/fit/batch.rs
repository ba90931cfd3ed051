//! A fitting step's data: each scan's points drawn for the step (surface and free samples, or a
//! cloud's points and the unit ball), a part of it (the parts cut by
//! `imface_model::parallel::plan_scan_parts`), and the codes' starting values.
use super::FitConfig;
use super::targets::FitTarget;
use burn::tensor::{Device, Tensor, TensorData};
use imface_data::seed::mix;
use imface_model::losses::{Batch, TargetWeights};
use imface_model::parallel::ScanPart;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// One step's data for a group, on the plain device: the points and targets in the training
/// losses' layout (no neutral landmarks: a new scan's person has no known neutral scan), with
/// the weights of the targets a scan lacks.
pub(super) struct StepBatch {
    pub(super) batch: Batch,
    pub(super) weights: TargetWeights,
    /// `[S, N]`: 1 at the points the scan does not support (`support.rs`), where a refined
    /// network is anchored to the shared one; 0 elsewhere.
    pub(super) unsupported: Tensor<2>,
    /// Whether any point of the step is unsupported.
    pub(super) any_unsupported: bool,
    /// `[S, N]`: the anchor's share of its weight at each unsupported point, by its distance to
    /// the scan (`SupportConfig::ramp`); 0 elsewhere.
    pub(super) anchor_ramp: Tensor<2>,
}

impl StepBatch {
    pub(super) fn part(&self, p: &ScanPart) -> StepBatch {
        let pts = |t: &Tensor<3>| t.clone().narrow(0, p.first, p.len).narrow(1, p.p0, p.plen);
        let per_point = |t: &Tensor<2>| t.clone().narrow(0, p.first, p.len).narrow(1, p.p0, p.plen);
        let (b, w) = (&self.batch, &self.weights);
        StepBatch {
            batch: Batch {
                points: pts(&b.points),
                sdf: per_point(&b.sdf),
                normals: pts(&b.normals),
                landmarks: b.landmarks.clone().narrow(0, p.first, p.len),
                neutral_landmarks: None,
                neutral: b.neutral[p.first..p.first + p.len].to_vec(),
            },
            weights: TargetWeights {
                sdf: per_point(&w.sdf),
                normal: per_point(&w.normal),
                landmarks: w.landmarks.clone().narrow(0, p.first, p.len),
            },
            unsupported: per_point(&self.unsupported),
            any_unsupported: self.any_unsupported,
            anchor_ramp: per_point(&self.anchor_ramp),
        }
    }

    /// Ties the unsupported points to `base` `[S, N]` (the SDF of the network the refinement
    /// started from, at the same codes): their SDF target becomes `base`, weighed `weight` times
    /// their ramp in the SDF term, and their normal target none (the anchor term of `support.rs`).
    pub(super) fn anchor(&mut self, base: Tensor<2>, weight: f64) {
        let m = self.unsupported.clone();
        let rest = m.clone().neg().add_scalar(1.0);
        self.batch.sdf = self.batch.sdf.clone() * rest.clone() + base * m.clone();
        self.weights.sdf = self.weights.sdf.clone() * rest.clone()
            + m * self.anchor_ramp.clone().mul_scalar(weight);
        self.weights.normal = self.weights.normal.clone() * rest;
    }

    /// [`StepBatch::anchor`] to `net`'s SDF at the codes `z_exp, z_id` `[S, D]` (any device; the
    /// SDF is computed on `plain`, without gradients), when there is anything to anchor.
    pub(super) fn anchor_to(
        &mut self,
        net: &imface_model::imface::ImFace,
        z_exp: Tensor<2>,
        z_id: Tensor<2>,
        weight: f64,
        plain: &Device,
    ) {
        if !self.any_unsupported || weight == 0.0 {
            return;
        }
        let on_plain = |t: Tensor<2>| Tensor::<2>::from_data(t.into_data(), plain);
        let base = net.sdf(
            self.batch.points.clone(),
            on_plain(z_exp),
            on_plain(z_id),
            &self.batch.neutral,
        );
        self.anchor(base, weight);
    }
}

/// Fresh N(0, std^2) codes of a scan, seeded by its name: the same scan gets
/// the same start whatever group it is fitted in.
pub(super) fn initial_code(name: &str, which: u64, dim: usize, cfg: &FitConfig) -> Vec<f32> {
    let seed = mix(
        cfg.seed,
        imface_data::fingerprint::fnv1a(name.as_bytes()),
        which,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, cfg.init_std).expect("a valid std");
    (0..dim).map(|_| normal.sample(&mut rng) as f32).collect()
}

/// Draws step `step`'s points for every scan of `group`.
pub(super) fn draw(
    group: &[&FitTarget],
    step: usize,
    cfg: &FitConfig,
    device: &Device,
) -> StepBatch {
    let (s, n) = (group.len(), cfg.points_per_scan);
    let n_surface = ((n as f64) * cfg.surface_fraction).round() as usize;
    let mut points = Vec::with_capacity(s * n * 3);
    let mut sdf = Vec::with_capacity(s * n);
    let mut sdf_w = Vec::with_capacity(s * n);
    let mut normals = Vec::with_capacity(s * n * 3);
    let mut normal_w = Vec::with_capacity(s * n);
    let mut landmarks = Vec::with_capacity(s * 15);
    let mut landmark_w = Vec::with_capacity(s);
    let mut unsupported = Vec::with_capacity(s * n);
    let mut ramp = Vec::with_capacity(s * n);
    for t in group {
        let seed = mix(
            cfg.seed ^ 0x5eed,
            imface_data::fingerprint::fnv1a(t.name.as_bytes()),
            step as u64,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for k in 0..n {
            if k < n_surface && t.surface.rows > 0 {
                let row = t.surface.row(rng.random_range(0..t.surface.rows));
                points.extend_from_slice(&row[..3]);
                sdf.push(0.0);
                sdf_w.push(1.0);
                if t.surface.cols >= 6 {
                    normals.extend_from_slice(&row[3..6]);
                    normal_w.push(1.0);
                } else {
                    normals.extend_from_slice(&[0.0, 0.0, 1.0]);
                    normal_w.push(0.0);
                }
                unsupported.push(0.0);
                ramp.push(0.0);
            } else if let Some(free) = t.free.as_ref().filter(|f| f.rows > 0) {
                let r = rng.random_range(0..free.rows);
                let row = free.row(r);
                // A sample whose closest scan point is on a boundary says nothing of the face.
                let supported = t.support.free_supported(r)
                    || t.support.free_distance(r) < cfg.support.keep_within;
                let w = if supported || !cfg.support.drop_unsupported {
                    1.0
                } else {
                    0.0
                };
                points.extend_from_slice(&row[..3]);
                sdf.push(row[3]);
                sdf_w.push(w);
                normals.extend_from_slice(&row[4..7]);
                normal_w.push(w);
                unsupported.push(if supported { 0.0 } else { 1.0 });
                ramp.push(if supported {
                    0.0
                } else {
                    cfg.support.ramp(t.support.free_distance(r)) as f32
                });
            } else {
                // Uniform in the unit ball: only the eikonal terms see it.
                let p = loop {
                    let p: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                    if p.iter().map(|x| x * x).sum::<f32>() <= 1.0 {
                        break p;
                    }
                };
                points.extend_from_slice(&p);
                sdf.push(0.0);
                sdf_w.push(0.0);
                normals.extend_from_slice(&[0.0, 0.0, 1.0]);
                normal_w.push(0.0);
                let away = t.support.drawn_unsupported(p);
                unsupported.push(if away.is_some() { 1.0 } else { 0.0 });
                ramp.push(away.map_or(0.0, |d| cfg.support.ramp(d) as f32));
            }
        }
        match &t.landmarks {
            Some(lm) => {
                landmarks.extend(lm.iter().flatten());
                landmark_w.push(1.0);
            }
            None => {
                landmarks.extend([0.0; 15]);
                landmark_w.push(0.0);
            }
        }
    }
    let t2 = |v: Vec<f32>, d: [usize; 2]| Tensor::<2>::from_data(TensorData::new(v, d), device);
    let t3 = |v: Vec<f32>, d: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, d), device);
    let any_unsupported = unsupported.iter().any(|&u| u > 0.0);
    StepBatch {
        unsupported: t2(unsupported, [s, n]),
        any_unsupported,
        anchor_ramp: t2(ramp, [s, n]),
        batch: Batch {
            points: t3(points, [s, n, 3]),
            sdf: t2(sdf, [s, n]),
            normals: t3(normals, [s, n, 3]),
            landmarks: t3(landmarks, [s, 5, 3]),
            neutral_landmarks: None,
            neutral: group.iter().map(|t| t.neutral).collect(),
        },
        weights: TargetWeights {
            sdf: t2(sdf_w, [s, n]),
            normal: t2(normal_w, [s, n]),
            landmarks: t2(landmark_w, [s, 1]),
        },
    }
}
