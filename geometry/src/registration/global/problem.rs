//! The search's fixed inputs (template, scan, their k-d trees, the template's centroid and
//! rim), and when two alignments count as distinct poses.
use super::rotations::rotation_degrees;
use super::{GlobalOptions, Oriented, centroid};
use crate::partitioning::nearest::KdTree;
use crate::registration::align::Similarity;
use glam::DVec3;

/// The search's fixed inputs.
pub(super) struct Problem<'a> {
    pub(super) template: Oriented<'a>,
    pub(super) scan: Oriented<'a>,
    pub(super) scan_tree: KdTree,
    pub(super) template_tree: KdTree,
    pub(super) template_centroid: DVec3,
    pub(super) rim_radius: f64,
    pub(super) opts: &'a GlobalOptions,
}

impl<'a> Problem<'a> {
    pub(super) fn new(
        template: Oriented<'a>,
        scan: Oriented<'a>,
        opts: &'a GlobalOptions,
    ) -> Option<Self> {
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

impl Problem<'_> {
    pub(super) fn distinct(&self, a: &Similarity, b: &Similarity) -> bool {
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
