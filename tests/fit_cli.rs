//! End-to-end tests of `imface fit`, `mesh --codes`, `correspond`, `edit` and
//! `sample` on a small model trained once for all of them.
mod common;

use common::{copy_files, imface, json, synth, text};
use imface_data::io::npy::read_npy;
use imface_infer::codes::FaceCodes;
use imface_infer::fit::nearest::Candidates;
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::parallel::sdf_many;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// 2 identities x 3 expressions, preprocessed, and a small model trained on them.
fn fixture() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let p = |s: &str| dir.path().join(s).to_string_lossy().into_owned();
        synth(
            &dir.path().join("scans"),
            "2",
            "neutral,smile,mouth_stretch",
        );
        let o = imface(&["preprocess", "--input", &p("scans"), "--out", &p("samples")]);
        assert!(o.status.success(), "{}", text(&o));
        let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/demo.toml");
        let mut args = vec![
            "train", "--config", config, "--out", "RUN", "--data", "DATA", "--epochs", "40",
        ];
        let (run, data) = (p("run"), p("samples"));
        args[4] = &run;
        args[6] = &data;
        for s in [
            "model.siren.width=16",
            "model.siren.hidden_layers=2",
            "model.fusion.width=16",
            "model.hypernet.width=16",
            "model.landmark_net.width=16",
            "model.embeddings.dim=16",
            "data.points_per_scan=512",
            "optim.batch_scans=3",
            "optim.lr=1e-3",
            "optim.decay_start=1000",
            "optim.checkpoint_every=40",
        ] {
            args.extend(["--set", s]);
        }
        let o = imface(&args);
        assert!(o.status.success(), "{}", text(&o));
        dir
    })
    .path()
}

fn path(s: &str) -> String {
    fixture().join(s).to_string_lossy().into_owned()
}

fn model() -> TrainedModel {
    TrainedModel::load(
        &fixture().join("run"),
        &device(BackendKind::Flex, Precision::F32).unwrap(),
    )
    .unwrap()
}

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

fn fit(input: &str, out: &str, steps: &str) -> std::process::Output {
    fit_with(input, out, steps, &[])
}

/// `imface fit` of `input` with the test run: the codes alone (`--codes-only`), which most of
/// these tests are about, unless `extra` says how to refine (`--refine`).
fn fit_with(input: &str, out: &str, steps: &str, extra: &[&str]) -> std::process::Output {
    let refines = extra.iter().any(|a| a.starts_with("--refine"));
    let mut extra = extra.to_vec();
    if !refines {
        extra.insert(0, "--codes-only");
    }
    fit_as_given(input, out, steps, &extra)
}

/// `imface fit` of `input` with the test run and `extra` as given (the embedded
/// configs/fit.toml refines by default).
fn fit_as_given(input: &str, out: &str, steps: &str, extra: &[&str]) -> std::process::Output {
    let run = path("run");
    let mut args = vec![
        "fit",
        "--model",
        &run,
        "--input",
        input,
        "--out",
        out,
        "--steps",
        steps,
        "--set",
        "points_per_scan=512",
    ];
    args.extend_from_slice(extra);
    imface(&args)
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

/// `average_tail` in a joint fit (`--refine`): the network returned is the mean of the last
/// steps' networks, as its codes are the mean of their codes (the shifts of the generated
/// weights averaged like the codes; the last step's shifts with averaged codes would pair a
/// network with codes it never saw).
#[test]
fn an_averaged_joint_fit_returns_the_mean_of_its_last_networks() {
    let scan = fixture().join("samples/002/smile");
    let m = model();
    let network = |out: &str, steps: &str, extra: &[&str]| {
        let mut args = vec![
            "--refine",
            "--set",
            "final_lr_fraction=1",
            "--set",
            "refine.precision=f32",
        ];
        args.extend_from_slice(extra);
        let o = fit_with(scan.to_str().unwrap(), &path(out), steps, &args);
        assert!(o.status.success(), "{}", text(&o));
        let dir = fixture().join(out).join("002/smile");
        let net = TrainedModel::load(&dir.join("model"), &m.device).unwrap();
        FaceCodes::read(&dir.join("codes.json"), &net).unwrap();
        parameters(&net.net)
    };
    let seven = network("javg_7", "7", &[]);
    let eight = network("javg_8", "8", &[]);
    let averaged = network("javg_8_tail", "8", &["--set", "average_tail=0.25"]);
    let mut moved = 0f32;
    for ((a, b), mean) in seven.iter().zip(&eight).zip(&averaged) {
        for ((x, y), z) in a.iter().zip(b).zip(mean) {
            assert!((z - (x + y) / 2.0).abs() <= 1e-6, "{z} vs ({x} + {y}) / 2");
            moved = moved.max((x - y).abs());
        }
    }
    assert!(
        moved > 5e-5,
        "the 8th step moved no generated weight ({moved})"
    );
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

#[test]
fn bad_inputs_are_named() {
    fixture();
    // A missing model.
    let o = imface(&[
        "fit",
        "--model",
        &path("nowhere"),
        "--input",
        &path("samples"),
        "--out",
        &path("x"),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("nowhere") && text(&o).contains("no such directory"),
        "{}",
        text(&o)
    );
    // Codes of another model.
    let m = model();
    let mut other = m.training_codes("002/smile").unwrap();
    other.model = "0123456789abcdef".into();
    let forged = fixture().join("forged.json");
    other.write(&forged).unwrap();
    let o = imface(&[
        "mesh",
        "--model",
        &path("run"),
        "--codes",
        forged.to_str().unwrap(),
        "--out",
        &path("f.obj"),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("codes of another model"), "{}", text(&o));
    assert!(!fixture().join("f.obj").exists());
    // A raw scan without landmarks fails by name; the one with landmarks is fitted.
    let raw = fixture().join("raw");
    std::fs::create_dir_all(&raw).unwrap();
    let src = fixture().join("scans/001/models_reg");
    let obj = std::fs::read_dir(&src)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with("_neutral.obj"))
        .expect("a synth neutral scan");
    std::fs::copy(&obj, raw.join("007_neutral.obj")).unwrap();
    std::fs::copy(&obj, raw.join("008_neutral.obj")).unwrap();
    let landmarks = landmarks_of_synth_scan(&obj);
    std::fs::write(raw.join("008_neutral.landmarks.txt"), landmarks).unwrap();
    let o = fit(raw.to_str().unwrap(), &path("fit_raw"), "2");
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(
        text(&o).contains("007/neutral") && text(&o).contains("landmarks"),
        "{}",
        text(&o)
    );
    assert!(fixture().join("fit_raw/008/neutral/codes.json").is_file());
    // A point cloud outside the model's frame without landmarks to align it.
    let cloud = fixture().join("cloud.xyz");
    std::fs::write(&cloud, "10 20 30\n11 21 31\n").unwrap();
    let o = fit(cloud.to_str().unwrap(), &path("fit_cloud"), "2");
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("cloud.landmarks.txt"), "{}", text(&o));
    // A fitting config typo.
    let o = imface(&[
        "fit",
        "--model",
        &path("run"),
        "--input",
        &path("samples"),
        "--out",
        &path("x"),
        "--set",
        "stepz=3",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("stepz"), "{}", text(&o));
    // A mesh resolution meshing would refuse is a usage error before any fitting.
    let o = fit_with(&path("samples"), &path("fit_mesh0"), "2", &["--mesh", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--mesh"), "{}", text(&o));
    assert!(!fixture().join("fit_mesh0").exists());
    // A missing input leaves no output directory behind.
    let o = fit(&path("no_such_scans"), &path("fit_missing"), "2");
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("no_such_scans: no such file or directory"),
        "{}",
        text(&o)
    );
    assert!(!fixture().join("fit_missing").exists());
}

/// The synth scan's five landmarks as `x y z` lines, from the kit's landmark vertices.
fn landmarks_of_synth_scan(obj: &Path) -> String {
    let mesh = imface_data::io::read_mesh(obj).unwrap();
    imface_data::ict::FIVE_LANDMARK_VERTICES
        .iter()
        .map(|&i| {
            let v = mesh.vertices[i];
            format!("{} {} {}\n", v.x, v.y, v.z)
        })
        .collect()
}

#[test]
fn a_point_cloud_in_the_model_frame_is_fitted() {
    // The surface samples of a preprocessed scan, without normals.
    let arr = read_npy(&fixture().join("samples/002/smile/surface.npy")).unwrap();
    let text_cloud: String = (0..arr.rows)
        .step_by(50)
        .map(|r| {
            let p = arr.row(r);
            format!("{} {} {}\n", p[0], p[1], p[2])
        })
        .collect();
    let cloud = fixture().join("clouds");
    std::fs::create_dir_all(&cloud).unwrap();
    std::fs::write(cloud.join("face.xyz"), text_cloud).unwrap();
    // As `imface fit` runs by default: the codes and the generated weights together; the
    // cloud taken as given in the model's frame (without, its face would be searched for).
    let o = fit_as_given(
        cloud.to_str().unwrap(),
        &path("fit_points"),
        "60",
        &["--set", "locate.points_in_model_frame=true"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let s = json(&fixture().join("fit_points/summary.json"));
    let scan = &s["scans"][0];
    assert_eq!(scan["name"], "face");
    assert_eq!(scan["terms"]["normal"], 0.0, "no normals, no normal term");
    assert!(scan["loss"].as_f64().unwrap() < scan["initial_loss"].as_f64().unwrap());
    let network = fixture().join("fit_points/face/model");
    let refined = TrainedModel::load(&network, &model().device).unwrap();
    FaceCodes::read(&fixture().join("fit_points/face/codes.json"), &refined).unwrap();
}

#[test]
fn correspondence_of_a_face_with_itself_is_the_identity() {
    fixture();
    let o = imface(&[
        "correspond",
        "--model",
        &path("run"),
        "--codes",
        "001/smile",
        "001/smile",
        "--out",
        &path("corr"),
        "--resolution",
        "32",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let c = read_npy(&fixture().join("corr/correspondence.npy")).unwrap();
    assert!(c.rows > 100);
    for r in 0..c.rows {
        assert_eq!(c.row(r)[0] as usize, r);
        assert_eq!(c.row(r)[1], 0.0);
    }
    let a = imface_data::io::read_mesh(&fixture().join("corr/a.ply")).unwrap();
    let b = imface_data::io::read_mesh(&fixture().join("corr/b.ply")).unwrap();
    assert_eq!(a.colors, b.colors);
    assert!(fixture().join("corr/correspondence.png").is_file());
    // Two different faces: every vertex of B gets some vertex of A.
    let o = imface(&[
        "correspond",
        "--model",
        &path("run"),
        "--codes",
        "001/smile",
        "002/mouth_stretch",
        "--out",
        &path("corr2"),
        "--resolution",
        "32",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let b = imface_data::io::read_mesh(&fixture().join("corr2/b.ply")).unwrap();
    let c = read_npy(&fixture().join("corr2/correspondence.npy")).unwrap();
    assert_eq!(c.rows, b.vertices.len());
}

#[test]
fn edit_swaps_expression_codes_and_sample_draws_faces() {
    fixture();
    let o = imface(&[
        "edit",
        "--model",
        &path("run"),
        "--codes",
        "001/neutral",
        "--expression-of",
        "002/smile",
        "--out",
        &path("edit"),
        "--resolution",
        "32",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let m = model();
    let a = m.training_codes("001/neutral").unwrap();
    let b = m.training_codes("002/smile").unwrap();
    let edited: PathBuf = fixture().join("edit/001_neutral+expression_of_002_smile/codes.json");
    let e = FaceCodes::read(&edited, &m).unwrap();
    assert_eq!(e.z_id, a.z_id);
    assert_eq!(e.z_exp, b.z_exp);
    assert!(!e.neutral);
    assert!(fixture().join("edit/edit.png").is_file());
    // Interpolation through the program: 3 frames are A, the midpoint and B, each code the
    // linear mix (1 - t) a + t b by hand.
    let o = imface(&[
        "edit",
        "--model",
        &path("run"),
        "--codes",
        "001/neutral",
        "--interpolate-to",
        "002/smile",
        "--frames",
        "3",
        "--out",
        &path("interpolate"),
        "--resolution",
        "24",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for (t, name) in [(0.0f32, "t0.00"), (0.5, "t0.50"), (1.0, "t1.00")] {
        let dir = fixture().join(format!("interpolate/001_neutral_to_002_smile_{name}"));
        let f = FaceCodes::read(&dir.join("codes.json"), &m).unwrap();
        for k in 0..f.z_id.len() {
            let want_id = (1.0 - t) * a.z_id[k] + t * b.z_id[k];
            let want_exp = (1.0 - t) * a.z_exp[k] + t * b.z_exp[k];
            assert!((f.z_id[k] - want_id).abs() < 1e-6, "t {t}: z_id[{k}]");
            assert!((f.z_exp[k] - want_exp).abs() < 1e-6, "t {t}: z_exp[{k}]");
        }
        assert!(dir.join("mesh.obj").is_file(), "{}", dir.display());
        // Only A is neutral, and only at t = 0.
        assert_eq!(f.neutral, t == 0.0, "t {t}");
    }
    let o = imface(&[
        "edit",
        "--model",
        &path("run"),
        "--codes",
        "001/neutral",
        "--interpolate-to",
        "002/smile",
        "--frames",
        "1",
        "--out",
        &path("interpolate1"),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("--frames"),
        "{}",
        text(&o)
    );
    let o = imface(&[
        "sample",
        "--model",
        &path("run"),
        "--out",
        &path("sample"),
        "--count",
        "2",
        "--components",
        "1",
        "--resolution",
        "24",
        "--size",
        "64",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for f in [
        "random.png",
        "components.png",
        "random/sample_000/mesh.obj",
        "components/id1/+30s/codes.json",
    ] {
        assert!(fixture().join("sample").join(f).is_file(), "{f}");
    }
    // The 0-sigma face of the identity row is the mean identity code.
    let mean =
        FaceCodes::read(&fixture().join("sample/components/id1/+0s/codes.json"), &m).unwrap();
    let (i1, i2) = (
        m.training_codes("001/smile").unwrap(),
        m.training_codes("002/smile").unwrap(),
    );
    for k in 0..mean.z_id.len() {
        assert!((mean.z_id[k] - 0.5 * (i1.z_id[k] + i2.z_id[k])).abs() < 1e-5);
    }
    // Other sigmas through the program: the columns are -5, -2, 0, +2, +5 sigma, and the
    // component's faces lie on one line through the mean, +5 sigma 2.5 times as far out as +2
    // and -2 the mirror of +2.
    let o = imface(&[
        "sample",
        "--model",
        &path("run"),
        "--out",
        &path("sample_sigmas"),
        "--count",
        "1",
        "--components",
        "1",
        "--sigmas",
        "2,5",
        "--resolution",
        "16",
        "--size",
        "32",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let at = |c: &str| {
        FaceCodes::read(
            &fixture().join(format!("sample_sigmas/components/id1/{c}/codes.json")),
            &m,
        )
        .unwrap()
    };
    let (zero, two, five, minus_two) = (at("+0s"), at("+2s"), at("+5s"), at("-2s"));
    let mut moved = 0.0f32;
    for k in 0..zero.z_id.len() {
        let (d2, d5, dm) = (
            two.z_id[k] - zero.z_id[k],
            five.z_id[k] - zero.z_id[k],
            minus_two.z_id[k] - zero.z_id[k],
        );
        assert!(
            (d5 - 2.5 * d2).abs() < 1e-5,
            "z_id[{k}]: {d5} vs 2.5 x {d2}"
        );
        assert!((dm + d2).abs() < 1e-5, "z_id[{k}]: {dm} vs -{d2}");
        moved = moved.max(d2.abs());
    }
    assert!(moved > 0.0, "the +2 sigma face is the mean");
    assert!(!fixture().join("sample_sigmas/components/id1/+3s").exists());
}

#[test]
fn a_codes_file_that_does_not_fit_the_tables_is_named() {
    // A copy of the run whose codes.json names one scan more than the model has codes for.
    let copy = fixture().join("run_extra_name");
    copy_files(&fixture().join("run"), &copy);
    let codes = copy.join("codes.json");
    let mut names: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&codes).unwrap()).unwrap();
    names["scans"]
        .as_array_mut()
        .unwrap()
        .push("009/smile".into());
    std::fs::write(&codes, names.to_string()).unwrap();
    let o = imface(&[
        "mesh",
        "--model",
        copy.to_str().unwrap(),
        "--scan",
        "009/smile",
        "--out",
        &path("extra.ply"),
        "--resolution",
        "16",
    ]);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("codes.json")
            && text(&o).contains("rows")
            && !text(&o).contains("panicked"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_sample_file_with_nan_is_named() {
    let dir = fixture().join("nan_scan/001/smile");
    copy_files(&fixture().join("samples/001/smile"), &dir);
    let mut surface = read_npy(&dir.join("surface.npy")).unwrap();
    surface.data[5 * surface.cols + 2] = f32::NAN;
    imface_data::io::npy::write_npy(&dir.join("surface.npy"), &surface).unwrap();
    let o = fit(dir.to_str().unwrap(), &path("fit_nan"), "5");
    assert!(!o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("surface.npy") && text(&o).contains("row 5, column 2 is NaN"),
        "{}",
        text(&o)
    );
}

/// Copies the fixture's preprocessed scans (files and summary) to `to`.
fn copy_samples(to: &Path) {
    let from = fixture().join("samples");
    for entry in walk(&from) {
        let target = to.join(entry.strip_prefix(&from).unwrap());
        std::fs::create_dir_all(target.parent().unwrap()).unwrap();
        std::fs::copy(&entry, target).unwrap();
    }
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut files = vec![];
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(walk(&path));
        } else {
            files.push(path);
        }
    }
    files
}

#[test]
fn a_diverging_scan_fails_by_name_while_the_others_finish() {
    let samples = fixture().join("diverging_samples");
    copy_samples(&samples);
    // Finite samples whose loss overflows: signed distances of 3e38 sum to infinity.
    let free_path = samples.join("002/smile/free.npy");
    let mut free = read_npy(&free_path).unwrap();
    for r in 0..free.rows {
        free.data[r * free.cols + 3] = 3e38;
    }
    imface_data::io::npy::write_npy(&free_path, &free).unwrap();
    let o = fit(samples.to_str().unwrap(), &path("fit_diverging"), "3");
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(
        text(&o).contains("002/smile") && text(&o).contains("the fitting loss became inf"),
        "{}",
        text(&o)
    );
    let summary = json(&fixture().join("fit_diverging/summary.json"));
    let scans = summary["scans"].as_array().unwrap();
    assert_eq!(scans.len(), 6, "{summary}");
    for s in scans {
        let failed = s["name"] == "002/smile";
        assert_eq!(s["status"], if failed { "failed" } else { "ok" }, "{s}");
        let codes = fixture()
            .join("fit_diverging")
            .join(s["name"].as_str().unwrap())
            .join("codes.json");
        assert_eq!(codes.is_file(), !failed, "{}", codes.display());
    }
}

#[test]
fn some_preprocessed_scans_copied_out_of_their_run_are_fitted() {
    // Two scans of the fixture's preprocessed run, without its summary.json: one copied, one
    // a symlink to its directory.
    let dir = tempfile::tempdir().unwrap();
    let samples = fixture().join("samples");
    let copy = dir.path().join("some/002/smile");
    std::fs::create_dir_all(&copy).unwrap();
    for f in std::fs::read_dir(samples.join("002/smile")).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, copy.join(f.file_name().unwrap())).unwrap();
    }
    std::fs::create_dir_all(dir.path().join("some/001")).unwrap();
    std::os::unix::fs::symlink(
        samples.join("001/neutral"),
        dir.path().join("some/001/neutral"),
    )
    .unwrap();
    let some = dir.path().join("some");
    let out = dir.path().join("fit");
    let o = fit(some.to_str().unwrap(), out.to_str().unwrap(), "2");
    assert!(o.status.success(), "{}", text(&o));
    let s = json(&out.join("summary.json"));
    assert_eq!(s["scans_ok"], 2, "{s}");
    let names: Vec<&str> = s["scans"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["001/neutral", "002/smile"]);
    assert!(out.join("001/neutral/codes.json").is_file());
}

/// Mean |f| of `model` with `codes` over every 13th surface sample of `scan`.
fn surface_gap(model: &TrainedModel, codes: &FaceCodes, scan: &Path) -> f64 {
    let arr = read_npy(&scan.join("surface.npy")).unwrap();
    let points: Vec<[f32; 3]> = (0..arr.rows)
        .step_by(13)
        .map(|r| {
            let row = arr.row(r);
            [row[0], row[1], row[2]]
        })
        .collect();
    let cond = model.condition(&[codes]);
    let f = sdf_many(&model.net, &cond, &points, 8192, &model.device);
    f.iter().map(|x| x.abs() as f64).sum::<f64>() / f.len() as f64
}

/// `--refine`: the network fine-tuned on the fitted scan passes closer to its surface than the
/// shared one with the same codes; the refined network is a model directory of its own that
/// its codes (and mesh) belong to, and the shared model refuses those codes by naming it. A
/// refit without refinement takes the refined network away with the codes it belonged to.
#[test]
fn a_refined_fit_is_closer_and_its_codes_belong_to_its_own_network() {
    let scan = fixture().join("samples/002/smile");
    let plain_out = path("refine_off");
    let o = fit(scan.to_str().unwrap(), &plain_out, "20");
    assert!(o.status.success(), "{}", text(&o));
    let refined_out = path("refine_on");
    let extra = ["--refine", "40", "--set", "refine.lr=3e-4", "--mesh", "16"];
    let o = fit_with(scan.to_str().unwrap(), &refined_out, "20", &extra);
    assert!(o.status.success(), "{}", text(&o));
    let dir = fixture().join("refine_on/002/smile");
    let shared = model();
    let plain = FaceCodes::read(&fixture().join("refine_off/002/smile/codes.json"), &shared);
    let plain = plain.unwrap();
    let refined = TrainedModel::load(&dir.join("model"), &shared.device).unwrap();
    let codes = FaceCodes::read(&dir.join("codes.json"), &refined).unwrap();
    // The codes are the fit's, unchanged; only the network moved.
    assert_eq!(codes.z_exp, plain.z_exp);
    assert_eq!(codes.z_id, plain.z_id);
    assert_ne!(refined.fingerprint, shared.fingerprint);
    let (before, after) = (
        surface_gap(&shared, &plain, &scan),
        surface_gap(&refined, &codes, &scan),
    );
    eprintln!("mean |f| on the surface: {before:.5} shared, {after:.5} refined");
    assert!(
        after < 0.8 * before,
        "mean |f| on the surface: {before:.5} shared, {after:.5} refined"
    );
    let record = &json(&dir.join("fit.json"))["refined"];
    let (first, last) = (
        record["initial_loss"].as_f64().unwrap(),
        record["loss"].as_f64().unwrap(),
    );
    assert!(last < first, "refinement loss {first} -> {last}");
    assert!(dir.join("mesh.obj").is_file(), "no mesh of the refined fit");
    // Moved elsewhere, a rerun finds the scan done and meshes it with the network beside its
    // codes (not the path recorded when it was written).
    let moved = path("refine_moved");
    std::fs::rename(&refined_out, &moved).unwrap();
    let moved_mesh = fixture().join("refine_moved/002/smile/mesh.obj");
    std::fs::remove_file(&moved_mesh).unwrap();
    let o = fit_with(scan.to_str().unwrap(), &moved, "20", &extra);
    assert!(
        o.status.success() && text(&o).contains("1 already done"),
        "{}",
        text(&o)
    );
    assert!(moved_mesh.is_file(), "the moved refined fit was not meshed");
    std::fs::rename(&moved, &refined_out).unwrap();
    // --model naming the model they were refined from reads them with their own network.
    let o = imface(&[
        "mesh",
        "--model",
        &path("run"),
        "--codes",
        dir.join("codes.json").to_str().unwrap(),
        "--out",
        &path("refine_named.ply"),
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("refined beside them"),
        "not read with their own network: {}",
        text(&o)
    );
    // Another model refuses the refined codes and says where their network is.
    let o = imface(&[
        "mesh",
        "--model",
        imface_infer::shipped::DEFAULT_MODEL,
        "--codes",
        dir.join("codes.json").to_str().unwrap(),
        "--out",
        &path("refine_wrong.ply"),
        "--resolution",
        "16",
    ]);
    assert!(!o.status.success(), "{}", text(&o));
    let model_dir = dir.join("model");
    assert!(
        text(&o).contains(model_dir.to_str().unwrap()) && !text(&o).contains("panicked"),
        "{}",
        text(&o)
    );
    // Without --model, the codes are read with the network beside them.
    let o = imface(&[
        "mesh",
        "--codes",
        dir.join("codes.json").to_str().unwrap(),
        "--out",
        &path("refine_implicit.ply"),
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    // Refitted without refinement: the network of the old codes goes with them.
    let o = fit_with(scan.to_str().unwrap(), &refined_out, "20", &["--force"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!model_dir.exists(), "a stale refined network was left");
    FaceCodes::read(&dir.join("codes.json"), &shared).unwrap();
}

/// A refinement whose loss overflows fails its scan by name (exit status 3) and leaves the
/// scan's earlier refined fit (codes, network, mesh) as it was.
#[test]
fn a_diverging_refinement_fails_by_name_and_keeps_the_earlier_fit() {
    let scan = fixture().join("samples/001/smile");
    let out = path("refine_diverging");
    let ok = ["--refine", "3", "--mesh", "16"];
    let o = fit_with(scan.to_str().unwrap(), &out, "5", &ok);
    assert!(o.status.success(), "{}", text(&o));
    let dir = fixture().join("refine_diverging/001/smile");
    let files = ["codes.json", "mesh.obj", "model/generated.bpk", "fit.json"];
    let read = || files.map(|f| std::fs::read(dir.join(f)).unwrap());
    // Refined again with another lr: the new network replaces the old, its codes follow it,
    // and no temporary directory is left beside them.
    let first = read();
    let again = [
        "--refine",
        "3",
        "--set",
        "refine.lr=3e-4",
        "--mesh",
        "16",
        "--force",
    ];
    let o = fit_with(scan.to_str().unwrap(), &out, "5", &again);
    assert!(o.status.success(), "{}", text(&o));
    let before = read();
    assert_ne!(first[2], before[2], "the refined network was not replaced");
    let refined = TrainedModel::load(&dir.join("model"), &model().device).unwrap();
    FaceCodes::read(&dir.join("codes.json"), &refined).unwrap();
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with(".imface")), "{names:?}");
    // Adam moves every weight by ~lr in its first step: 1e30 overflows the SDF's gradient.
    let bad = ["--refine", "3", "--set", "refine.lr=1e30", "--force"];
    let o = fit_with(scan.to_str().unwrap(), &out, "5", &bad);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(
        text(&o).contains("001/smile")
            && text(&o).contains("refinement's loss became")
            && !text(&o).contains("panicked"),
        "{}",
        text(&o)
    );
    assert!(before == read(), "the earlier refined fit was changed");
    let summary = json(&fixture().join("refine_diverging/summary.json"));
    assert_eq!(summary["scans"][0]["status"], "failed", "{summary}");
}

/// The default fit, and `--refine` without a number, fit the generated weights with the codes
/// (`refine.joint`), no steps after them; with a number, that many steps after the codes and no
/// joint fit; `--codes-only` and `--refine 0` fit the codes alone (no refinement in the
/// settings' record, no network of the scan's own); `--set refine.*` counts over the flags.
#[test]
fn a_bare_refine_flag_fits_the_generated_weights_with_the_codes() {
    let scan = fixture().join("samples/001/neutral");
    for (out, extra, joint, steps) in [
        ("refine_default", vec![], true, 0),
        ("refine_bare", vec!["--refine"], true, 0),
        ("refine_after", vec!["--refine", "2"], false, 2),
        ("refine_none", vec!["--codes-only"], false, 0),
        ("refine_zero", vec!["--refine", "0"], false, 0),
        // A refine key given with --set counts over what the flags switch off.
        (
            "refine_joint_then",
            vec!["--set", "refine.joint=true", "--refine", "2"],
            true,
            2,
        ),
        (
            "refine_codes_then",
            vec!["--codes-only", "--set", "refine.steps=2"],
            false,
            2,
        ),
    ] {
        let o = fit_as_given(scan.to_str().unwrap(), &path(out), "2", &extra);
        assert!(o.status.success(), "{}", text(&o));
        let summary = json(&fixture().join(out).join("summary.json"));
        let network = fixture().join(out).join("001/neutral/model");
        if !joint && steps == 0 {
            assert!(
                summary["config"].get("refine").is_none(),
                "{out}: {summary}"
            );
            assert!(
                summary["scans"][0].get("refined").is_none(),
                "{out}: {summary}"
            );
            assert!(!network.exists(), "{out}: a network of the scan's own");
            continue;
        }
        let refine = &summary["config"]["refine"];
        assert_eq!(refine["steps"], steps, "{out}: {summary}");
        assert_eq!(
            refine["joint"].as_bool().unwrap_or(false),
            joint,
            "{out}: {summary}"
        );
        assert!(
            summary["scans"][0]["refined"]["loss"].is_number(),
            "{out}: {summary}"
        );
        assert!(network.join("refined.json").is_file(), "{out}: no network");
    }
    // --codes-only and --refine N say opposite things.
    let o = fit_as_given(
        scan.to_str().unwrap(),
        &path("refine_conflict"),
        "2",
        &["--codes-only", "--refine", "2"],
    );
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("--codes-only"), "{}", text(&o));
}

/// Every float parameter of `net` as numbers, in the module's visiting order.
fn parameters(net: &imface_model::ImFace) -> Vec<Vec<f32>> {
    use burn::module::{Module, ModuleVisitor, Param};
    struct Collect(Vec<Vec<f32>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, p: &Param<burn::tensor::Tensor<D>>) {
            self.0.push(p.val().try_into_vec_as::<f32>().unwrap());
        }
    }
    let mut c = Collect(vec![]);
    net.visit(&mut c);
    c.0
}

/// The default refinement moves the hypernetworks' output biases (the scan's generated
/// mini-net weights) and nothing else; `refine.weights = "network"` moves the rest too.
#[test]
fn the_default_refinement_moves_only_the_generated_weights() {
    let scan = fixture().join("samples/001/mouth_stretch");
    let shared = model();
    // Two hypernets (weight and bias) per generated layer, of IDNet and of ExpNet.
    let exp_layers = shared
        .net
        .exp_net
        .as_ref()
        .map_or(0, |e| e.hypernet.layers.len());
    let last_biases = 2 * (shared.net.id_net.hypernet.layers.len() + exp_layers);
    let changed = |out: &str, extra: &[&str]| {
        let o = fit_with(scan.to_str().unwrap(), &path(out), "5", extra);
        assert!(o.status.success(), "{}", text(&o));
        let dir = fixture().join(out).join("001/mouth_stretch/model");
        let refined = TrainedModel::load(&dir, &shared.device).unwrap();
        let (a, b) = (parameters(&shared.net), parameters(&refined.net));
        assert_eq!(a.len(), b.len());
        a.iter().zip(&b).filter(|(x, y)| x != y).count()
    };
    let f32s = ["--set", "refine.precision=f32"];
    let generated = changed("refine_generated", &["--refine", "10", f32s[0], f32s[1]]);
    assert_eq!(
        generated, last_biases,
        "tensors changed by the default refinement"
    );
    let all = [
        "--refine",
        "10",
        f32s[0],
        f32s[1],
        "--set",
        "refine.weights=network",
    ];
    let network = changed("refine_network", &all);
    assert!(network > 3 * last_biases, "{network} tensors changed");
}

/// A joint fit (`refine.joint`) moves the generated weights with the codes within the
/// fit's own steps, a shift per scan of the group: every scan gets a network of its own,
/// differing from the shared one in the hypernetworks' output biases alone and from its
/// groupmates', that passes closer to its scan than the codes alone do after as many steps.
#[test]
fn a_joint_fit_gives_each_scan_of_a_group_its_own_generated_weights() {
    // The three scans of identity 002, one group.
    let root = fixture().join("joint_in");
    std::fs::create_dir_all(&root).unwrap();
    let input = root.join("002");
    if !input.exists() {
        std::os::unix::fs::symlink(fixture().join("samples/002"), &input).unwrap();
    }
    let shared = model();
    let o = fit(root.to_str().unwrap(), &path("joint_off"), "20");
    assert!(o.status.success(), "{}", text(&o));
    let extra = [
        "--set",
        "refine.joint=true",
        "--set",
        "refine.lr=3e-4",
        "--set",
        "refine.precision=f32",
    ];
    let o = fit_with(root.to_str().unwrap(), &path("joint_on"), "20", &extra);
    assert!(o.status.success(), "{}", text(&o));
    let summary = json(&fixture().join("joint_on/summary.json"));
    assert_eq!(summary["config"]["refine"]["joint"], true, "{summary}");
    let exp_layers = shared
        .net
        .exp_net
        .as_ref()
        .map_or(0, |e| e.hypernet.layers.len());
    let last_biases = 2 * (shared.net.id_net.hypernet.layers.len() + exp_layers);
    let mut networks = vec![];
    for expression in ["mouth_stretch", "neutral", "smile"] {
        let scan = input.join(expression);
        let dir = fixture().join("joint_on/002").join(expression);
        let refined = TrainedModel::load(&dir.join("model"), &shared.device).unwrap();
        let codes = FaceCodes::read(&dir.join("codes.json"), &refined).unwrap();
        let plain_codes = fixture()
            .join("joint_off/002")
            .join(expression)
            .join("codes.json");
        let plain = FaceCodes::read(&plain_codes, &shared).unwrap();
        let (a, b) = (parameters(&shared.net), parameters(&refined.net));
        let changed = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        // A neutral scan skips ExpNet, so only IDNet's biases move for it.
        let expected = if expression == "neutral" {
            2 * shared.net.id_net.hypernet.layers.len()
        } else {
            last_biases
        };
        assert_eq!(changed, expected, "{expression}: tensors changed");
        let (before, after) = (
            surface_gap(&shared, &plain, &scan),
            surface_gap(&refined, &codes, &scan),
        );
        eprintln!(
            "{expression}: mean |f| on the surface {before:.5} codes alone, {after:.5} joint"
        );
        assert!(
            after < 0.8 * before,
            "{expression}: {before:.5} -> {after:.5}"
        );
        networks.push(b);
    }
    assert!(
        networks[0] != networks[2],
        "two scans of a group got the same network"
    );
}

/// Total size of the files directly in `dir`.
fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum()
}

/// A refinement of the generated weights stores only them, beside its base model's path and
/// fingerprint: a refined directory of a fraction of a full model's size that loads as the
/// network it was written from, exports as a model that stands alone, and names its base when
/// the base is gone or has changed, instead of reading other weights.
#[test]
fn a_refined_network_stores_only_its_generated_weights_and_names_its_base() {
    let scan = fixture().join("samples/002/neutral");
    // A copy of the shared model to take away afterwards.
    let base = fixture().join("refine_base");
    copy_files(&fixture().join("run"), &base);
    let base_str = base.to_string_lossy().into_owned();
    let out = path("refine_small");
    let args = [
        "fit",
        "--model",
        &base_str,
        "--input",
        scan.to_str().unwrap(),
        "--out",
        &out,
        "--steps",
        "5",
        "--refine",
        "--set",
        "refine.precision=f32",
    ];
    let o = imface(&args);
    assert!(o.status.success(), "{}", text(&o));
    let dir = fixture().join("refine_small/002/neutral/model");
    assert!(
        !dir.join("model.bpk").exists(),
        "a full copy of the weights"
    );
    assert!(dir.join("generated.bpk").is_file() && dir.join("refined.json").is_file());
    let (small, full) = (dir_bytes(&dir), dir_bytes(&base));
    assert!(
        small * 5 < full,
        "refined {small} bytes against the model's {full}"
    );
    let shared = model();
    let refined = TrainedModel::load(&dir, &shared.device).unwrap();
    assert_ne!(refined.fingerprint, shared.fingerprint);
    FaceCodes::read(&dir.parent().unwrap().join("codes.json"), &refined).unwrap();
    // Exported, it stands alone with the same weights (and so the same fingerprint's network).
    let exported = path("refine_small_export");
    let dir_str = dir.to_string_lossy().into_owned();
    let o = imface(&["export", "--model", &dir_str, "--out", &exported]);
    assert!(o.status.success(), "{}", text(&o));
    let standalone = TrainedModel::load(Path::new(&exported), &shared.device).unwrap();
    assert!(
        parameters(&standalone.net) == parameters(&refined.net),
        "the export's weights differ"
    );
    assert!(Path::new(&exported).join("model.bpk").is_file());
    let mesh = |to: &str| {
        let codes = dir.parent().unwrap().join("codes.json");
        imface(&[
            "mesh",
            "--codes",
            codes.to_str().unwrap(),
            "--resolution",
            "16",
            "--out",
            &path(to),
        ])
    };
    assert!(mesh("refine_small.ply").status.success());
    // Its own weights truncated: named.
    let generated = dir.join("generated.bpk");
    let bytes = std::fs::read(&generated).unwrap();
    std::fs::write(&generated, &bytes[..bytes.len() / 2]).unwrap();
    let o = mesh("refine_small_truncated.ply");
    assert!(!o.status.success());
    assert!(text(&o).contains("generated.bpk"), "{}", text(&o));
    std::fs::write(&generated, &bytes).unwrap();
    // The base changed: named, with both fingerprints.
    let weights = base.join("model.bpk");
    let original = std::fs::read(&weights).unwrap();
    let mut changed = original.clone();
    let k = changed.len() - 1;
    changed[k] ^= 1;
    std::fs::write(&weights, &changed).unwrap();
    let o = mesh("refine_small_changed.ply");
    assert!(!o.status.success());
    assert!(
        text(&o).contains(&base_str) && text(&o).contains("changed since"),
        "{}",
        text(&o)
    );
    // The base gone: named.
    std::fs::remove_file(&weights).unwrap();
    let o = mesh("refine_small_gone.ply");
    assert!(!o.status.success());
    assert!(
        text(&o).contains(&base_str) && text(&o).contains("not there"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_refined_network_moved_together_with_its_base_still_loads() {
    let scan = fixture().join("samples/002/neutral");
    // A project directory: the model and the fits beside it, moved as one afterwards.
    let project = fixture().join("refine_project");
    let moved = fixture().join("refine_project_moved");
    copy_files(&fixture().join("run"), &project.join("models/base"));
    let base = project.join("models/base");
    let out = project.join("fits");
    let o = imface(&[
        "fit",
        "--model",
        base.to_str().unwrap(),
        "--input",
        scan.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--steps",
        "3",
        "--refine",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let shared = model();
    let before = TrainedModel::load(&out.join("002/neutral/model"), &shared.device).unwrap();
    std::fs::rename(&project, &moved).unwrap();
    let after = TrainedModel::load(&moved.join("fits/002/neutral/model"), &shared.device)
        .unwrap_or_else(|e| panic!("after the move: {e}"));
    assert_eq!(after.fingerprint, before.fingerprint);
    assert!(parameters(&after.net) == parameters(&before.net));
    // Another model where the base was (retrained there): the copy that moved along is still
    // the one with the recorded weights.
    copy_files(&fixture().join("run"), &base);
    let weights = base.join("model.bpk");
    let mut changed = std::fs::read(&weights).unwrap();
    let k = changed.len() - 1;
    changed[k] ^= 1;
    std::fs::write(&weights, &changed).unwrap();
    let again = TrainedModel::load(&moved.join("fits/002/neutral/model"), &shared.device)
        .unwrap_or_else(|e| panic!("with a changed model at the old place: {e}"));
    assert_eq!(again.fingerprint, before.fingerprint);
    // An edit of the moved faces writes networks that name the base where it is now.
    let codes = moved.join("fits/002/neutral/codes.json");
    let edit = fixture().join("refine_project_edit");
    let o = imface(&[
        "edit",
        "--codes",
        codes.to_str().unwrap(),
        "--expression-of",
        codes.to_str().unwrap(),
        "--out",
        edit.to_str().unwrap(),
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let record = json(&edit.join("002_neutral/model/refined.json"));
    let moved_base = moved.join("models/base").canonicalize().unwrap();
    assert_eq!(Path::new(record["base"].as_str().unwrap()), moved_base);
    std::fs::remove_dir_all(project.join("models")).unwrap();
    // The fits moved without their base: named, with both places looked in.
    let alone = fixture().join("refine_fits_alone");
    std::fs::rename(moved.join("fits"), &alone).unwrap();
    let err = TrainedModel::load(&alone.join("002/neutral/model"), &shared.device)
        .err()
        .expect("a refined network without its base");
    let msg = format!("{err:#}");
    assert!(
        msg.contains(base.to_str().unwrap()) && msg.matches("no model.bpk").count() == 2,
        "{msg}"
    );
    // A broken record: named.
    let record = alone.join("002/neutral/model/refined.json");
    std::fs::write(&record, "{\"base\": 3").unwrap();
    let err = TrainedModel::load(&alone.join("002/neutral/model"), &shared.device)
        .err()
        .expect("a broken refined.json");
    let msg = format!("{err:#}");
    assert!(msg.contains(record.to_str().unwrap()), "{msg}");
}

/// Two scans fitted with `--refine` have two networks of one model: `mesh` of their directory,
/// `correspond` and `edit` read each face with its own network, and an edit's mixed network
/// (IDNet's generated weights from A's, ExpNet's from B's) is written beside its codes, so that
/// they mesh again without `--model`.
#[test]
fn faces_of_two_refined_networks_mesh_correspond_and_edit() {
    let scans = path("refined_pair_scans");
    for scan in ["001/smile", "002/mouth_stretch"] {
        copy_files(
            &fixture().join("samples").join(scan),
            &Path::new(&scans).join(scan),
        );
    }
    let out = path("refined_pair");
    let extra = [
        "--refine",
        "--set",
        "refine.lr=3e-3",
        "--set",
        "refine.precision=f32",
    ];
    let o = fit_with(&scans, &out, "10", &extra);
    assert!(o.status.success(), "{}", text(&o));
    let codes = |scan: &str| format!("{out}/{scan}/codes.json");
    let (a, b) = (codes("001/smile"), codes("002/mouth_stretch"));
    let shared = model();
    let net_a = TrainedModel::load(
        &fixture().join("refined_pair/001/smile/model"),
        &shared.device,
    )
    .unwrap();
    let net_b = TrainedModel::load(
        &fixture().join("refined_pair/002/mouth_stretch/model"),
        &shared.device,
    )
    .unwrap();
    assert_ne!(net_a.fingerprint, net_b.fingerprint);
    // Their directory meshes, each face with its network.
    let meshes = path("refined_pair_meshes");
    let o = imface(&[
        "mesh",
        "--codes",
        &out,
        "--out",
        &meshes,
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for scan in ["001/smile", "002/mouth_stretch"] {
        assert!(
            Path::new(&meshes).join(scan).join("mesh.obj").is_file(),
            "{scan}"
        );
    }
    // A refined face with itself corresponds exactly; with the other, every vertex matched.
    let correspond = |x: &str, y: &str, to: &str| {
        imface(&[
            "correspond",
            "--codes",
            x,
            y,
            "--out",
            &path(to),
            "--resolution",
            "32",
        ])
    };
    let o = correspond(&a, &a, "corr_refined_self");
    assert!(o.status.success(), "{}", text(&o));
    let c = read_npy(&fixture().join("corr_refined_self/correspondence.npy")).unwrap();
    assert!(c.rows > 100);
    assert!((0..c.rows).all(|r| c.row(r)[0] as usize == r && c.row(r)[1] == 0.0));
    let o = correspond(&a, &b, "corr_refined");
    assert!(o.status.success(), "{}", text(&o));
    let mesh_b = imface_data::io::read_mesh(&fixture().join("corr_refined/b.ply")).unwrap();
    let c = read_npy(&fixture().join("corr_refined/correspondence.npy")).unwrap();
    assert_eq!(c.rows, mesh_b.vertices.len());
    // A's identity with B's expression.
    let edit = path("edit_refined");
    let o = imface(&[
        "edit",
        "--codes",
        &a,
        "--expression-of",
        &b,
        "--out",
        &edit,
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let face = fixture().join("edit_refined/001_smile+expression_of_002_mouth_stretch");
    let mixed = TrainedModel::load(&face.join("model"), &shared.device).unwrap();
    let e = FaceCodes::read(&face.join("codes.json"), &mixed).unwrap();
    let fitted_a = FaceCodes::read(Path::new(&a), &net_a).unwrap();
    let fitted_b = FaceCodes::read(Path::new(&b), &net_b).unwrap();
    assert_eq!((&e.z_id, &e.z_exp), (&fitted_a.z_id, &fitted_b.z_exp));
    let (mut m, mut na, mut nb) = (mixed.net.clone(), net_a.net.clone(), net_b.net.clone());
    let value = |b: &mut burn::module::Param<burn::tensor::Tensor<3>>| {
        b.val().try_into_vec_as::<f32>().unwrap()
    };
    let (got, of_a, of_b): (Vec<_>, Vec<_>, Vec<_>) = (
        m.generated_biases_by_warp()
            .into_iter()
            .map(|(w, b)| (w, value(b)))
            .collect(),
        na.generated_biases_mut().into_iter().map(value).collect(),
        nb.generated_biases_mut().into_iter().map(value).collect(),
    );
    for (((w, g), x), y) in got.iter().zip(&of_a).zip(&of_b) {
        let want = match w {
            imface_model::Warp::Identity => x,
            imface_model::Warp::Expression => y,
        };
        assert!(
            g == want,
            "{w:?}'s generated weights are not the right face's"
        );
    }
    assert!(of_a != of_b, "the two refined networks are alike");
    // The edit's faces, A's own too, mesh again from their codes alone.
    for dir in ["001_smile", "001_smile+expression_of_002_mouth_stretch"] {
        let codes = fixture().join("edit_refined").join(dir).join("codes.json");
        let o = imface(&[
            "mesh",
            "--codes",
            codes.to_str().unwrap(),
            "--out",
            &path(&format!("edit_refined_{dir}.ply")),
            "--resolution",
            "16",
        ]);
        assert!(o.status.success(), "{dir}: {}", text(&o));
    }
    // The edit's output as a directory: its faces, not its networks' code names.
    let o = imface(&[
        "mesh",
        "--codes",
        &edit,
        "--out",
        &path("edit_refined_meshes"),
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).matches("vertices").count() >= 3, "{}", text(&o));
    // The same edit of the shared model's faces in its place: no network is left to claim them.
    let o = imface(&[
        "edit",
        "--model",
        &path("run"),
        "--codes",
        "001/smile",
        "--expression-of",
        "002/mouth_stretch",
        "--out",
        &edit,
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        !face.join("model").exists(),
        "a stale mixed network was left"
    );
    FaceCodes::read(&face.join("codes.json"), &shared).unwrap();
    // A scan refined in every weight has a full network of its own; an edit copies it along.
    let whole = path("refined_whole");
    let o = fit_with(
        &scans,
        &whole,
        "3",
        &["--refine", "2", "--set", "refine.weights=network"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let whole_codes = format!("{whole}/001/smile/codes.json");
    let whole_edit = path("edit_whole");
    let o = imface(&[
        "edit",
        "--codes",
        &whole_codes,
        "--expression-of",
        &whole_codes,
        "--out",
        &whole_edit,
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let copied = fixture().join("edit_whole/001_smile/model");
    assert!(
        copied.join("model.bpk").is_file(),
        "the full network was not copied"
    );
    let o = imface(&[
        "mesh",
        "--codes",
        copied
            .parent()
            .unwrap()
            .join("codes.json")
            .to_str()
            .unwrap(),
        "--out",
        &path("edit_whole.ply"),
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    // The model they were refined from, named explicitly, reads them with their own networks;
    // another model refuses them, naming their network.
    let o = imface(&[
        "correspond",
        "--model",
        &path("run"),
        "--codes",
        &a,
        &b,
        "--out",
        &path("corr_named"),
        "--resolution",
        "16",
    ]);
    assert!(
        o.status.success() && text(&o).matches("refined beside them").count() == 2,
        "{}",
        text(&o)
    );
    let o = imface(&[
        "correspond",
        "--model",
        imface_infer::shipped::DEFAULT_MODEL,
        "--codes",
        &a,
        &b,
        "--out",
        &path("corr_wrong"),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("refined_pair/001/smile/model"),
        "{}",
        text(&o)
    );
}

#[test]
fn mesh_normals_are_the_networks_gradient_by_finite_differences() {
    // `imface mesh` gives each vertex the network's analytic gradient, normalised: checked
    // against central differences of the network's own SDF (f64 arithmetic on f32 values,
    // step 1e-3 of the unit: its error, curvature x h^2 plus f32 rounding / h, is far below
    // the 1 degree allowed).
    fixture();
    // PLY: its reader keeps the normals (the OBJ reader drops `vn`).
    let out = path("mesh_normals.ply");
    let o = imface(&[
        "mesh",
        "--model",
        &path("run"),
        "--codes",
        "001/smile",
        "--out",
        &out,
        "--resolution",
        "48",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let mesh = imface_data::io::read_mesh(Path::new(&out)).unwrap();
    let normals = mesh.normals.as_ref().expect("vertex normals");
    let m = model();
    let codes = m.training_codes("001/smile").unwrap();
    let cond = m.condition(&[&codes]);
    // Central differences converge to the gradient as h shrinks until f32's rounding takes
    // over: on the toy network the worst vertex measured 2.08 degrees off at h = 3e-3, 1.58 at
    // 1e-3 and 0.10 at 3e-4 (the truncation error of a SIREN's curvature, not the normals').
    let h = 3e-4f32;
    let mut worst = 0.0f64;
    for (v, n) in mesh.vertices.iter().zip(normals).step_by(97) {
        let p = [v.x as f32, v.y as f32, v.z as f32];
        let mut probes = vec![];
        for axis in 0..3 {
            for sign in [1.0f32, -1.0] {
                let mut q = p;
                q[axis] += sign * h;
                probes.push(q);
            }
        }
        let f = sdf_many(&m.net, &cond, &probes, 64, &m.device);
        let g = glam::DVec3::new(
            (f[0] - f[1]) as f64 / (2.0 * h as f64),
            (f[2] - f[3]) as f64 / (2.0 * h as f64),
            (f[4] - f[5]) as f64 / (2.0 * h as f64),
        );
        let angle = g
            .normalize()
            .dot(n.normalize())
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        worst = worst.max(angle);
    }
    assert!(
        worst < 1.0,
        "a normal {worst:.3} degrees off the SDF's gradient"
    );
}
