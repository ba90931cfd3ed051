//! The demo's training stage: ImFace trained on the training samples with `configs/demo.toml`
//! (or `--train-config`), skipped when finished and resumed when interrupted.
use super::DemoOptions;
use anyhow::Result;
use imface_data::config_file::Override;
use imface_run::config::DEMO_CONFIG;
use imface_run::config::TrainConfig;
use imface_train::{trainer::TrainOptions, trainer::train};
use std::path::Path;

pub(super) fn train_stage(a: &DemoOptions, run: &Path) -> Result<()> {
    let mut overrides: Vec<Override> = a.set.iter().map(|s| s.as_str().into()).collect();
    let samples = a.out.join("samples").join("train");
    overrides.push(Override::flag(
        format!("--out {} (its samples/train)", a.out.display()),
        format!("data.dir={:?}", samples.display().to_string()),
    ));
    overrides.push(Override::flag(
        format!("--out {} (its run)", a.out.display()),
        format!("output.dir={:?}", run.display().to_string()),
    ));
    let train_cfg = match &a.train_config {
        Some(p) => TrainConfig::load(p, &overrides)?,
        None => TrainConfig::parse(DEMO_CONFIG, "configs/demo.toml", &overrides)?,
    };
    if run.join(imface_run::files::MODEL).is_file() {
        println!(
            "train: {} is finished; delete it to train again",
            run.display()
        );
        return Ok(());
    }
    let resume = run.join("checkpoints").join("latest.json").is_file();
    let s = train(
        &train_cfg,
        &TrainOptions {
            resume,
            progress: true,
            group: Default::default(),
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
    Ok(())
}
