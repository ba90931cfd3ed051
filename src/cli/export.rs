//! `imface export`: a finished run (or shipped model) as a self-contained model directory,
//! its network's weights at f32 or f16 (`imface_run::export`).
use anyhow::{Context, Result};
use imface_model::backend::{BackendKind, Precision, device};
use imface_run::export::WeightPrecision;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct ExportArgs {
    /// A training run directory (`imface train --out`) or a shipped model's name.
    #[arg(long)]
    pub model: String,
    /// The model directory to write (must not exist).
    #[arg(long)]
    pub out: PathBuf,
    /// How the network's weights are stored: f32 (as trained) or f16 (half the file; read
    /// back as f32).
    #[arg(long, default_value = "f32")]
    pub precision: WeightPrecision,
}

pub fn run(a: &ExportArgs) -> Result<ExitCode> {
    let run = imface_infer::shipped::resolve(Some(&a.model))?;
    let dev = device(BackendKind::Flex, Precision::F32)?;
    let moved = imface_infer::trained::moved_shipped_base;
    imface_run::export::export(&run, &a.out, a.precision, &dev, &moved)?;
    let weights = a.out.join(imface_run::files::MODEL);
    let size = std::fs::metadata(&weights)
        .with_context(|| format!("cannot read {}", weights.display()))?
        .len();
    println!(
        "export: {} -> {} (weights {:?}, model.bpk {:.1} MB)",
        run.display(),
        a.out.display(),
        a.precision,
        size as f64 / 1e6
    );
    Ok(ExitCode::SUCCESS)
}
