//! The ICP rounds: one round's update (point to plane where there are normals, else point to
//! point; the scale fixed or free), the coarse rounds at a start's scale, and the refinement
//! with the scale free, matching both ways.
use super::matching::Pair;
use super::problem::Problem;
use super::rotations::rotation_degrees;
use super::{Alignment, GlobalOptions, Oriented, strided};
use crate::registration::align::{Similarity, fit};
use crate::registration::icp::solve;
use glam::{DQuat, DVec3};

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

impl Problem<'_> {
    /// `rounds` rigid rounds at the start's scale from `start`.
    pub(super) fn coarse(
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
    pub(super) fn refine(
        &self,
        start: Similarity,
        idx: &[usize],
        scan_idx: &[usize],
    ) -> Similarity {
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
}

/// The refinement and score of [`align_template`] from a known start (template to scan):
/// the alignment it settles in. `None` when either has fewer than 3 points.
///
/// [`align_template`]: super::align_template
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
