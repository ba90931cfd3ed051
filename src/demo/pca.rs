//! The PCA baseline: built from the training scans, fitted to the held-out ones and evaluated
//! as the other methods are.
use super::{DemoOptions, HeldOut, Stages, evaluate_into};
use anyhow::{Result, bail};
use imface_data::preprocess::config::PreprocessConfig;
use imface_data::sources::discover;
use imface_eval::baseline::build::{BuildOptions, build_model};
use imface_eval::baseline::fit::{FitOptions, fit_directory};
use imface_eval::baseline::model::PcaModel;
use imface_eval::report::EvalReport;
use std::path::Path;

/// The PCA baseline built from the training scans, fitted to the held-out ones into `pca_fit`,
/// and evaluated.
pub(super) fn pca_and_evaluate(
    a: &DemoOptions,
    stages: &mut Stages,
    pre: &PreprocessConfig,
    held_out: &HeldOut,
    pca_fit: &Path,
) -> Result<EvalReport> {
    stages.time("PCA baseline (build + fit)", || {
        pca_stage(a, pre, &held_out.gt, pca_fit)
    })?;
    stages.time("eval (PCA)", || {
        evaluate_into(
            pca_fit,
            &held_out.gt,
            &a.out.join("eval").join("pca"),
            &held_out.eval,
        )
    })
}

/// Builds the PCA model from the training scans and fits it to the held-out scans.
fn pca_stage(a: &DemoOptions, pre: &PreprocessConfig, gt: &Path, fit_out: &Path) -> Result<()> {
    let dir = a.out.join("pca").join("model");
    if !dir.join(imface_eval::baseline::model::HEADER).is_file() {
        let records = discover(&a.out.join("scans").join("train"))?;
        build_model(
            &records,
            &BuildOptions {
                preprocess: pre.clone(),
                ..BuildOptions::default()
            },
        )?
        .save(&dir)?;
    }
    // Fitted with the model as stored (its files round the components), so that a rerun,
    // which loads it, reports the first run's figures.
    let model = PcaModel::load(&dir)?;
    let results = fit_directory(&model, gt, fit_out, &[], &FitOptions::default())?;
    let failed: Vec<String> = results
        .iter()
        .filter_map(|(id, r)| r.as_ref().err().map(|e| format!("{id}: {e:#}")))
        .collect();
    if !failed.is_empty() {
        bail!(
            "the PCA fit failed on {} scans: {}",
            failed.len(),
            failed.join("; ")
        );
    }
    println!(
        "PCA: {} identity + {} expression components, fitted to {} scans",
        model.identity.len(),
        model.expression.len(),
        results.len()
    );
    Ok(())
}
