//! Scoring: the share of the template the scan explains, the share of the scan the template
//! covers (both within the inlier distance, normals agreeing), and their harmonic mean.
use super::problem::Problem;
use super::{Alignment, GlobalOptions, Oriented};
use crate::registration::align::Similarity;

impl Problem<'_> {
    /// The alignment `t` scored on the template points `idx` and the scan points `scan_idx`.
    pub(super) fn score(&self, t: &Similarity, idx: &[usize], scan_idx: &[usize]) -> Alignment {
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
