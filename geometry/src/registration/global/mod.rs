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
//!
//! The files follow the method: `rotations` (the starts' rotations), `problem` (the search's
//! fixed inputs), `matching` (one round's pairs), `rounds` (the coarse rounds and the
//! refinement), `score`, and `search`, which strings them together; the types they share are
//! here.
mod matching;
mod problem;
mod rotations;
mod rounds;
mod score;
mod search;

pub use problem::distinct_poses;
pub use rotations::{rotation_degrees, shoemake, super_fibonacci};
pub use rounds::refine_alignment;
pub use score::inlier_share;
pub use search::align_template;

use crate::registration::align::Similarity;
use glam::DVec3;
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
