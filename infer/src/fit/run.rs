//! `imface fit` over a whole input: read the targets, skip the scans a
//! previous run with the same model and settings finished, fit the rest group
//! by group (each group's results are written before the next starts, so an
//! interrupted run keeps them), and summarise.
//!
//! Output: `<out>/<name>/codes.json` (the codes), `<out>/<name>/fit.json`
//! (losses, settings fingerprint) and `<out>/summary.json` (a refit removes
//! the scan's `mesh.obj`, made from its old codes); with refinement
//! (`refine.rs`) also `<out>/<name>/model/`, the network the codes belong to;
//! raw input scans are preprocessed into `<out>/preprocessed/` (their
//! ground-truth meshes).
use super::generated::shifted;
use super::landmarks::{LandmarksRecord, write_landmarks};
use super::located::Locating;
use super::refine::{REFINED_MODEL, Refined, RefinedWeights, refine, refined_model_in};
use super::targets::{FitTarget, InputKind, load_targets};
use super::{FitConfig, FitOutcome, FitTerms, fit, weights};
use crate::codes::{CODES_FILE, FaceCodes, Origin};
use crate::trained::TrainedModel;
use imface_data::io::atomic;
use imface_data::job::{self, Counts, JobRecord};
use imface_data::preprocess::config::PreprocessConfig;
use imface_data::preprocess::layout::{RunSummary, SUMMARY};
use imface_data::scan_id::ScanId;
use imface_run::error::{Context, Result, bail};
use imface_run::files::PREPROCESS;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A scan's [`FittedScan`] in its output directory, written last: it marks the scan fitted.
pub const FIT_FILE: &str = "fit.json";
/// Where raw input scans are preprocessed to, under the output directory.
pub const PREPROCESSED: &str = "preprocessed";

/// How [`fit_run`] reads its input and reports progress.
#[derive(Debug, Clone, Default)]
pub struct FitRunOptions {
    /// What the input path holds.
    pub kind: InputKind,
    /// Refit scans that are already finished.
    pub force: bool,
    /// Show a progress bar.
    pub progress: bool,
    /// Settings for raw scans; default: those of the model's training data.
    pub preprocess: Option<PreprocessConfig>,
    /// A bar to count the run's scan-steps on (its length is set here), for a caller that
    /// shows progress its own way; it overrides `progress`.
    pub bar: Option<ProgressBar>,
}

/// How a scan's fit ended (the resumable-job status of `imface_data::job`).
use imface_data::job::Status;

/// One scan of a fitting run (also its `fit.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FittedScan {
    /// The target's name (`<identity>/<expression>` or a point cloud's stem).
    pub name: String,
    /// Whether the fit finished or failed.
    pub status: Status,
    /// Why it failed, when it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Where the target was read from.
    pub source: PathBuf,
    /// Model fingerprint and fitting settings; a finished scan is refitted when it changes.
    pub settings: String,
    /// True when this run found the scan fitted with the same model and settings and left it
    /// alone.
    #[serde(default)]
    pub skipped: bool,
    /// The weighted loss at the first step (NaN for a failed fit).
    pub initial_loss: f64,
    /// The weighted loss at the last step (NaN for a failed fit).
    pub loss: f64,
    /// The unweighted terms at the last step, by name.
    pub terms: FitTerms,
    /// The scan's share of its group's fitting time.
    pub seconds: f64,
    /// The network's refinement on this scan, when the settings asked for one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refined: Option<RefinedRecord>,
    /// Its landmarks (`landmarks.txt`): found or given, and how far the fit's lie from given
    /// ones.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landmarks: Option<LandmarksRecord>,
}

/// How a scan's refinement went (`FittedScan::refined`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RefinedRecord {
    /// The refined network's directory (`<out>/<name>/model`).
    pub model: PathBuf,
    /// The weighted loss where it started: at its first step after the codes (the fitted codes
    /// on the shared network, or on the jointly fitted one), or, fitted with the codes alone
    /// (`refine.joint`, no steps after), at the fit's first step.
    pub initial_loss: f64,
    /// The weighted loss at its last step.
    pub loss: f64,
    /// The unweighted terms at its last step, by name.
    pub terms: FitTerms,
    /// Its wall time.
    pub seconds: f64,
    /// Whether the generated weights moved with the codes (a joint fit).
    #[serde(default)]
    pub joint: bool,
    /// Its steps after the codes were fitted, the codes held (a narrow scan's, or
    /// `--refine N`).
    #[serde(default)]
    pub steps_after_codes: usize,
}

impl FittedScan {
    /// A scan that could not be fitted, and why.
    fn failed(name: String, source: PathBuf, settings: &str, error: String) -> Self {
        Self {
            name,
            status: Status::Failed,
            error: Some(error),
            source,
            settings: settings.to_string(),
            skipped: false,
            initial_loss: f64::NAN,
            loss: f64::NAN,
            terms: FitTerms::default(),
            seconds: 0.0,
            refined: None,
            landmarks: None,
        }
    }
}

/// A fitting run's record (`summary.json`): the model, the settings, the totals, every scan.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FitRunSummary {
    /// The model's run directory.
    pub model: PathBuf,
    /// Fingerprint of the model's weights.
    pub model_fingerprint: String,
    /// The fitting settings in effect (weights resolved).
    pub config: FitConfig,
    /// Fitted, by this run or an earlier one.
    pub scans_ok: usize,
    /// Of those, the ones an earlier run fitted.
    pub scans_skipped: usize,
    /// Scans whose fit failed (each with its error in `scans`).
    pub scans_failed: usize,
    /// Wall time of the run.
    pub seconds: f64,
    /// Every scan's record, sorted by name.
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

impl JobRecord for FittedScan {
    fn status(&self) -> Status {
        self.status
    }
    fn fingerprint(&self) -> &str {
        &self.settings
    }
    fn skipped(&self) -> bool {
        self.skipped
    }
    fn set_skipped(&mut self) {
        self.skipped = true;
    }
}

/// The scan's record in `dir` when it was fitted with `settings` and its codes are there (and
/// its refined network, when `refined`).
fn finished(dir: &Path, settings: &str, refined: bool) -> Option<FittedScan> {
    if !dir.join(CODES_FILE).is_file() {
        return None;
    }
    if refined && refined_model_in(dir).is_none() {
        return None;
    }
    job::finished(&dir.join(FIT_FILE), settings)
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
    let locating = Locating::new(model, cfg, out, opts.force, pre.crop.radius_mm);
    let (targets, unreadable) = load_targets(
        input,
        opts.kind,
        &out.join(PREPROCESSED),
        &pre,
        Some(&locating),
    )?;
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
        let dir = ScanId::dir_of_name(out, &t.name);
        match finished(&dir, &settings, cfg.refine.enabled()).filter(|_| !opts.force) {
            Some(done) => {
                // A finished scan keeps its files; what a killed writer left beside them goes.
                atomic::remove_stale_temporaries(&dir)?;
                scans.push(done)
            }
            None => todo.push(t),
        }
    }
    // Narrow scans (`FitConfig::for_scan`) are fitted in groups of their own, after the rest,
    // under the one narrow setting (each scan's support counted once).
    todo.sort_by_cached_key(|t| cfg.fits_narrow(t));
    let first_narrow = todo.partition_point(|t| !cfg.fits_narrow(t));
    let narrow_cfg = cfg.narrow_fit();
    if first_narrow < todo.len() {
        tracing::info!(
            scans = todo.len() - first_narrow,
            share = cfg.support.narrow_share,
            "scans narrower than the training scans (more of their free samples over no data \
             than the share): their codes fitted first, then their network refined, the codes held"
        );
    }
    let (regular, narrow) = todo.split_at(first_narrow);
    let parts = [(regular, cfg), (narrow, &narrow_cfg)];
    let scan_steps: usize = parts
        .iter()
        .map(|(scans, c)| scans.len() * (c.steps + c.refine.steps))
        .sum();
    let bar = if let Some(bar) = &opts.bar {
        bar.set_length(scan_steps as u64);
        bar.clone()
    } else if opts.progress {
        ProgressBar::new(scan_steps as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "fit {bar:30} {pos}/{len} scan-steps {elapsed}/{duration} {msg}",
        )
        .expect("valid template"),
    );
    let radius_mm = pre.crop.radius_mm;
    for (part, part_cfg) in parts.into_iter().filter(|(p, _)| !p.is_empty()) {
        scans.extend(fit_groups(
            model, part, out, part_cfg, &settings, &bar, radius_mm,
        )?);
    }
    bar.finish_and_clear();
    scans.sort_by(|a, b| a.name.cmp(&b.name));
    let counts = Counts::of(&scans);
    let summary = FitRunSummary {
        model: model.run.clone(),
        model_fingerprint: model.fingerprint.clone(),
        config: effective,
        scans_ok: counts.ok,
        scans_skipped: counts.skipped,
        scans_failed: counts.failed,
        seconds: start.elapsed().as_secs_f64(),
        scans,
    };
    atomic::write_json(&out.join(SUMMARY), &summary)?;
    Ok(summary)
}

/// Fits `todo` (scans of one setting, `cfg`) group by group, each group's results written before the next starts (an
/// interrupted run keeps them), with one log line per group.
fn fit_groups(
    model: &TrainedModel,
    todo: &[FitTarget],
    out: &Path,
    cfg: &FitConfig,
    settings: &str,
    bar: &ProgressBar,
    radius_mm: f64,
) -> Result<Vec<FittedScan>> {
    let mut scans = vec![];
    let groups = todo.len().div_ceil(cfg.scans_per_group.max(1));
    let started = std::time::Instant::now();
    for (g, group) in todo.chunks(cfg.scans_per_group.max(1)).enumerate() {
        let group_start = std::time::Instant::now();
        let outcomes = fit(model, group, cfg, bar)?;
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
                    scans.push(FittedScan::failed(t.name.clone(), source, settings, error));
                    continue;
                }
            };
            scans.push(write_fit(model, t, o, out, cfg, settings, bar, radius_mm)?);
        }
    }
    Ok(scans)
}

/// Writes a fitted scan's codes, landmarks and `fit.json` into its directory under `out`
/// (removing the mesh of its previous codes), refining its network first where `cfg` asks (a
/// refinement that diverges fails the scan, not the run, and leaves an earlier fit's files as
/// they were), and returns its record; `radius_mm`: mm per normalised unit.
#[allow(clippy::too_many_arguments)]
fn write_fit(
    model: &TrainedModel,
    t: &FitTarget,
    o: FitOutcome,
    out: &Path,
    cfg: &FitConfig,
    settings: &str,
    bar: &ProgressBar,
    radius_mm: f64,
) -> Result<FittedScan> {
    let dir = ScanId::dir_of_name(out, &t.name);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    atomic::remove_stale_temporaries(&dir)?;
    // A refinement that fails returns before anything of an earlier fit is touched.
    let (codes, refined, own) = if cfg.refine.enabled() {
        match refine_scan(model, t, &o, &dir, cfg, bar)? {
            Ok(r) => (r.0, Some(r.1), Some(r.2)),
            Err(error) => {
                tracing::warn!(scan = %t.name, "refinement failed: {error}");
                bar.println(format!("failed {}: {error}", t.name));
                return Ok(FittedScan::failed(
                    t.name.clone(),
                    t.source.clone(),
                    settings,
                    error,
                ));
            }
        }
    } else {
        // The network of an earlier refined fit belongs to its codes, not to these.
        let old = dir.join(REFINED_MODEL);
        if old.is_dir() {
            std::fs::remove_dir_all(&old)
                .with_context(|| format!("cannot remove the stale {}", old.display()))?;
        }
        (o.codes, None, None)
    };
    // A mesh of the scan's previous codes no longer belongs to it, nor what says which part
    // of that mesh the scan saw.
    for name in [
        imface_data::mesh_file::MESH,
        super::observed::SUPPORT_FILE,
        super::observed::OBSERVED_MESH,
    ] {
        let stale = dir.join(name);
        if stale.is_file() {
            std::fs::remove_file(&stale)
                .with_context(|| format!("cannot remove the stale {}", stale.display()))?;
        }
    }
    codes.write(&dir.join(CODES_FILE))?;
    // The landmarks through the network the codes belong to (a refined fit's own).
    let landmarks = write_landmarks(&dir, own.as_ref().unwrap_or(model), t, &codes, radius_mm)?;
    if let Some(mm) = landmarks.given_mean_mm {
        tracing::debug!(scan = %t.name, mm, "the fit's landmarks from the given ones");
    }
    let scan = FittedScan {
        name: t.name.clone(),
        status: Status::Ok,
        error: None,
        source: t.source.clone(),
        settings: settings.to_string(),
        skipped: false,
        initial_loss: o.initial_loss,
        loss: o.loss,
        terms: o.terms,
        seconds: o.seconds,
        refined,
        landmarks: Some(landmarks),
    };
    atomic::write_json(&dir.join(FIT_FILE), &scan)?;
    tracing::debug!(scan = %t.name, loss = o.loss, "fitted");
    Ok(scan)
}

/// Refines the network on a fitted scan and writes it to `<dir>/model`: the codes for it (the
/// fitted ones, under the refined weights' fingerprint), the refinement's record and the
/// network as read back, or the reason it failed (its loss diverged). Errors writing the model fail the run.
fn refine_scan(
    model: &TrainedModel,
    t: &FitTarget,
    o: &FitOutcome,
    dir: &Path,
    cfg: &FitConfig,
    bar: &ProgressBar,
) -> Result<std::result::Result<(FaceCodes, RefinedRecord, TrainedModel), String>> {
    let start = Instant::now();
    let (z_exp, z_id) = (&o.codes.z_exp, &o.codes.z_id);
    let start_net = match &o.generated {
        Some(shifts) => shifted(model.net.clone(), shifts),
        None => model.net.clone(),
    };
    let r = if cfg.refine.steps > 0 {
        match refine(model, start_net, t, z_exp, z_id, cfg, bar) {
            Ok(r) => r,
            // An interrupted refinement stops the run; one that diverged fails its scan.
            Err(e) if crate::interrupt::requested() => return Err(e),
            Err(e) => return Ok(Err(e.to_string())),
        }
    } else {
        // A joint fit alone: the network is the one the codes were fitted with.
        Refined {
            net: start_net,
            initial_loss: o.initial_loss,
            loss: o.loss,
            terms: o.terms.clone(),
        }
    };
    let path = dir.join(REFINED_MODEL);
    let precision = cfg.refine.precision;
    match cfg.refine.weights {
        // Only the generated-weight biases differ from the shared model: they alone are
        // written, beside the shared model's path and fingerprint (~0.2 MB, not 9.9).
        RefinedWeights::Generated => imface_run::refined::write_refined_like(
            &model.run,
            &model.base_dir,
            &model.base_fingerprint,
            r.net,
            precision,
            &path,
        )?,
        RefinedWeights::Network => {
            let trained = imface_run::trainable::Trainable {
                net: r.net,
                codes: model.codes.clone(),
            };
            imface_run::export::write_model_like(&model.run, trained, precision, &path)?
        }
    }
    // Read back: the codes carry the fingerprint of the bytes on disk, and a model that does
    // not load is caught here, not by the next reader.
    let refined = TrainedModel::load(&path, &model.device)?;
    let codes = FaceCodes::new(
        &refined,
        &t.name,
        t.neutral,
        z_exp.clone(),
        z_id.clone(),
        Origin::Fit,
    );
    bar.suspend(|| {
        tracing::info!(
            scan = %t.name,
            loss = %format!("{:.3e} -> {:.3e}", r.initial_loss, r.loss),
            seconds = %format!("{:.1}", start.elapsed().as_secs_f64()),
            "network refined"
        )
    });
    let record = RefinedRecord {
        model: path,
        initial_loss: r.initial_loss,
        loss: r.loss,
        terms: r.terms,
        seconds: start.elapsed().as_secs_f64(),
        joint: cfg.refine.joint,
        steps_after_codes: cfg.refine.steps,
    };
    Ok(Ok((codes, record, refined)))
}
