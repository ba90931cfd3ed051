//! Two claims about fitted faces checked against what is true of them, with the shipped model
//! and the binary as a user runs them.
//!
//! Correspondence against the true vertices (issue 40): a face matched with itself gives the
//! identity whatever the warps do, so only two different faces can show whether `imface
//! correspond` is right. ICT synth scans share one topology, so vertex i of one scan is the same
//! point of the face as vertex i of another; held-out scans are fitted, each one's true vertices
//! carried through the template space to the other fitted faces as `imface correspond` carries
//! its mesh's (`infer/examples/correspondence_truth.rs`, included here, is the measurement of
//! `scripts/correspondence-study` and QUALITY.md, "Correspondence against the true vertices"),
//! and the distance to the other scan's true vertex of the same index must stay under a bound
//! drawn from that measurement at the same settings, and well under what the transfer becomes
//! when the warps are ignored (as a correspond whose warps returned their input would give).
//!
//! A scan's fit does not depend on its group (README, "Fitting and inference"): scans fitted
//! together share each step but each has its own loss, so two scans fitted alone and fitted
//! together get the same codes up to the f32 rounding that Adam carries, and far from each
//! other's.
mod common;

#[allow(dead_code)] // the study's example: its measurement is used here, not its `main`
#[path = "../infer/examples/correspondence_truth.rs"]
mod truth;

use common::{imface, json, text};
use std::path::Path;
use truth::{Kind, Stats, pooled};

/// The margin over the figures measured at these settings: fits differ in their f32 rounding
/// from one machine (and thread split) to another, which moves the codes by hundredths
/// (configs/fit.toml, `scans_per_group`).
const MARGIN: f64 = 1.3;

/// `imface fit` settings of both tests: the default fit at 150 steps instead of 225 (which
/// README documents as nearly as close), so the tests run in about a minute.
const STEPS: &str = "steps=150";

// The figures of `scripts/correspondence-study test` (these settings: 901-902 x neutral,
// mouth_stretch, `--set steps=150`, meshed at 128^3), mm; measured: see QUALITY.md.
/// A scan's true vertices carried to its own fitted face and back: the floor.
const MEASURED_FLOOR_MEAN_MM: f64 = f64::NAN;
/// Every ordered pair of two different scans: the transfer's mean.
const MEASURED_MEAN_MM: f64 = f64::NAN;
/// Every ordered pair of two different scans: the transfer's 95th percentile.
const MEASURED_P95_MM: f64 = f64::NAN;
/// The expression pairs (one identity, neutral against mouth_stretch): the transfer's mean over
/// the mean of the warps ignored.
const MEASURED_EXPRESSION_RATIO: f64 = f64::NAN;

/// ICT synth scans of identities `first`.. (`count` of them) x `expressions` into `out`.
fn synth(out: &Path, first: &str, count: &str, expressions: &str) {
    let kit = common::kit();
    let o = imface(&[
        "synth",
        "--ict",
        kit.to_str().unwrap(),
        "--first-identity",
        first,
        "--identities",
        count,
        "--expressions",
        expressions,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
}

/// `imface fit` (the shipped model, its default fit) of `input` into `out` with `sets`.
fn fit(input: &Path, out: &Path, sets: &[&str]) {
    let mut args = vec!["fit", "--input", input.to_str().unwrap()];
    args.extend(["--out", out.to_str().unwrap()]);
    for s in sets {
        args.extend(["--set", s]);
    }
    let o = imface(&args);
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn transferred_vertices_land_near_their_true_counterparts() {
    let tmp = tempfile::tempdir().unwrap();
    let (scans, fitted) = (tmp.path().join("scans"), tmp.path().join("fit"));
    synth(&scans, "901", "2", "neutral,mouth_stretch");
    fit(&scans, &fitted, &[STEPS]);
    let faces = truth::load_all(&scans, &fitted, 128).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(faces.len(), 4, "two identities x two expressions");
    let pairs = truth::all_pairs(&faces);
    let stats = |kind, measure: usize| Stats::of(&pooled(&pairs, kind, None)[measure]);
    let (transfer, warps_ignored, identity_map) = (0, 1, 2);
    eprintln!("{}", truth::tables(&pairs));

    // Each face to itself: its true vertices to the template and back onto its own fitted
    // mesh, the fit's error and the mesh's vertex spacing (cells of 1.6 mm at 128^3).
    let floor = stats(Some(Kind::Itself), transfer);
    assert!(
        floor.n > 1000 && floor.mean < MARGIN * MEASURED_FLOOR_MEAN_MM,
        "a face to itself: {floor:?}, bound {:.2} mm",
        MARGIN * MEASURED_FLOOR_MEAN_MM
    );
    // Every ordered pair of two different faces (other identity, other expression, both).
    let all = stats(None, transfer);
    assert!(
        all.n > 10_000,
        "too few vertices measured ({all:?}): the crop or visibility filter lost them"
    );
    assert!(
        all.mean < MARGIN * MEASURED_MEAN_MM && all.p95 < MARGIN * MEASURED_P95_MM,
        "transfer error {all:?}, bounds: mean {:.2} mm, p95 {:.2} mm",
        MARGIN * MEASURED_MEAN_MM,
        MARGIN * MEASURED_P95_MM
    );
    // Between two expressions of one face the warps must do the work: the point of B's fitted
    // face nearest in space to A's vertex (what the transfer is when the warps return their
    // input) and A's vertex itself both land further from the truth. The ratio's bound is the
    // measured one with the margin, under 1 (a transfer that ignored the warps measures 1).
    let moved = stats(Some(Kind::Expression), transfer);
    let ignored = stats(Some(Kind::Expression), warps_ignored);
    let unmoved = stats(Some(Kind::Expression), identity_map);
    let ratio_bound = (MARGIN * MEASURED_EXPRESSION_RATIO).min(0.9);
    assert!(
        moved.mean < ratio_bound * ignored.mean && moved.mean < unmoved.mean,
        "expression pairs: transfer {moved:?} against the warps ignored {ignored:?} (bound \
         {ratio_bound:.2} of it) and the identity map {unmoved:?}"
    );
}

/// z_id then z_exp of a codes file.
fn codes(path: &Path) -> Vec<f64> {
    let c = json(path);
    let v = |k: &str| -> Vec<f64> {
        c[k].as_array()
            .unwrap_or_else(|| panic!("{}: no {k}", path.display()))
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    [v("z_id"), v("z_exp")].concat()
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// How far the codes of one scan fitted alone and in a group of two may lie apart, over the
/// norm of its codes: the margin over the largest of the two scans measured at these settings
/// (`scripts/correspondence-study group`; measured: see QUALITY.md).
const MEASURED_GROUP_DIFFERENCE: f64 = f64::NAN;
/// The two scans' codes (901/smile and 902/smile, each fitted alone) lie apart by this over the
/// norm of 901's (measured: see QUALITY.md); the check below asks for a tenth of it.
const MEASURED_SEPARATION: f64 = f64::NAN;

#[test]
fn a_scans_codes_do_not_depend_on_its_group() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s);
    synth(&p("scans"), "901", "2", "smile");
    let steps = STEPS;
    fit(&p("scans"), &p("together"), &[steps, "scans_per_group=2"]);
    let names = ["901/smile", "902/smile"];
    let mut alone = vec![];
    for name in names {
        // Each scan alone, from the preprocessed scan the group's run left (the same samples).
        let out = p(&format!("alone-{}", &name[..3]));
        fit(
            &p("together/preprocessed").join(name),
            &out,
            &[steps, "scans_per_group=1"],
        );
        alone.push(codes(&out.join(name).join("codes.json")));
    }
    let together: Vec<Vec<f64>> = names
        .iter()
        .map(|n| codes(&p("together").join(n).join("codes.json")))
        .collect();
    let norm = |a: &[f64]| distance(a, &vec![0.0; a.len()]);
    let bound = MARGIN * MEASURED_GROUP_DIFFERENCE;
    for ((name, a), t) in names.iter().zip(&alone).zip(&together) {
        let d = distance(a, t) / norm(a);
        eprintln!("{name}: alone against together {d:.3e} of its codes' norm (bound {bound:.3e})");
        assert!(
            d < bound,
            "{name}: its codes fitted alone and in a group of two differ by {d:.3e} of their \
             norm, more than f32 rounding carries (bound {bound:.3e})"
        );
    }
    // Not vacuous: another scan's codes lie much further away than the rounding moves them.
    let apart = distance(&alone[0], &alone[1]) / norm(&alone[0]);
    eprintln!("901/smile against 902/smile: {apart:.3e} of 901's codes' norm");
    assert!(
        apart > MEASURED_SEPARATION / 10.0 && apart > 10.0 * bound,
        "901/smile and 902/smile: codes {apart:.3e} apart, too close to tell the group's \
         rounding from another scan (bound {bound:.3e})"
    );
}
