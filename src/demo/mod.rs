//! `imface demo`: the main job on the embedded default (ICT-FaceKit synth),
//! end to end: synthesise training and held-out identities, preprocess both,
//! train ImFace (`configs/demo.toml`), fit the held-out scans with it by
//! their codes alone (and with the shipped model, `models/ict-v5`, by its codes
//! and refined on each scan as `imface fit` does by default), mesh them,
//! evaluate against the ground truth, build and
//! fit the PCA baseline on the same scans, render, and write `report.md` and
//! `metrics.json`. A rerun skips finished stages and resumes an interrupted
//! training run.
//!
//! Layout of `--out`: `scans/{train,test}` (raw synth scans),
//! `samples/{train,test}` (preprocessed; the test meshes are the ground
//! truth), `run/` (the trained model), `fit/<id>/<expr>/` (codes, mesh),
//! `shipped/fit/` (the shipped model's fits), `shipped/refined/` (refined on
//! each scan, a network per scan), `pca/{model,fit}`,
//! `eval/{imface,shipped,shipped_refined,pca}`, `renders/`, `report.md`, `metrics.json`.
//!
//! The self-contained stages are in the files named after them (`data`, `train`, `pca`,
//! `renders`; `report` writes the report); the run, the held-out fits and the report's facts
//! are here.
mod data;
mod pca;
mod renders;
pub mod report;
mod train;

use anyhow::{Result, bail};
use data::prepare_data;
use imface_data::config_file::Override;
use imface_data::io::atomic;
use imface_eval::pairing::pair_up;
use imface_eval::protocol::{EvalOptions, evaluate};
use imface_eval::report::{EvalReport, write_report};
use imface_geometry::meshing::MeshOptions;
use imface_geometry::registration::icp::IcpOptions;
use imface_infer::face_mesh::mesh_missing;
use imface_infer::fit::FitConfig;
use imface_infer::fit::run::{FitRunOptions, fit_run};
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use pca::pca_and_evaluate;
use renders::renders;
use report::{Method, ReportContext, markdown, metrics_json};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;
use train::train_stage;

/// The demo's target mean Chamfer distance on the held-out scans (issue 5).
const TARGET_CHAMFER_MM: f64 = 1.0;

/// The options of `imface demo`.
#[derive(clap::Args)]
pub struct DemoOptions {
    /// ICT-FaceKit directory (else $IMFACE_ICT, else the user data directory).
    #[arg(long)]
    pub ict: Option<PathBuf>,
    /// Output directory (scans, samples, run, fits, evaluations, renders, report).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Training identities (the paper's 15 training expressions each).
    #[arg(long, default_value_t = 12)]
    pub identities: usize,
    /// Held-out identities, fitted and evaluated.
    #[arg(long, default_value_t = 2)]
    pub held_out: usize,
    /// Number of the first held-out identity: 901 by default, beyond the training identities
    /// of the demo and of the shipped model (001-100), so it is held out from both.
    #[arg(long, default_value_t = 901)]
    pub first_held_out: usize,
    /// The shipped model to fit the held-out scans with besides the one the demo trains
    /// (a name or a run directory; `none` skips it).
    #[arg(long, default_value = imface_infer::shipped::DEFAULT_MODEL)]
    pub shipped_model: String,
    /// Expressions of the held-out identities (`all`, `train` or a list);
    /// the default mixes training expressions with unseen ones.
    #[arg(
        long,
        default_value = "neutral,smile,mouth_stretch,anger,jaw_left,eye_closed"
    )]
    pub test_expressions: String,
    /// Seed of the synthetic scans.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Preprocessing settings (default: the embedded configs/preprocess.toml).
    #[arg(long)]
    pub preprocess_config: Option<PathBuf>,
    /// Training settings (default: the embedded configs/demo.toml).
    #[arg(long)]
    pub train_config: Option<PathBuf>,
    /// Override any training key: --set section.key=value (repeatable).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Override a fitting key (configs/fit.toml): --fit-set key=value (repeatable). The
    /// trained model's and the shipped model's codes rows fit the codes alone whatever it says
    /// of refine.*; the refined row fits as `imface fit` does with these keys.
    #[arg(long = "fit-set")]
    pub fit_set: Vec<String>,
    /// Marching-cubes resolution of the fitted meshes.
    #[arg(long, default_value_t = 128, value_parser = clap::value_parser!(u32).range(imface_geometry::meshing::MESH_RESOLUTIONS))]
    pub resolution: u32,
    /// Points sampled per mesh for the metrics (the protocol's 150,000).
    #[arg(long, default_value_t = 150_000)]
    pub eval_points: usize,
}

/// Wall time of each stage of this invocation.
#[derive(Default)]
struct Stages(Vec<(String, f64)>);

impl Stages {
    fn time<T>(&mut self, name: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let t = Instant::now();
        let r = f()?;
        self.0.push((name.to_string(), t.elapsed().as_secs_f64()));
        Ok(r)
    }
}

/// What every method's held-out fit shares: the ground truth, the fitting settings, the
/// evaluation protocol, the mesh resolution.
#[derive(Clone)]
struct HeldOut {
    gt: PathBuf,
    fit: FitConfig,
    eval: EvalOptions,
    resolution: u32,
}

/// Runs the demo: every stage that is not finished yet, then the report.
pub fn run(a: &DemoOptions) -> Result<ExitCode> {
    // The fitting settings first: a mistake in --fit-set is named before hours of training.
    let held_out = held_out(a)?;
    let refined = refined_fit(a)?;
    let mut stages = Stages::default();
    let pre = prepare_data(a, &mut stages)?;
    let run = a.out.join("run");
    stages.time("train", || train_stage(a, &run))?;

    imface_model::backend::tune_allocator();
    let model = TrainedModel::load(&run, &device(BackendKind::Flex, Precision::F32)?)?;
    let imface_eval = fit_and_evaluate(
        &mut stages,
        "ImFace",
        &model,
        &held_out,
        &a.out.join("fit"),
        &a.out.join("eval").join("imface"),
    )?;
    // The shipped model on the same held-out scans: what a converged model reaches.
    let shipped = load_shipped(a, &model)?;
    let shipped_eval = match &shipped {
        Some((name, m)) => Some((
            name.clone(),
            fit_and_evaluate(
                &mut stages,
                name,
                m,
                &held_out,
                &a.out.join("shipped").join("fit"),
                &a.out.join("eval").join("shipped"),
            )?,
        )),
        None => None,
    };
    // And refined on each scan (`imface fit` by default: the generated weights fitted with the
    // codes, in the same steps): the closest the shipped model comes to a new face.
    let refined_label = shipped.as_ref().map(|(name, _)| format!("{name}, refined"));
    let refined_eval = match (&shipped, &refined_label) {
        (Some((_, m)), Some(label)) => {
            let held_out = HeldOut {
                fit: refined,
                ..held_out.clone()
            };
            Some(fit_and_evaluate(
                &mut stages,
                label,
                m,
                &held_out,
                &a.out.join("shipped").join("refined"),
                &a.out.join("eval").join("shipped_refined"),
            )?)
        }
        _ => None,
    };
    let pca_fit = a.out.join("pca").join("fit");
    let pca_eval = pca_and_evaluate(a, &mut stages, &pre, &held_out, &pca_fit)?;
    let mut shipped_fits: Vec<(&str, &EvalReport)> = vec![];
    if let Some((name, r)) = &shipped_eval {
        shipped_fits.push((name, r));
    }
    if let (Some(label), Some(r)) = (&refined_label, &refined_eval) {
        shipped_fits.push((label, r));
    }
    let pictures = stages.time("renders", || {
        renders(a, &imface_eval, &shipped_fits, &pca_fit, &held_out.gt)
    })?;
    let ctx = ReportContext {
        timings: stages.0,
        pictures,
        facts: facts(a, &model, shipped.as_ref(), &held_out.fit),
        target_chamfer_mm: TARGET_CHAMFER_MM,
    };
    let mut methods = vec![Method {
        key: "imface",
        label: "ImFace",
        report: &imface_eval,
    }];
    if let Some((name, r)) = &shipped_eval {
        methods.push(Method {
            key: "shipped",
            label: name,
            report: r,
        });
    }
    if let (Some(label), Some(r)) = (&refined_label, &refined_eval) {
        methods.push(Method {
            key: "shipped_refined",
            label,
            report: r,
        });
    }
    methods.push(Method {
        key: "pca",
        label: "PCA",
        report: &pca_eval,
    });
    write_outputs(a, &methods, &ctx)?;
    Ok(ExitCode::SUCCESS)
}

/// The held-out scans and how they are fitted (`configs/fit.toml` with `--fit-set`, the codes
/// alone: what each model reaches by its codes, whatever `--fit-set` says of `refine`), meshed
/// and evaluated.
fn held_out(a: &DemoOptions) -> Result<HeldOut> {
    let mut overrides = fit_overrides(a);
    for off in ["refine.joint=false", "refine.steps=0"] {
        overrides.push(Override::flag("the demo's codes rows", off));
    }
    Ok(HeldOut {
        gt: a.out.join("samples").join("test"),
        fit: FitConfig::embedded(&overrides)?,
        eval: EvalOptions {
            points: a.eval_points,
            icp: Some(IcpOptions::default()),
            ..EvalOptions::default()
        },
        resolution: a.resolution,
    })
}

/// `--fit-set`'s overrides of `configs/fit.toml`, blamed on the flag.
fn fit_overrides(a: &DemoOptions) -> Vec<Override> {
    a.fit_set
        .iter()
        .map(|s| Override::flag(format!("--fit-set {s}"), s.as_str()))
        .collect()
}

/// The shipped model's refined row: `configs/fit.toml` as `imface fit` runs it (the generated
/// weights fitted with the codes), with `--fit-set`; the joint fit if `--fit-set` turned every
/// refinement off.
fn refined_fit(a: &DemoOptions) -> Result<FitConfig> {
    let mut overrides = fit_overrides(a);
    let fit = FitConfig::embedded(&overrides)?;
    if fit.refine.enabled() {
        return Ok(fit);
    }
    // Parsed again, so that the joint fit's own checks apply to what --fit-set left.
    overrides.push(Override::flag(
        "the demo's refined row",
        "refine.joint=true",
    ));
    Ok(FitConfig::embedded(&overrides)?)
}

/// The shipped model named by `--shipped-model`, on the demo model's device; `None` for
/// `none`, or (said, not an error) when it cannot be found.
fn load_shipped(a: &DemoOptions, model: &TrainedModel) -> Result<Option<(String, TrainedModel)>> {
    match a.shipped_model.as_str() {
        "none" => Ok(None),
        name => match imface_infer::shipped::resolve(Some(name)) {
            Ok(dir) => Ok(Some((
                name.to_string(),
                TrainedModel::load(&dir, &model.device)?,
            ))),
            Err(e) => {
                tracing::warn!("{e:#}; the report leaves the shipped model out");
                println!("shipped model left out: {e:#}");
                Ok(None)
            }
        },
    }
}

/// The report's lines about the data, the models and the protocol.
fn facts(
    a: &DemoOptions,
    model: &TrainedModel,
    shipped: Option<&(String, TrainedModel)>,
    fit: &FitConfig,
) -> Vec<String> {
    let train_cfg = &model.config;
    vec![
        format!(
            "Data: ICT-FaceKit synth, {} training identities x {} expressions ({} scans); {} held-out identities (from {:03}) x [{}].",
            model.names.identities.len(),
            model.names.expressions.len(),
            model.names.scans.len(),
            a.held_out,
            a.first_held_out,
            a.test_expressions
        ),
        format!(
            "ImFace: {} epochs of {} scans x {} points per step (configs/demo.toml), lr {:e}; fitting: {} steps x {} points per scan (configs/fit.toml), the codes alone; meshes at {}^3.",
            train_cfg.optim.epochs,
            train_cfg.optim.batch_scans,
            train_cfg.data.points_per_scan,
            train_cfg.optim.lr,
            fit.steps,
            fit.points_per_scan,
            a.resolution
        ),
        match shipped {
            Some((name, m)) => format!(
                "{name}: the shipped model ({}), trained on {} identities x {} expressions ({} scans) for {} epochs of {} points per scan; fitted with the same settings, the codes alone (`imface fit --codes-only`), and refined on each scan as `imface fit` does by default (`{name}, refined`: the mini-net weights generated for the scan fitted with its codes in the same steps; each scan gets a network of its own).",
                m.run.display(),
                m.names.identities.len(),
                m.names.expressions.len(),
                m.names.scans.len(),
                m.config.optim.epochs,
                m.config.data.points_per_scan
            ),
            None => "Shipped model: left out (--shipped-model none, or not found).".into(),
        },
        "PCA: identity and expression components (at most 128 each, the size of z_id and z_exp) of the training scans' registered meshes, fitted by closest points with landmarks.".into(),
        format!(
            "Evaluation: {} points per mesh, rigid ICP, Chamfer (mean of both directions) and F-score at 1 mm.",
            a.eval_points
        ),
    ]
}

/// `report.md`, `metrics.json`, and a line per method on stdout.
fn write_outputs(a: &DemoOptions, methods: &[Method], ctx: &ReportContext) -> Result<()> {
    atomic::write_bytes(&a.out.join("report.md"), markdown(methods, ctx).as_bytes())?;
    atomic::write_json(&a.out.join("metrics.json"), &metrics_json(methods, ctx))?;
    let line: Vec<String> = methods
        .iter()
        .filter_map(|m| {
            m.report.mean.map(|x| {
                format!(
                    "{} Chamfer {:.3} mm, F@1mm {:.2} %",
                    m.label, x.chamfer_mm, x.fscore
                )
            })
        })
        .collect();
    println!("held-out: {}", line.join("; "));
    println!("report -> {}", a.out.join("report.md").display());
    Ok(())
}

/// Fits the held-out scans with `model` into `fitted`, meshes and evaluates them (into
/// `eval_out`), each a timed stage labelled with `label`.
fn fit_and_evaluate(
    stages: &mut Stages,
    label: &str,
    model: &TrainedModel,
    held_out: &HeldOut,
    fitted: &Path,
    eval_out: &Path,
) -> Result<EvalReport> {
    stages.time(&format!("fit ({label})"), || {
        let s = fit_run(
            model,
            &held_out.gt,
            fitted,
            &held_out.fit,
            &FitRunOptions {
                progress: true,
                ..Default::default()
            },
        )?;
        println!(
            "fit ({label}): {} held-out scans fitted ({} already done, {} failed) in {:.0} s",
            s.scans_ok - s.scans_skipped,
            s.scans_skipped,
            s.scans_failed,
            s.seconds
        );
        if s.scans_failed > 0 {
            bail!(
                "{} held-out scans could not be fitted with {label}; see {}",
                s.scans_failed,
                fitted.join("summary.json").display()
            );
        }
        Ok(())
    })?;
    stages.time(&format!("mesh ({label})"), || {
        mesh_fitted(model, fitted, held_out.resolution)
    })?;
    stages.time(&format!("eval ({label})"), || {
        evaluate_into(fitted, &held_out.gt, eval_out, &held_out.eval)
    })
}

/// Meshes every fitted scan that has no mesh yet.
fn mesh_fitted(model: &TrainedModel, fitted: &Path, resolution: u32) -> Result<()> {
    let opts = MeshOptions {
        resolution,
        ..MeshOptions::default()
    };
    mesh_missing(model, &imface_infer::codes::codes_files(fitted)?, &opts)?;
    Ok(())
}

fn evaluate_into(pred: &Path, gt: &Path, out: &Path, opts: &EvalOptions) -> Result<EvalReport> {
    let report = evaluate(&pair_up(pred, gt, false)?, opts);
    write_report(out, &report)?;
    Ok(report)
}
