//! `imface fit` over a whole input: read the targets, skip the scans a
//! previous run with the same model and settings finished, fit the rest group
//! by group (each group's results are written before the next starts, so an
//! interrupted run keeps them), and summarise.
//!
//! Output: `<out>/<name>/codes.json` (the codes), `<out>/<name>/fit.json`
//! (losses, settings fingerprint) and `<out>/summary.json` (a refit removes
//! the scan's `mesh.obj`, made from its old codes); raw input scans
//! are preprocessed into `<out>/preprocessed/` (their ground-truth meshes).
use super::targets::{FitTarget, InputKind, load_targets};
use super::{FitConfig, FitTerms, fit, weights};
use crate::codes::CODES_FILE;
use crate::trained::TrainedModel;
use anyhow::{Context, Result, bail};
use imface_data::io::atomic;
use imface_data::preprocess::PreprocessConfig;
use imface_data::preprocess::run::{RunSummary, SUMMARY, scan_name_dir};
use imface_run::files::PREPROCESS;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub const FIT_FILE: &str = "fit.json";
pub const PREPROCESSED: &str = "preprocessed";

#[derive(Debug, Clone, Default)]
pub struct FitRunOptions {
    pub kind: InputKind,
    /// Refit scans that are already finished.
    pub force: bool,
    pub progress: bool,
    /// Settings for raw scans; default: those of the model's training data.
    pub preprocess: Option<PreprocessConfig>,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FitStatus {
    Ok,
    Skipped,
    Failed,
}

/// One scan of a fitting run (also its `fit.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FittedScan {
    pub name: String,
    pub status: FitStatus,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    pub source: PathBuf,
    /// Model fingerprint and fitting settings; a finished scan is refitted when it changes.
    pub settings: String,
    pub initial_loss: f64,
    pub loss: f64,
    pub terms: FitTerms,
    pub seconds: f64,
}

impl FittedScan {
    /// A scan that could not be fitted, and why.
    fn failed(name: String, source: PathBuf, settings: &str, error: String) -> Self {
        Self {
            name,
            status: FitStatus::Failed,
            error: Some(error),
            source,
            settings: settings.to_string(),
            initial_loss: f64::NAN,
            loss: f64::NAN,
            terms: FitTerms::default(),
            seconds: 0.0,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FitRunSummary {
    pub model: PathBuf,
    pub model_fingerprint: String,
    pub config: FitConfig,
    pub scans_ok: usize,
    pub scans_skipped: usize,
    pub scans_failed: usize,
    pub seconds: f64,
    pub scans: Vec<FittedScan>,
}

/// The preprocessing settings the model's training data was made with: the run's own copy
/// (`preprocess.toml`), else the data directory's summary if it is still there, else the
/// defaults (a run trained before runs kept the copy, its data moved).
pub fn training_preprocess_config(model: &TrainedModel) -> PreprocessConfig {
    let saved = model.run.join(PREPROCESS);
    if saved.is_file() {
        match PreprocessConfig::load(&saved) {
            Ok(cfg) => return cfg,
            Err(e) => tracing::warn!("{e}; falling back to the training data's settings"),
        }
    }
    let path = model.config.data.dir.join(SUMMARY);
    std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str::<RunSummary>(&t).ok())
        .map(|s| s.config)
        .unwrap_or_else(|| {
            tracing::warn!(
                "{}: neither {PREPROCESS} nor the training data's summary ({}); raw scans are \
                 preprocessed with the default settings",
                model.run.display(),
                path.display()
            );
            PreprocessConfig::default()
        })
}

fn finished(dir: &Path, settings: &str) -> Option<FittedScan> {
    if !dir.join(CODES_FILE).is_file() {
        return None;
    }
    let text = std::fs::read_to_string(dir.join(FIT_FILE)).ok()?;
    let s: FittedScan = serde_json::from_str(&text).ok()?;
    (s.status == FitStatus::Ok && s.settings == settings).then_some(s)
}

/// Fits every scan of `input` with `model` (on a plain device) into `out`.
pub fn fit_run(
    model: &TrainedModel,
    input: &Path,
    out: &Path,
    cfg: &FitConfig,
    opts: &FitRunOptions,
) -> Result<FitRunSummary> {
    if !input.exists() {
        bail!("{}: no such file or directory", input.display());
    }
    let created = !out.exists();
    let result = fit_into(model, input, out, cfg, opts);
    if result.is_err() && created {
        // A run that failed before writing anything leaves no empty directory behind
        // (remove_dir only removes an empty one).
        std::fs::remove_dir(out).ok();
    }
    result
}

fn fit_into(
    model: &TrainedModel,
    input: &Path,
    out: &Path,
    cfg: &FitConfig,
    opts: &FitRunOptions,
) -> Result<FitRunSummary> {
    let start = Instant::now();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    atomic::remove_stale_temporaries(out)?;
    let pre = opts
        .preprocess
        .clone()
        .unwrap_or_else(|| training_preprocess_config(model));
    let (targets, unreadable) = load_targets(input, opts.kind, &out.join(PREPROCESSED), &pre)?;
    let mut effective = cfg.clone();
    effective.weights = Some(weights(model, cfg));
    let settings = imface_data::fingerprint::hex(
        format!(
            "{}{}",
            model.fingerprint,
            serde_json::to_string(&effective).unwrap_or_default()
        )
        .as_bytes(),
    );
    let mut scans: Vec<FittedScan> = unreadable
        .into_iter()
        .map(|(name, error)| {
            tracing::warn!(scan = %name, "cannot fit: {error}");
            FittedScan::failed(name, input.to_path_buf(), &settings, error)
        })
        .collect();
    let mut todo: Vec<FitTarget> = vec![];
    for t in targets {
        match finished(&scan_name_dir(out, &t.name), &settings).filter(|_| !opts.force) {
            Some(mut done) => {
                done.status = FitStatus::Skipped;
                scans.push(done);
            }
            None => todo.push(t),
        }
    }
    let bar = if opts.progress {
        ProgressBar::new((todo.len() * cfg.steps) as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "fit {bar:30} {pos}/{len} scan-steps {elapsed}/{duration} {msg}",
        )
        .expect("valid template"),
    );
    let groups = todo.len().div_ceil(cfg.scans_per_group.max(1));
    let started = std::time::Instant::now();
    for (g, group) in todo.chunks(cfg.scans_per_group.max(1)).enumerate() {
        let group_start = std::time::Instant::now();
        let outcomes = fit(model, group, cfg, &bar)?;
        // One line per group for logs and jobs, where the bar is not drawn.
        let mean = started.elapsed().as_secs_f64() / (g + 1) as f64;
        let losses: Vec<String> = outcomes
            .iter()
            .map(|o| match o {
                Ok(o) => format!("{:.3e} -> {:.3e}", o.initial_loss, o.loss),
                Err(_) => "failed".into(),
            })
            .collect();
        let points = (group.len() * cfg.steps * cfg.points_per_scan) as f64;
        bar.suspend(|| {
            tracing::info!(
                group = g + 1,
                of = groups,
                scans = group.len(),
                loss = losses.join(", "),
                points_per_second = %format!("{:.0}", points / group_start.elapsed().as_secs_f64()),
                left = %format!("{:.0}s", mean * (groups - g - 1) as f64),
                "fitting group done"
            )
        });
        for (t, o) in group.iter().zip(outcomes) {
            let o = match o {
                Ok(o) => o,
                Err(error) => {
                    let source = t.source.clone();
                    scans.push(FittedScan::failed(t.name.clone(), source, &settings, error));
                    continue;
                }
            };
            let dir = scan_name_dir(out, &t.name);
            std::fs::create_dir_all(&dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            // A mesh of the scan's previous codes no longer belongs to it.
            let stale = dir.join(crate::face_mesh::MESH_FILE);
            if stale.is_file() {
                std::fs::remove_file(&stale)
                    .with_context(|| format!("cannot remove the stale {}", stale.display()))?;
            }
            o.codes.write(&dir.join(CODES_FILE))?;
            let scan = FittedScan {
                name: t.name.clone(),
                status: FitStatus::Ok,
                error: None,
                source: t.source.clone(),
                settings: settings.clone(),
                initial_loss: o.initial_loss,
                loss: o.loss,
                terms: o.terms,
                seconds: o.seconds,
            };
            atomic::write_json(&dir.join(FIT_FILE), &scan)?;
            tracing::debug!(scan = %t.name, loss = o.loss, "fitted");
            scans.push(scan);
        }
    }
    bar.finish_and_clear();
    scans.sort_by(|a, b| a.name.cmp(&b.name));
    let count = |s: FitStatus| scans.iter().filter(|x| x.status == s).count();
    let summary = FitRunSummary {
        model: model.run.clone(),
        model_fingerprint: model.fingerprint.clone(),
        config: effective,
        scans_ok: count(FitStatus::Ok),
        scans_skipped: count(FitStatus::Skipped),
        scans_failed: count(FitStatus::Failed),
        seconds: start.elapsed().as_secs_f64(),
        scans,
    };
    atomic::write_json(&out.join(SUMMARY), &summary)?;
    Ok(summary)
}
