//! `imface demo` end to end through the real binary: the README's first line as written (read
//! from the README, so this test fails whenever a newcomer copying that line would), run from the
//! workspace root with its `--out` moved to a temporary directory and the sizes of a run of
//! about a minute appended: every stage (synth, preprocess, train, the fits with the model it
//! trains and with the shipped one, meshes, the PCA baseline, evaluation, renders, report) on
//! 2 training identities, a tiny network for 2 epochs and 2 held-out scans. The default size
//! (12 identities, the paper's network, 48 epochs) takes 20-40 minutes on 2 cores, too long for
//! CI; its figures are in QUALITY.md.
mod common;

use common::{TINY_MODEL, json, small_config, text};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The arguments of the README's first command (`cargo run -- demo ...`), after `--`.
fn readme_demo_args() -> Vec<String> {
    let readme = std::fs::read_to_string(Path::new(ROOT).join("README.md")).unwrap();
    let block = readme
        .split("```")
        .nth(1)
        .expect("README.md opens with a code block");
    let line = block
        .lines()
        .skip(1) // the fence's language tag
        .map(|l| l.split('#').next().unwrap().trim())
        .find(|l| !l.is_empty())
        .expect("the README's first code block has a command");
    let words: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(
        words[..3],
        ["cargo", "run", "--"],
        "README.md's first command is not `cargo run -- ...`: {line}"
    );
    assert_eq!(words[3], "demo", "README.md's first command: {line}");
    words[3..].iter().map(|w| w.to_string()).collect()
}

/// The README's demo line with `--out` set to `out` and `extra` appended, run from the root.
fn demo(out: &Path, extra: &[String]) -> Output {
    let mut args = readme_demo_args();
    let at = args
        .iter()
        .position(|a| a == "--out")
        .expect("the README's demo line names --out");
    args[at + 1] = out.to_str().unwrap().to_string();
    args.extend(extra.iter().cloned());
    Command::new(env!("CARGO_BIN_EXE_imface"))
        .args(&args)
        .current_dir(ROOT)
        .env_remove("IMFACE_ICT")
        .output()
        .expect("the imface binary runs")
}

/// The sizes of a quick run.
fn quick(preprocess: &Path) -> Vec<String> {
    let mut args: Vec<String> = [
        "--identities",
        "2",
        "--held-out",
        "1",
        "--test-expressions",
        "neutral,smile",
        "--preprocess-config",
        preprocess.to_str().unwrap(),
        "--set",
        "optim.epochs=2",
        "--set",
        "data.points_per_scan=256",
        "--fit-set",
        "steps=10",
        "--fit-set",
        "points_per_scan=256",
        "--resolution",
        "48",
        "--eval-points",
        "5000",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for s in TINY_MODEL {
        args.extend(["--set".to_string(), s.to_string()]);
    }
    args
}

fn chamfer(metrics: &Value, method: &str) -> f64 {
    metrics[method]["chamfer_mm"]
        .as_f64()
        .unwrap_or_else(|| panic!("{method} has a Chamfer distance: {metrics}"))
}

#[test]
fn the_demo_runs_every_stage_reports_four_methods_and_a_rerun_reuses_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let extra = quick(&small_config(dir.path()));
    let o = demo(&out, &extra);
    assert!(o.status.success(), "{}", text(&o));

    let metrics = json(&out.join("metrics.json"));
    for method in ["imface", "shipped", "shipped_refined", "pca"] {
        let m = &metrics[method];
        assert_eq!(m["scans"], 2, "{method}: {m}");
        assert_eq!(m["failed"], 0, "{method}: {m}");
        let c = chamfer(&metrics, method);
        assert!(c.is_finite() && c > 0.0, "{method}: Chamfer {c}");
        let f = m["fscore"].as_f64().unwrap();
        assert!((0.0..=100.0).contains(&f), "{method}: F-score {f}");
        // The other measures (openings excluded, within the scan, and both after the robust
        // alignment) are reported for every method.
        for key in [
            "chamfer_openings_excluded_mm",
            "chamfer_within_scan_mm",
            "chamfer_robust_mm",
            "chamfer_robust_within_scan_mm",
        ] {
            let x = m[key].as_f64().unwrap();
            assert!(x.is_finite() && x > 0.0, "{method} {key}: {m}");
        }
    }
    assert_eq!(
        metrics["shipped"]["label"],
        imface_infer::shipped::DEFAULT_MODEL
    );
    // Each refined fit has a network of its own, only its generated weights stored; the
    // codes-only fits (the trained model's, the shipped model's by its codes) have none,
    // although `imface fit` refines by default.
    let scan_dirs = |fits: &str| {
        let mut scans = vec![];
        for id in std::fs::read_dir(out.join(fits)).unwrap() {
            let id = id.unwrap().path();
            if id.is_dir() && id.file_name().unwrap() != "preprocessed" {
                for scan in std::fs::read_dir(&id).unwrap() {
                    scans.push(scan.unwrap().path());
                }
            }
        }
        scans
    };
    let refined = scan_dirs("shipped/refined");
    assert_eq!(refined.len(), 2, "refined fits under shipped/refined");
    for scan in &refined {
        let model = scan.join("model");
        assert!(model.join("refined.json").is_file(), "{}", model.display());
        assert!(model.join("generated.bpk").is_file(), "{}", model.display());
    }
    for fits in ["fit", "shipped/fit"] {
        let scans = scan_dirs(fits);
        assert_eq!(scans.len(), 2, "fits under {fits}");
        for scan in scans {
            assert!(
                !scan.join("model").exists(),
                "{} has a network",
                scan.display()
            );
        }
    }
    eprintln!(
        "Chamfer: imface {:.3}, shipped {:.3}, shipped refined {:.3}, pca {:.3}",
        chamfer(&metrics, "imface"),
        chamfer(&metrics, "shipped"),
        chamfer(&metrics, "shipped_refined"),
        chamfer(&metrics, "pca")
    );
    // The methods' order at this size: the shipped model refined on each scan, then by its
    // codes alone, then PCA, then the tiny network trained for two epochs on two identities
    // (at the demo's full size that network comes before PCA: QUALITY.md, "The runs").
    // Each step is asserted with a margin of about half the gap measured at this size
    // (QUALITY.md, "Tests that prove it").
    let [refined, codes, pca, own] =
        ["shipped_refined", "shipped", "pca", "imface"].map(|m| chamfer(&metrics, m));
    assert!(
        refined < 0.97 * codes,
        "refined {refined} vs codes {codes}: {metrics}"
    );
    assert!(codes < 0.8 * pca, "codes {codes} vs PCA {pca}: {metrics}");
    assert!(
        pca < 0.8 * own,
        "PCA {pca} vs the demo's network {own}: {metrics}"
    );

    let shipped = imface_infer::shipped::DEFAULT_MODEL;
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "ImFace Chamfer".to_string(),
        format!("{shipped} Chamfer"),
        format!("{shipped}, refined Chamfer"),
        "PCA Chamfer".to_string(),
        "| mean, openings excluded |".to_string(),
        "| mean, within the scan |".to_string(),
        "| mean, robust alignment |".to_string(),
        "| mean, robust alignment, within the scan |".to_string(),
    ] {
        assert!(
            report.contains(&needle),
            "report.md lacks {needle:?}:\n{report}"
        );
    }
    // Every picture the report shows exists.
    for link in report.split("](").skip(1) {
        let file = &link[..link.find(')').unwrap()];
        assert!(out.join(file).is_file(), "report.md shows missing {file}");
    }
    assert!(
        report.contains(".png)"),
        "report.md shows no render:\n{report}"
    );
    for stage in [
        "train".to_string(),
        "fit (ImFace)".to_string(),
        format!("fit ({shipped})"),
        format!("fit ({shipped}, refined)"),
        "eval (PCA)".to_string(),
        "renders".to_string(),
    ] {
        assert!(
            metrics["timings_s"][&stage].is_number(),
            "no timing for {stage}: {metrics}"
        );
    }

    // A rerun finds every stage finished and reports the same figures.
    let again = demo(&out, &extra);
    assert!(again.status.success(), "{}", text(&again));
    let said = text(&again);
    assert!(said.contains("is finished"), "{said}");
    assert!(
        said.contains("0 held-out scans fitted (2 already done"),
        "{said}"
    );
    let rerun = json(&out.join("metrics.json"));
    for method in ["imface", "shipped", "shipped_refined", "pca"] {
        assert_eq!(
            chamfer(&rerun, method),
            chamfer(&metrics, method),
            "{method}"
        );
    }
}
