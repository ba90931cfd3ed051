//! End-to-end tests of `imface train` and `imface mesh` through the binary.
mod common;

use common::{imface, json, synth, text};
use imface_infer::shipped::DEFAULT_MODEL;

#[test]
fn train_resume_and_mesh_through_the_cli() {
    let dir = tempfile::tempdir().unwrap();
    let p = |s: &str| dir.path().join(s).to_string_lossy().into_owned();
    synth(&dir.path().join("scans"), "1", "neutral,smile");
    let o = imface(&["preprocess", "--input", &p("scans"), "--out", &p("samples")]);
    assert!(o.status.success(), "{}", text(&o));
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/demo.toml");
    let train = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "--set",
            "data.points_per_scan=64",
            "--set",
            "optim.checkpoint_every=1",
        ];
        args.extend_from_slice(extra);
        imface(&args)
    };
    let o = train(&[
        "--config",
        config,
        "--data",
        &p("samples"),
        "--out",
        &p("run"),
        "--epochs",
        "1",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(json(&dir.path().join("run/summary.json"))["epochs"], 1);
    // Training again into the finished run is refused; --resume extends it.
    let o = train(&[
        "--config",
        config,
        "--data",
        &p("samples"),
        "--out",
        &p("run"),
        "--epochs",
        "1",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("already holds a training run"),
        "{}",
        text(&o)
    );
    let o = train(&["--resume", &p("run"), "--epochs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(json(&dir.path().join("run/summary.json"))["epochs"], 2);
    // stderr is not a terminal here: no bar, but one log line per epoch with the loss terms,
    // the speed and the time left (none after the last epoch).
    let log = String::from_utf8_lossy(&o.stderr);
    let line = log
        .lines()
        .find(|l| l.contains("epoch done"))
        .unwrap_or_else(|| panic!("no epoch line in {log}"));
    for field in [
        "epoch=2",
        "of=2",
        "sdf=",
        "eikonal=",
        "points_per_second=",
        "left=0s",
    ] {
        assert!(line.contains(field), "{field} missing from {line}");
    }
    // A resumed run keeps its own config; --epochs cannot shorten it.
    let o = train(&["--resume", &p("run"), "--config", config]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("cannot be used with"), "{}", text(&o));
    let o = train(&["--resume", &p("run"), "--epochs", "1"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("has trained 2 epochs already; --epochs 1 cannot shorten it"),
        "{}",
        text(&o)
    );
    // A truncated newest checkpoint: resuming falls back to the one before it, saying so.
    let newest = dir.path().join("run/checkpoints/epoch-000002/model.bpk");
    let bytes = std::fs::read(&newest).unwrap();
    std::fs::write(&newest, &bytes[..bytes.len() / 2]).unwrap();
    let o = train(&["--resume", &p("run"), "--epochs", "3"]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("epoch-000002: unreadable model.bpk"), "{t}");
    assert!(t.contains("resuming from the older checkpoint"), "{t}");
    assert_eq!(json(&dir.path().join("run/summary.json"))["epochs"], 3);
    // A typo in --set is named.
    let o = train(&[
        "--config",
        config,
        "--out",
        &p("typo"),
        "--set",
        "optim.epoch=3",
    ]);
    assert!(text(&o).contains("epoch"), "{}", text(&o));
    assert_eq!(o.status.code(), Some(1));

    // A warm start from the shipped model, by name: it was trained on synth identity 001 too,
    // so it brings its network and the codes of both of this run's scans, and the first epoch
    // fits far better than the cold start's first epoch above.
    let warm = |out: &str, from: &str| {
        train(&[
            "--config",
            config,
            "--data",
            &p("samples"),
            "--out",
            &p(out),
            "--epochs",
            "1",
            "--init-from",
            from,
        ])
    };
    let o = warm("warm", DEFAULT_MODEL);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("warm start")
            && t.contains("identities_copied=1")
            && t.contains("expressions_copied=2"),
        "{t}"
    );
    let first = |run: &str| {
        json(&dir.path().join(run).join("summary.json"))["history"][0]["total"]
            .as_f64()
            .unwrap()
    };
    let (warm_total, cold_total) = (first("warm"), first("run"));
    println!("first epoch: warm {warm_total}, cold {cold_total}");
    assert!(
        warm_total < 0.5 * cold_total,
        "first epoch: warm {warm_total}, cold {cold_total}"
    );
    let o = warm("warm-nowhere", "no-such-model");
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("no-such-model"), "{}", text(&o));

    let o = imface(&[
        "mesh",
        "--model",
        &p("run"),
        "--scan",
        "001/smile",
        "--out",
        &p("m.ply"),
        "--resolution",
        "32",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(imface_data::io::read_mesh(&dir.path().join("m.ply")).is_ok());
    let o = imface(&[
        "mesh",
        "--model",
        &p("run"),
        "--scan",
        "001/grin",
        "--out",
        &p("x.ply"),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("001/grin: neither a codes file") && text(&o).contains("training scan"),
        "{}",
        text(&o)
    );
    let o = imface(&[
        "mesh",
        "--model",
        &p("nowhere"),
        "--scan",
        "001/smile",
        "--out",
        &p("x.ply"),
    ]);
    assert!(text(&o).contains("nowhere"), "{}", text(&o));
}
