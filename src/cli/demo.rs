//! `imface demo`: the main job on the embedded default (ICT-FaceKit synth).
//! It synthesises training and held-out identities, preprocesses both into
//! SDF samples and trains ImFace on the training scans (`configs/demo.toml`);
//! fitting and evaluation of the held-out scans join it as those stages land.
//! A rerun skips finished stages and resumes an interrupted training run.
use anyhow::{Result, bail};
use imface_data::expressions::ExpressionTable;
use imface_data::ict::{IctKit, locate};
use imface_data::preprocess::{PreprocessConfig, RunOptions, run as preprocess};
use imface_data::sources::discover;
use imface_data::sources::ict_synth::{SynthOptions, synthesize};
use imface_train::config::DEMO_CONFIG;
use imface_train::{TrainConfig, TrainOptions, train};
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
    #[arg(long, default_value_t = 8)]
    pub identities: usize,
    /// Held-out identities (all 20 expressions each).
    #[arg(long, default_value_t = 3)]
    pub held_out: usize,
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
    let run = a.out.join("run");
    let mut overrides = a.set.clone();
    overrides.push(format!(
        "data.dir={:?}",
        a.out.join("samples").join("train").display().to_string()
    ));
    overrides.push(format!("output.dir={:?}", run.display().to_string()));
    let train_cfg = match &a.train_config {
        Some(p) => TrainConfig::load(p, &overrides)?,
        None => TrainConfig::parse(DEMO_CONFIG, "configs/demo.toml", &overrides)?,
    };
    if run.join(imface_train::trainer::MODEL).is_file() {
        println!(
            "train: {} is finished; delete it to train again",
            run.display()
        );
    } else {
        let resume = run.join("checkpoints").join("latest.json").is_file();
        let s = train(
            &train_cfg,
            &TrainOptions {
                resume,
                progress: true,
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
    }
    Ok(ExitCode::SUCCESS)
}
