//! The evaluation protocol of the paper over directories of meshes:
//! for each scan, 150,000 points sampled on the reconstruction and on the
//! preprocessed ground truth, rigid ICP of the reconstruction's samples
//! onto the ground truth's (point to plane, see [`imface_geometry::registration::icp`]), then the
//! [`imface_geometry::metrics`] in mm; per scan and the mean, as CSV, Markdown and
//! JSON.
//!
//! Each scan is measured three times: over all the reconstruction's samples (`metrics`); with
//! the samples over the scan's openings left out of the reconstruction-to-scan direction
//! (`openings_excluded`): those whose closest point on the scan lies on the rim of a hole,
//! the eyes and the mouth ([`imface_geometry::openings`]; past the outline still counts); and
//! with the samples past the scan's outline left out as well (`within_scan`: Turk and Levoy's
//! rule on every boundary, the comparison over the area the scan covers).
//! The paper's ground truth bridges the openings, so its figures compare with the second; the
//! first also charges a model for closing a mouth the scan has no surface in. The third is for
//! scans that end inside the crop sphere: an SDF signed front and back (the samples' sign
//! rule) has a zero set that must cross the whole ball, so its surface goes on from the scan's
//! outline to the sphere whatever the model, and the second charges that strip's distance to
//! the outline (on FaceScape's heads the scans fill the sphere nearly to its rim; the ICT
//! kit's face area ends inside it on many faces, QUALITY.md "The floor and the outline").
//!
//! Each scan is also aligned a second way, robustly (`robust`): ICP on the matches the
//! reconstruction shares with the scan only (a reconstruction sample is matched where its
//! closest point on the scan lies inside the surface, not on the outline nor on a rim, and
//! matches beyond three times the round's median distance are trimmed:
//! [`imface_geometry::registration::icp::icp_robust`]), then measured over all its samples and
//! within the scan. The authors' ICP aligns every sample, so surface a model puts where a
//! narrower scan has none (a brim past its outline) rotates a well-fitted face off its scan;
//! the robust figure within the scan is the one that measures the face the scan saw.
//!
//! Each scan also gets its normal error ([`imface_geometry::metrics::normal_error_deg`]), the
//! openings left out the same way: the figure that sees a bumpy texture over the right shape.
//!
//! Both directories use the layout of the preprocessed data,
//! `<root>/<identity>/<expression>/mesh.obj` (or `mesh.ply`). A scan whose
//! mesh cannot be read or sampled is reported as failed, naming the file,
//! and the others still finish.
use glam::DVec3;
use imface_data::io::{atomic, read_mesh};
use imface_geometry::metrics::{
    Metrics, from_distances, mean_metrics, nearest_distances_mm, normal_angles_deg,
    normal_error_deg,
};
use imface_geometry::openings::{Closest, Openings};
use imface_geometry::partitioning::nearest::KdTree;
use imface_geometry::registration::icp::{
    IcpOptions, IcpResult, ROBUST_MEDIAN_FACTOR, Trim, icp, icp_robust,
};
use imface_geometry::sampling::sample_with_normals;
use imface_run::error::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The report as CSV, one row per scan and the mean, in the output directory.
pub const CSV: &str = "metrics.csv";
/// The report as a Markdown table.
pub const MARKDOWN: &str = "metrics.md";
/// The whole [`EvalReport`] as JSON.
pub const JSON: &str = "metrics.json";

/// The evaluation protocol's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EvalOptions {
    /// Points sampled on each mesh.
    pub points: usize,
    /// Seed of the surface samples (the same for prediction and ground truth).
    pub seed: u64,
    /// F-score threshold.
    pub threshold_mm: f64,
    /// Length of one normalised unit (100 mm for the preprocessed data).
    pub mm_per_unit: f64,
    /// Rigid ICP before measuring (`None`: measure as given; the robust figures then too).
    #[serde(skip)]
    pub icp: Option<IcpOptions>,
    /// The robust alignment's outlier rule: matches beyond this many times the round's
    /// median distance are left out of its fit (never those within `threshold_mm`).
    pub robust_median_factor: f64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            points: 150_000,
            seed: 0,
            threshold_mm: 1.0,
            mm_per_unit: 100.0,
            icp: Some(IcpOptions::default()),
            robust_median_factor: ROBUST_MEDIAN_FACTOR,
        }
    }
}

/// A reconstruction and its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Pair {
    /// `<identity>/<expression>`.
    pub id: String,
    /// The reconstruction's mesh file.
    pub pred: PathBuf,
    /// The ground truth's mesh file.
    pub gt: PathBuf,
}

/// One scan's evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScanResult {
    /// `<identity>/<expression>`.
    pub id: String,
    /// The reconstruction's mesh file.
    pub pred: PathBuf,
    /// The ground truth's mesh file.
    pub gt: PathBuf,
    /// Chamfer distance and F-score (after ICP, when enabled).
    #[serde(flatten)]
    pub metrics: Metrics,
    /// The same with the reconstruction's samples over the scan's openings (closest point on
    /// the rim of a hole) left out of rec -> gt and the precision.
    pub openings_excluded: Metrics,
    /// The same with the samples past the scan's outline (closest point on the outline) left
    /// out too: the reconstruction measured over the area the scan covers.
    pub within_scan: Metrics,
    /// Mean angle (degrees) between the normals of nearest samples, both directions averaged,
    /// the reconstruction's samples over the openings left out as in `openings_excluded`.
    pub normal_error_deg: f64,
    /// Percent of the reconstruction's samples left out of `openings_excluded`.
    pub excluded_percent: f64,
    /// Percent of the reconstruction's samples past the scan's outline (closest point on
    /// it; counted in `metrics` and `openings_excluded`, left out of `within_scan`): a face
    /// wider or taller than the scan.
    pub past_outline_percent: f64,
    /// The reconstruction aligned robustly (on the matches it shares with the scan) instead.
    pub robust: RobustResult,
    /// ICP iterations run (0 without ICP).
    pub icp_iterations: usize,
    /// RMS nearest distance of the ICP subsample before and after, mm.
    pub icp_rms_before_mm: f64,
    /// RMS nearest distance of the ICP subsample after ICP, mm (NaN without ICP).
    pub icp_rms_after_mm: f64,
    /// Wall time of the scan's evaluation.
    pub seconds: f64,
}

/// A scan measured after the robust alignment ([`icp_robust`], see the module comment).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RobustResult {
    /// Over all the reconstruction's samples, as `ScanResult::metrics`.
    pub metrics: Metrics,
    /// Within the scan, as `ScanResult::within_scan`: the figure to quote for a scan that
    /// covers less than the crop sphere.
    pub within_scan: Metrics,
    /// Rounds of the robust ICP (0 without ICP).
    pub icp_iterations: usize,
    /// RMS distance of the matches it kept after its last round, mm (NaN without ICP).
    pub icp_rms_after_mm: f64,
}

/// A scan that could not be evaluated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FailedScan {
    /// `<identity>/<expression>`.
    pub id: String,
    /// Why, with its cause chain.
    pub error: String,
}

/// The evaluation of a set of scans (`metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// The settings it ran with.
    pub options: EvalOptions,
    /// Whether the reconstructions were aligned by ICP first.
    pub icp: bool,
    /// Mean over the scans that succeeded.
    pub mean: Option<Metrics>,
    /// Mean of the scans' `openings_excluded`.
    pub mean_openings_excluded: Option<Metrics>,
    /// Mean of the scans' `within_scan`.
    pub mean_within_scan: Option<Metrics>,
    /// Mean of the scans' `normal_error_deg`.
    pub mean_normal_error_deg: Option<f64>,
    /// Mean of the scans' `robust.metrics`.
    pub mean_robust: Option<Metrics>,
    /// Mean of the scans' `robust.within_scan`.
    pub mean_robust_within_scan: Option<Metrics>,
    /// Every scan evaluated, in input order.
    pub scans: Vec<ScanResult>,
    /// The scans that failed.
    pub failed: Vec<FailedScan>,
}

/// The scan meshes under `root`: `<identity>/<expression>` -> mesh file.
pub fn scan_meshes(root: &Path) -> Result<BTreeMap<String, PathBuf>> {
    if !root.is_dir() {
        bail!("{}: not a directory", root.display());
    }
    let mut out = BTreeMap::new();
    for identity in sorted_dirs(root)? {
        for expression in sorted_dirs(&identity)? {
            if let Some(mesh) = imface_data::mesh_file::find_in(&expression) {
                let name = |p: &Path| {
                    p.file_name()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .into_owned()
                };
                let id = imface_data::ScanId::new(name(&identity), name(&expression));
                out.insert(id.to_string(), mesh);
            }
        }
    }
    Ok(out)
}

/// The directories in `dir` (symlinks to directories included), sorted.
pub(crate) fn sorted_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot list", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

/// Matches reconstructions to ground truths by scan id. Unless
/// `allow_missing`, both sets must be equal; the error lists the
/// differences.
pub fn pair_up(pred: &Path, gt: &Path, allow_missing: bool) -> Result<Vec<Pair>> {
    let p = scan_meshes(pred)?;
    let g = scan_meshes(gt)?;
    if g.is_empty() {
        bail!(
            "{}: no ground-truth meshes (expected <identity>/<expression>/mesh.obj or mesh.ply)",
            gt.display()
        );
    }
    let no_pred: Vec<&String> = g.keys().filter(|k| !p.contains_key(*k)).collect();
    let no_gt: Vec<&String> = p.keys().filter(|k| !g.contains_key(*k)).collect();
    let list = |v: &[&String]| {
        let mut s = v
            .iter()
            .take(10)
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join(", ");
        if v.len() > 10 {
            let _ = write!(s, " and {} more", v.len() - 10);
        }
        s
    };
    if !allow_missing && (!no_pred.is_empty() || !no_gt.is_empty()) {
        let mut msg = String::from("the reconstructions and the ground truth do not match");
        if !no_pred.is_empty() {
            let _ = write!(
                msg,
                "; {} scans have no reconstruction in {}: {}",
                no_pred.len(),
                pred.display(),
                list(&no_pred)
            );
        }
        if !no_gt.is_empty() {
            let _ = write!(
                msg,
                "; {} reconstructions have no ground truth in {}: {}",
                no_gt.len(),
                gt.display(),
                list(&no_gt)
            );
        }
        bail!("{msg} (--allow-missing evaluates the scans present in both)");
    }
    if !no_pred.is_empty() {
        tracing::warn!(
            "{} scans have no reconstruction: {}",
            no_pred.len(),
            list(&no_pred)
        );
    }
    let pairs: Vec<Pair> = g
        .into_iter()
        .filter_map(|(id, gt)| {
            let pred = p.get(&id)?.clone();
            Some(Pair { id, pred, gt })
        })
        .collect();
    if pairs.is_empty() {
        bail!(
            "no scan has both a reconstruction in {} and a ground truth in {}",
            pred.display(),
            gt.display()
        );
    }
    Ok(pairs)
}

/// Vertices farther than this from the origin (normalised units: 100 km) are errors.
const MAX_COORDINATE: f64 = 1e6;

/// Evaluates one pair.
pub fn evaluate_pair(pair: &Pair, opts: &EvalOptions) -> Result<ScanResult> {
    let t = Instant::now();
    let load = |p: &Path, seed: u64| -> Result<_> {
        let mesh = read_mesh(p)?;
        // Readers reject non-finite coordinates; a finite but absurd one (1e39) would still
        // turn areas, ICP and distances into inf and NaN.
        if let Some((i, v)) = mesh
            .vertices
            .iter()
            .enumerate()
            .find(|(_, v)| v.abs().max_element() > MAX_COORDINATE)
        {
            bail!(
                "{}: vertex {} at ({}, {}, {}) is more than {MAX_COORDINATE:e} units from the origin: not a face in the scans' frame",
                p.display(),
                i + 1,
                v.x,
                v.y,
                v.z
            );
        }
        let samples = sample_with_normals(&mesh, opts.points, seed)
            .with_context(|| format!("{}", p.display()))?;
        Ok((mesh, samples))
    };
    let (_, rec) = load(&pair.pred, opts.seed)?;
    // The same seed on both: identical meshes get identical samples and
    // score exactly 0 mm / 100 %; different meshes get unrelated samples
    // anyway. (Independent samples of one surface score about half the
    // sample spacing, the protocol's floor: a face meshed from its scan's
    // exact SDF at 256^3, the same surface to ~0.01 mm, measures 0.28 mm
    // against the scan at 150k points and 0.145 at 600k; QUALITY.md.)
    let (gt_mesh, gt) = load(&pair.gt, opts.seed)?;
    let gt_tree = KdTree::new(&gt.points);
    let openings = Openings::of(&gt_mesh);
    let gt_side = GroundTruth {
        id: &pair.id,
        samples: &gt,
        tree: &gt_tree,
        openings: &openings,
    };
    let aligned = |r: Option<IcpResult>| -> (Vec<DVec3>, Vec<DVec3>) {
        match r {
            Some(r) => (
                rec.points.iter().map(|p| r.transform.apply(*p)).collect(),
                rec.normals
                    .iter()
                    .map(|n| r.transform.rotation * *n)
                    .collect(),
            ),
            None => (rec.points.clone(), rec.normals.clone()),
        }
    };
    let authors = opts
        .icp
        .as_ref()
        .map(|o| icp(&rec.points, &gt_tree, Some(&gt.normals), o));
    let (points, normals) = aligned(authors);
    let m = gt_side.measure(&points, &normals, opts);
    let robust_icp = opts.icp.as_ref().map(|o| {
        let trim = Trim {
            median_factor: opts.robust_median_factor,
            floor: opts.threshold_mm / opts.mm_per_unit,
        };
        icp_robust(&rec.points, &gt_tree, Some(&gt.normals), o, &trim, |p| {
            openings.supports(p)
        })
    });
    let (points, normals) = aligned(robust_icp);
    let r = gt_side.measure(&points, &normals, opts);
    let (it, before, after) = authors.map_or((0, f64::NAN, f64::NAN), |r| {
        (r.iterations, r.rms_before, r.rms_after)
    });
    Ok(ScanResult {
        id: pair.id.clone(),
        pred: pair.pred.clone(),
        gt: pair.gt.clone(),
        metrics: m.metrics,
        openings_excluded: m.openings_excluded,
        within_scan: m.within_scan,
        normal_error_deg: m.normal_error_deg,
        excluded_percent: m.excluded_percent,
        past_outline_percent: m.past_outline_percent,
        robust: RobustResult {
            metrics: r.metrics,
            within_scan: r.within_scan,
            icp_iterations: robust_icp.map_or(0, |r| r.iterations),
            icp_rms_after_mm: robust_icp.map_or(f64::NAN, |r| r.rms_after * opts.mm_per_unit),
        },
        icp_iterations: it,
        icp_rms_before_mm: before * opts.mm_per_unit,
        icp_rms_after_mm: after * opts.mm_per_unit,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// A scan's side of the comparison: its samples, their tree and its openings.
struct GroundTruth<'a> {
    id: &'a str,
    samples: &'a imface_geometry::sampling::Samples,
    tree: &'a KdTree,
    openings: &'a Openings,
}

/// What one alignment of a reconstruction measures (the fields of [`ScanResult`]).
struct Measured {
    metrics: Metrics,
    openings_excluded: Metrics,
    within_scan: Metrics,
    normal_error_deg: f64,
    excluded_percent: f64,
    past_outline_percent: f64,
}

impl GroundTruth<'_> {
    /// The three figures and the normal error of the reconstruction's samples `rec_points`
    /// (with their normals) where they stand.
    fn measure(&self, rec_points: &[DVec3], rec_normals: &[DVec3], opts: &EvalOptions) -> Measured {
        let gt = self.samples;
        let rec_tree = KdTree::new(rec_points);
        // One search per point and direction: its distance and its nearest point's normal.
        let (nearest_rec, nearest_gt) = (
            rec_tree.nearest_each(&gt.points),
            self.tree.nearest_each(rec_points),
        );
        let gt_to_rec = nearest_distances_mm(&nearest_rec, opts.mm_per_unit);
        let rec_to_gt = nearest_distances_mm(&nearest_gt, opts.mm_per_unit);
        let metrics = from_distances(&gt_to_rec, &rec_to_gt, opts.threshold_mm);
        let closest: Vec<Option<Closest>> = rec_points
            .par_iter()
            .map(|p| self.openings.closest(*p))
            .collect();
        let share = |c: Closest| {
            100.0 * closest.iter().filter(|x| **x == Some(c)).count() as f64
                / rec_points.len() as f64
        };
        let kept = |values: &[f64], leave_out: &[Closest]| -> Vec<f64> {
            values
                .iter()
                .zip(&closest)
                .filter_map(|(d, c)| (!c.is_some_and(|c| leave_out.contains(&c))).then_some(*d))
                .collect()
        };
        let rec_to_gt_angles = normal_angles_deg(&nearest_gt, &gt.normals, rec_normals);
        let (mut rec_to_surface, mut rec_to_surface_angles) = (
            kept(&rec_to_gt, &[Closest::Opening]),
            kept(&rec_to_gt_angles, &[Closest::Opening]),
        );
        if rec_to_surface.is_empty() {
            // A reconstruction entirely over a hole has nothing left to measure: count it all
            // rather than report a mean of nothing.
            tracing::warn!(scan = %self.id, "every sample of the reconstruction lies over an opening of the scan; counting them all");
            rec_to_surface = rec_to_gt.clone();
            rec_to_surface_angles = rec_to_gt_angles;
        }
        let openings_excluded = from_distances(&gt_to_rec, &rec_to_surface, opts.threshold_mm);
        let mut rec_within = kept(&rec_to_gt, &[Closest::Opening, Closest::Outline]);
        if rec_within.is_empty() {
            // As above: count what the openings figure counts rather than a mean of nothing.
            tracing::warn!(scan = %self.id, "every sample of the reconstruction lies past the scan's boundaries; counting those past its outline");
            rec_within = rec_to_surface.clone();
        }
        let within_scan = from_distances(&gt_to_rec, &rec_within, opts.threshold_mm);
        let gt_to_rec_angles = normal_angles_deg(&nearest_rec, rec_normals, &gt.normals);
        Measured {
            metrics,
            openings_excluded,
            within_scan,
            normal_error_deg: normal_error_deg(&gt_to_rec_angles, &rec_to_surface_angles),
            excluded_percent: share(Closest::Opening),
            past_outline_percent: share(Closest::Outline),
        }
    }
}

/// Evaluates all pairs (in parallel, with a progress bar).
pub fn evaluate(pairs: &[Pair], opts: &EvalOptions) -> EvalReport {
    let bar = ProgressBar::new(pairs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("eval {bar:40} {pos}/{len} scans [{elapsed_precise} < {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let results: Vec<(String, Result<ScanResult>)> = pairs
        .par_iter()
        .map(|p| {
            let r = evaluate_pair(p, opts);
            match &r {
                Ok(s) => tracing::debug!(id = %s.id, chamfer_mm = s.metrics.chamfer_mm, fscore = s.metrics.fscore, "evaluated"),
                Err(e) => tracing::warn!("{}: {e:#}", p.id),
            }
            bar.inc(1);
            (p.id.clone(), r)
        })
        .collect();
    bar.finish_and_clear();
    let mut scans = Vec::new();
    let mut failed = Vec::new();
    for (id, r) in results {
        match r {
            Ok(s) => scans.push(s),
            Err(e) => failed.push(FailedScan {
                id,
                error: format!("{e:#}"),
            }),
        }
    }
    let all: Vec<Metrics> = scans.iter().map(|s| s.metrics).collect();
    let excluded: Vec<Metrics> = scans.iter().map(|s| s.openings_excluded).collect();
    let within: Vec<Metrics> = scans.iter().map(|s| s.within_scan).collect();
    let angles = scans.iter().map(|s| s.normal_error_deg);
    let robust: Vec<Metrics> = scans.iter().map(|s| s.robust.metrics).collect();
    let robust_within: Vec<Metrics> = scans.iter().map(|s| s.robust.within_scan).collect();
    EvalReport {
        options: *opts,
        icp: opts.icp.is_some(),
        mean: mean_metrics(&all),
        mean_openings_excluded: mean_metrics(&excluded),
        mean_within_scan: mean_metrics(&within),
        mean_normal_error_deg: (!scans.is_empty())
            .then(|| angles.sum::<f64>() / scans.len() as f64),
        mean_robust: mean_metrics(&robust),
        mean_robust_within_scan: mean_metrics(&robust_within),
        scans,
        failed,
    }
}

/// One row of the report: a scan's or the mean's three measures and normal error.
struct Row<'a> {
    id: String,
    all: &'a Metrics,
    openings_excluded: &'a Metrics,
    within_scan: &'a Metrics,
    normal_error_deg: f64,
    robust: &'a Metrics,
    robust_within_scan: &'a Metrics,
    icp_iterations: String,
}

/// The mean's row (when any scan succeeded), then one row per scan.
fn rows(r: &EvalReport) -> (Option<Row<'_>>, Vec<Row<'_>>) {
    let mean = match (
        &r.mean,
        &r.mean_openings_excluded,
        &r.mean_within_scan,
        r.mean_normal_error_deg,
        (&r.mean_robust, &r.mean_robust_within_scan),
    ) {
        (Some(m), Some(x), Some(w), Some(a), (Some(rm), Some(rw))) => Some(Row {
            id: "mean".into(),
            all: m,
            openings_excluded: x,
            within_scan: w,
            normal_error_deg: a,
            robust: rm,
            robust_within_scan: rw,
            icp_iterations: String::new(),
        }),
        _ => None,
    };
    let scans = r
        .scans
        .iter()
        .map(|x| Row {
            id: x.id.clone(),
            all: &x.metrics,
            openings_excluded: &x.openings_excluded,
            within_scan: &x.within_scan,
            normal_error_deg: x.normal_error_deg,
            robust: &x.robust.metrics,
            robust_within_scan: &x.robust.within_scan,
            icp_iterations: x.icp_iterations.to_string(),
        })
        .collect();
    (mean, scans)
}

/// The report as CSV: one row per scan, then `mean`.
pub fn to_csv(r: &EvalReport) -> String {
    let mut s = String::from(
        "id,chamfer_mm,gt_to_rec_mm,rec_to_gt_mm,precision,recall,fscore,icp_iterations,\
         chamfer_openings_excluded_mm,rec_to_gt_openings_excluded_mm,fscore_openings_excluded,\
         chamfer_within_scan_mm,rec_to_gt_within_scan_mm,fscore_within_scan,normal_error_deg,\
         chamfer_robust_mm,fscore_robust,chamfer_robust_within_scan_mm,fscore_robust_within_scan\n",
    );
    let row = |s: &mut String, r: &Row| {
        let (m, x, w) = (r.all, r.openings_excluded, r.within_scan);
        let _ = writeln!(
            s,
            "{},{:.6},{:.6},{:.6},{:.4},{:.4},{:.4},{},{:.6},{:.6},{:.4},{:.6},{:.6},{:.4},{:.4},{:.6},{:.4},{:.6},{:.4}",
            r.id,
            m.chamfer_mm,
            m.gt_to_rec_mm,
            m.rec_to_gt_mm,
            m.precision,
            m.recall,
            m.fscore,
            r.icp_iterations,
            x.chamfer_mm,
            x.rec_to_gt_mm,
            x.fscore,
            w.chamfer_mm,
            w.rec_to_gt_mm,
            w.fscore,
            r.normal_error_deg,
            r.robust.chamfer_mm,
            r.robust.fscore,
            r.robust_within_scan.chamfer_mm,
            r.robust_within_scan.fscore
        );
    };
    let (mean, scans) = rows(r);
    for x in &scans {
        row(&mut s, x);
    }
    if let Some(m) = &mean {
        row(&mut s, m);
    }
    s
}

/// The report as a Markdown table (mean first), then the failures.
pub fn to_markdown(r: &EvalReport) -> String {
    let mut s = format!(
        "Chamfer distance and F-score at {} mm, {} points per mesh, {}.\n\n",
        r.options.threshold_mm,
        r.options.points,
        if r.icp {
            "after rigid ICP"
        } else {
            "without ICP"
        }
    );
    s.push_str(
        "\"Openings excluded\" leaves out the reconstruction's samples over the scan's openings \
         (closest point on the rim of a hole; past the outline still counts), and so does the \
         normal error, the mean angle between the normals of nearest samples; \"within the \
         scan\" leaves out those past the scan's outline too. \"Robust\" aligns the \
         reconstruction on the matches it shares with the scan instead (closest point inside \
         the scan, outliers past three median distances trimmed), so that surface where the \
         scan has none cannot pull the face off it; quote the robust figure within the scan \
         for scans that cover less than the crop sphere.\n\n",
    );
    s.push_str("| scan | Chamfer (mm) | gt->rec (mm) | rec->gt (mm) | precision (%) | recall (%) | F-score (%) | Chamfer, openings excluded (mm) | F-score, openings excluded (%) | Chamfer, within the scan (mm) | F-score, within the scan (%) | normal error (deg) | Chamfer, robust (mm) | F-score, robust (%) | Chamfer, robust within the scan (mm) | F-score, robust within the scan (%) |\n");
    s.push_str(
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let row = |s: &mut String, id: &str, r: &Row| {
        let (m, x, w) = (r.all, r.openings_excluded, r.within_scan);
        let _ = writeln!(
            s,
            "| {id} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {:.2} | {:.3} | {:.2} | {:.3} | {:.2} | {:.2} | {:.3} | {:.2} | {:.3} | {:.2} |",
            m.chamfer_mm,
            m.gt_to_rec_mm,
            m.rec_to_gt_mm,
            m.precision,
            m.recall,
            m.fscore,
            x.chamfer_mm,
            x.fscore,
            w.chamfer_mm,
            w.fscore,
            r.normal_error_deg,
            r.robust.chamfer_mm,
            r.robust.fscore,
            r.robust_within_scan.chamfer_mm,
            r.robust_within_scan.fscore
        );
    };
    let (mean, scans) = rows(r);
    if let Some(m) = &mean {
        row(&mut s, &format!("**mean of {}**", r.scans.len()), m);
    }
    for x in &scans {
        row(&mut s, &x.id, x);
    }
    if !r.failed.is_empty() {
        let _ = writeln!(s, "\n{} scans failed:\n", r.failed.len());
        for f in &r.failed {
            let _ = writeln!(s, "- {}: {}", f.id, f.error);
        }
    }
    s
}

/// Writes `metrics.csv`, `metrics.md` and `metrics.json` into `dir`,
/// atomically.
pub fn write_report(dir: &Path, r: &EvalReport) -> Result<()> {
    atomic::write_bytes(&dir.join(CSV), to_csv(r).as_bytes())?;
    atomic::write_bytes(&dir.join(MARKDOWN), to_markdown(r).as_bytes())?;
    atomic::write_json(&dir.join(JSON), r)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;
    use imface_data::io::write_mesh;
    use imface_geometry::TriMesh;

    /// A bumpy height-field patch, in normalised units.
    fn patch(offset: DVec3) -> TriMesh {
        height_field(40, 40, offset)
    }

    /// [`patch`] on a grid of `nx` x `ny` cells.
    fn height_field(nx: usize, ny: usize, offset: DVec3) -> TriMesh {
        let mut m = TriMesh::height_field([-0.5, -0.5], [0.5, 0.5], [nx, ny], |x, y| {
            0.3 * (-(x * x + 2.0 * y * y) * 6.0).exp() + 0.1 * x * y
        });
        m.map_vertices(|v| v + offset);
        m
    }

    fn opts() -> EvalOptions {
        EvalOptions {
            points: 30_000,
            ..Default::default()
        }
    }

    /// 60k points a mesh and no ICP: a reconstruction measured where it stands.
    fn unaligned() -> EvalOptions {
        EvalOptions {
            points: 60_000,
            icp: None,
            ..Default::default()
        }
    }

    /// `mesh` with only the triangles whose centroid `keep` accepts (its vertices all kept).
    fn cut(mesh: &TriMesh, keep: impl Fn(DVec3) -> bool) -> TriMesh {
        let mut out = mesh.clone();
        out.triangles
            .retain(|t| keep(t.iter().map(|&v| mesh.vertices[v as usize]).sum::<DVec3>() / 3.0));
        out
    }

    /// One scan `id` evaluated [`unaligned`]: `pred` against `gt`, written under a fresh
    /// directory (returned with the report, so that it lives as long as the caller needs).
    fn evaluate_one(id: &str, gt: &TriMesh, pred: &TriMesh) -> (tempfile::TempDir, EvalReport) {
        let dir = tempfile::tempdir().unwrap();
        let (gt_root, pred_root) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mesh(&gt_root.join(id).join("mesh.obj"), gt).unwrap();
        write_mesh(&pred_root.join(id).join("mesh.obj"), pred).unwrap();
        let r = evaluate(&pair_up(&pred_root, &gt_root, false).unwrap(), &unaligned());
        (dir, r)
    }

    #[test]
    fn a_mesh_with_a_far_vertex_fails_alone() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        for id in ["a/neutral", "b/smile"] {
            write_mesh(&gt.join(id).join("mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        }
        write_mesh(&pred.join("a/neutral/mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        // Typed into the file: finite as f64, far beyond any face.
        let text = imface_data::io::obj::obj_text(&patch(DVec3::ZERO));
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let v = lines.iter().position(|l| l.starts_with("v ")).unwrap() + 7;
        lines[v] = "v 1e39 0 0".into();
        std::fs::create_dir_all(pred.join("b/smile")).unwrap();
        std::fs::write(pred.join("b/smile/mesh.obj"), lines.join("\n") + "\n").unwrap();
        let pairs = pair_up(&pred, &gt, false).unwrap();
        let r = evaluate(&pairs, &opts());
        assert_eq!(r.scans.len(), 1, "{:?}", r.failed);
        assert_eq!(r.failed.len(), 1);
        assert_eq!(r.failed[0].id, "b/smile");
        assert!(
            r.failed[0].error.contains("b/smile/mesh.obj")
                && r.failed[0]
                    .error
                    .contains("vertex 8 at (1000000000000000000000000000000000000000, 0, 0)"),
            "{}",
            r.failed[0].error
        );
    }

    #[test]
    fn pairs_an_identical_and_a_shifted_reconstruction() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mesh(&gt.join("a/neutral/mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        write_mesh(&gt.join("b/smile/mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        write_mesh(&pred.join("a/neutral/mesh.ply"), &patch(DVec3::ZERO)).unwrap();
        // Shifted by 2 mm along z: ICP undoes it, no ICP measures it.
        write_mesh(
            &pred.join("b/smile/mesh.obj"),
            &patch(DVec3::new(0.0, 0.0, 0.02)),
        )
        .unwrap();
        let pairs = pair_up(&pred, &gt, false).unwrap();
        assert_eq!(
            pairs.iter().map(|p| p.id.as_str()).collect::<Vec<_>>(),
            ["a/neutral", "b/smile"]
        );
        let r = evaluate(&pairs, &opts());
        assert!(r.failed.is_empty());
        for s in &r.scans {
            // Independent samples of the same surface: sampling noise only.
            assert!(
                s.metrics.chamfer_mm < 0.2 && s.metrics.fscore > 99.0,
                "{s:?}"
            );
        }
        let raw = evaluate(
            &pairs,
            &EvalOptions {
                icp: None,
                ..opts()
            },
        );
        let b = &raw.scans[1].metrics;
        assert!((b.chamfer_mm - 2.0).abs() < 0.25 && b.fscore < 5.0, "{b:?}");
        write_report(dir.path(), &r).unwrap();
        let csv = std::fs::read_to_string(dir.path().join(CSV)).unwrap();
        assert_eq!(csv.lines().count(), 4, "{csv}");
        assert!(csv.lines().last().unwrap().starts_with("mean,"));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(JSON)).unwrap()).unwrap();
        assert!(json["mean"]["chamfer_mm"].as_f64().unwrap() < 0.2);
        assert!(
            std::fs::read_to_string(dir.path().join(MARKDOWN))
                .unwrap()
                .contains("| b/smile |")
        );
    }

    #[test]
    fn a_filled_opening_is_charged_only_where_openings_count() {
        // The scan has a 20 x 20 mm hole in the middle; the reconstruction is the same surface
        // with the hole closed over, as an SDF model closes a mouth.
        let full = patch(DVec3::ZERO);
        let holed = cut(&full, |c| c.x.abs() > 0.1 || c.y.abs() > 0.1);
        let (dir, r) = evaluate_one("a/open", &holed, &full);
        let s = &r.scans[0];
        let (all, open) = (&s.metrics, &s.openings_excluded);
        // The hole is 4 % of the square's footprint (a little more of the bumped surface's
        // area); a square's points lie a/6 = 3.3 mm from its rim on average, so the closed
        // hole adds ~0.04 x 3.3 = 0.13 mm to rec -> gt, and the points more than 1 mm inside
        // the rim (81 % of it) cost ~3.2 % of precision.
        assert!((3.0..8.0).contains(&s.excluded_percent), "{s:?}");
        // The same outline: nothing past it but the samples on the rim's line itself.
        assert!(s.past_outline_percent < 0.5, "{s:?}");
        assert!(all.rec_to_gt_mm - open.rec_to_gt_mm > 0.08, "{s:?}");
        assert!(all.precision < 98.0 && open.precision > 99.5, "{s:?}");
        // What is left is the sampling noise of two independent samplings (60k points on
        // ~1.1 units^2: half the 0.43 mm spacing each way).
        assert!(open.chamfer_mm < 0.3, "{open:?}");
        // Against itself nothing is excluded: the scan's own samples are over its surface.
        let scan = dir.path().join("gt/a/open/mesh.obj");
        let same = evaluate_pair(
            &Pair {
                id: "a/open".into(),
                pred: scan.clone(),
                gt: scan,
            },
            &unaligned(),
        )
        .unwrap();
        assert!(same.excluded_percent < 0.01, "{same:?}");
        assert_eq!(same.openings_excluded.chamfer_mm, 0.0);
    }

    #[test]
    fn a_face_wider_than_its_scan_is_charged_except_within_the_scan() {
        // The scan is the flat square of half-width a = 0.3 in the middle of the
        // reconstruction's, of half-width b = 0.5, as a fitted face goes on where a scan ends
        // inside the crop sphere. A point (x, y) of the reconstruction lies
        // sqrt(max(|x| - a, 0)^2 + max(|y| - a, 0)^2) from the scan; its mean over the big
        // square, with c = b - a: (2 a c^2 / 2 + c^3 K) / b^2, K = (sqrt 2 + ln(1 + sqrt 2)) / 3
        // the mean distance to a corner of the unit square, = 0.0725 units.
        let (a, b) = (0.3, 0.5);
        let plane = TriMesh::height_field([-b, -b], [b, b], [40, 40], |_, _| 0.0);
        let flat = |half: f64| cut(&plane, |c| c.x.abs() < half && c.y.abs() < half);
        let (dir, r) = evaluate_one("a/narrow", &flat(a), &flat(b));
        let s = &r.scans[0];
        let c = b - a;
        let k = (2f64.sqrt() + (1.0 + 2f64.sqrt()).ln()) / 3.0;
        let by_hand_mm = 100.0 * (a * c * c + c.powi(3) * k) / (b * b);
        // The square past the outline is 1 - (a / b)^2 = 64 % of the reconstruction.
        assert!((62.0..66.0).contains(&s.past_outline_percent), "{s:?}");
        assert!(s.excluded_percent < 0.5, "no openings: {s:?}");
        // Past the outline counts in the paper's figure and with the openings excluded...
        for m in [&s.metrics, &s.openings_excluded] {
            assert!((m.rec_to_gt_mm - by_hand_mm).abs() < 0.3, "{m:?}");
            // ...and 36 % + the 1 mm band around the rim (2.4 % of the square) is precise.
            assert!((36.0..41.0).contains(&m.precision), "{m:?}");
        }
        // Within the scan only the sampling noise is left; the scan's side is the same.
        let w = &s.within_scan;
        assert!(w.rec_to_gt_mm < 0.3 && w.precision > 99.0, "{w:?}");
        assert_eq!(w.gt_to_rec_mm, s.metrics.gt_to_rec_mm);
        assert!(s.metrics.gt_to_rec_mm < 0.3, "{s:?}");
        let mean = r.mean_within_scan.unwrap();
        assert_eq!(mean.chamfer_mm, w.chamfer_mm);
        write_report(dir.path(), &r).unwrap();
        let csv = std::fs::read_to_string(dir.path().join(CSV)).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
        let col = header
            .iter()
            .position(|h| *h == "chamfer_within_scan_mm")
            .unwrap();
        assert!((last[col].parse::<f64>().unwrap() - w.chamfer_mm).abs() < 1e-5);
    }

    #[test]
    fn a_shell_past_the_scan_drags_the_authors_alignment_but_not_the_robust_one() {
        // The scan is a bumpy square of half-width 0.3; the reconstruction is that surface
        // exactly, plus, on one side only, a shell past the outline that curls away from the
        // scan's plane (up to 0.6 x 0.2^2 / 0.2 = 2.4 cm over 2 cm): what a fit draws past a
        // narrow crop. ICP on every sample turns the face to bring the shell nearer the
        // outline; the robust alignment matches only samples over the scan's surface.
        let bump = |x: f64, y: f64| 0.05 * (-(x * x + 2.0 * y * y) * 20.0).exp() + 0.02 * x * y;
        let face = TriMesh::height_field([-0.3, -0.3], [0.3, 0.3], [60, 60], bump);
        let shelled = TriMesh::height_field([-0.3, -0.3], [0.5, 0.3], [80, 60], |x, y| {
            bump(x, y)
                + if x > 0.3 {
                    0.6 * (x - 0.3).powi(2) / 0.2
                } else {
                    0.0
                }
        });
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mesh(&gt.join("a/perfect/mesh.obj"), &face).unwrap();
        write_mesh(&gt.join("a/shelled/mesh.obj"), &face).unwrap();
        write_mesh(&pred.join("a/perfect/mesh.obj"), &face).unwrap();
        write_mesh(&pred.join("a/shelled/mesh.obj"), &shelled).unwrap();
        let opts = EvalOptions {
            points: 100_000,
            ..Default::default()
        };
        let r = evaluate(&pair_up(&pred, &gt, false).unwrap(), &opts);
        assert!(r.failed.is_empty(), "{:?}", r.failed);
        let [perfect, shelled] = [&r.scans[0], &r.scans[1]];
        // The same surface: identical samples, 0 mm however aligned.
        assert_eq!(perfect.robust.within_scan.chamfer_mm, 0.0, "{perfect:?}");
        assert_eq!(perfect.within_scan.chamfer_mm, 0.0, "{perfect:?}");
        // With the shell, the authors' alignment tilts the face off its scan...
        assert!(
            shelled.within_scan.chamfer_mm > 0.3 && shelled.within_scan.fscore < 97.0,
            "{shelled:?}"
        );
        // ...the robust one leaves it where it is: within the scan, only the sampling noise
        // of two different samplings of the same surface (the scan's 100k points spaced
        // 0.19 mm apart, the reconstruction's 0.25: about half of that each way).
        let w = &shelled.robust.within_scan;
        assert!(w.chamfer_mm < 0.15 && w.fscore > 99.9, "{shelled:?}");
        assert!(
            shelled.robust.icp_rms_after_mm < 0.2,
            "the kept matches fit: {shelled:?}"
        );
        // Over all samples the shell still counts, after either alignment.
        assert!(shelled.robust.metrics.rec_to_gt_mm > 1.0, "{shelled:?}");
        let mean = r.mean_robust_within_scan.unwrap();
        assert!((mean.chamfer_mm - w.chamfer_mm / 2.0).abs() < 1e-12);
        write_report(dir.path(), &r).unwrap();
        let csv = std::fs::read_to_string(dir.path().join(CSV)).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let row: Vec<&str> = csv.lines().nth(2).unwrap().split(',').collect();
        let col = header
            .iter()
            .position(|h| *h == "chamfer_robust_within_scan_mm")
            .unwrap();
        assert_eq!(row.len(), header.len());
        assert!((row[col].parse::<f64>().unwrap() - w.chamfer_mm).abs() < 1e-5);
        let md = std::fs::read_to_string(dir.path().join(MARKDOWN)).unwrap();
        assert!(md.contains("Chamfer, robust within the scan (mm)"), "{md}");
    }

    #[test]
    fn a_rippled_surface_has_a_normal_error_its_chamfer_distance_hides() {
        // The patch with ripples of 0.1 mm amplitude and 10 mm wavelength along x over it, on
        // a grid of 1 mm along x: the surface moves by their mean height, 0.06 mm, while their
        // slope tilts its normals by atan(0.001 * 2 pi / 0.1) = 3.6 degrees at most, 2.3 on
        // average (against the smooth patch's, whose nearest sample's normal is nearly the
        // same anywhere within a sample spacing).
        let fine = |ripple: f64| {
            let mut m = height_field(1000, 40, DVec3::ZERO);
            let k = 2.0 * std::f64::consts::PI / 0.1;
            m.map_vertices(|v| v + DVec3::Z * (ripple * (k * v.x).sin()));
            m
        };
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mesh(&gt.join("a/smooth/mesh.obj"), &fine(0.0)).unwrap();
        write_mesh(&gt.join("a/rippled/mesh.obj"), &fine(0.0)).unwrap();
        write_mesh(&pred.join("a/smooth/mesh.obj"), &fine(0.0)).unwrap();
        write_mesh(&pred.join("a/rippled/mesh.obj"), &fine(0.001)).unwrap();
        let r = evaluate(&pair_up(&pred, &gt, false).unwrap(), &opts());
        let [rippled, smooth] = [&r.scans[0], &r.scans[1]];
        // acos near 1 in f64 leaves ~1e-7 degrees of rounding.
        assert!(smooth.normal_error_deg < 1e-4, "{smooth:?}");
        assert!(rippled.metrics.chamfer_mm < 0.35, "{rippled:?}");
        assert!(
            (1.5..3.0).contains(&rippled.normal_error_deg),
            "{rippled:?}"
        );
        let mean = r.mean_normal_error_deg.unwrap();
        let by_hand = (rippled.normal_error_deg + smooth.normal_error_deg) / 2.0;
        assert!((mean - by_hand).abs() < 1e-12, "{mean} vs {by_hand}");
        write_report(dir.path(), &r).unwrap();
        let csv = std::fs::read_to_string(dir.path().join(CSV)).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
        let col = header
            .iter()
            .position(|h| *h == "normal_error_deg")
            .unwrap();
        assert_eq!(last.len(), header.len());
        assert!((last[col].parse::<f64>().unwrap() - mean).abs() < 1e-4);
    }

    #[test]
    fn mismatched_sets_and_bad_meshes_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, pred) = (dir.path().join("gt"), dir.path().join("pred"));
        write_mesh(&gt.join("a/neutral/mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        write_mesh(&gt.join("a/smile/mesh.obj"), &patch(DVec3::ZERO)).unwrap();
        std::fs::create_dir_all(pred.join("a/neutral")).unwrap();
        std::fs::write(pred.join("a/neutral/mesh.obj"), "v 0 0 0\nf 1 2 3\n").unwrap();
        let e = pair_up(&pred, &gt, false).unwrap_err().to_string();
        assert!(
            e.contains("a/smile") && e.contains("no reconstruction"),
            "{e}"
        );
        let pairs = pair_up(&pred, &gt, true).unwrap();
        assert_eq!(pairs.len(), 1);
        let r = evaluate(&pairs, &opts());
        assert_eq!(r.failed.len(), 1);
        assert!(
            r.failed[0].error.contains("mesh.obj"),
            "{}",
            r.failed[0].error
        );
        assert!(r.mean.is_none());
        let e = pair_up(&dir.path().join("nope"), &gt, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope"), "{e}");
    }
}
