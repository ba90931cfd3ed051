//! The demo's data: the training and the held-out identities synthesised from ICT-FaceKit and
//! preprocessed into SDF samples (the held-out meshes are the ground truth).
use super::{DemoOptions, Stages};
use anyhow::{Result, bail};
use imface_data::expressions::ExpressionTable;
use imface_data::ict::{IctKit, locate};
use imface_data::preprocess::{config::PreprocessConfig, run::RunOptions, run::run as preprocess};
use imface_data::sources::discover;
use imface_data::sources::ict_synth::{SynthOptions, synthesize};

/// Synthesises and preprocesses the training and the held-out identities; returns the
/// preprocessing settings.
pub(super) fn prepare_data(a: &DemoOptions, stages: &mut Stages) -> Result<PreprocessConfig> {
    let kit = IctKit::load(&locate(a.ict.as_deref())?)?;
    let pre = match &a.preprocess_config {
        Some(p) => PreprocessConfig::load(p)?,
        None => PreprocessConfig::default(),
    };
    if a.first_held_out <= a.identities {
        bail!(
            "--first-held-out {} would hold out training identities (--identities {} trains \
             001-{:03}); give a number above {}",
            a.first_held_out,
            a.identities,
            a.identities,
            a.identities
        );
    }
    let splits = [
        ("train", a.identities, 1, "train"),
        (
            "test",
            a.held_out,
            a.first_held_out,
            a.test_expressions.as_str(),
        ),
    ];
    for (split, identities, first_identity, expressions) in splits {
        stages.time(&format!("synth + preprocess {split}"), || {
            synth_and_preprocess(
                a,
                &kit,
                &pre,
                split,
                identities,
                first_identity,
                expressions,
            )
        })?;
    }
    Ok(pre)
}

fn synth_and_preprocess(
    a: &DemoOptions,
    kit: &IctKit,
    pre: &PreprocessConfig,
    split: &str,
    identities: usize,
    first_identity: usize,
    expressions: &str,
) -> Result<()> {
    let scans = a.out.join("scans").join(split);
    let opts = SynthOptions {
        identities,
        first_identity,
        seed: a.seed,
        expressions: expressions.into(),
        table: ExpressionTable::default_table(),
    };
    let manifest = synthesize(kit, &opts, &scans)?;
    tracing::info!(split, scans = manifest.scans.len(), "synthesised");
    let samples = a.out.join("samples").join(split);
    let summary = preprocess(&discover(&scans)?, &samples, pre, &RunOptions::default())?;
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
    Ok(())
}
