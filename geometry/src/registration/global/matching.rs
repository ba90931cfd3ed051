//! Matching: one round's closest-point pairs, template points to the scan (trimmed beyond a
//! few medians) and scan points to the template (near its surface, off its rim).
use super::problem::Problem;
use crate::registration::align::Similarity;
use glam::DVec3;

/// A template point matched to a scan point, with the normal its distance is measured along
/// (the scan's for a template point's match, the template's for a scan point's).
#[derive(Debug, Clone, Copy)]
pub(super) struct Pair {
    pub(super) template: DVec3,
    pub(super) scan: DVec3,
    pub(super) normal: Option<DVec3>,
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

impl Problem<'_> {
    /// Template points `idx` matched to the scan under `t`, trimmed.
    pub(super) fn template_matches(&self, t: &Similarity, idx: &[usize]) -> Vec<Pair> {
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
    pub(super) fn scan_matches(&self, t: &Similarity, idx: &[usize]) -> Vec<Pair> {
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
}
