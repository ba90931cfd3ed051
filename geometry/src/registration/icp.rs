//! Rigid ICP: the reconstruction's samples are moved onto the ground
//! truth's by alternating nearest-point matching (a [`KdTree`] of the
//! target) and a rigid fit. The evaluation protocol of the authors runs this
//! before measuring, so that a global offset of the reconstruction is not
//! counted as shape error.
//!
//! Two fits: point to point (Besl and McKay 1992; the closed form of the
//! preprocessing crate, Horn's quaternion method), and point to plane (Chen
//! and Medioni 1992; linearised, a 6x6 solve) when the target's normals are
//! given. Point to point slides along smooth surfaces slowly (hundreds of
//! iterations on a face-like patch); point to plane converges in a few, to
//! the same alignment, so the evaluation uses it.
use crate::partitioning::nearest::KdTree;
use crate::registration::align::{Similarity, fit};
use glam::DVec3;
use rayon::prelude::*;
use serde::Serialize;

/// When [`icp`] stops and how many source points it matches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpOptions {
    /// Most match-and-fit rounds.
    pub max_iterations: usize,
    /// Stop when the mean squared distance improves by less than this
    /// fraction.
    pub relative_tolerance: f64,
    /// Source points used for matching (evenly strided); the transform is
    /// then applied to all of them.
    pub subsample: usize,
}

impl Default for IcpOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            relative_tolerance: 1e-6,
            subsample: 20_000,
        }
    }
}

/// What [`icp`] found: the transform and how well it fits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IcpResult {
    /// Source to target (rigid: scale 1).
    pub transform: Similarity,
    /// Match-and-fit rounds run.
    pub iterations: usize,
    /// RMS nearest-point distance of the subsample before and after.
    pub rms_before: f64,
    /// RMS nearest-point distance of the subsample after the last round.
    pub rms_after: f64,
}

/// The rigid transform taking `source` onto the points of `target`; point
/// to plane when `normals` (of the target points, in the order the tree was
/// built from; sign does not matter) are given.
pub fn icp(
    source: &[DVec3],
    target: &KdTree,
    normals: Option<&[DVec3]>,
    opts: &IcpOptions,
) -> IcpResult {
    icp_matching(source, target, normals, opts, None, |_| true)
}

/// The outlier rule of the robust alignment `imface eval` and the within-the-scan heatmaps use:
/// matches beyond this many times the round's median distance ([`Trim::median_factor`]).
pub const ROBUST_MEDIAN_FACTOR: f64 = 3.0;

/// Which matches a robust ICP ([`icp_robust`]) rejects, each round: those farther than
/// `median_factor` times the round's median match distance (but never below `floor`, in the
/// points' units, so that an aligned pair keeps its matches).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trim {
    /// Matches beyond this many medians are outliers.
    pub median_factor: f64,
    /// The distance under which no match is rejected.
    pub floor: f64,
}

/// ICP on the matches a reconstruction and its scan share: a source point (where the round's
/// transform puts it) is matched only when `supported` says the scan has data there (its
/// closest point on the scan inside the surface, not on a boundary: `crate::support`), and
/// only when its match is not an outlier by `trim`. Surface that a model puts where the scan
/// has none (past its outline, over a hole) then cannot drag the alignment off the face: the
/// trimmed ICP of range-scan registration (Chetverikov et al. 2002), with Turk and Levoy's
/// boundary rejection.
pub fn icp_robust(
    source: &[DVec3],
    target: &KdTree,
    normals: Option<&[DVec3]>,
    opts: &IcpOptions,
    trim: &Trim,
    supported: impl Fn(DVec3) -> bool + Sync,
) -> IcpResult {
    icp_matching(source, target, normals, opts, Some(trim), supported)
}

/// One match of a round: the target point, squared distance, its index in the tree.
type Match = (DVec3, f64, usize);

/// The rounds of [`icp`] and [`icp_robust`]: match, keep what `trim` and `accept` allow, fit.
fn icp_matching(
    source: &[DVec3],
    target: &KdTree,
    normals: Option<&[DVec3]>,
    opts: &IcpOptions,
    trim: Option<&Trim>,
    accept: impl Fn(DVec3) -> bool + Sync,
) -> IcpResult {
    let stride = source.len().div_ceil(opts.subsample.max(1)).max(1);
    let all: Vec<DVec3> = source.iter().step_by(stride).copied().collect();
    let mut transform = Similarity::IDENTITY;
    let mut result = IcpResult {
        transform,
        iterations: 0,
        rms_before: f64::NAN,
        rms_after: f64::NAN,
    };
    if all.len() < 3 || target.len() < 3 {
        return result;
    }
    let mut previous = f64::INFINITY;
    for it in 0..opts.max_iterations {
        let matched: Vec<Option<(DVec3, Match)>> = all
            .par_iter()
            .map(|p| {
                let moved = transform.apply(*p);
                if !accept(moved) {
                    return None;
                }
                let n = target.nearest(moved).expect("target not empty");
                Some((*p, (n.point, n.distance_squared, n.index)))
            })
            .collect();
        let mut kept: Vec<(DVec3, Match)> = matched.into_iter().flatten().collect();
        if let Some(t) = trim {
            let mut d2: Vec<f64> = kept.iter().map(|m| m.1.1).collect();
            if !d2.is_empty() {
                let mid = d2.len() / 2;
                let median = d2.select_nth_unstable_by(mid, f64::total_cmp).1.sqrt();
                let limit = (t.median_factor * median).max(t.floor);
                kept.retain(|m| m.1.1 <= limit * limit);
            }
        }
        if kept.len() < 3 {
            break;
        }
        let (src, matches): (Vec<DVec3>, Vec<Match>) = kept.into_iter().unzip();
        let mse = matches.iter().map(|m| m.1).sum::<f64>() / matches.len() as f64;
        if it == 0 {
            result.rms_before = mse.sqrt();
        }
        result.rms_after = mse.sqrt();
        result.iterations = it;
        if mse >= previous * (1.0 - opts.relative_tolerance) {
            break;
        }
        previous = mse;
        transform = match normals {
            Some(normals) => {
                let step = point_to_plane_step(&src, &transform, &matches, normals);
                transform.then(&step)
            }
            None => {
                let targets: Vec<DVec3> = matches.iter().map(|m| m.0).collect();
                // The fit from the original points gives the whole
                // transform: no drift from composing many small steps.
                fit(&src, &targets, false)
            }
        };
        result.transform = transform;
        result.iterations = it + 1;
    }
    result
}

/// The small rigid motion (rotation vector w, translation t) minimising
/// sum ((p' + w x p' + t - q) . n)^2 over the matches, p' = T(p): normal
/// equations of a 6-unknown linear least squares.
fn point_to_plane_step(
    src: &[DVec3],
    transform: &Similarity,
    matches: &[Match],
    normals: &[DVec3],
) -> Similarity {
    let mut a = [[0.0f64; 6]; 6];
    let mut b = [0.0f64; 6];
    for (p, (q, _, i)) in src.iter().zip(matches) {
        let p = transform.apply(*p);
        let n = normals[*i];
        let c = p.cross(n);
        let row = [c.x, c.y, c.z, n.x, n.y, n.z];
        let r = (p - *q).dot(n);
        for j in 0..6 {
            b[j] -= row[j] * r;
            for k in 0..6 {
                a[j][k] += row[j] * row[k];
            }
        }
    }
    match solve(a, b) {
        Some(x) => Similarity {
            rotation: glam::DQuat::from_scaled_axis(DVec3::new(x[0], x[1], x[2])),
            translation: DVec3::new(x[3], x[4], x[5]),
            scale: 1.0,
        },
        // Degenerate (e.g. a plane: sliding along it is free): stay.
        None => Similarity::IDENTITY,
    }
}

/// `a x = b` by Gaussian elimination with partial pivoting; `None` when singular.
pub(crate) fn solve<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    let scale = (0..N).map(|i| a[i][i].abs()).fold(0.0, f64::max);
    for col in 0..N {
        let piv = (col..N).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() <= 1e-12 * scale.max(1e-300) {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        let pivot = a[col];
        for r in col + 1..N {
            let f = a[r][col] / pivot[col];
            for (v, p) in a[r].iter_mut().zip(pivot).skip(col) {
                *v -= f * p;
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0; N];
    for r in (0..N).rev() {
        let s: f64 = (r + 1..N).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    /// A bumpy, asymmetric patch (so the alignment is unique).
    fn patch(n: usize) -> Vec<DVec3> {
        let mut v = Vec::new();
        let h = 2.0 / n as f64;
        for i in 0..n {
            for j in 0..n {
                let (x, y) = (i as f64 * h - 1.0, j as f64 * h - 1.0);
                v.push(DVec3::new(
                    x,
                    y,
                    0.6 * (-(x * x + 2.0 * y * y) * 3.0).exp() + 0.2 * x * y + 0.1 * x,
                ));
            }
        }
        v
    }

    /// Normals of the patch's height field by central differences.
    fn patch_normals(points: &[DVec3]) -> Vec<DVec3> {
        let z = |x: f64, y: f64| 0.6 * (-(x * x + 2.0 * y * y) * 3.0).exp() + 0.2 * x * y + 0.1 * x;
        let e = 1e-6;
        points
            .iter()
            .map(|p| {
                let dx = (z(p.x + e, p.y) - z(p.x - e, p.y)) / (2.0 * e);
                let dy = (z(p.x, p.y + e) - z(p.x, p.y - e)) / (2.0 * e);
                DVec3::new(-dx, -dy, 1.0).normalize()
            })
            .collect()
    }

    #[test]
    fn recovers_a_small_rigid_motion() {
        // The source is a coarse sampling, the target a fine one: nearest
        // points are then within 1/300 of the true correspondents.
        let target = patch(300);
        let motion = Similarity {
            rotation: DQuat::from_euler(glam::EulerRot::XYZ, 0.03, -0.04, 0.02),
            translation: DVec3::new(0.02, -0.01, 0.03),
            scale: 1.0,
        };
        // The source covers the middle of the target only, so that no
        // source point hangs over the target's border after the motion.
        let source: Vec<DVec3> = patch(61)
            .iter()
            .filter(|p| p.x.abs() <= 0.8 && p.y.abs() <= 0.8)
            .map(|p| motion.apply(*p))
            .collect();
        let normals = patch_normals(&target);
        let tree = KdTree::new(&target);
        // Point to plane converges in a few iterations; point to point
        // gets there slowly (and is only checked for progress).
        let r = icp(&source, &tree, Some(&normals), &IcpOptions::default());
        assert!(r.rms_before > 0.02);
        assert!(r.rms_after < 4e-3 && r.iterations < 30, "{r:?}");
        for p in source.iter().step_by(97) {
            let back = r.transform.apply(*p);
            let truth = motion.rotation.inverse() * (*p - motion.translation);
            assert!((back - truth).length() < 1e-3, "{back} vs {truth}");
        }
        assert_eq!(r.transform.scale, 1.0);
        let pp = icp(&source, &tree, None, &IcpOptions::default());
        assert!(pp.rms_after < pp.rms_before / 5.0, "{pp:?}");
    }

    #[test]
    fn aligned_input_stays_put() {
        let target = patch(50);
        for normals in [None, Some(patch_normals(&target))] {
            let r = icp(
                &target,
                &KdTree::new(&target),
                normals.as_deref(),
                &IcpOptions::default(),
            );
            assert_eq!(r.rms_before, 0.0);
            assert!(r.transform.translation.length() < 1e-12);
        }
    }
}
