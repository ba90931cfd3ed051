//! `imface demo`: the main job on the embedded default (ICT-FaceKit synth).
//! Today it synthesises training and held-out identities and preprocesses
//! both into SDF samples; training, fitting and evaluation join it as those
//! stages land.
use anyhow::{Result, bail};
use imface_data::expressions::ExpressionTable;
use imface_data::ict::{IctKit, locate};
use imface_data::preprocess::{PreprocessConfig, RunOptions, run as preprocess};
use imface_data::sources::discover;
use imface_data::sources::ict_synth::{SynthOptions, synthesize};
use std::path::PathBuf;
use std::process::ExitCode;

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
    /// Held-out identities (all 20 expressions each).
    #[arg(long, default_value_t = 3)]
    pub held_out: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Preprocessing settings (default: the embedded configs/preprocess.toml).
    #[arg(long)]
    pub preprocess_config: Option<PathBuf>,
}

pub fn run(a: &DemoArgs) -> Result<ExitCode> {
    let kit = IctKit::load(&locate(a.ict.as_deref())?)?;
    let cfg = match &a.preprocess_config {
        Some(p) => PreprocessConfig::load(p)?,
        None => PreprocessConfig::default(),
    };
    let splits = [
        ("train", a.identities, 1, "train"),
        ("test", a.held_out, a.identities + 1, "all"),
    ];
    for (split, identities, first_identity, expressions) in splits {
        let scans = a.out.join("scans").join(split);
        let opts = SynthOptions {
            identities,
            first_identity,
            seed: a.seed,
            expressions: expressions.into(),
            table: ExpressionTable::default_table(),
        };
        let manifest = synthesize(&kit, &opts, &scans)?;
        tracing::info!(split, scans = manifest.scans.len(), "synthesised");
        let samples = a.out.join("samples").join(split);
        let summary = preprocess(&discover(&scans)?, &samples, &cfg, &RunOptions::default())?;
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
    }
    Ok(ExitCode::SUCCESS)
}
