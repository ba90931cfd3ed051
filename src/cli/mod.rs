//! Command-line interface: one module per subcommand. Exit status (docs/commands.md):
//! 0 success, 1 a fatal error (printed with its cause chain), 2 a usage error (clap's
//! convention: an unknown flag, a missing or conflicting argument), 3 partial success (some
//! scans failed, each named; the others are finished).
mod baseline;
mod check_grad;
mod correspond;
mod edit;
mod eval;
mod export;
mod fit;
mod mesh;
mod model_arg;
mod model_info;
mod preprocess;
mod render;
mod robustness;
mod sample;
mod synth;
mod train;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "imface",
    version,
    about = "ImFace: a nonlinear 3D morphable face model"
)]
struct Cli {
    /// Log filter (tracing's env-filter syntax), e.g. `debug` or `imface_data=trace`.
    #[arg(long, global = true, env = "IMFACE_LOG", default_value = "info")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job end to end on the embedded default (ICT-FaceKit synth).
    Demo(imface::demo::DemoOptions),
    /// Synthesise scans of many identities and expressions from the ICT-FaceKit.
    Synth(synth::SynthArgs),
    /// Align, crop, clean and sample scans into SDF training data.
    Preprocess(preprocess::PreprocessArgs),
    /// Parameter counts per part and FLOPs per point of a model config (also written as JSON).
    ModelInfo(model_info::ModelInfoArgs),
    /// Analytic input and parameter gradients of a random model against finite differences.
    CheckGrad(check_grad::CheckGradArgs),
    /// Chamfer distance and F-score of reconstructions against the preprocessed ground truth.
    Eval(eval::EvalArgs),
    /// Shaded PNG renders of meshes, or per-vertex error heatmaps against a ground truth.
    Render(render::RenderArgs),
    /// The linear PCA morphable-model baseline: build it, fit it to scans.
    Baseline(baseline::BaselineArgs),
    /// Train an ImFace model on preprocessed scans (configs/*.toml).
    Train(train::TrainArgs),
    /// A finished run as a model directory without its checkpoints, weights at f32 or f16.
    Export(export::ExportArgs),
    /// Marching cubes of a trained model's SDF for given codes (or a training scan).
    Mesh(mesh::MeshArgs),
    /// Fit new scans (raw, preprocessed or point clouds): fresh codes, and the weights the
    /// network generates for each scan fitted with them (`--codes-only`: the codes alone).
    Fit(fit::FitArgs),
    /// Dense correspondence of two faces through the template space (colour transfer).
    Correspond(correspond::CorrespondArgs),
    /// Give a face another's expression, or interpolate between two faces.
    Edit(edit::EditArgs),
    /// New faces from the learnt code distributions; principal components as a grid.
    Sample(sample::SampleArgs),
    /// The foreign-scans suite: held-out ICT faces cropped, holed, noised, re-triangulated and
    /// posed, fitted and measured (robust alignment, completion, shell).
    Robustness(robustness::RobustnessArgs),
}

/// Exit status of a run where some scans failed and the others finished.
pub const SOME_SCANS_FAILED: u8 = 3;

pub fn run() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_new(&cli.log)
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        // Colours only for a terminal: a log file or a job's output gets plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .init();
    let result = match &cli.command {
        Command::Demo(a) => imface::demo::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Preprocess(a) => preprocess::run(a),
        Command::ModelInfo(a) => model_info::run(a),
        Command::CheckGrad(a) => check_grad::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Render(a) => render::run(a),
        Command::Baseline(a) => baseline::run(a),
        Command::Train(a) => train::run(a),
        Command::Export(a) => export::run(a),
        Command::Mesh(a) => mesh::run(a),
        Command::Fit(a) => fit::run(a),
        Command::Correspond(a) => correspond::run(a),
        Command::Edit(a) => edit::run(a),
        Command::Sample(a) => sample::run(a),
        Command::Robustness(a) => robustness::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
