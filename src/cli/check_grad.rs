//! `imface check-grad`: the analytic input gradients (the reverse sweep and/or the forward
//! jets) and parameter gradients (autodiff) of a randomly initialised model against central
//! finite differences.
use super::model_info::load_config;
use anyhow::Result;
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::config::InputGradients;
use imface_model::grad_check::{GradCheckOptions, GradCheckReport, check};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct CheckGradArgs {
    /// Model config (TOML); without it `--preset`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Preset used without `--config`: `paper`, `code` or `tiny`.
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// flex, wgpu or cuda (f64 on the CPU backend, f32 on the GPU ones).
    #[arg(long, default_value = "flex")]
    pub backend: String,
    /// Points per scan (two scans, one of them neutral).
    #[arg(long, default_value_t = 16)]
    pub points: usize,
    /// Parameter entries sampled for the parameter-gradient check.
    #[arg(long, default_value_t = 24)]
    pub params: usize,
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Compute in f32 even where the backend has f64 (wgpu always computes in f32). The paper
    /// preset is too high-frequency for f32 finite differences: check it in f64.
    #[arg(long)]
    pub f32: bool,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Which input gradients to check: `reverse`, `forward` or `both` (default: both, whatever
    /// the config's `input_gradients` says).
    #[arg(long, default_value = "both")]
    pub mode: String,
}

pub fn run(a: &CheckGradArgs) -> Result<ExitCode> {
    let mut config = load_config(a.config.as_deref(), &a.preset)?;
    // The embedding tables do not enter the check: keep them small.
    config.embeddings.identities = config.embeddings.identities.min(2);
    config.embeddings.scans = config.embeddings.scans.min(2);
    config.embeddings.expressions = config.embeddings.expressions.min(2);
    let backend: BackendKind = a.backend.parse()?;
    let precision = if backend.supports_f64() && !a.f32 {
        Precision::F64
    } else {
        Precision::F32
    };
    let dev = device(backend, precision)?;
    let options = GradCheckOptions {
        points: a.points,
        parameters: a.params,
        seed: a.seed,
    };
    let modes = match a.mode.as_str() {
        "both" => vec![InputGradients::Reverse, InputGradients::Forward],
        "reverse" => vec![InputGradients::Reverse],
        "forward" => vec![InputGradients::Forward],
        other => anyhow::bail!("unknown --mode `{other}` (expected reverse, forward or both)"),
    };
    let mut passed = true;
    let mut reports = Vec::new();
    for mode in modes {
        config.input_gradients = mode;
        let report = check(&config, &dev, &options);
        passed &= report.passed;
        if !a.json {
            print_report(backend, mode, &report);
        }
        reports.push(serde_json::json!({ "input_gradients": mode, "report": report }));
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&reports)?);
    }
    Ok(if passed {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn print_report(backend: BackendKind, mode: InputGradients, report: &GradCheckReport) {
    println!(
        "backend {backend}, {}, input gradients {mode:?}",
        report.precision
    );
    let line = |name: &str, err: f64, tol: f64| {
        let verdict = if err < tol { "ok" } else { "FAILED" };
        println!("  {name:<40} {err:>10.3e}  (tolerance {tol:.0e})  {verdict}");
    };
    line(
        "grad_p f vs finite differences",
        report.input_gradient_error,
        report.input_tolerance,
    );
    line(
        "grad_p' T(I(p')) vs finite differences",
        report.canonical_gradient_error,
        report.input_tolerance,
    );
    line(
        &format!("d loss / d params ({} entries)", report.checked_parameters),
        report.parameter_gradient_error,
        report.parameter_tolerance,
    );
}
