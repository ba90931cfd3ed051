//! `imface fit`: fresh codes for new scans (paper Sec. 3.4), by default with
//! the mini-net weights generated for each scan fitted with them. Raw scans
//! (with landmarks, or found in any pose and unit without), preprocessed scans or point
//! clouds; a whole directory at once. Writes `<out>/<name>/codes.json` (what
//! `imface mesh --codes` reads), `<out>/<name>/landmarks.txt` (the fit's five landmarks in
//! the scan's own frame and units; a scan whose face was found also has `located.json`) and
//! `<out>/summary.json`; with `--mesh`
//! also `<out>/<name>/mesh.obj`; and, by default (not with `--codes-only`), the
//! network fine-tuned on each scan, `<out>/<name>/model/`, which its codes and
//! mesh belong to.
use super::model_arg::ModelArg;
use anyhow::Result;
use imface_data::config_file::Override;
use imface_data::job::Status;
use imface_data::mesh_file;
use imface_data::scan_id::ScanId;
use imface_geometry::meshing::MESH_RESOLUTIONS;
use imface_geometry::meshing::MeshOptions;
use imface_infer::codes::CODES_FILE;
use imface_infer::face_mesh::mesh_missing;
use imface_infer::fit::observed::{OBSERVED_MESH, SUPPORT_FILE, support_of_source, write_observed};
use imface_infer::fit::run::{FitRunOptions, FittedScan, fit_run, training_preprocess_config};
use imface_infer::fit::{FitConfig, targets::InputKind};
use imface_model::backend::BackendKind;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct FitArgs {
    #[command(flatten)]
    pub model: ModelArg,
    /// Scans to fit: raw scans (any layout `imface preprocess` reads; those without landmarks
    /// have their face found, in any pose and unit), preprocessed scans (`imface preprocess`
    /// output or one scan directory of it), or point clouds (.ply/.xyz, a file or a
    /// directory; without a landmark sidecar, found as raw scans are).
    #[arg(long)]
    pub input: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// What --input holds: auto, raw, preprocessed, points.
    #[arg(long, default_value = "auto")]
    pub kind: String,
    /// Fitting settings (default: the embedded configs/fit.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a setting: --set key=value (repeatable), e.g. --set steps=400.
    #[arg(long = "set")]
    pub set: Vec<String>,
    #[arg(long)]
    pub steps: Option<usize>,
    #[arg(long)]
    pub lr: Option<f64>,
    /// How the network is refined on each scan (its own model, `<out>/<name>/model/`; the
    /// embedded configs/fit.toml refines by default): without a number, the generated weights
    /// are fitted with the codes at every step (`refine.joint`: closer surfaces in the codes'
    /// time); with one, that many steps after the codes fitted alone, the codes held
    /// (`refine.steps`, `refine.joint` off unless --set turns it on); 0: no steps after the
    /// codes, so the codes alone (as --codes-only).
    #[arg(long, num_args = 0..=1, value_name = "STEPS", conflicts_with = "codes_only")]
    pub refine: Option<Option<usize>>,
    /// The paper's fit: the codes alone, read with the shared network as it is (no network of
    /// the scan's own; `refine.joint=false`, `refine.steps=0`).
    #[arg(long)]
    pub codes_only: bool,
    /// Find the face of every raw scan and point cloud, even of those with landmarks (theirs
    /// are then left unread; `locate.ignore_landmarks`).
    #[arg(long)]
    pub ignore_landmarks: bool,
    /// Refit scans that a previous run finished.
    #[arg(long)]
    pub force: bool,
    /// Also mesh every fitted scan at this resolution (mesh.obj next to its codes).
    #[arg(long, value_parser = clap::value_parser!(u32).range(MESH_RESOLUTIONS))]
    pub mesh: Option<u32>,
    /// With --mesh, also write the part of each fitted face that its scan saw,
    /// `<out>/<name>/observed.obj` (every fitted mesh gets `support.npy` beside it: per vertex
    /// the distance to the scan in mm and 1 where observed, 0 where the model completed it).
    #[arg(long, requires = "mesh")]
    pub observed: bool,
    #[arg(long, default_value = "flex")]
    pub backend: String,
}

/// `support.npy` (and with `observed`, `observed.obj`) beside each fitted scan's mesh that has
/// none yet, from the scan it was fitted to.
fn write_support(
    model: &imface_infer::trained::TrainedModel,
    out: &std::path::Path,
    scans: &[FittedScan],
    observed: bool,
) -> Result<()> {
    let preprocess = training_preprocess_config(model);
    for s in scans.iter().filter(|s| s.status != Status::Failed) {
        let dir = ScanId::dir_of_name(out, &s.name);
        let done =
            dir.join(SUPPORT_FILE).is_file() && (!observed || dir.join(OBSERVED_MESH).is_file());
        if done || !dir.join(mesh_file::MESH).is_file() {
            continue;
        }
        // A scan whose support cannot be told (its preprocessed mesh gone) keeps its fit and
        // mesh; it is named, the others go on.
        let written = support_of_source(&s.source, &preprocess, &dir).and_then(|support| {
            write_observed(&dir, &support, preprocess.crop.radius_mm, observed)
        });
        match written {
            Ok(stats) => {
                tracing::info!(scan = %s.name, vertices = stats.vertices, observed = stats.observed, "observed part")
            }
            Err(e) => {
                tracing::warn!(scan = %s.name, "no {SUPPORT_FILE}: {e:#}");
                eprintln!("{}: no {SUPPORT_FILE} written: {e:#}", s.name);
            }
        }
    }
    Ok(())
}

pub fn run(a: &FitArgs) -> Result<ExitCode> {
    let mut overrides: Vec<Override> = vec![];
    // What the flags switch off goes before --set: a refine key given there explicitly still
    // counts (`--set refine.joint=true --refine 100`: the joint fit and 100 steps after it).
    if a.codes_only {
        overrides.push(Override::flag("--codes-only", "refine.joint=false"));
        overrides.push(Override::flag("--codes-only", "refine.steps=0"));
    }
    if let Some(Some(n)) = a.refine {
        overrides.push(Override::flag(
            format!("--refine {n}"),
            "refine.joint=false",
        ));
    }
    if a.ignore_landmarks {
        overrides.push(Override::flag(
            "--ignore-landmarks",
            "locate.ignore_landmarks=true",
        ));
    }
    overrides.extend(a.set.iter().map(|s| s.as_str().into()));
    if let Some(s) = a.steps {
        overrides.push(Override::flag(format!("--steps {s}"), format!("steps={s}")));
    }
    if let Some(lr) = a.lr {
        overrides.push(Override::flag(format!("--lr {lr}"), format!("lr={lr}")));
    }
    match a.refine {
        Some(Some(n)) => overrides.push(Override::flag(
            format!("--refine {n}"),
            format!("refine.steps={n}"),
        )),
        Some(None) => overrides.push(Override::flag("--refine", "refine.joint=true")),
        None => {}
    }
    let cfg = match &a.config {
        Some(p) => FitConfig::load(p, &overrides)?,
        None => FitConfig::embedded(&overrides)?,
    };
    let kind: InputKind = a.kind.parse()?;
    imface_model::backend::tune_allocator();
    let backend: BackendKind = a.backend.parse()?;
    let model = a.model.load(backend)?;
    let summary = fit_run(
        &model,
        &a.input,
        &a.out,
        &cfg,
        &FitRunOptions {
            kind,
            force: a.force,
            progress: true,
            ..Default::default()
        },
    )?;
    for s in summary.scans.iter().filter(|s| s.status == Status::Failed) {
        eprintln!("failed {}: {}", s.name, s.error.as_deref().unwrap_or(""));
    }
    if let Some(resolution) = a.mesh {
        let opts = MeshOptions {
            resolution,
            ..MeshOptions::default()
        };
        // Each refined scan is meshed with its own network (`mesh_missing` finds it).
        let codes: Vec<_> = summary
            .scans
            .iter()
            .filter(|s| s.status != Status::Failed)
            .map(|s| ScanId::dir_of_name(&a.out, &s.name).join(CODES_FILE))
            .collect();
        mesh_missing(&model, &codes, &opts)?;
        write_support(&model, &a.out, &summary.scans, a.observed)?;
    }
    let given: Vec<f64> = summary
        .scans
        .iter()
        .filter_map(|s| s.landmarks.as_ref()?.given_mean_mm)
        .collect();
    if !given.is_empty() {
        println!(
            "landmarks: the fit's lie {:.2} mm from the given ones (mean over {} scans; each \
             scan's in its fit.json, the fit's in its landmarks.txt)",
            given.iter().sum::<f64>() / given.len() as f64,
            given.len()
        );
    }
    let located = summary
        .scans
        .iter()
        .filter(|s| s.landmarks.as_ref().is_some_and(|l| l.located))
        .count();
    if located > 0 {
        println!("landmarks: {located} scans had their face found (located.json beside their fit)");
    }
    println!(
        "fit: {} scans fitted, {} already done, {} failed in {:.1} s -> {}",
        summary.scans_ok - summary.scans_skipped,
        summary.scans_skipped,
        summary.scans_failed,
        summary.seconds,
        a.out.display()
    );
    Ok(if summary.scans_failed > 0 {
        ExitCode::from(super::SOME_SCANS_FAILED)
    } else {
        ExitCode::SUCCESS
    })
}
