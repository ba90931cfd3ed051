//! `imface robustness`: the foreign-scans suite. Held-out ICT identities are synthesised, then
//! made foreign in each way of [`Variant::suite`] (narrower crops down to a mask of eyes, nose,
//! mouth and cheeks, holes, noise, decimated and re-triangulated meshes, another vertex order,
//! another pose: `imface_data::foreign`), preprocessed as a user's scans are, fitted by the
//! default fit and by the codes alone, meshed, and measured:
//!
//! - the authors' protocol and the robust alignment, over all samples and within the scan
//!   (`imface_eval`), each variant against its own preprocessed scan;
//! - the completion: the true face (the unmodified scan, preprocessed at the standard crop)
//!   where the variant has no data, its mean distance to the fitted surface;
//! - the shell: the share of the fitted surface more than [`SHELL_MM`] from both the scan
//!   and the codes-only fit's surface, and the farthest such point.
//!
//! The table (`robustness.md`, `robustness.json`) gives each variant's means and, for the
//! robust figure within the scan, its change from the same scans' full-crop figure.
mod measure;
mod report;

use anyhow::{Context, Result};
use imface_data::expressions::ExpressionTable;
use imface_data::foreign::{Variant, make_foreign};
use imface_data::ict::IctKit;
use imface_data::io::{atomic, read_mesh, write_mesh};
use imface_data::landmarks::Landmarks;
use imface_data::mesh_file;
use imface_data::preprocess::config::PreprocessConfig;
use imface_data::preprocess::run::{RunOptions, run as preprocess};
use imface_data::sources::discover;
use imface_data::sources::ict_synth::{SynthOptions, synthesize};
use imface_eval::pairing::pair_up;
use imface_eval::protocol::{EvalOptions, evaluate};
use imface_eval::report::{EvalReport, write_report};
use imface_geometry::meshing::MeshOptions;
use imface_infer::face_mesh::mesh_missing;
use imface_infer::fit::run::{FitRunOptions, fit_run, training_preprocess_config};
use imface_infer::fit::{FitConfig, targets::InputKind};
use imface_infer::trained::TrainedModel;
use std::path::{Path, PathBuf};

pub use measure::{SHELL_MM, ScanExtras};
pub use report::{VariantRow, markdown};

/// What the suite runs on.
#[derive(Debug, Clone)]
pub struct RobustnessOptions {
    /// The ICT-FaceKit directory.
    pub ict: PathBuf,
    /// Where everything goes.
    pub out: PathBuf,
    /// Identities synthesised (never trained on: numbered from `first_identity`).
    pub identities: usize,
    /// Number of the first identity.
    pub first_identity: usize,
    /// Expressions, as `imface synth --expressions` takes them.
    pub expressions: String,
    /// Synthesis and variant seed.
    pub seed: u64,
    /// Variants to run (default: [`Variant::suite`]).
    pub variants: Vec<Variant>,
    /// Marching-cubes resolution of the fits' meshes.
    pub resolution: u32,
    /// Points per mesh for the evaluation.
    pub eval_points: usize,
    /// `key=value` overrides of the fit config, for both fits (before the codes-only switches).
    pub fit_set: Vec<String>,
}

/// The two fits each variant gets: the codes alone first (the default fit's shell is measured
/// against its surface), then the default (refined) fit.
pub const FITS: [(&str, bool); 2] = [("codes", true), ("default", false)];

/// Runs the suite; returns one row per variant (also written to `<out>/robustness.md` and
/// `robustness.json`).
pub fn run(model: &TrainedModel, o: &RobustnessOptions) -> Result<Vec<VariantRow>> {
    let kit = IctKit::load(&o.ict)?;
    let scans = o.out.join("scans");
    let manifest = synthesize(
        &kit,
        &SynthOptions {
            identities: o.identities,
            first_identity: o.first_identity,
            seed: o.seed,
            expressions: o.expressions.clone(),
            table: ExpressionTable::default_table(),
        },
        &scans,
    )?;
    let pre = training_preprocess_config(model);
    let mut rows = vec![];
    let truth = o.out.join("preprocessed").join(Variant::Full.name());
    for variant in &o.variants {
        let name = variant.name();
        let raw = o.out.join("foreign").join(&name);
        // Foreign scans come as meshes with sidecar landmarks (the generic layout), named by
        // a manifest: no shared topology to give landmarks by vertex index.
        let mut rows_csv = String::from("mesh,identity,expression,landmarks\n");
        for s in &manifest.scans {
            let stem = format!("{}-{}", s.identity, s.expression);
            write_variant(
                &scans.join(&s.file),
                &raw.join(format!("{stem}.obj")),
                variant,
                o.seed,
            )?;
            rows_csv += &format!(
                "{stem}.obj,{},{},{stem}.landmarks.txt\n",
                s.identity, s.expression
            );
        }
        atomic::write_bytes(
            &raw.join(imface_data::sources::generic::MANIFEST),
            rows_csv.as_bytes(),
        )?;
        let gt = o.out.join("preprocessed").join(&name);
        let summary = preprocess(&discover(&raw)?, &gt, &pre, &RunOptions::default())?;
        tracing::info!(variant = %name, ok = summary.scans_ok, failed = summary.scans_failed, "preprocessed");
        let mut reports: Vec<(EvalReport, Vec<ScanExtras>)> = vec![];
        let codes_dir = o.out.join("fits").join(&name).join("codes");
        for (fit_name, codes_only) in FITS {
            let fitted = o.out.join("fits").join(&name).join(fit_name);
            fit_one(model, &gt, &fitted, codes_only, o.resolution, &o.fit_set)?;
            // A scan that could not be fitted is left out (and named), the others measured.
            let pairs = pair_up(&fitted, &gt, true)?;
            let report = evaluate(
                &pairs,
                &EvalOptions {
                    points: o.eval_points,
                    ..EvalOptions::default()
                },
            );
            write_report(&fitted, &report)?;
            let extras = measure::extras(&pairs, &truth, &codes_dir, &pre, o.eval_points)?;
            reports.push((report, extras));
        }
        rows.push(VariantRow::of(variant, &reports));
        println!("{}", report::line(rows.last().expect("just pushed")));
    }
    report::with_full_crop_changes(&mut rows);
    atomic::write_bytes(&o.out.join("robustness.md"), markdown(&rows).as_bytes())?;
    atomic::write_json(&o.out.join("robustness.json"), &rows)?;
    Ok(rows)
}

/// The foreign copy `dst` of the synth scan `src`, with its landmarks beside it; left alone
/// when it is there already.
fn write_variant(src: &Path, dst: &Path, v: &Variant, seed: u64) -> Result<()> {
    // Seeded by the scan's name, not where the suite writes it.
    let file = dst
        .file_stem()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned();
    let landmarks_of = |p: &Path| p.with_extension("landmarks.txt");
    if dst.is_file() && landmarks_of(dst).is_file() {
        return Ok(());
    }
    let mesh = read_mesh(src)?;
    let landmarks = Landmarks::read_coordinates(&landmarks_of(src))?;
    let scan_seed =
        imface_data::seed::mix(seed, imface_data::fingerprint::fnv1a(file.as_bytes()), 0);
    let (foreign, landmarks) = make_foreign(&mesh, &landmarks, v, scan_seed, src)?;
    landmarks.write(&landmarks_of(dst))?;
    write_mesh(dst, &foreign)?;
    Ok(())
}

/// Fits the preprocessed scans `gt` into `fitted` (the default fit, or the codes alone) and
/// meshes them; scans a previous run finished are kept.
fn fit_one(
    model: &TrainedModel,
    gt: &Path,
    fitted: &Path,
    codes_only: bool,
    resolution: u32,
    fit_set: &[String],
) -> Result<()> {
    let mut overrides: Vec<imface_data::config_file::Override> =
        fit_set.iter().map(|s| s.as_str().into()).collect();
    if codes_only {
        overrides.push(imface_data::config_file::Override::flag(
            "the codes-only fit",
            "refine.joint=false",
        ));
        overrides.push(imface_data::config_file::Override::flag(
            "the codes-only fit",
            "refine.steps=0",
        ));
    }
    let cfg = FitConfig::embedded(&overrides)?;
    let s = fit_run(
        model,
        gt,
        fitted,
        &cfg,
        &FitRunOptions {
            kind: InputKind::Preprocessed,
            progress: true,
            ..Default::default()
        },
    )?;
    if s.scans_failed > 0 {
        tracing::warn!(
            failed = s.scans_failed,
            "some scans of {} could not be fitted",
            gt.display()
        );
    }
    let opts = MeshOptions {
        resolution,
        ..MeshOptions::default()
    };
    mesh_missing(model, &imface_infer::codes::codes_files(fitted)?, &opts)?;
    Ok(())
}

/// The preprocessed mesh of scan `id` under `root`.
fn scan_mesh(root: &Path, id: &str) -> Result<imface_geometry::TriMesh> {
    let path = imface_data::scan_id::ScanId::dir_of_name(root, id).join(mesh_file::MESH);
    read_mesh(&path).with_context(|| format!("the scan {id}"))
}

/// Millimetres per normalised unit under the preprocessing settings `pre`.
fn mm_per_unit(pre: &PreprocessConfig) -> f64 {
    pre.crop.radius_mm
}
