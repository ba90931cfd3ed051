//! `imface synth`: synthetic scans from the ICT-FaceKit.
use anyhow::Result;
use imface_data::expressions::ExpressionTable;
use imface_data::ict::{IctKit, locate};
use imface_data::sources::ict_synth::{SynthOptions, synthesize};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct SynthArgs {
    /// ICT-FaceKit directory (else $IMFACE_ICT, else the user data directory).
    #[arg(long)]
    pub ict: Option<PathBuf>,
    /// Number of identities (at least 1).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub identities: u64,
    /// Number of the first identity (names are zero-padded numbers).
    #[arg(long, default_value_t = 1)]
    pub first_identity: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// `all`, `train` (the paper's 15 training expressions) or a comma-separated list.
    #[arg(long, default_value = "all")]
    pub expressions: String,
    /// An edited copy of configs/expressions.toml.
    #[arg(long)]
    pub expression_table: Option<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(a: &SynthArgs) -> Result<ExitCode> {
    let kit = IctKit::load(&locate(a.ict.as_deref())?)?;
    let table = match &a.expression_table {
        Some(p) => ExpressionTable::load(p)?,
        None => ExpressionTable::default_table(),
    };
    let opts = SynthOptions {
        identities: a.identities as usize,
        first_identity: a.first_identity,
        seed: a.seed,
        expressions: a.expressions.clone(),
        table,
    };
    let manifest = synthesize(&kit, &opts, &a.out)?;
    println!(
        "wrote {} scans of {} identities to {}",
        manifest.scans.len(),
        manifest.identities.len(),
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
