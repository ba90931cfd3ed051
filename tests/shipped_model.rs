//! The shipped model (`models/ict-v5`): it loads, its fingerprint is the one its model card
//! and its example codes carry, and it fits a held-out ICT synth scan, given raw as a user
//! would give it and without `--model`, under the bound its model card documents (and, with
//! the network refined on the scan, under the card's refined bound); and it fits one of its
//! own training scans anew about as closely as that scan's training codes mesh.
mod common;

use common::{imface, json, text};
use imface_infer::codes::{FaceCodes, codes_files};
use imface_infer::shipped;
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use std::path::{Path, PathBuf};

fn model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(shipped::DEFAULT_MODEL)
}

fn card() -> serde_json::Value {
    json(&model_dir().join("model.json"))
}

#[test]
fn loads_and_its_fingerprint_matches_its_card_and_codes() {
    let dir = model_dir();
    let model = TrainedModel::load(&dir, &device(BackendKind::Flex, Precision::F32).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e:#}", dir.display()));
    let card = card();
    assert_eq!(card["name"], shipped::DEFAULT_MODEL);
    assert_eq!(
        card["fingerprint"].as_str(),
        Some(model.fingerprint.as_str())
    );
    assert_eq!(
        card["training"]["identities"].as_u64(),
        Some(model.names.identities.len() as u64)
    );
    assert_eq!(
        card["training"]["scans"].as_u64(),
        Some(model.names.scans.len() as u64)
    );
    // Small enough to keep in the repository (issue 13: under ~25 MB; `imface export
    // --precision f16` halves a model that is not).
    let bytes = std::fs::metadata(dir.join("model.bpk")).unwrap().len();
    assert!(bytes < 25_000_000, "model.bpk is {bytes} bytes");
    // Every example codes file is read against the weights: one of another model is refused.
    let files = codes_files(&dir.join("examples")).unwrap();
    assert!(!files.is_empty(), "no example codes in {}", dir.display());
    for f in &files {
        let codes = FaceCodes::read(f, &model).unwrap_or_else(|e| panic!("{e:#}"));
        assert_eq!(codes.z_exp.len(), model.code_dim());
    }
    // Without --model the default resolves to this directory (from the source tree).
    let resolved = shipped::resolve(None).unwrap();
    assert_eq!(
        std::fs::canonicalize(resolved).unwrap(),
        std::fs::canonicalize(&dir).unwrap()
    );
    // Fitting raw scans prepares them as the training scans were.
    let pre = dir.join(imface_run::files::PREPROCESS);
    imface_data::preprocess::config::PreprocessConfig::load(&pre).unwrap_or_else(|e| panic!("{e}"));
}

/// ICT synth scan `identity`/`expression`, given raw to `imface fit` without `--model` (the
/// default fit, meshed at 128^3) in `tmp`; returns the fit's mean Chamfer distance against its
/// own preprocessed ground truth (`fit/preprocessed`).
fn fit_raw_scan(tmp: &Path, identity: u64, expression: &str, extra: &[&str]) -> f64 {
    let p = |s: &str| tmp.join(s).to_string_lossy().into_owned();
    synth_one(&tmp.join("scans"), identity, expression);
    let (scans, fit) = (p("scans"), p("fit"));
    let mut args = vec!["fit", "--input", &scans, "--out", &fit, "--mesh", "128"];
    args.extend_from_slice(extra);
    let o = imface(&args);
    assert!(o.status.success(), "{}", text(&o));
    // A raw scan's fit leaves its preprocessed ground truth under fit/preprocessed.
    mean_chamfer(tmp, "fit", "eval")
}

/// ICT synth scan `identity`/`expression`, raw, into `out`.
fn synth_one(out: &Path, identity: u64, expression: &str) {
    let kit = common::kit();
    let o = imface(&[
        "synth",
        "--ict",
        kit.to_str().unwrap(),
        "--identities",
        "1",
        "--first-identity",
        &identity.to_string(),
        "--expressions",
        expression,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
}

/// `imface eval` of the meshes under `tmp/pred` against `tmp/fit/preprocessed`, into
/// `tmp/out`: the mean Chamfer distance.
fn mean_chamfer(tmp: &Path, pred: &str, out: &str) -> f64 {
    let p = |s: &str| tmp.join(s).to_string_lossy().into_owned();
    let o = imface(&[
        "eval",
        "--pred",
        &p(pred),
        "--gt",
        &p("fit/preprocessed"),
        "--out",
        &p(out),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    json(&tmp.join(out).join("metrics.json"))["mean"]["chamfer_mm"]
        .as_f64()
        .expect("a mean Chamfer")
}

/// A held-out scan fitted by its codes alone (`--codes-only`, the paper's fit) without being
/// told the model lands under the card's codes-only bound.
#[test]
fn fits_a_held_out_raw_scan_by_its_codes_without_being_told_the_model() {
    let card = card();
    let bound = card["test"]["chamfer_bound_mm"].as_f64().expect("a bound");
    let identity = card["test"]["identity"]
        .as_u64()
        .expect("an identity number");
    let expression = card["test"]["expression"].as_str().expect("an expression");
    let tmp = tempfile::tempdir().unwrap();
    let chamfer = fit_raw_scan(tmp.path(), identity, expression, &["--codes-only"]);
    let own_network = tmp
        .path()
        .join(format!("fit/{identity:03}/{expression}/model"));
    assert!(!own_network.exists(), "--codes-only wrote a network");
    eprintln!("held-out {identity:03}/{expression}: Chamfer {chamfer:.3} mm (bound {bound})");
    assert!(
        chamfer <= bound,
        "held-out {identity:03}/{expression}: Chamfer {chamfer:.3} mm, the model card's bound is {bound} mm"
    );
}

/// The same held-out scan with the network refined on it (the card's `refine` arguments of
/// `imface fit`: `--refine`, the generated weights fitted with its codes) lands under the card's
/// refined bound, well under the codes-only one.
#[test]
fn a_refined_fit_of_the_held_out_scan_lands_under_its_own_bound() {
    let card = card();
    let test = &card["test"];
    let bound = test["refined_chamfer_bound_mm"].as_f64().expect("a bound");
    let refine: Vec<&str> = test["refine"]
        .as_str()
        .expect("the refinement's arguments")
        .split_whitespace()
        .collect();
    let identity = test["identity"].as_u64().expect("an identity number");
    let expression = test["expression"].as_str().expect("an expression");
    let tmp = tempfile::tempdir().unwrap();
    let chamfer = fit_raw_scan(tmp.path(), identity, expression, &refine);
    eprintln!(
        "held-out {identity:03}/{expression} refined: Chamfer {chamfer:.3} mm (bound {bound})"
    );
    assert!(
        chamfer <= bound,
        "held-out {identity:03}/{expression} refined ({}): Chamfer {chamfer:.3} mm, the model card's bound is {bound} mm",
        refine.join(" ")
    );
}

/// A scan the model was trained on, fitted anew by its codes alone (`--codes-only`), comes back
/// about as close as its own training codes do; fitted as `imface fit` does by default (the
/// scan's generated weights refined with its codes), closer. A codes' fit started from noise
/// around zero at a high lr carried the codes far beyond every training code and fitted this
/// scan (001/jaw_left) markedly worse than its training codes; started at the nearest training
/// face it fits as well as they do (QUALITY.md, "The codes' scale").
#[test]
fn fits_its_own_training_scan_as_well_as_its_training_codes() {
    let (identity, expression) = (1, "jaw_left");
    let by_codes = fit_raw_scan(
        tempfile::tempdir().unwrap().path(),
        identity,
        expression,
        &["--codes-only"],
    );
    let tmp = tempfile::tempdir().unwrap();
    let fitted = fit_raw_scan(tmp.path(), identity, expression, &[]);
    let name = format!("{identity:03}/{expression}");
    let own_network = tmp.path().join("fit").join(&name).join("model");
    assert!(
        own_network.join("refined.json").is_file(),
        "the default fit did not refine {name}"
    );
    let mesh = tmp.path().join("codes_mesh").join(&name).join("mesh.obj");
    std::fs::create_dir_all(mesh.parent().unwrap()).unwrap();
    let o = imface(&[
        "mesh",
        "--codes",
        &name,
        "--out",
        mesh.to_str().unwrap(),
        "--resolution",
        "128",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let trained = mean_chamfer(tmp.path(), "codes_mesh", "codes_eval");
    eprintln!(
        "{name}: fitted anew {fitted:.3} mm ({by_codes:.3} by the codes alone), from its training codes {trained:.3} mm"
    );
    assert!(
        by_codes <= 1.1 * trained,
        "{name} fitted anew by its codes: Chamfer {by_codes:.3} mm, its training codes {trained:.3} mm"
    );
    assert!(
        fitted <= trained,
        "{name} fitted anew (refined): Chamfer {fitted:.3} mm, its training codes {trained:.3} mm"
    );
}

/// A scan refined against a copy of the shipped model stores only its generated weights beside
/// the copy's path; with the copy gone (a clone that moved), it loads against the shipped model
/// of the same name wherever that is found, whose fingerprint is the copy's.
#[test]
fn a_refined_fit_finds_its_shipped_base_after_the_base_moved() {
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join(shipped::DEFAULT_MODEL);
    common::copy_files(&model_dir(), &copy);
    // A held-out scan, raw.
    let p = |s: &str| tmp.path().join(s).to_string_lossy().into_owned();
    synth_one(&tmp.path().join("raw"), 905, "smile");
    let copy_str = copy.to_string_lossy().into_owned();
    let o = imface(&[
        "fit",
        "--model",
        &copy_str,
        "--input",
        &p("raw"),
        "--out",
        &p("fit"),
        "--steps",
        "2",
        "--set",
        "points_per_scan=64",
        "--refine",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let codes = tmp.path().join("fit/905/smile/codes.json");
    let refined_dir = codes.parent().unwrap().join("model");
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    let before = TrainedModel::load(&refined_dir, &dev).unwrap();
    std::fs::remove_dir_all(&copy).unwrap();
    let after = TrainedModel::load(&refined_dir, &dev).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(before.fingerprint, after.fingerprint);
    FaceCodes::read(&codes, &after).unwrap();
    // Exported, it finds it too.
    let o = imface(&[
        "export",
        "--model",
        refined_dir.to_str().unwrap(),
        "--out",
        &p("exported"),
    ]);
    assert!(o.status.success(), "{}", text(&o));
}
