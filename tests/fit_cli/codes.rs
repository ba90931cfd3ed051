//! Fitting the codes alone: what a fit returns (the mean of its last steps' codes with
//! `average_tail`), where it starts (`init = "nearest"`), and that a training scan's fit lands
//! on its training reconstruction, is found done by a rerun and meshes close to it.

use crate::common::{imface, json, text};
use crate::{fit_with, fixture, model, path};
use imface_data::io::npy::read_npy;
use imface_infer::codes::FaceCodes;
use imface_infer::fit::nearest::Candidates;
use imface_infer::trained::TrainedModel;
use imface_model::parallel::sdf_many;
use std::path::Path;

/// Mean |f_a - f_b| over a scan's free and surface samples.
fn sdf_gap(model: &TrainedModel, a: &FaceCodes, b: &FaceCodes, scan: &Path) -> f64 {
    let mut points: Vec<[f32; 3]> = vec![];
    for (file, step) in [("free.npy", 7), ("surface.npy", 97)] {
        let arr = read_npy(&scan.join(file)).unwrap();
        points.extend((0..arr.rows).step_by(step).map(|r| {
            let row = arr.row(r);
            [row[0], row[1], row[2]]
        }));
    }
    let eval = |c: &FaceCodes| {
        sdf_many(
            &model.net,
            &model.condition(&[c]),
            &points,
            8192,
            &model.device,
        )
    };
    let (fa, fb) = (eval(a), eval(b));
    fa.iter()
        .zip(&fb)
        .map(|(x, y)| (x - y).abs() as f64)
        .sum::<f64>()
        / fa.len() as f64
}

/// The training objective's embedding prior (configs/fit.toml weakens it for held-out faces):
/// with the same objective as training, a training scan's fit should land on its training codes.
const TRAINING_PRIOR: [&str; 2] = ["--set", "weights.embedding=1e6"];

/// `average_tail`: a fit returns the mean of its last steps' codes. With a constant lr, a fit of
/// 8 steps runs the 7 steps of a fit of 7 first (the points of a step are seeded by its
/// number), so the mean of its last two codes is the mean of the two fits' results.
#[test]
fn an_averaged_fit_returns_the_mean_of_its_last_codes() {
    let scan = fixture().join("samples/002/smile");
    let m = model();
    let codes = |out: &str, steps: &str, extra: &[&str]| {
        let mut args = vec!["--set", "final_lr_fraction=1"];
        args.extend_from_slice(extra);
        let o = fit_with(scan.to_str().unwrap(), &path(out), steps, &args);
        assert!(o.status.success(), "{}", text(&o));
        FaceCodes::read(&fixture().join(out).join("002/smile/codes.json"), &m).unwrap()
    };
    let (seven, eight) = (codes("avg_7", "7", &[]), codes("avg_8", "8", &[]));
    let averaged = codes("avg_8_tail", "8", &["--set", "average_tail=0.25"]);
    let mut moved = 0f32;
    for (a, b, mean) in [
        (&seven.z_exp, &eight.z_exp, &averaged.z_exp),
        (&seven.z_id, &eight.z_id, &averaged.z_id),
    ] {
        for ((x, y), z) in a.iter().zip(b).zip(mean) {
            assert!((z - (x + y) / 2.0).abs() <= 1e-6, "{z} vs ({x} + {y}) / 2");
            moved = moved.max((x - y).abs());
        }
    }
    // The last step moved the codes, so the mean is neither fit's result.
    assert!(moved > 1e-4, "the 8th step moved no code ({moved})");
    let s = json(&fixture().join("avg_8_tail/summary.json"));
    assert!(s["scans"][0]["loss"].as_f64().unwrap().is_finite());
}

/// `init = "nearest"`: the start is the training face with the least mean |f| over the scan's
/// surface points, first among the identities at rest, then among the winner's scans; checked
/// against `sdf_many`, the meshing path, one face at a time.
#[test]
fn the_nearest_start_is_the_training_face_closest_to_the_surface() {
    let m = model();
    let surface = read_npy(&fixture().join("samples/002/mouth_stretch/surface.npy")).unwrap();
    let points: Vec<[f32; 3]> = (0..surface.rows)
        .step_by(surface.rows / 300)
        .map(|r| {
            let row = surface.row(r);
            [row[0], row[1], row[2]]
        })
        .collect();
    let got = Candidates::of(&m)
        .unwrap()
        .nearest_to(&m, &points, false)
        .unwrap();
    let score = |c: &FaceCodes| {
        let c = FaceCodes {
            neutral: false,
            ..c.clone()
        };
        let f = sdf_many(&m.net, &m.condition(&[&c]), &points, 8192, &m.device);
        f.iter().map(|v| v.abs() as f64).sum::<f64>() / f.len() as f64
    };
    let all = m.all_training_codes().unwrap();
    let of = |id: &str| -> Vec<&FaceCodes> {
        all.iter()
            .filter(|c| c.name.starts_with(&format!("{id}/")))
            .collect()
    };
    let rest = |id: &str| *of(id).iter().find(|c| c.neutral).unwrap_or(&of(id)[0]);
    let identity = got.name.split('/').next().unwrap();
    let best_rest = ["001", "002"]
        .map(|id| score(rest(id)))
        .into_iter()
        .fold(f64::INFINITY, f64::min);
    assert!(
        score(rest(identity)) <= best_rest * (1.0 + 1e-5),
        "{identity} at rest scores {} against the best {best_rest}",
        score(rest(identity))
    );
    let best_scan = of(identity)
        .into_iter()
        .map(&score)
        .fold(f64::INFINITY, f64::min);
    assert!(
        score(&got) <= best_scan * (1.0 + 1e-5),
        "{} scores {} against {identity}'s best {best_scan}",
        got.name,
        score(&got)
    );
    let training = m.training_codes(&got.name).unwrap();
    assert_eq!((&got.z_exp, &got.z_id), (&training.z_exp, &training.z_id));
    // Scored one candidate a pass (both rounds split into batches, as a FaceScape-sized
    // model's 847 identities are) and two (the winner's three scans split), the choice is the
    // same face.
    for batch in [1, 2] {
        let split = Candidates::of(&m)
            .unwrap()
            .in_batches_of(batch)
            .nearest_to(&m, &points, false)
            .unwrap();
        assert_eq!(split.name, got.name, "scored {batch} a pass");
    }

    // Through `imface fit`: one Adam step at lr 1e-3 moves no entry further than ~1e-3 from
    // where the fit started, so the result lies that close to a training face's codes (a
    // start drawn around zero would not: the codes' noise alone is 1e-2).
    let scan = fixture().join("samples/002/mouth_stretch");
    let o = fit_with(
        scan.to_str().unwrap(),
        &path("fit_nearest"),
        "1",
        &["--lr", "0.001", "--set", "init=nearest"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let fitted = FaceCodes::read(
        &fixture().join("fit_nearest/002/mouth_stretch/codes.json"),
        &m,
    )
    .unwrap();
    let gap = |c: &FaceCodes| {
        c.z_exp
            .iter()
            .zip(&fitted.z_exp)
            .chain(c.z_id.iter().zip(&fitted.z_id))
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max)
    };
    let nearest = all.iter().map(gap).fold(f32::INFINITY, f32::min);
    assert!(nearest <= 1.01e-3, "{nearest}");
}

#[test]
fn fitting_a_training_scan_recovers_its_reconstruction() {
    let scan = fixture().join("samples/001/smile");
    let o = fit_with(
        scan.to_str().unwrap(),
        &path("fit_long"),
        "300",
        &TRAINING_PRIOR,
    );
    assert!(o.status.success(), "{}", text(&o));
    // Not a terminal: one log line per fitting group instead of the bar.
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(
        log.lines().any(|l| l.contains("fitting group done")
            && l.contains("group=1 of=1")
            && l.contains("left=0s")),
        "no group line in {log}"
    );
    let o = fit_with(
        scan.to_str().unwrap(),
        &path("fit_start"),
        "1",
        &TRAINING_PRIOR,
    );
    assert!(o.status.success(), "{}", text(&o));
    let m = model();
    let trained = m.training_codes("001/smile").unwrap();
    let fitted = FaceCodes::read(&fixture().join("fit_long/001/smile/codes.json"), &m).unwrap();
    let gap_fit = sdf_gap(&m, &fitted, &trained, &scan);
    // The fitted field is nearer this scan's training reconstruction than any other training
    // face is. Not "nearer than where the fit started": the fixture's short training leaves
    // every code near the initial one, so the start is sometimes already close. The margin
    // is chaotic in the kernels' rounding (40 epochs of training, then 300 Adam steps): with
    // four variants of the kernels that agree to 5e-4 on every gradient (model/tests/fused.rs)
    // the ratio below measured 0.28, 0.40, 0.59 and 0.74; a fit that did not work lands near
    // or above 1.
    let nearest_other = [
        "001/neutral",
        "001/mouth_stretch",
        "002/neutral",
        "002/smile",
        "002/mouth_stretch",
    ]
    .iter()
    .map(|name| sdf_gap(&m, &m.training_codes(name).unwrap(), &trained, &scan))
    .fold(f64::INFINITY, f64::min);
    assert!(
        gap_fit < 0.8 * nearest_other,
        "fitted {gap_fit} vs the nearest other training face {nearest_other}"
    );
    // One step barely moves the codes; 300 move them to lower the fitting loss.
    let start = json(&fixture().join("fit_start/summary.json"));
    let start_loss = start["scans"][0]["loss"].as_f64().unwrap();
    let s = json(&fixture().join("fit_long/summary.json"));
    assert_eq!(s["scans_ok"], 1);
    let scan_fit = &s["scans"][0];
    assert!(scan_fit["loss"].as_f64().unwrap() < scan_fit["initial_loss"].as_f64().unwrap());
    assert!(scan_fit["loss"].as_f64().unwrap() < start_loss);
    // A second run finds the scan finished; --force refits it.
    let o = fit_with(
        scan.to_str().unwrap(),
        &path("fit_long"),
        "300",
        &TRAINING_PRIOR,
    );
    assert!(text(&o).contains("1 already done"), "{}", text(&o));
    // Meshes of both codes are close (the 40^3 grid has 5 cm voxels, so this is coarse).
    for (codes, out) in [
        ("001/smile", "trained.ply"),
        ("fit_long/001/smile/codes.json", "fitted.ply"),
    ] {
        let codes = if codes.contains('.') {
            path(codes)
        } else {
            codes.into()
        };
        let o = imface(&[
            "mesh",
            "--model",
            &path("run"),
            "--codes",
            &codes,
            "--out",
            &path(out),
            "--resolution",
            "40",
        ]);
        assert!(o.status.success(), "{}", text(&o));
    }
    let read = |f: &str| imface_data::io::read_mesh(&fixture().join(f)).unwrap();
    let (a, b) = (read("trained.ply"), read("fitted.ply"));
    assert!(a.normals.is_some(), "analytic normals are written");
    let metrics = imface_geometry::metrics::compare(&a.vertices, &b.vertices, 100.0, 1.0);
    assert!(metrics.chamfer_mm < 5.0, "{metrics:?}");
}
