//! `imface robustness`: the foreign-scans suite (`imface::robustness`).
use super::model_arg::ModelArg;
use anyhow::Result;
use imface::robustness::{RobustnessOptions, run as run_suite};
use imface_data::foreign::Variant;
use imface_data::ict::locate;
use imface_geometry::meshing::MESH_RESOLUTIONS;
use imface_model::backend::BackendKind;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct RobustnessArgs {
    #[command(flatten)]
    pub model: ModelArg,
    /// ICT-FaceKit directory (else $IMFACE_ICT, else the user data directory).
    #[arg(long)]
    pub ict: Option<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
    /// Identities synthesised, numbered from --first-identity (901: never trained on).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub identities: u64,
    #[arg(long, default_value_t = 901)]
    pub first_identity: usize,
    /// Expressions (`imface synth --expressions`).
    #[arg(long, default_value = "neutral,smile")]
    pub expressions: String,
    /// Variants by name (comma-separated; default: the whole suite, `full` first).
    #[arg(long)]
    pub variants: Option<String>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Marching-cubes resolution of the fits.
    #[arg(long, default_value_t = 128, value_parser = clap::value_parser!(u32).range(MESH_RESOLUTIONS))]
    pub resolution: u32,
    /// Override a fit setting for both fits: --fit-set key=value (repeatable).
    #[arg(long = "fit-set")]
    pub fit_set: Vec<String>,
    /// Points sampled per mesh for the measures.
    #[arg(long, default_value_t = 100_000, value_parser = clap::value_parser!(u64).range(1000..=10_000_000))]
    pub eval_points: u64,
}

pub fn run(a: &RobustnessArgs) -> Result<ExitCode> {
    let suite = Variant::suite();
    let variants = match &a.variants {
        None => suite,
        Some(list) => {
            let mut chosen = vec![];
            for name in list.split(',').map(str::trim) {
                match suite.iter().find(|v| v.name() == name) {
                    Some(v) => chosen.push(v.clone()),
                    None => anyhow::bail!(
                        "--variants: no variant '{name}' (the suite's: {})",
                        suite
                            .iter()
                            .map(|v| v.name())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                }
            }
            // The changes are measured against the full crop: it always runs, first.
            if !chosen.contains(&Variant::Full) {
                chosen.insert(0, Variant::Full);
            }
            chosen
        }
    };
    imface_model::backend::tune_allocator();
    let model = a.model.load(BackendKind::Flex)?;
    let rows = run_suite(
        &model,
        &RobustnessOptions {
            ict: locate(a.ict.as_deref())?,
            out: a.out.clone(),
            identities: a.identities as usize,
            first_identity: a.first_identity,
            expressions: a.expressions.clone(),
            seed: a.seed,
            variants,
            resolution: a.resolution,
            eval_points: a.eval_points as usize,
            fit_set: a.fit_set.clone(),
        },
    )?;
    println!(
        "robustness: {} variants -> {}",
        rows.len(),
        a.out.join("robustness.md").display()
    );
    Ok(ExitCode::SUCCESS)
}
