//! Bad input and failing scans are named: a missing model or input, codes of another model,
//! scans without landmarks, config typos, codes tables that do not match, NaN samples, and a
//! scan whose loss diverges while the others finish.

use crate::common::{copy_files, imface, json, text};
use crate::{fit, fit_with, fixture, model, path};
use imface_data::io::npy::read_npy;
use std::path::{Path, PathBuf};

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
