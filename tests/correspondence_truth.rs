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
//! A scan's fit does not depend on its group (docs/fitting.md): scans fitted
//! together share each step but each has its own loss, so a scan fitted in a group gets the
//! codes it gets alone where the step is split into the same parts, and otherwise differs only
//! by the f32 rounding that Adam carries, far less than from another scan's fit.
mod common;

#[allow(dead_code)] // the study's example: its measurement is used here, not its `main`
#[path = "../infer/examples/correspondence_truth.rs"]
mod truth;

use common::{imface, text};
use std::path::Path;
use truth::{Kind, Stats, pooled};

/// The margin over the figures measured at these settings. With the fit's threads pinned
/// (`fit`), another machine still rounds f32 otherwise (its SIMD width), and Adam carries that
/// rounding into the codes as it carries a different thread split's (the group test).
const MARGIN: f64 = 1.3;

/// `imface fit` settings of both tests: the default fit at 150 steps instead of 225 (which
/// docs/shipped-model.md documents as nearly as close), so the tests run in about a minute.
const STEPS: &str = "steps=150";

// The figures of `scripts/correspondence-study test` (these settings: 901-902 x neutral,
// mouth_stretch, `--set steps=150` on two threads, meshed at 128^3), mm; measured: see
// QUALITY.md.
/// A scan's true vertices carried to its own fitted face and back: the floor.
const MEASURED_FLOOR_MEAN_MM: f64 = 0.89;
/// Every ordered pair of two different scans: the transfer's mean.
const MEASURED_MEAN_MM: f64 = 4.39;
/// Every ordered pair of two different scans: the transfer's 95th percentile.
const MEASURED_P95_MM: f64 = 12.45;
/// The expression pairs (one identity, neutral against mouth_stretch): the transfer's mean over
/// the mean of the warps ignored.
const MEASURED_EXPRESSION_RATIO: f64 = 0.52;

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

/// `imface fit` (the shipped model, its default fit) of `input` into `out` with `sets`, on
/// `threads` threads (RAYON_NUM_THREADS). The fit splits each step into parts by threads, and
/// the split's f32 rounding, carried by Adam, moves the codes (the group test below); pinning
/// the threads makes every machine split alike, as the measurements behind the bounds did.
fn fit(threads: &str, input: &Path, out: &Path, sets: &[&str]) {
    let mut args = vec!["fit", "--input", input.to_str().unwrap()];
    args.extend(["--out", out.to_str().unwrap()]);
    for s in sets {
        args.extend(["--set", s]);
    }
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_imface"))
        .args(&args)
        .env_remove("IMFACE_ICT")
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .expect("the imface binary runs");
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn transferred_vertices_land_near_their_true_counterparts() {
    let tmp = tempfile::tempdir().unwrap();
    let (scans, fitted) = (tmp.path().join("scans"), tmp.path().join("fit"));
    synth(&scans, "901", "2", "neutral,mouth_stretch");
    fit("2", &scans, &fitted, &[STEPS]);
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

// The figures of `scripts/correspondence-study group` (these settings: 901/smile and 902/smile,
// `--set steps=150`), the larger of the two scans'; measured: see QUALITY.md.
/// A scan fitted alone on two threads (its points split in two) against fitted in a group of
/// two on two threads (one part each): its codes' distance over their norm. The two splits
/// round differently, and Adam's normalised steps carry that into codes that differ by a large
/// share of their norm while the surface barely moves: the fit's loss is nearly flat along
/// those directions of the codes (the generated weights fitted with them make up the rest).
const MEASURED_SPLIT_CODES: f64 = 0.72;
/// The same two fits: the mean |SDF difference| at the scan's surface samples, mm.
const MEASURED_SPLIT_SDF_MM: f64 = 0.10;

/// Scans fitted together share each step but not their losses, so a scan's fit is its own:
/// 901/smile fitted in a group of two on two threads, where each scan is one part of the step
/// on its own thread, must come out exactly as 901/smile fitted alone on one thread, where it
/// is again one part (the same arithmetic: whatever of 902/smile reached it would show as a
/// difference). Alone on two threads, its points split in two, the rounding differs and Adam
/// carries it into the codes; the surface must stay within what that rounding moves it, far
/// nearer than 902/smile's fit.
#[test]
fn a_scans_fit_does_not_depend_on_its_group() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s);
    synth(&p("scans"), "901", "2", "smile");
    let (alone, group) = (["scans_per_group=1", STEPS], ["scans_per_group=2", STEPS]);
    fit("2", &p("scans"), &p("together"), &group);
    let (name, other) = ("901/smile", "902/smile");
    // Alone from the preprocessed scan the group's run left: the same samples.
    let scan = p("together/preprocessed").join(name);
    fit("1", &scan, &p("alone-1"), &alone);
    fit("2", &scan, &p("alone-2"), &alone);

    let shared = truth::shared_model().unwrap();
    let points = truth::surface_points(&scan, truth::COMPARE_POINTS).unwrap();
    let compare = |a: &Path, b: &Path| {
        let d = truth::compare_fits(&a.join(name), &b.join(name), &points, &shared).unwrap();
        eprintln!("{} against {}: {d:?}", a.display(), b.display());
        d
    };
    let same_split = compare(&p("alone-1"), &p("together"));
    assert!(
        same_split.codes == 0.0 && same_split.sdf_max_mm == 0.0,
        "{name} alone and in a group of two, split alike, differ: {same_split:?}"
    );
    let split = compare(&p("alone-2"), &p("together"));
    let (codes_bound, sdf_bound) = (
        MARGIN * MEASURED_SPLIT_CODES,
        MARGIN * MEASURED_SPLIT_SDF_MM,
    );
    assert!(
        split.codes < codes_bound && split.sdf_mean_mm < sdf_bound,
        "{name} alone (split in two) and in a group of two: {split:?}; bounds: codes {codes_bound:.3} \
         of their norm, SDF {sdf_bound:.3} mm"
    );
    // Not vacuous: another scan's fit lies much further off than the rounding moves this one.
    let d = truth::compare_fits(
        &p("together").join(other),
        &p("together").join(name),
        &points,
        &shared,
    )
    .unwrap();
    eprintln!("{other} against {name} at {name}'s samples: {d:?}");
    assert!(
        d.codes > codes_bound && d.sdf_mean_mm > 10.0 * sdf_bound,
        "{other}'s fit is too near {name}'s ({d:?}) to tell a group's rounding from another scan"
    );
}
