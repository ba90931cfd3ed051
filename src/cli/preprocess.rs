//! `imface preprocess`: scans to SDF samples.
use anyhow::Result;
use imface_data::preprocess::{
    config::PreprocessConfig, run::RunOptions, run::run as run_pipeline,
};
use imface_data::sources::{DiscoverOptions, Layout, discover_with};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum LayoutArg {
    Auto,
    Facescape,
    Generic,
}

#[derive(clap::Args)]
pub struct PreprocessArgs {
    /// A FaceScape-layout tree (as `imface synth` writes) or a generic scan directory.
    #[arg(long)]
    pub input: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Settings (default: the embedded configs/preprocess.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Redo scans that are already finished.
    #[arg(long)]
    pub force: bool,
    #[arg(long, value_enum, default_value = "auto")]
    pub layout: LayoutArg,
    /// Generic layout: file-stem pattern with {identity} and {expression}.
    #[arg(long)]
    pub pattern: Option<String>,
    /// FaceScape layout: landmark vertex-index file (default <input>/landmark_indices.txt).
    #[arg(long)]
    pub landmark_indices: Option<PathBuf>,
}

pub fn run(a: &PreprocessArgs) -> Result<ExitCode> {
    let cfg = match &a.config {
        Some(p) => PreprocessConfig::load(p)?,
        None => PreprocessConfig::default(),
    };
    let opts = DiscoverOptions {
        layout: match a.layout {
            LayoutArg::Auto => Layout::Auto,
            LayoutArg::Facescape => Layout::FaceScape,
            LayoutArg::Generic => Layout::Generic,
        },
        pattern: a.pattern.clone(),
        landmark_indices: a.landmark_indices.clone(),
    };
    let records = discover_with(&a.input, &opts)?;
    let summary = run_pipeline(
        &records,
        &a.out,
        &cfg,
        &RunOptions {
            jobs: a.jobs,
            force: a.force,
        },
    )?;
    println!(
        "{} scans ok ({} already done), {} failed, in {:.1} s; summary in {}",
        summary.scans_ok,
        summary.scans_skipped,
        summary.scans_failed,
        summary.seconds,
        a.out.join("summary.json").display()
    );
    for s in summary.scans.iter().filter(|s| s.error.is_some()) {
        eprintln!("failed {}: {}", s.id, s.error.as_deref().unwrap_or(""));
    }
    Ok(if summary.scans_failed > 0 {
        ExitCode::from(super::SOME_SCANS_FAILED)
    } else {
        ExitCode::SUCCESS
    })
}
