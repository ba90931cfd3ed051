//! End-to-end tests of `imface baseline`, `imface eval` and `imface render`
//! through the real binary, on ICT-FaceKit synth scans (the kit comes from
//! $IMFACE_ICT or ../shared/ict-facekit).
mod common;

use common::{imface, kit, text};
use std::path::Path;

fn ok(args: &[&str]) -> String {
    let o = imface(args);
    assert!(o.status.success(), "imface {args:?} failed: {}", text(&o));
    text(&o)
}

#[test]
fn baseline_fit_eval_and_render_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let p = |s: &str| dir.path().join(s).to_string_lossy().into_owned();
    let kit = kit();
    ok(&[
        "synth",
        "--ict",
        kit.to_str().unwrap(),
        "--identities",
        "5",
        "--seed",
        "7",
        "--expressions",
        "neutral,smile,mouth_stretch",
        "--out",
        &p("scans"),
    ]);
    let cfg = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/preprocess.toml"),
    )
    .unwrap()
    .replace("surface = 250000", "surface = 2000")
    .replace("free = 15000", "free = 500");
    std::fs::write(dir.path().join("small.toml"), cfg).unwrap();
    ok(&[
        "preprocess",
        "--input",
        &p("scans"),
        "--out",
        &p("pre"),
        "--config",
        &p("small.toml"),
    ]);
    let mut ids: Vec<String> = std::fs::read_dir(dir.path().join("scans"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().join("models_reg").is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    ids.sort();
    let test_id = ids.last().unwrap().clone();

    // The baseline: built without the test identity, fitted to it.
    let out = ok(&[
        "baseline",
        "build",
        "--input",
        &p("scans"),
        "--out",
        &p("model"),
        "--exclude-identities",
        &test_id,
    ]);
    assert!(out.contains("3 identity + "), "{out}");
    let header: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("model/pca.json")).unwrap())
            .unwrap();
    assert_eq!(header["format"], "imface-pca/1");
    assert_eq!(header["training_identities"], 4);
    ok(&[
        "baseline",
        "fit",
        "--model",
        &p("model"),
        "--gt",
        &p("pre"),
        "--identities",
        &test_id,
        "--out",
        &p("pred"),
    ]);
    for e in ["neutral", "smile", "mouth_stretch"] {
        assert!(
            dir.path()
                .join(format!("pred/{test_id}/{e}/mesh.obj"))
                .is_file()
        );
    }

    // Eval needs matching sets: the ground truth has all five identities.
    let o = imface(&[
        "eval",
        "--pred",
        &p("pred"),
        "--gt",
        &p("pre"),
        "--points",
        "20000",
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("no reconstruction") && text(&o).contains("--allow-missing"),
        "{}",
        text(&o)
    );
    let out = ok(&[
        "eval",
        "--pred",
        &p("pred"),
        "--gt",
        &p("pre"),
        "--points",
        "20000",
        "--allow-missing",
        "--out",
        &p("metrics"),
    ]);
    assert!(out.contains("3 scans"), "{out}");
    let m: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("metrics/metrics.json")).unwrap(),
    )
    .unwrap();
    let chamfer = m["mean"]["chamfer_mm"].as_f64().unwrap();
    let fscore = m["mean"]["fscore"].as_f64().unwrap();
    // A held-out ICT identity from a 4-identity PCA: about 3 mm (a
    // training identity fits to about 0.5 mm).
    assert!(chamfer > 0.0 && chamfer < 6.0, "Chamfer {chamfer} mm");
    assert!((0.0..=100.0).contains(&fscore));
    assert_eq!(m["scans"].as_array().unwrap().len(), 3);
    let csv = std::fs::read_to_string(dir.path().join("metrics/metrics.csv")).unwrap();
    assert!(csv.starts_with("id,chamfer_mm") && csv.contains("\nmean,"));
    assert!(dir.path().join("metrics/metrics.md").is_file());

    // Self-evaluation: the ground truth against itself is perfect.
    let out = ok(&[
        "eval",
        "--pred",
        &p("pre"),
        "--gt",
        &p("pre"),
        "--points",
        "20000",
        "--out",
        &p("self"),
    ]);
    assert!(
        out.contains("Chamfer 0.000 mm") && out.contains("100.00 %"),
        "{out}"
    );

    // Render: shaded, and a heatmap against the ground truth.
    let gt = p(&format!("pre/{test_id}/smile/mesh.obj"));
    let pred = p(&format!("pred/{test_id}/smile/mesh.obj"));
    ok(&[
        "render",
        &gt,
        &pred,
        "--out",
        &p("shaded.png"),
        "--size",
        "128",
    ]);
    ok(&[
        "render",
        &pred,
        "--error-to",
        &gt,
        "--out",
        &p("heat.png"),
        "--size",
        "128",
    ]);
    for f in ["shaded.png", "heat.png"] {
        let bytes = std::fs::read(dir.path().join(f)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f}");
    }
}

#[test]
fn bad_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = |s: &str| dir.path().join(s).to_string_lossy().into_owned();
    let o = imface(&["eval", "--pred", &p("none"), "--gt", &p("none2")]);
    assert!(
        !o.status.success() && text(&o).contains("none"),
        "{}",
        text(&o)
    );
    std::fs::write(dir.path().join("broken.obj"), "v 1 2\n").unwrap();
    let o = imface(&["render", &p("broken.obj"), "--out", &p("x.png")]);
    assert!(
        !o.status.success() && text(&o).contains("broken.obj"),
        "{}",
        text(&o)
    );
    assert!(!dir.path().join("x.png").exists());
    // Out-of-range eval and synth settings are refused, naming the flag.
    for args in [
        vec!["eval", "--pred", "a", "--gt", "b", "--points", "0"],
        vec!["eval", "--pred", "a", "--gt", "b", "--threshold-mm", "-1"],
        vec!["eval", "--pred", "a", "--gt", "b", "--threshold-mm", "nan"],
        vec!["eval", "--pred", "a", "--gt", "b", "--mm-per-unit", "0"],
        vec!["synth", "--out", "s", "--identities", "0"],
    ] {
        let o = imface(&args);
        let flag = args[args.len() - 2];
        assert!(
            !o.status.success() && text(&o).contains(flag) && !text(&o).contains("panicked"),
            "{args:?}: {}",
            text(&o)
        );
    }
    // Out-of-range render settings are refused before any mesh is read or picture made.
    std::fs::write(
        dir.path().join("tri.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    )
    .unwrap();
    // A ground truth without triangles is blamed on the ground truth.
    std::fs::write(dir.path().join("cloud.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap();
    let o = imface(&[
        "render",
        &p("tri.obj"),
        "--error-to",
        &p("cloud.obj"),
        "--out",
        &p("e.png"),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("cloud.obj: the ground truth of --error-to has no triangles"),
        "{}",
        text(&o)
    );
    for (flag, value, named) in [
        ("--size", "4000000000", "--size"),
        ("--size", "0", "--size"),
        ("--max-mm", "-5", "--max-mm"),
        ("--max-mm", "nan", "--max-mm"),
        ("--mm-per-unit", "0", "--mm-per-unit"),
    ] {
        let o = imface(&["render", &p("tri.obj"), "--out", &p("y.png"), flag, value]);
        assert!(
            !o.status.success() && text(&o).contains(named) && !text(&o).contains("panicked"),
            "{flag} {value}: {}",
            text(&o)
        );
        assert!(!dir.path().join("y.png").exists());
    }
    let o = imface(&[
        "baseline",
        "fit",
        "--model",
        &p("nomodel"),
        "--gt",
        &p("g"),
        "--out",
        &p("o"),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("pca.json"),
        "{}",
        text(&o)
    );
}
