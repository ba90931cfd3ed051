//! Global registration of a face template onto a scan in any pose and unit: the similarity
//! transform (rotation from all of SO(3), translation, uniform scale) that lays the template's
//! surface points onto the scan's, found without landmarks or an initial guess.
//!
//! The method, a multi-start trimmed ICP:
//! 1. **Starts.** Rotations from a super-Fibonacci spiral over SO(3) (Alexa, CVPR 2022: the
//!    most uniform cheap covering of the rotation group), each paired with scales around
//!    the ratio of the two point sets' RMS radii (a scan can be a narrower crop than the
//!    template or a whole head around it) and a translation that puts the template's centroid
//!    on the scan's, or, for the smaller scales, in front of it along the template's facing
//!    direction (a face sits on the front of a head).
//! 2. **Coarse rounds.** From every start a few rounds of rigid ICP at the start's fixed
//!    scale on a small subsample of the template, matches beyond a few medians trimmed
//!    (Chetverikov et al. 2002: the template may reach past a cropped scan), then a score.
//! 3. **Refinement.** The best few distinct starts are refined with the scale free, on more
//!    points, matching both ways: template points to their closest scan point, and scan points
//!    near the template's surface to their closest template point (the second set keeps a
//!    free scale from shrinking the template into a patch of the scan; scan points that match
//!    the template's rim, past which the template has no surface, are left out).
//! 4. **Score.** The share of template points whose closest scan point lies within
//!    [`GlobalOptions::inlier_distance`] (template units) with a compatible normal (the sign
//!    is not trusted: meshes come wound either way). The best refined start and the best one
//!    distinct from it (another rotation or place) are returned, so that the caller can tell a
//!    clear alignment from an ambiguous one, and a face from a mesh that is none.
//!
//! Written here rather than taken from a crate: the Rust registration crates offer local ICP
//! only; the global searches that exist (FPFH with RANSAC, Go-ICP) need normals estimated on
//! the raw scan and are slower on 2 cores than this search over a template the size of a face.
use crate::partitioning::nearest::KdTree;
use crate::registration::align::{Similarity, fit};
use crate::registration::icp::solve;
use glam::{DQuat, DVec3};
use rayon::prelude::*;
use serde::Serialize;

/// Points with normals (normals may be absent for a point cloud).
#[derive(Debug, Clone, Copy)]
pub struct Oriented<'a> {
    /// The points.
    pub points: &'a [DVec3],
    /// Unit normals, one per point, when known (their sign is not used).
    pub normals: Option<&'a [DVec3]>,
}

/// How hard [`align_template`] searches.
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalOptions {
    /// Rotations sampled from SO(3).
    pub rotations: usize,
    /// Scales tried per rotation, as factors of the RMS-radius ratio.
    pub scale_factors: Vec<f64>,
    /// Scale factors below this also start in front of the scan's centroid.
    pub front_below: f64,
    /// How far in front, in the scan's RMS radii.
    pub front_offset: f64,
    /// Template points matched in the coarse rounds.
    pub coarse_points: usize,
    /// Coarse rounds from each start.
    pub coarse_iterations: usize,
    /// The best this many coarse results go on for [`Self::survivor_iterations`] more rounds.
    pub survivors: usize,
    /// Rounds more for the survivors, before they are ranked for refinement.
    pub survivor_iterations: usize,
    /// Starts refined.
    pub refine_candidates: usize,
    /// Template points matched in the refinement.
    pub refine_points: usize,
    /// Refinement rounds.
    pub refine_iterations: usize,
    /// Matches farther than this many medians of a round are trimmed.
    pub trim_medians: f64,
    /// A template point is an inlier within this distance of the scan (template units).
    pub inlier_distance: f64,
    /// ... and with normals at most this far apart (cosine; sign ignored).
    pub inlier_normal_cos: f64,
    /// Template points at least this far from the template's centroid, relative to the
    /// farthest, form its rim: scan points matched to them are left out of the refinement.
    pub rim: f64,
    /// Two alignments are distinct when their rotations differ by more than this (degrees) ...
    pub distinct_degrees: f64,
    /// ... or they place the template's centroid this far apart (template units).
    pub distinct_distance: f64,
}

impl Default for GlobalOptions {
    fn default() -> Self {
        Self {
            rotations: 192,
            scale_factors: vec![1.25, 1.0, 0.8, 0.64, 0.51],
            front_below: 0.9,
            front_offset: 0.5,
            coarse_points: 128,
            coarse_iterations: 5,
            survivors: 48,
            survivor_iterations: 10,
            refine_candidates: 10,
            refine_points: 1000,
            refine_iterations: 40,
            trim_medians: 2.5,
            inlier_distance: 0.04,
            inlier_normal_cos: 0.7,
            rim: 0.9,
            distinct_degrees: 25.0,
            distinct_distance: 0.2,
        }
    }
}

/// One alignment: template to scan, and how well it fits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Alignment {
    /// Template coordinates to scan coordinates.
    pub transform: Similarity,
    /// The harmonic mean of the two shares below: a template shrunk (or grown) to cover more
    /// of one surface covers less of the other.
    pub score: f64,
    /// Share of template points within [`GlobalOptions::inlier_distance`] of the scan, normals
    /// agreeing: how much of the face the scan explains.
    pub template_share: f64,
    /// Share of scan points within that distance of the template: how much of the scan is
    /// this face (all of a face crop, part of a head).
    pub scan_share: f64,
    /// RMS distance of the inliers to the scan, in template units.
    pub inlier_rms: f64,
}

/// What [`align_template`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GlobalAlignment {
    /// The best alignment.
    pub best: Alignment,
    /// The best alignment distinct from it (another rotation or place), when any start led
    /// to one.
    pub runner_up: Option<Alignment>,
    /// Every refined alignment, best first (distinct from each other where they started).
    pub candidates: Vec<Alignment>,
    /// Starts tried.
    pub starts: usize,
}

/// `n` rotations spread evenly over SO(3): the super-Fibonacci spiral.
pub fn super_fibonacci(n: usize) -> Vec<DQuat> {
    const PHI: f64 = std::f64::consts::SQRT_2;
    const PSI: f64 = 1.533_751_168_755_204_3;
    (0..n)
        .map(|i| {
            let s = i as f64 + 0.5;
            let r = (s / n as f64).sqrt();
            let big_r = (1.0 - s / n as f64).sqrt();
            let alpha = std::f64::consts::TAU * s / PHI;
            let beta = std::f64::consts::TAU * s / PSI;
            DQuat::from_xyzw(
                r * alpha.sin(),
                r * alpha.cos(),
                big_r * beta.sin(),
                big_r * beta.cos(),
            )
            .normalize()
        })
        .collect()
}

/// The rotation of three uniform numbers in [0, 1): uniform over SO(3) when they are
/// (Shoemake 1992), for drawing test poses.
pub fn shoemake(u: [f64; 3]) -> DQuat {
    let tau = std::f64::consts::TAU;
    DQuat::from_xyzw(
        (1.0 - u[0]).sqrt() * (tau * u[1]).sin(),
        (1.0 - u[0]).sqrt() * (tau * u[1]).cos(),
        u[0].sqrt() * (tau * u[2]).sin(),
        u[0].sqrt() * (tau * u[2]).cos(),
    )
}

/// The angle between two rotations, in degrees.
pub fn rotation_degrees(a: DQuat, b: DQuat) -> f64 {
    let dot = a.dot(b).abs().min(1.0);
    (2.0 * dot.acos()).to_degrees()
}

fn centroid(points: &[DVec3]) -> DVec3 {
    points.iter().copied().sum::<DVec3>() / points.len().max(1) as f64
}

fn rms_radius(points: &[DVec3], c: DVec3) -> f64 {
    (points.iter().map(|p| p.distance_squared(c)).sum::<f64>() / points.len().max(1) as f64).sqrt()
}

/// Every `len / n`-th index, `n` of them at most.
fn strided(len: usize, n: usize) -> Vec<usize> {
    let stride = len.div_ceil(n.max(1)).max(1);
    (0..len).step_by(stride).collect()
}

/// A template point matched to a scan point, with the normal its distance is measured along
/// (the scan's for a template point's match, the template's for a scan point's).
#[derive(Debug, Clone, Copy)]
struct Pair {
    template: DVec3,
    scan: DVec3,
    normal: Option<DVec3>,
}

/// The next transform from `t` by one round over `pairs`: point to plane (Chen and Medioni)
/// where the pairs have normals, linearised about the moved points' centroid, with a scale
/// unknown when `with_scale`; else the closed-form point-to-point fit. The scale stays as it
/// is without `with_scale`.
fn step(t: &Similarity, pairs: &[Pair], with_scale: bool) -> Similarity {
    if pairs.iter().any(|p| p.normal.is_none()) {
        let (src, dst): (Vec<DVec3>, Vec<DVec3>) =
            pairs.iter().map(|p| (p.template * t.scale, p.scan)).unzip();
        let next = fit(&src, &dst, with_scale);
        return Similarity {
            scale: next.scale * t.scale,
            ..next
        };
    }
    // In template units about the moved points' centroid, so that the unknowns (rotation
    // vector, translation, relative scale change) are of one size.
    let moved: Vec<DVec3> = pairs.iter().map(|p| t.apply(p.template)).collect();
    let c = moved.iter().copied().sum::<DVec3>() / moved.len() as f64;
    let mut a = [[0.0f64; 7]; 7];
    let mut b = [0.0f64; 7];
    for (x, p) in moved.iter().zip(pairs) {
        let n = p.normal.expect("checked above");
        let d = (*x - c) / t.scale;
        let r = (*x - p.scan).dot(n) / t.scale;
        let w = d.cross(n);
        let row = [w.x, w.y, w.z, n.x, n.y, n.z, d.dot(n)];
        for j in 0..7 {
            b[j] -= row[j] * r;
            for k in 0..7 {
                a[j][k] += row[j] * row[k];
            }
        }
    }
    let x = if with_scale {
        solve(a, b)
    } else {
        let a6: [[f64; 6]; 6] = std::array::from_fn(|j| std::array::from_fn(|k| a[j][k]));
        let b6: [f64; 6] = std::array::from_fn(|j| b[j]);
        solve(a6, b6).map(|x| [x[0], x[1], x[2], x[3], x[4], x[5], 0.0])
    };
    // Degenerate (a plane slides freely along itself): stay.
    let Some(x) = x else {
        return *t;
    };
    let rotation = DQuat::from_scaled_axis(DVec3::new(x[0], x[1], x[2]));
    let grow = (1.0 + x[6]).max(0.5);
    let shift = DVec3::new(x[3], x[4], x[5]) * t.scale;
    // y -> grow * rotation * (y - c) + c + shift.
    let update = Similarity {
        rotation,
        translation: c + shift - grow * (rotation * c),
        scale: grow,
    };
    t.then(&update)
}

/// The distance under which a round keeps its matches: `trim_medians` medians, never below
/// `floor`.
fn trim_threshold(d2: &mut [f64], trim_medians: f64, floor: f64) -> f64 {
    if d2.is_empty() {
        return floor * floor;
    }
    let mid = d2.len() / 2;
    let median = *d2.select_nth_unstable_by(mid, f64::total_cmp).1;
    (trim_medians * trim_medians * median).max(floor * floor)
}

/// The search's fixed inputs.
struct Problem<'a> {
    template: Oriented<'a>,
    scan: Oriented<'a>,
    scan_tree: KdTree,
    template_tree: KdTree,
    template_centroid: DVec3,
    rim_radius: f64,
    opts: &'a GlobalOptions,
}

impl Problem<'_> {
    /// The alignment `t` scored on the template points `idx` and the scan points `scan_idx`.
    fn score(&self, t: &Similarity, idx: &[usize], scan_idx: &[usize]) -> Alignment {
        let limit = self.opts.inlier_distance;
        let cos = self.opts.inlier_normal_cos;
        let mut template_inliers = 0usize;
        let mut sum = 0.0;
        for &i in idx {
            let Some(n) = self.scan_tree.nearest(t.apply(self.template.points[i])) else {
                continue;
            };
            let d2 = n.distance_squared / (t.scale * t.scale);
            let facing = match (self.template.normals, self.scan.normals) {
                (Some(tn), Some(sn)) => (t.rotation * tn[i]).dot(sn[n.index]).abs() >= cos,
                _ => true,
            };
            if d2 <= limit * limit && facing {
                template_inliers += 1;
                sum += d2;
            }
        }
        let back = t.inverse();
        let scan_inliers = scan_idx
            .iter()
            .filter(|&&j| {
                let Some(n) = self.template_tree.nearest(back.apply(self.scan.points[j])) else {
                    return false;
                };
                let facing = match (self.template.normals, self.scan.normals) {
                    (Some(tn), Some(sn)) => (t.rotation * tn[n.index]).dot(sn[j]).abs() >= cos,
                    _ => true,
                };
                n.distance_squared <= limit * limit && facing
            })
            .count();
        let template_share = template_inliers as f64 / idx.len().max(1) as f64;
        let scan_share = scan_inliers as f64 / scan_idx.len().max(1) as f64;
        let score = if template_share + scan_share > 0.0 {
            2.0 * template_share * scan_share / (template_share + scan_share)
        } else {
            0.0
        };
        Alignment {
            transform: *t,
            score,
            template_share,
            scan_share,
            inlier_rms: if template_inliers > 0 {
                (sum / template_inliers as f64).sqrt()
            } else {
                f64::INFINITY
            },
        }
    }

    /// Template points `idx` matched to the scan under `t`, trimmed.
    fn template_matches(&self, t: &Similarity, idx: &[usize]) -> Vec<Pair> {
        let mut m: Vec<(Pair, f64)> = idx
            .iter()
            .filter_map(|&i| {
                let q = self.template.points[i];
                let n = self.scan_tree.nearest(t.apply(q))?;
                let normal = self.scan.normals.map(|s| s[n.index]);
                Some((
                    Pair {
                        template: q,
                        scan: n.point,
                        normal,
                    },
                    n.distance_squared,
                ))
            })
            .collect();
        let mut d2: Vec<f64> = m.iter().map(|x| x.1).collect();
        let floor = self.opts.inlier_distance * t.scale;
        let keep = trim_threshold(&mut d2, self.opts.trim_medians, floor);
        m.retain(|x| x.1 <= keep);
        m.into_iter().map(|(p, _)| p).collect()
    }

    /// Scan points `idx` near the template's surface under `t` (within twice the inlier
    /// distance, not on its rim), paired with their closest template point.
    fn scan_matches(&self, t: &Similarity, idx: &[usize]) -> Vec<Pair> {
        let back = t.inverse();
        let limit = 2.0 * self.opts.inlier_distance;
        idx.iter()
            .filter_map(|&j| {
                let p = self.scan.points[j];
                let n = self.template_tree.nearest(back.apply(p))?;
                let on_rim = n.point.distance(self.template_centroid) > self.rim_radius;
                let normal = self.template.normals.map(|tn| t.rotation * tn[n.index]);
                (n.distance_squared <= limit * limit && !on_rim).then_some(Pair {
                    template: n.point,
                    scan: p,
                    normal,
                })
            })
            .collect()
    }

    /// `rounds` rigid rounds at the start's scale from `start`.
    fn coarse(
        &self,
        start: Similarity,
        rounds: usize,
        idx: &[usize],
        scan_idx: &[usize],
    ) -> Alignment {
        let mut t = start;
        for _ in 0..rounds {
            let pairs = self.template_matches(&t, idx);
            if pairs.len() < 7 {
                break;
            }
            t = step(&t, &pairs, false);
        }
        self.score(&t, idx, scan_idx)
    }

    /// Rounds with a free scale, matching both ways.
    fn refine(&self, start: Similarity, idx: &[usize], scan_idx: &[usize]) -> Similarity {
        let mut t = start;
        for _ in 0..self.opts.refine_iterations {
            let mut pairs = self.template_matches(&t, idx);
            pairs.extend(self.scan_matches(&t, scan_idx));
            if pairs.len() < 7 {
                break;
            }
            let next = step(&t, &pairs, true);
            let moved = rotation_degrees(next.rotation, t.rotation);
            let shift = next.translation.distance(t.translation) / t.scale;
            let grown = (next.scale / t.scale - 1.0).abs();
            t = next;
            if moved < 1e-3 && shift < 1e-5 && grown < 1e-5 {
                break;
            }
        }
        t
    }

    fn distinct(&self, a: &Similarity, b: &Similarity) -> bool {
        distinct_poses(a, b, self.template_centroid, self.opts)
    }
}

/// Whether two alignments (template to scan) are distinct poses: their rotations more than
/// [`GlobalOptions::distinct_degrees`] apart, or the template point `centre` placed more than
/// [`GlobalOptions::distinct_distance`] (template units) apart.
pub fn distinct_poses(a: &Similarity, b: &Similarity, centre: DVec3, opts: &GlobalOptions) -> bool {
    rotation_degrees(a.rotation, b.rotation) > opts.distinct_degrees
        || a.apply(centre).distance(b.apply(centre)) / a.scale > opts.distinct_distance
}

/// The refinement and score of [`align_template`] from a known start (template to scan):
/// the alignment it settles in. `None` when either has fewer than 3 points.
pub fn refine_alignment(
    template: Oriented,
    scan: Oriented,
    start: Similarity,
    opts: &GlobalOptions,
) -> Option<Alignment> {
    let problem = Problem::new(template, scan, opts)?;
    let refine_idx = strided(template.points.len(), opts.refine_points);
    let scan_idx = strided(scan.points.len(), 2 * opts.refine_points);
    let t = problem.refine(start, &refine_idx, &scan_idx);
    let score_idx: Vec<usize> = (0..template.points.len()).collect();
    let score_scan_idx = strided(scan.points.len(), 4 * opts.refine_points);
    Some(problem.score(&t, &score_idx, &score_scan_idx))
}

/// The share of `template`'s points that are inliers on `scan` under `t` (template to
/// scan): within [`GlobalOptions::inlier_distance`], normals agreeing. `None` when either has
/// fewer than 3 points.
pub fn inlier_share(
    template: Oriented,
    scan: Oriented,
    t: &Similarity,
    opts: &GlobalOptions,
) -> Option<f64> {
    let problem = Problem::new(template, scan, opts)?;
    let idx: Vec<usize> = (0..template.points.len()).collect();
    Some(problem.score(t, &idx, &[]).template_share)
}

impl<'a> Problem<'a> {
    fn new(template: Oriented<'a>, scan: Oriented<'a>, opts: &'a GlobalOptions) -> Option<Self> {
        if template.points.len() < 3 || scan.points.len() < 3 {
            return None;
        }
        let template_centroid = centroid(template.points);
        let farthest = template
            .points
            .iter()
            .map(|p| p.distance(template_centroid))
            .fold(0.0, f64::max);
        Some(Problem {
            template,
            scan,
            scan_tree: KdTree::new(scan.points),
            template_tree: KdTree::new(template.points),
            template_centroid,
            rim_radius: opts.rim * farthest,
            opts,
        })
    }
}

/// Aligns `template` onto `scan`, both with at least 3 points: the best alignment and its
/// best distinct rival. `None` when either has fewer than 3 points.
pub fn align_template(
    template: Oriented,
    scan: Oriented,
    opts: &GlobalOptions,
) -> Option<GlobalAlignment> {
    let problem = Problem::new(template, scan, opts)?;
    let template_centroid = problem.template_centroid;
    let scan_centroid = centroid(scan.points);
    let ratio = rms_radius(scan.points, scan_centroid)
        / rms_radius(template.points, template_centroid).max(f64::MIN_POSITIVE);
    let scan_radius = rms_radius(scan.points, scan_centroid);
    // The template's facing direction: its mean normal (sign-fixed to point away from its
    // centroid, as a face's outer normals do on average).
    let facing = template.normals.map_or(DVec3::Z, |n| {
        let away: f64 = template
            .points
            .iter()
            .zip(n)
            .map(|(p, n)| (*p - template_centroid).dot(*n))
            .sum();
        let sum: DVec3 = n.iter().copied().sum::<DVec3>() * away.signum();
        sum.try_normalize().unwrap_or(DVec3::Z)
    });

    let mut starts = vec![];
    for r in super_fibonacci(opts.rotations) {
        for &f in &opts.scale_factors {
            let s = ratio * f;
            let mut offsets = vec![DVec3::ZERO];
            if f < opts.front_below {
                offsets.push(r * facing * (opts.front_offset * scan_radius));
            }
            for o in offsets {
                starts.push(Similarity {
                    rotation: r,
                    translation: scan_centroid + o - s * (r * template_centroid),
                    scale: s,
                });
            }
        }
    }
    let coarse_idx = strided(template.points.len(), opts.coarse_points);
    let coarse_scan_idx = strided(scan.points.len(), 2 * opts.coarse_points);
    let by_score = |a: &Alignment, b: &Alignment| b.score.total_cmp(&a.score);
    let rounds = |starts: &[Similarity], n: usize| -> Vec<Alignment> {
        let mut done: Vec<Alignment> = starts
            .par_iter()
            .map(|s| problem.coarse(*s, n, &coarse_idx, &coarse_scan_idx))
            .collect();
        done.sort_by(by_score);
        done
    };
    let first = rounds(&starts, opts.coarse_iterations);
    let survivors: Vec<Similarity> = first
        .iter()
        .take(opts.survivors)
        .map(|a| a.transform)
        .collect();
    let coarse = rounds(&survivors, opts.survivor_iterations);
    let mut picked: Vec<Alignment> = vec![];
    for c in coarse {
        if picked.len() >= opts.refine_candidates {
            break;
        }
        if picked
            .iter()
            .all(|p| problem.distinct(&p.transform, &c.transform))
        {
            picked.push(c);
        }
    }
    let refine_idx = strided(template.points.len(), opts.refine_points);
    let scan_idx = strided(scan.points.len(), 2 * opts.refine_points);
    let score_idx: Vec<usize> = (0..template.points.len()).collect();
    let score_scan_idx = strided(scan.points.len(), 4 * opts.refine_points);
    let mut refined: Vec<Alignment> = picked
        .par_iter()
        .map(|c| {
            let t = problem.refine(c.transform, &refine_idx, &scan_idx);
            problem.score(&t, &score_idx, &score_scan_idx)
        })
        .collect();
    // Best score first; equal scores by the tighter fit.
    refined.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.inlier_rms.total_cmp(&b.inlier_rms))
    });
    let best = refined[0];
    let runner_up = refined[1..]
        .iter()
        .find(|a| problem.distinct(&best.transform, &a.transform))
        .copied();
    Some(GlobalAlignment {
        best,
        runner_up,
        starts: starts.len(),
        candidates: refined,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A face-like height field over a disc: a nose, brows and a chin, not symmetric under
    /// any rotation (one cheek fuller), with its normals.
    fn face(n: usize) -> (Vec<DVec3>, Vec<DVec3>) {
        let height = |x: f64, y: f64| {
            0.35 * (-((x * x) / 0.02 + (y + 0.05) * (y + 0.05) / 0.06)).exp()
                + 0.12 * (-((x - 0.3).powi(2) + (y - 0.3).powi(2)) / 0.02).exp()
                + 0.12 * (-((x + 0.3).powi(2) + (y - 0.3).powi(2)) / 0.02).exp()
                + 0.08 * (-((x - 0.35).powi(2) + (y + 0.25).powi(2)) / 0.05).exp()
                - 0.3 * (x * x + y * y)
                + 0.05 * y
        };
        let mut points = vec![];
        let mut normals = vec![];
        let side = (n as f64).sqrt().ceil() as i64;
        for i in 0..side {
            for j in 0..side {
                let x = -0.8 + 1.6 * i as f64 / (side - 1) as f64;
                let y = -0.8 + 1.6 * j as f64 / (side - 1) as f64;
                if x * x + y * y > 0.64 {
                    continue;
                }
                let h = 1e-4;
                let dx = (height(x + h, y) - height(x - h, y)) / (2.0 * h);
                let dy = (height(x, y + h) - height(x, y - h)) / (2.0 * h);
                points.push(DVec3::new(x, y, height(x, y)));
                normals.push(DVec3::new(-dx, -dy, 1.0).normalize());
            }
        }
        (points, normals)
    }

    fn moved(t: &Similarity, p: &[DVec3], n: &[DVec3]) -> (Vec<DVec3>, Vec<DVec3>) {
        (
            p.iter().map(|p| t.apply(*p)).collect(),
            n.iter().map(|n| t.rotation * *n).collect(),
        )
    }

    #[test]
    fn super_fibonacci_covers_the_rotations() {
        let rs = super_fibonacci(192);
        // Every rotation of a fine set lies within 40 degrees of a sample (the coarse rounds
        // converge from farther on a face).
        let mut worst: f64 = 0.0;
        for q in super_fibonacci(5000) {
            let q = q * DQuat::from_rotation_x(0.1);
            let near = rs
                .iter()
                .map(|r| rotation_degrees(*r, q))
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(near);
        }
        assert!(
            worst < 40.0,
            "a rotation {worst:.1} degrees from every sample"
        );
        assert!(rs.iter().all(|q| (q.length() - 1.0).abs() < 1e-12));
    }

    #[test]
    fn finds_any_pose_and_unit() {
        let (tp, tn) = face(2500);
        let template = Oriented {
            points: &tp,
            normals: Some(&tn),
        };
        let turns = [
            DQuat::from_euler(glam::EulerRot::YXZ, 3.0, 0.4, -2.5),
            DQuat::from_rotation_x(std::f64::consts::PI),
            DQuat::from_euler(glam::EulerRot::ZYX, 1.2, -1.4, 0.3),
        ];
        for (k, (turn, scale)) in turns.iter().zip([1000.0, 0.01, 37.0]).enumerate() {
            let truth = Similarity {
                rotation: *turn,
                translation: DVec3::new(5.0, -3.0, 2.0) * scale,
                scale,
            };
            // The scan: the same surface sampled elsewhere, trimmed to a narrower disc.
            let (sp, sn) = face(3100);
            let (sp, sn): (Vec<DVec3>, Vec<DVec3>) = sp
                .into_iter()
                .zip(sn)
                .filter(|(p, _)| p.x * p.x + p.y * p.y < 0.5)
                .unzip();
            let (sp, sn) = moved(&truth, &sp, &sn);
            let found = align_template(
                template,
                Oriented {
                    points: &sp,
                    normals: Some(&sn),
                },
                &GlobalOptions::default(),
            )
            .unwrap();
            let t = found.best.transform;
            eprintln!(
                "pose {k}: {:?} vs {:?} truth {:?}",
                found.best, found.runner_up, truth
            );
            let degrees = rotation_degrees(t.rotation, truth.rotation);
            assert!(degrees < 1.0, "pose {k}: {degrees:.2} degrees off");
            assert!(
                (t.scale / scale - 1.0).abs() < 0.01,
                "pose {k}: scale {} for {scale}",
                t.scale
            );
            let off = t.apply(DVec3::ZERO).distance(truth.apply(DVec3::ZERO)) / scale;
            assert!(off < 0.01, "pose {k}: centre {off:.4} off");
            assert!(
                found.best.score > 0.7,
                "pose {k}: score {}",
                found.best.score
            );
        }
    }

    #[test]
    fn a_sphere_scores_low_and_is_ambiguous() {
        let (tp, tn) = face(2500);
        let sphere: Vec<DVec3> = super_fibonacci(3000)
            .iter()
            .map(|q| *q * DVec3::Z * 0.9)
            .collect();
        let normals: Vec<DVec3> = sphere.iter().map(|p| p.normalize()).collect();
        let found = align_template(
            Oriented {
                points: &tp,
                normals: Some(&tn),
            },
            Oriented {
                points: &sphere,
                normals: Some(&normals),
            },
            &GlobalOptions::default(),
        )
        .unwrap();
        let (face_points, face_normals) = face(3100);
        let itself = align_template(
            Oriented {
                points: &tp,
                normals: Some(&tn),
            },
            Oriented {
                points: &face_points,
                normals: Some(&face_normals),
            },
            &GlobalOptions::default(),
        )
        .unwrap();
        assert!(
            found.best.score < 0.8 * itself.best.score,
            "sphere {} vs face {}",
            found.best.score,
            itself.best.score
        );
        let rival = found.runner_up.expect("a sphere fits many ways");
        assert!(rival.score > 0.8 * found.best.score);
    }
}
