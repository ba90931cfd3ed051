//! `imface demo`: the main job on the embedded default (ICT-FaceKit synth),
//! end to end: synthesise training and held-out identities, preprocess both,
//! train ImFace (`configs/demo.toml`), fit the held-out scans with the
//! network frozen, mesh them, evaluate against the ground truth, build and
//! fit the PCA baseline on the same scans, render, and write `report.md` and
//! `metrics.json`. A rerun skips finished stages and resumes an interrupted
//! training run.
//!
//! Layout of `--out`: `scans/{train,test}` (raw synth scans),
//! `samples/{train,test}` (preprocessed; the test meshes are the ground
//! truth), `run/` (the trained model), `fit/<id>/<expr>/` (codes, mesh),
//! `pca/{model,fit}`, `eval/{imface,pca}`, `renders/`, `report.md`,
//! `metrics.json`.
use anyhow::{Result, bail};
use imface_data::expressions::ExpressionTable;
use imface_data::ict::{IctKit, locate};
use imface_data::io::{atomic, read_mesh};
use imface_data::preprocess::{PreprocessConfig, RunOptions, run as preprocess};
use imface_data::sources::discover;
use imface_data::sources::ict_synth::{SynthOptions, synthesize};
use imface_infer::MeshOptions;
use imface_infer::baseline::fit::fit_directory;
use imface_infer::baseline::{BuildOptions, FitOptions, PcaModel, build_model};
use imface_infer::eval::{EvalOptions, EvalReport, evaluate, pair_up, write_report};
use imface_infer::face_mesh::{MESH_FILE, mesh_missing};
use imface_infer::fit::run::{FitRunOptions, fit_run};
use imface_infer::fit::{DEFAULT_CONFIG as FIT_CONFIG, FitConfig};
use imface_infer::heatmap::{HeatmapOptions, error_heatmap};
use imface_infer::icp::IcpOptions;
use imface_infer::render::{RenderOptions, render_panels};
use imface_infer::report::{ReportContext, markdown, metrics_json};
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use imface_train::config::DEMO_CONFIG;
use imface_train::config::Override;
use imface_train::{TrainConfig, TrainOptions, train};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// The demo's target mean Chamfer distance on the held-out scans (issue 5).
const TARGET_CHAMFER_MM: f64 = 1.0;

#[derive(clap::Args)]
pub struct DemoArgs {
    /// ICT-FaceKit directory (else $IMFACE_ICT, else the user data directory).
    #[arg(long)]
    pub ict: Option<PathBuf>,
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Training identities (the paper's 15 training expressions each).
    #[arg(long, default_value_t = 12)]
    pub identities: usize,
    /// Held-out identities, fitted and evaluated.
    #[arg(long, default_value_t = 2)]
    pub held_out: usize,
    /// Expressions of the held-out identities (`all`, `train` or a list);
    /// the default mixes training expressions with unseen ones.
    #[arg(
        long,
        default_value = "neutral,smile,mouth_stretch,anger,jaw_left,eye_closed"
    )]
    pub test_expressions: String,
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
    /// Override a fitting key (configs/fit.toml): --fit-set key=value (repeatable).
    #[arg(long = "fit-set")]
    pub fit_set: Vec<String>,
    /// Marching-cubes resolution of the fitted meshes.
    #[arg(long, default_value_t = 128, value_parser = clap::value_parser!(u32).range(imface_infer::meshing::MESH_RESOLUTIONS))]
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

pub fn run(a: &DemoArgs) -> Result<ExitCode> {
    let mut stages = Stages::default();
    let kit = IctKit::load(&locate(a.ict.as_deref())?)?;
    let pre = match &a.preprocess_config {
        Some(p) => PreprocessConfig::load(p)?,
        None => PreprocessConfig::default(),
    };
    let splits = [
        ("train", a.identities, 1, "train"),
        (
            "test",
            a.held_out,
            a.identities + 1,
            a.test_expressions.as_str(),
        ),
    ];
    for (split, identities, first_identity, expressions) in splits {
        stages.time(&format!("synth + preprocess {split}"), || {
            synth_and_preprocess(
                a,
                &kit,
                &pre,
                split,
                identities,
                first_identity,
                expressions,
            )
        })?;
    }
    let run = a.out.join("run");
    stages.time("train", || train_stage(a, &run))?;

    imface_model::backend::tune_allocator();
    let model = TrainedModel::load(&run, &device(BackendKind::Flex, Precision::F32)?)?;
    let gt = a.out.join("samples").join("test");
    let fitted = a.out.join("fit");
    let fit_set: Vec<Override> = a
        .fit_set
        .iter()
        .map(|s| Override::flag(format!("--fit-set {s}"), s.as_str()))
        .collect();
    let fit_cfg = FitConfig::parse(FIT_CONFIG, "configs/fit.toml", &fit_set)?;
    stages.time("fit (ImFace)", || {
        let s = fit_run(
            &model,
            &gt,
            &fitted,
            &fit_cfg,
            &FitRunOptions {
                progress: true,
                ..Default::default()
            },
        )?;
        println!(
            "fit: {} held-out scans fitted ({} already done, {} failed) in {:.0} s",
            s.scans_ok, s.scans_skipped, s.scans_failed, s.seconds
        );
        if s.scans_failed > 0 {
            bail!(
                "{} held-out scans could not be fitted; see {}",
                s.scans_failed,
                fitted.join("summary.json").display()
            );
        }
        Ok(())
    })?;
    stages.time("mesh (ImFace)", || {
        mesh_fitted(&model, &fitted, a.resolution)
    })?;
    let eval_opts = EvalOptions {
        points: a.eval_points,
        icp: Some(IcpOptions::default()),
        ..EvalOptions::default()
    };
    let imface_eval = stages.time("eval (ImFace)", || {
        evaluate_into(&fitted, &gt, &a.out.join("eval").join("imface"), &eval_opts)
    })?;
    let pca_fit = a.out.join("pca").join("fit");
    stages.time("PCA baseline (build + fit)", || {
        pca_stage(a, &pre, &gt, &pca_fit)
    })?;
    let pca_eval = stages.time("eval (PCA)", || {
        evaluate_into(&pca_fit, &gt, &a.out.join("eval").join("pca"), &eval_opts)
    })?;
    let pictures = stages.time("renders", || renders(a, &imface_eval, &pca_fit, &gt))?;

    let train_cfg = &model.config;
    let ctx = ReportContext {
        timings: stages.0,
        pictures,
        facts: vec![
            format!(
                "Data: ICT-FaceKit synth, {} training identities x {} expressions ({} scans); {} held-out identities x [{}].",
                model.names.identities.len(),
                model.names.expressions.len(),
                model.names.scans.len(),
                a.held_out,
                a.test_expressions
            ),
            format!(
                "ImFace: {} epochs of {} scans x {} points per step (configs/demo.toml), lr {:e}; fitting: {} steps x {} points per scan (configs/fit.toml); meshes at {}^3.",
                train_cfg.optim.epochs,
                train_cfg.optim.batch_scans,
                train_cfg.data.points_per_scan,
                train_cfg.optim.lr,
                fit_cfg.steps,
                fit_cfg.points_per_scan,
                a.resolution
            ),
            "PCA: identity and expression components (at most 128 each, the size of z_id and z_exp) of the training scans' registered meshes, fitted by closest points with landmarks.".into(),
            format!("Evaluation: {} points per mesh, rigid ICP, Chamfer (mean of both directions) and F-score at 1 mm.", a.eval_points),
        ],
        target_chamfer_mm: TARGET_CHAMFER_MM,
    };
    atomic::write_bytes(
        &a.out.join("report.md"),
        markdown(&imface_eval, &pca_eval, &ctx).as_bytes(),
    )?;
    atomic::write_json(
        &a.out.join("metrics.json"),
        &metrics_json(&imface_eval, &pca_eval, &ctx),
    )?;
    if let (Some(i), Some(p)) = (&imface_eval.mean, &pca_eval.mean) {
        println!(
            "held-out: ImFace Chamfer {:.3} mm, F@1mm {:.2} %; PCA {:.3} mm, {:.2} %",
            i.chamfer_mm, i.fscore, p.chamfer_mm, p.fscore
        );
    }
    println!("report -> {}", a.out.join("report.md").display());
    Ok(ExitCode::SUCCESS)
}

fn synth_and_preprocess(
    a: &DemoArgs,
    kit: &IctKit,
    pre: &PreprocessConfig,
    split: &str,
    identities: usize,
    first_identity: usize,
    expressions: &str,
) -> Result<()> {
    let scans = a.out.join("scans").join(split);
    let opts = SynthOptions {
        identities,
        first_identity,
        seed: a.seed,
        expressions: expressions.into(),
        table: ExpressionTable::default_table(),
    };
    let manifest = synthesize(kit, &opts, &scans)?;
    tracing::info!(split, scans = manifest.scans.len(), "synthesised");
    let samples = a.out.join("samples").join(split);
    let summary = preprocess(&discover(&scans)?, &samples, pre, &RunOptions::default())?;
    println!(
        "{split}: {} scans of {identities} identities -> {} ({} ok, {} failed, {:.1} s)",
        manifest.scans.len(),
        samples.display(),
        summary.scans_ok,
        summary.scans_failed,
        summary.seconds
    );
    if summary.scans_failed > 0 {
        bail!(
            "{} {split} scans failed; see {}",
            summary.scans_failed,
            samples.join("summary.json").display()
        );
    }
    Ok(())
}

fn train_stage(a: &DemoArgs, run: &Path) -> Result<()> {
    let mut overrides: Vec<Override> = a.set.iter().map(|s| s.as_str().into()).collect();
    let samples = a.out.join("samples").join("train");
    overrides.push(Override::flag(
        format!("--out {} (its samples/train)", a.out.display()),
        format!("data.dir={:?}", samples.display().to_string()),
    ));
    overrides.push(Override::flag(
        format!("--out {} (its run)", a.out.display()),
        format!("output.dir={:?}", run.display().to_string()),
    ));
    let train_cfg = match &a.train_config {
        Some(p) => TrainConfig::load(p, &overrides)?,
        None => TrainConfig::parse(DEMO_CONFIG, "configs/demo.toml", &overrides)?,
    };
    if run.join(imface_train::trainer::MODEL).is_file() {
        println!(
            "train: {} is finished; delete it to train again",
            run.display()
        );
        return Ok(());
    }
    let resume = run.join("checkpoints").join("latest.json").is_file();
    let s = train(
        &train_cfg,
        &TrainOptions {
            resume,
            progress: true,
            node: None,
        },
    )?;
    println!(
        "train: {} epochs, {} steps in {:.0} s ({:.0} points/s), final loss {:.4e} -> {}",
        s.epochs,
        s.steps,
        s.seconds,
        s.points_per_second,
        s.final_total,
        run.display()
    );
    Ok(())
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

/// Builds the PCA model from the training scans and fits it to the held-out scans.
fn pca_stage(a: &DemoArgs, pre: &PreprocessConfig, gt: &Path, fit_out: &Path) -> Result<()> {
    let dir = a.out.join("pca").join("model");
    let model = if dir.join("pca.json").is_file() {
        PcaModel::load(&dir)?
    } else {
        let records = discover(&a.out.join("scans").join("train"))?;
        let m = build_model(
            &records,
            &BuildOptions {
                preprocess: pre.clone(),
                ..BuildOptions::default()
            },
        )?;
        m.save(&dir)?;
        m
    };
    let results = fit_directory(&model, gt, fit_out, &[], &FitOptions::default())?;
    let failed: Vec<String> = results
        .iter()
        .filter_map(|(id, r)| r.as_ref().err().map(|e| format!("{id}: {e:#}")))
        .collect();
    if !failed.is_empty() {
        bail!(
            "the PCA fit failed on {} scans: {}",
            failed.len(),
            failed.join("; ")
        );
    }
    println!(
        "PCA: {} identity + {} expression components, fitted to {} scans",
        model.identity.len(),
        model.expression.len(),
        results.len()
    );
    Ok(())
}

/// Ground truth, ImFace and PCA side by side, and their error heatmaps, for
/// one scan per expression of the first held-out identity.
fn renders(
    a: &DemoArgs,
    imface: &EvalReport,
    pca_fit: &Path,
    gt: &Path,
) -> Result<Vec<(String, String)>> {
    let dir = a.out.join("renders");
    let first = imface
        .scans
        .first()
        .map(|s| s.id.split('/').next().unwrap_or_default().to_string());
    let mut pictures = vec![];
    std::fs::create_dir_all(&dir)?;
    let opts = RenderOptions {
        width: 320,
        height: 320,
        ..RenderOptions::default()
    };
    for s in imface
        .scans
        .iter()
        .filter(|s| Some(s.id.split('/').next().unwrap_or_default().to_string()) == first)
    {
        let gt_mesh = read_mesh(&gt.join(&s.id).join(MESH_FILE))?;
        let ours = read_mesh(&s.pred)?;
        let pca = read_mesh(&pca_fit.join(&s.id).join(MESH_FILE))?;
        let max_mm = 3.0;
        let heat = HeatmapOptions {
            max_mm: Some(max_mm),
            ..HeatmapOptions::default()
        };
        let (ours_err, _, _) = error_heatmap(&ours, &gt_mesh, &heat)?;
        let (pca_err, _, _) = error_heatmap(&pca, &gt_mesh, &heat)?;
        let img = render_panels(
            &[gt_mesh, ours, pca, ours_err, pca_err],
            &opts,
            Some(max_mm),
        )?;
        let name = format!("{}.png", s.id.replace('/', "_"));
        img.write_png(&dir.join(&name))?;
        pictures.push((
            format!(
                "{}: ground truth, ImFace, PCA; ImFace error, PCA error (0-{max_mm} mm)",
                s.id
            ),
            format!("renders/{name}"),
        ));
    }
    Ok(pictures)
}
