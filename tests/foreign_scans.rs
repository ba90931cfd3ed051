//! Scans as they come (issue 34): a held-out ICT face cropped narrower than the training
//! scans, fitted by the shipped model as a user fits it, keeps its fitted surface on the face
//! (no shell past the crop), and its outputs say which part the scan saw.
mod common;

use common::{held_out_neutral, imface, kit, text};
use glam::DVec3;
use imface_data::foreign::{Variant, make_foreign};
use imface_data::io::npy::read_npy;
use imface_data::io::{read_mesh, write_mesh};
use imface_data::landmarks::Landmarks;
use std::path::Path;

/// Held-out identity 901's neutral scan, cropped to `radius_mm`, as a generic scan directory
/// (mesh, sidecar landmarks, manifest) under `dir`.
fn cropped_scan(dir: &Path, radius_mm: f64) {
    let src = held_out_neutral(dir);
    let mesh = read_mesh(&src).unwrap();
    let landmarks = Landmarks::read_coordinates(&src.with_extension("landmarks.txt")).unwrap();
    let (crop, landmarks) =
        make_foreign(&mesh, &landmarks, &Variant::Crop { radius_mm }, 0, &src).unwrap();
    let raw = dir.join("raw");
    write_mesh(&raw.join("901-neutral.obj"), &crop).unwrap();
    landmarks
        .write(&raw.join("901-neutral.landmarks.txt"))
        .unwrap();
    std::fs::write(
        raw.join("manifest.csv"),
        "mesh,identity,expression,landmarks\n901-neutral.obj,901,neutral,901-neutral.landmarks.txt\n",
    )
    .unwrap();
}

/// Identity 901's neutral face uncropped, in the shipped model's normalised frame.
fn true_face(dir: &Path) -> imface_geometry::TriMesh {
    let src = dir.join("synth/901/models_reg/1_neutral.obj");
    let mut mesh = read_mesh(&src).unwrap();
    let landmarks = Landmarks::read_coordinates(&src.with_extension("landmarks.txt")).unwrap();
    let cfg = imface_data::preprocess::config::PreprocessConfig::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("models/ict-v5/preprocess.toml"),
    )
    .unwrap();
    let t =
        imface_data::preprocess::scan::normalising_transform(&landmarks.five(&src).unwrap(), &cfg);
    mesh.map_vertices(|v| t.apply(v));
    mesh
}

/// The share of `mesh`'s vertices farther than 10 mm from `truth`'s surface.
fn far_share(mesh: &imface_geometry::TriMesh, truth: &imface_geometry::TriMesh) -> f64 {
    let bvh = imface_geometry::partitioning::bvh::Bvh::new(truth);
    let far = mesh
        .vertices
        .iter()
        .filter(|v| bvh.closest(**v).unwrap().distance_squared.sqrt() > 0.1)
        .count();
    far as f64 / mesh.vertices.len() as f64
}

/// The distance from `p` to the nearest of `points`, by brute force.
fn nearest(points: &[DVec3], p: DVec3) -> f64 {
    points
        .iter()
        .map(|q| q.distance(p))
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn a_narrow_crop_is_fitted_without_a_shell_and_its_observed_part_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    cropped_scan(tmp.path(), 70.0);
    let p = |s: &str| tmp.path().join(s).to_string_lossy().into_owned();
    let (raw, fit) = (p("raw"), p("fit"));
    let o = imface(&[
        "fit",
        "--input",
        &raw,
        "--out",
        &fit,
        "--mesh",
        "64",
        "--observed",
        "--set",
        "steps=120",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let dir = tmp.path().join("fit/901/neutral");
    let mesh = read_mesh(&dir.join("mesh.obj")).unwrap();
    let observed = read_mesh(&dir.join("observed.obj")).unwrap();
    let support = read_npy(&dir.join("support.npy")).unwrap();
    assert_eq!((support.rows, support.cols), (mesh.vertices.len(), 2));
    // The scan as the fit saw it: the crop, preprocessed (normalised, 1 unit = 100 mm).
    let scan = read_mesh(&tmp.path().join("fit/preprocessed/901/neutral/mesh.obj")).unwrap();
    // Every observed vertex lies within 3 mm of the scan's surface, so within 3 mm plus the
    // scan's vertex spacing (under 2.5 mm on the ICT face) of one of its vertices.
    for v in &observed.vertices {
        let mm = 100.0 * nearest(&scan.vertices, *v);
        assert!(mm < 5.5, "an observed vertex {mm:.2} mm from the scan");
    }
    // The per-vertex record agrees with the observed mesh, and the crop leaves a real part of
    // the whole face to the model's completion (the 70 mm crop keeps about half of the face
    // the 100 mm training crop gives).
    let flagged = (0..support.rows)
        .filter(|&r| support.row(r)[1] == 1.0)
        .count();
    assert!(flagged >= observed.vertices.len(), "{flagged} flagged");
    let share = flagged as f64 / mesh.vertices.len() as f64;
    assert!((0.25..0.9).contains(&share), "observed share {share:.3}");
    for r in 0..support.rows {
        let [mm, flag] = [support.row(r)[0], support.row(r)[1]];
        assert!(flag == 0.0 || mm <= 3.0, "row {r}: observed at {mm} mm");
    }
    // No shell: the share of the fitted surface farther than 10 mm from the true face (the
    // uncropped scan, normalised as the fit's frame is) against the same fit with the samples
    // over no data kept and fitted jointly, as every fit made them before: the brim they
    // describe goes on from the crop's outline, a hood several centimetres wide.
    let old = p("fit_old");
    let o = imface(&[
        "fit",
        "--input",
        &raw,
        "--out",
        &old,
        "--mesh",
        "64",
        "--set",
        "steps=120",
        "--set",
        "support.drop_unsupported=false",
        "--set",
        "support.narrow_share=0",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let truth = true_face(tmp.path());
    let (now, before) = (
        far_share(&mesh, &truth),
        far_share(
            &read_mesh(&tmp.path().join("fit_old/901/neutral/mesh.obj")).unwrap(),
            &truth,
        ),
    );
    eprintln!(
        "far from the true face: {:.2} % now, {:.2} % with the boundary samples kept",
        100.0 * now,
        100.0 * before
    );
    assert!(
        now < 0.5 * before && now < 0.08,
        "far from the true face: {:.1} % of the fit's vertices, {:.1} % with the boundary samples kept",
        100.0 * now,
        100.0 * before
    );
    // The crop is narrow: its codes were fitted alone, then its network refined with them
    // held; fitted jointly instead, the codes follow the weights' shift and the completion
    // past the crop (the true face's part the crop lacks, to the fitted surface) is farther
    // from the true face.
    let fit_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("fit.json")).unwrap()).unwrap();
    let refined = &fit_json["refined"];
    assert_eq!(refined["joint"], false, "{refined}");
    assert_eq!(refined["steps_after_codes"], 100, "{refined}");
    let joint = p("fit_joint");
    let o = imface(&[
        "fit",
        "--input",
        &raw,
        "--out",
        &joint,
        "--mesh",
        "64",
        "--set",
        "steps=120",
        "--set",
        "support.narrow_share=0",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let joint_json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(tmp.path().join("fit_joint/901/neutral/fit.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(joint_json["refined"]["joint"], true, "{joint_json}");
    let completion = |fitted: &imface_geometry::TriMesh| {
        let on_scan = imface_geometry::partitioning::bvh::Bvh::new(&scan);
        let on_fit = imface_geometry::partitioning::bvh::Bvh::new(fitted);
        let past: Vec<f64> = truth
            .vertices
            .iter()
            .filter(|v| v.length() < 1.0)
            .filter(|v| on_scan.closest(**v).unwrap().distance_squared.sqrt() > 0.03)
            .map(|v| 100.0 * on_fit.closest(*v).unwrap().distance_squared.sqrt())
            .collect();
        assert!(
            past.len() > 500,
            "{} true vertices past the crop",
            past.len()
        );
        past.iter().sum::<f64>() / past.len() as f64
    };
    let joint_mesh = read_mesh(&tmp.path().join("fit_joint/901/neutral/mesh.obj")).unwrap();
    let (held, moved) = (completion(&mesh), completion(&joint_mesh));
    eprintln!("completion past the crop: {held:.2} mm codes first, {moved:.2} mm jointly");
    assert!(
        held < moved,
        "past the crop {held:.2} mm with the codes held, {moved:.2} mm fitted jointly"
    );
    // The render greys the completion out: its pixels are of two colours, skin and grey.
    let png = p("observed.png");
    let o = imface(&[
        "render",
        dir.join("mesh.obj").to_str().unwrap(),
        "--observed",
        "--out",
        &png,
        "--size",
        "64",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(Path::new(&png).is_file());
    // The error heatmap within the scan, through the program: against the crop, the fitted
    // face's vertices past the crop are painted grey and left out of the mean, so it is taken
    // over fewer vertices, and over a surface the fit matches, a smaller error.
    let vertex_error = |within: bool| -> (f64, usize) {
        let scan_file = tmp.path().join("fit/preprocessed/901/neutral/mesh.obj");
        let mut args: Vec<String> = vec![
            "render".into(),
            dir.join("mesh.obj").to_str().unwrap().to_string(),
            "--error-to".into(),
            scan_file.to_str().unwrap().into(),
            "--out".into(),
            p("heat.png"),
            "--size".into(),
            "64".into(),
        ];
        if within {
            args.push("--within-scan".into());
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = imface(&args);
        assert!(o.status.success(), "{}", text(&o));
        let t = text(&o);
        let line = t
            .lines()
            .find(|l| l.contains("mean vertex error"))
            .expect("the mean");
        let words: Vec<&str> = line.split_whitespace().collect();
        let at = |w: &str| words.iter().position(|x| *x == w).unwrap();
        (
            words[at("error") + 1].parse().unwrap(),
            words[at("over") + 1].parse().unwrap(),
        )
    };
    let ((all_mm, all_n), (within_mm, within_n)) = (vertex_error(false), vertex_error(true));
    assert_eq!(all_n, mesh.vertices.len());
    assert!(
        within_n < all_n && (within_n as f64) > 0.2 * all_n as f64,
        "{within_n} of {all_n}"
    );
    assert!(
        within_mm < all_mm,
        "{within_mm} mm within, {all_mm} mm over all"
    );
    // A preprocessed scan copied without its mesh is fitted and meshed all the same, named as
    // having no support file (nothing to tell its observed part by).
    let copied = tmp.path().join("copied/901/neutral");
    common::copy_files(&tmp.path().join("fit/preprocessed/901/neutral"), &copied);
    std::fs::remove_file(copied.join("mesh.obj")).unwrap();
    let o = imface(&[
        "fit",
        "--input",
        &p("copied"),
        "--out",
        &p("fit_copied"),
        "--mesh",
        "32",
        "--set",
        "steps=5",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("no support.npy written"), "{}", text(&o));
    assert!(tmp.path().join("fit_copied/901/neutral/mesh.obj").is_file());
    // A mesh without its support file is refused with the file named.
    let bare = p("bare.obj");
    write_mesh(Path::new(&bare), &mesh).unwrap();
    let o = imface(&["render", &bare, "--observed", "--out", &p("x.png")]);
    assert!(!o.status.success());
    assert!(text(&o).contains("support.npy"), "{}", text(&o));
}

#[test]
fn the_robustness_suite_runs_from_one_command() {
    // The suite at a toy size: one held-out face, the full crop and one narrower, a short fit.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("rob");
    let o = imface(&[
        "robustness",
        "--ict",
        kit().to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--identities",
        "1",
        "--expressions",
        "neutral",
        "--variants",
        "crop70",
        "--resolution",
        "32",
        "--eval-points",
        "3000",
        "--fit-set",
        "steps=20",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("robustness.json")).unwrap())
            .unwrap();
    let rows = rows.as_array().unwrap();
    // The full crop comes first even when not named: the changes are measured against it.
    let names: Vec<&str> = rows
        .iter()
        .map(|r| r["variant"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["full", "crop70"]);
    for r in rows {
        let fits: Vec<&str> = r["fits"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["fit"].as_str().unwrap())
            .collect();
        assert_eq!(fits, ["codes", "default"], "{r}");
    }
    let fit = |row: usize, k: usize| &rows[row]["fits"][k];
    // The full crop lacks nothing of itself; the crop lacks the face past 70 mm, and the
    // change of the full crop from itself is zero.
    assert!(fit(0, 1)["completion_mm"].is_null(), "{}", fit(0, 1));
    assert!(fit(1, 1)["completion_mm"].as_f64().unwrap() > 0.0);
    assert_eq!(fit(0, 1)["change_percent"].as_f64(), Some(0.0));
    assert!(fit(1, 1)["change_percent"].as_f64().is_some());
    let md = std::fs::read_to_string(out.join("robustness.md")).unwrap();
    assert!(md.contains("| crop70 | default | 1 |"), "{md}");
    // A variant the suite does not have is named with the ones it has.
    let o = imface(&[
        "robustness",
        "--ict",
        kit().to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--variants",
        "crop42",
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("crop42") && text(&o).contains("holes_eye"),
        "{}",
        text(&o)
    );
}
