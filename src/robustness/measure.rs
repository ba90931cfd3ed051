//! The suite's measures beyond `imface eval`'s: how well a fit completes the face where its
//! scan has no data, and whether it draws a shell there.
use super::{mm_per_unit, scan_mesh};
use anyhow::Result;
use imface_data::preprocess::config::PreprocessConfig;
use imface_eval::pairing::Pair;
use imface_geometry::partitioning::bvh::Bvh;
use imface_geometry::sampling::sample_points;
use imface_geometry::support::Support;
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;

/// A point of the fitted surface this far (mm) from both the scan and the codes-only fit's
/// surface is shell: surface that neither the data nor the model's completion put there.
pub const SHELL_MM: f64 = 10.0;

/// A point of the true face this far (mm) from the variant's scan, or over none of its
/// surface, is one the variant lacks: the completion is measured there.
const MISSING_MM: f64 = 1.0;

/// One scan's completion and shell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScanExtras {
    /// Mean distance (mm) from the true face where the scan has no data to the fitted
    /// surface; `None` where the scan lacks less than 1 % of the true face.
    pub completion_mm: Option<f64>,
    /// Percent of the fitted surface that is shell (see [`SHELL_MM`]).
    pub shell_percent: f64,
    /// The farthest shell point's distance to the nearer of the scan and the codes-only fit
    /// (mm; 0 without shell).
    pub shell_max_mm: f64,
}

/// The completion and shell of each pair's fit: `truth` holds the unmodified scans
/// (preprocessed at the standard crop), `codes_dir` the codes-only fits' meshes.
pub fn extras(
    pairs: &[Pair],
    truth: &Path,
    codes_dir: &Path,
    pre: &PreprocessConfig,
    points: usize,
) -> Result<Vec<ScanExtras>> {
    let mm = mm_per_unit(pre);
    pairs
        .iter()
        .map(|p| {
            let scan = imface_data::io::read_mesh(&p.gt)?;
            let fitted = imface_data::io::read_mesh(&p.pred)?;
            let true_face = scan_mesh(truth, &p.id)?;
            let codes = scan_mesh(codes_dir, &p.id)?;
            Ok(ScanExtras {
                completion_mm: completion_mm(&true_face, &scan, &fitted, mm, points)?,
                ..shell(&fitted, &scan, &codes, mm, points)?
            })
        })
        .collect()
}

/// The distance from `q` to the surface of `bvh` (infinite for an empty one).
fn distance(bvh: &Bvh, q: glam::DVec3) -> f64 {
    bvh.closest(q)
        .map_or(f64::INFINITY, |c| c.distance_squared.sqrt())
}

/// Mean distance (mm) from the samples of `true_face` that `scan` lacks to `fitted`.
fn completion_mm(
    true_face: &imface_geometry::TriMesh,
    scan: &imface_geometry::TriMesh,
    fitted: &imface_geometry::TriMesh,
    mm: f64,
    points: usize,
) -> Result<Option<f64>> {
    let samples = sample_points(true_face, points, 1)?;
    let support = Support::of_mesh(scan);
    let missing: Vec<_> = samples
        .par_iter()
        .filter(|q| {
            support
                .locate(**q)
                .is_none_or(|l| !l.supported || l.distance * mm > MISSING_MM)
        })
        .copied()
        .collect();
    if (missing.len() as f64) < 0.01 * samples.len() as f64 {
        return Ok(None);
    }
    let bvh = Bvh::new(fitted);
    let total: f64 = missing.par_iter().map(|q| distance(&bvh, *q)).sum();
    Ok(Some(total / missing.len() as f64 * mm))
}

/// The shell of `fitted` against `scan` and the codes-only fit `codes`.
fn shell(
    fitted: &imface_geometry::TriMesh,
    scan: &imface_geometry::TriMesh,
    codes: &imface_geometry::TriMesh,
    mm: f64,
    points: usize,
) -> Result<ScanExtras> {
    let samples = sample_points(fitted, points, 2)?;
    let (to_scan, to_codes) = (Bvh::new(scan), Bvh::new(codes));
    let far: Vec<f64> = samples
        .par_iter()
        .map(|q| mm * distance(&to_scan, *q).min(distance(&to_codes, *q)))
        .filter(|d| *d > SHELL_MM)
        .collect();
    Ok(ScanExtras {
        completion_mm: None,
        shell_percent: 100.0 * far.len() as f64 / samples.len() as f64,
        shell_max_mm: far.iter().copied().fold(0.0, f64::max),
    })
}
