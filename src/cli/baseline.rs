//! `imface baseline build|fit`: the linear PCA morphable model of the
//! paper's Table 1 (the FLAME / FaceScape-bilinear row), built from the
//! training scans and fitted to the preprocessed test scans, so that
//! `imface eval` scores it exactly like ImFace.
use anyhow::Result;
use imface_data::sources::{DiscoverOptions, discover_with};
use imface_eval::baseline::build::{BuildOptions, build_model, select_identities};
use imface_eval::baseline::fit::{FitOptions, fit_directory};
use imface_eval::baseline::model::PcaModel;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct BaselineArgs {
    #[command(subcommand)]
    pub command: BaselineCommand,
}

#[derive(clap::Subcommand)]
pub enum BaselineCommand {
    /// Build the PCA model from raw registered scans of one topology.
    Build(BuildArgs),
    /// Fit the model to preprocessed scans; writes meshes `imface eval` reads.
    Fit(FitArgs),
}

#[derive(clap::Args)]
pub struct BuildArgs {
    /// Raw scans of one topology: `<input>/<id>/models_reg/<k>_<expression>.obj`
    /// (what `imface synth` writes; FaceScape TU models).
    #[arg(long)]
    pub input: PathBuf,
    /// The model directory (pca.json, mean/identity/expression.npy, template.obj).
    #[arg(long)]
    pub out: PathBuf,
    /// At most this many identity components (ImFace's z_id: 128).
    #[arg(long, default_value_t = 128)]
    pub identity_components: usize,
    /// At most this many expression components (ImFace's z_exp: 128).
    #[arg(long, default_value_t = 128)]
    pub expression_components: usize,
    /// Use only these identities (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub identities: Vec<String>,
    /// Leave these identities out (the test identities; comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub exclude_identities: Vec<String>,
    /// Expression name of the neutral scans.
    #[arg(long, default_value = "neutral")]
    pub neutral: String,
    /// FaceScape layout: landmark vertex-index file (default <input>/landmark_indices.txt).
    #[arg(long)]
    pub landmark_indices: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct FitArgs {
    /// A model directory from `imface baseline build`.
    #[arg(long)]
    pub model: PathBuf,
    /// Preprocessed scans (`imface preprocess` output): their mesh.obj and landmarks.txt.
    #[arg(long)]
    pub gt: PathBuf,
    /// Fitted meshes go to <out>/<identity>/<expression>/mesh.obj.
    #[arg(long)]
    pub out: PathBuf,
    /// Fit only these identities (comma-separated; default all).
    #[arg(long, value_delimiter = ',')]
    pub identities: Vec<String>,
    #[arg(long, default_value_t = FitOptions::default().iterations)]
    pub iterations: usize,
    /// Model vertices in the closest-point term.
    #[arg(long, default_value_t = FitOptions::default().vertices)]
    pub vertices: usize,
    #[arg(long, default_value_t = FitOptions::default().regularisation)]
    pub regularisation: f64,
    #[arg(long, default_value_t = FitOptions::default().landmark_weight)]
    pub landmark_weight: f64,
    /// Closest-point pairs farther apart are ignored, mm.
    #[arg(long, default_value_t = 100.0 * FitOptions::default().max_distance)]
    pub max_distance_mm: f64,
}

pub fn run(a: &BaselineArgs) -> Result<ExitCode> {
    match &a.command {
        BaselineCommand::Build(b) => build(b),
        BaselineCommand::Fit(f) => fit(f),
    }
}

fn build(a: &BuildArgs) -> Result<ExitCode> {
    let opts = DiscoverOptions {
        landmark_indices: a.landmark_indices.clone(),
        ..Default::default()
    };
    let records = discover_with(&a.input, &opts)?;
    let records = select_identities(records, &a.identities, &a.exclude_identities)?;
    tracing::info!("building the PCA model from {} scans", records.len());
    let model = build_model(
        &records,
        &BuildOptions {
            identity_components: a.identity_components,
            expression_components: a.expression_components,
            neutral: a.neutral.clone(),
            ..Default::default()
        },
    )?;
    model.save(&a.out)?;
    println!(
        "PCA model of {} scans ({} identities): {} vertices, {} identity + {} expression components, in {}",
        model.training_scans,
        model.training_identities,
        model.vertex_count(),
        model.identity.len(),
        model.expression.len(),
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn fit(a: &FitArgs) -> Result<ExitCode> {
    let model = PcaModel::load(&a.model)?;
    let opts = FitOptions {
        iterations: a.iterations,
        vertices: a.vertices,
        regularisation: a.regularisation,
        landmark_weight: a.landmark_weight,
        max_distance: a.max_distance_mm / 100.0,
        ..Default::default()
    };
    let results = fit_directory(&model, &a.gt, &a.out, &a.identities, &opts)?;
    let failed: Vec<_> = results
        .iter()
        .filter_map(|(id, r)| r.as_ref().err().map(|e| (id, e)))
        .collect();
    for (id, e) in &failed {
        eprintln!("failed {id}: {e:#}");
    }
    println!(
        "fitted {} scans ({} failed) into {}; score them with `imface eval --pred {} --gt {}`",
        results.len() - failed.len(),
        failed.len(),
        a.out.display(),
        a.out.display(),
        a.gt.display()
    );
    Ok(if failed.is_empty() {
        ExitCode::SUCCESS
    } else if failed.len() == results.len() {
        ExitCode::FAILURE
    } else {
        ExitCode::from(super::SOME_SCANS_FAILED)
    })
}
