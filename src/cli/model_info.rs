//! `imface model-info`: parameter counts per part and arithmetic per point of a model config.
use anyhow::Result;
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::complexity::{ParameterCounts, PointCost};
use imface_model::{config::ModelConfig, embeddings::Embeddings, imface::ImFace};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct ModelInfoArgs {
    /// Model config (TOML: the model keys at the top level or in a `[model]` table).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Preset used without `--config`: `paper` or `code` (the authors' public code).
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// Where to write the JSON report.
    #[arg(long, default_value = "model-info.json")]
    pub out: PathBuf,
}

/// The config of `--config`, else of `--preset`.
pub fn load_config(config: Option<&Path>, preset: &str) -> Result<ModelConfig> {
    match config {
        Some(path) => Ok(ModelConfig::from_toml_file(path)?),
        None => match preset {
            "paper" => Ok(ModelConfig::paper()),
            "code" => Ok(ModelConfig::code()),
            "tiny" => Ok(ModelConfig::tiny()),
            other => anyhow::bail!("unknown preset `{other}` (expected paper, code or tiny)"),
        },
    }
}

pub fn run(a: &ModelInfoArgs) -> Result<ExitCode> {
    let config = load_config(a.config.as_deref(), &a.preset)?;
    let dev = device(BackendKind::Flex, Precision::F32)?;
    let model = ImFace::new(&config, &dev);
    let codes = Embeddings::new(&config, &dev);
    let counts = ParameterCounts::of(&model, &codes);
    let cost = PointCost::of(&config);
    let rows = [
        ("hypernets", counts.hypernets),
        ("mini-nets (TempNet)", counts.mininets),
        ("fusion networks", counts.fusion),
        ("landmark nets", counts.landmark_nets),
        ("embeddings", counts.embeddings),
        ("fixed (template landmarks)", counts.fixed),
        ("total", counts.total),
    ];
    let report = serde_json::json!({
        "config": config,
        "parameters": counts,
        "per_point": cost,
    });
    // The file first, then the table: a reader that stops early loses nothing.
    imface_data::io::atomic::write_json(&a.out, &report)?;
    println!("parameters");
    for (name, n) in rows {
        println!("  {name:<28} {n:>12}");
    }
    println!(
        "  {:<28} {:>12}",
        "generated per sample", counts.generated_per_sample
    );
    println!("per point of one SDF evaluation");
    println!("  {:<28} {:>12}", "FLOPs (2 x multiply-adds)", cost.flops);
    println!("  {:<28} {:>12}", "sines and cosines", cost.sines);
    println!("wrote {}", a.out.display());
    Ok(ExitCode::SUCCESS)
}
