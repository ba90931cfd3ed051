//! `imface eval`: the paper's metrics of reconstructions against the
//! preprocessed ground truth (Chamfer in mm, F-score at 1 mm).
use anyhow::Result;
use imface_eval::pairing::pair_up;
use imface_eval::protocol::{EvalOptions, evaluate};
use imface_eval::report::{CSV, JSON, MARKDOWN, write_report};
use imface_geometry::registration::icp::IcpOptions;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Reconstructions: <pred>/<identity>/<expression>/mesh.obj (or .ply).
    #[arg(long)]
    pub pred: PathBuf,
    /// Ground truth: the output of `imface preprocess` (its mesh.obj files).
    #[arg(long)]
    pub gt: PathBuf,
    /// Where metrics.csv, metrics.md and metrics.json go (default: --pred).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Points sampled on each mesh (at least 1,000).
    #[arg(long, default_value_t = 150_000, value_parser = clap::value_parser!(u64).range(1000..=100_000_000))]
    pub points: u64,
    /// F-score threshold in mm.
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    pub threshold_mm: f64,
    /// Millimetres per unit of the meshes (100 for preprocessed data).
    #[arg(long, default_value_t = 100.0, allow_hyphen_values = true)]
    pub mm_per_unit: f64,
    /// Measure as given, without rigid ICP.
    #[arg(long)]
    pub no_icp: bool,
    /// Evaluate the scans present in both directories instead of failing
    /// when the sets differ.
    #[arg(long)]
    pub allow_missing: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(a: &EvalArgs) -> Result<ExitCode> {
    for (flag, v) in [
        ("--threshold-mm", a.threshold_mm),
        ("--mm-per-unit", a.mm_per_unit),
    ] {
        if !(v.is_finite() && v > 0.0) {
            anyhow::bail!("{flag} must be a positive length, not {v}");
        }
    }
    let pairs = pair_up(&a.pred, &a.gt, a.allow_missing)?;
    tracing::info!("evaluating {} scans", pairs.len());
    let opts = EvalOptions {
        points: a.points as usize,
        seed: a.seed,
        threshold_mm: a.threshold_mm,
        mm_per_unit: a.mm_per_unit,
        icp: (!a.no_icp).then(IcpOptions::default),
        ..EvalOptions::default()
    };
    let report = evaluate(&pairs, &opts);
    let out = a.out.clone().unwrap_or_else(|| a.pred.clone());
    write_report(&out, &report)?;
    if let (Some(m), Some(x), Some(w), Some(angle), Some(rm), Some(rw)) = (
        &report.mean,
        &report.mean_openings_excluded,
        &report.mean_within_scan,
        report.mean_normal_error_deg,
        &report.mean_robust,
        &report.mean_robust_within_scan,
    ) {
        println!(
            "{} scans, the authors' ICP: Chamfer {:.3} mm, F-score@{} mm {:.2} % ({:.3} mm, {:.2} % with the openings excluded; {:.3} mm, {:.2} % within the scan), normal error {angle:.2} deg",
            report.scans.len(),
            m.chamfer_mm,
            a.threshold_mm,
            m.fscore,
            x.chamfer_mm,
            x.fscore,
            w.chamfer_mm,
            w.fscore
        );
        println!(
            "{} scans, robust ICP (on the scan's support, outliers trimmed): Chamfer {:.3} mm, F-score {:.2} %; within the scan {:.3} mm, {:.2} %",
            report.scans.len(),
            rm.chamfer_mm,
            rm.fscore,
            rw.chamfer_mm,
            rw.fscore
        );
    }
    println!("wrote {}, {}, {} in {}", CSV, MARKDOWN, JSON, out.display());
    for f in &report.failed {
        eprintln!("failed {}: {}", f.id, f.error);
    }
    Ok(match (report.scans.is_empty(), report.failed.is_empty()) {
        (_, true) => ExitCode::SUCCESS,
        (true, false) => ExitCode::FAILURE,
        (false, false) => ExitCode::from(super::SOME_SCANS_FAILED),
    })
}
