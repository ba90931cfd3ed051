//! Scan names from a `manifest.csv` that are not path-safe (`john doe`): preprocessing writes
//! them to sanitised directories, and training and fitting still find them there; names that
//! would share a directory, and rows listed twice, are refused by name.
mod common;

use common::{TINY_MODEL, imface, json, synth, text};
use std::path::Path;

/// A generic scan directory with `manifest.csv` rows `mesh,identity,expression` over copies
/// of synth scans (the mesh and its landmark sidecar).
fn manifest_dir(scans: &Path, raw: &Path, rows: &[(&str, &str, &str)]) {
    std::fs::create_dir_all(raw).unwrap();
    let mut manifest = String::from("mesh,identity,expression\n");
    for (i, (source, identity, expression)) in rows.iter().enumerate() {
        let stem = format!("s{i}");
        let from = scans.join("001/models_reg");
        std::fs::copy(
            from.join(format!("{source}.obj")),
            raw.join(format!("{stem}.obj")),
        )
        .unwrap();
        std::fs::copy(
            from.join(format!("{source}.landmarks.txt")),
            raw.join(format!("{stem}.landmarks.txt")),
        )
        .unwrap();
        manifest += &format!("{stem}.obj,{identity},{expression}\n");
    }
    std::fs::write(raw.join("manifest.csv"), manifest).unwrap();
}

#[test]
fn names_with_spaces_are_preprocessed_trained_and_fitted() {
    let dir = tempfile::tempdir().unwrap();
    let p = |s: &str| dir.path().join(s).to_string_lossy().into_owned();
    synth(&dir.path().join("scans"), "1", "neutral,smile");
    manifest_dir(
        &dir.path().join("scans"),
        &dir.path().join("raw"),
        &[
            ("1_neutral", "john doe", "neutral"),
            ("2_smile", "john doe", "big smile"),
        ],
    );
    let o = imface(&["preprocess", "--input", &p("raw"), "--out", &p("samples")]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        dir.path()
            .join("samples/john_doe/big_smile/surface.npy")
            .is_file()
    );

    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/demo.toml");
    let mut args = vec![
        "train".to_string(),
        "--config".into(),
        config.into(),
        "--data".into(),
        p("samples"),
        "--out".into(),
        p("run"),
        "--epochs".into(),
        "1".into(),
    ];
    for s in TINY_MODEL.iter().chain(&["data.points_per_scan=64"]) {
        args.extend(["--set".into(), (*s).into()]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = imface(&args);
    assert!(o.status.success(), "{}", text(&o));
    let codes = std::fs::read_to_string(dir.path().join("run/codes.json")).unwrap();
    assert!(codes.contains("john doe/big smile"), "{codes}");

    let o = imface(&[
        "fit",
        "--model",
        &p("run"),
        "--input",
        &p("samples"),
        "--out",
        &p("fit"),
        "--steps",
        "2",
        "--set",
        "points_per_scan=64",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let summary = json(&dir.path().join("fit/summary.json"));
    let scans = summary["scans"].as_array().unwrap();
    assert_eq!(scans.len(), 2, "{summary}");
    assert!(scans.iter().all(|s| s["status"] == "ok"), "{summary}");
    // Fits land in the same directory names as the samples, so `eval` pairs them.
    assert!(dir.path().join("fit/john_doe/big_smile").is_dir());
}

#[test]
fn colliding_and_repeated_names_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let p = |s: &str| dir.path().join(s).to_string_lossy().into_owned();
    synth(&dir.path().join("scans"), "1", "neutral");
    let scans = dir.path().join("scans");
    manifest_dir(
        &scans,
        &dir.path().join("collide"),
        &[
            ("1_neutral", "a b", "neutral"),
            ("1_neutral", "a_b", "neutral"),
        ],
    );
    let o = imface(&["preprocess", "--input", &p("collide"), "--out", &p("out1")]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("manifest.csv:3: scans a b/neutral (row 2) and a_b/neutral would both be written to a_b/neutral"),
        "{t}"
    );
    assert!(!dir.path().join("out1/a_b").exists(), "nothing is written");

    manifest_dir(
        &scans,
        &dir.path().join("twice"),
        &[
            ("1_neutral", "ann", "neutral"),
            ("1_neutral", "ann", "neutral"),
        ],
    );
    let o = imface(&["preprocess", "--input", &p("twice"), "--out", &p("out2")]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("scan ann/neutral is listed twice"),
        "{}",
        text(&o)
    );
}
