//! Training over two processes on the loopback address (`--nodes 2 --node-rank R
//! --coordinator 127.0.0.1:PORT`): the same losses and weights as one process, a process
//! killed mid-run makes the other fail by name instead of hanging, and `--resume` continues
//! both.
mod common;

use common::{TINY_MODEL, imface, small_config, synth, text, training_sdf};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const SETTINGS: [&str; 3] = [
    "data.points_per_scan=128",
    "optim.batch_scans=3",
    "optim.checkpoint_every=1",
];

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn args(data: &Path, out: &Path, epochs: &str) -> Vec<String> {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/demo.toml");
    let mut a: Vec<String> = ["train", "--config", config, "--data"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    a.extend([
        data.display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "--epochs".into(),
        epochs.into(),
    ]);
    for s in TINY_MODEL.iter().chain(&SETTINGS) {
        a.extend(["--set".to_string(), s.to_string()]);
    }
    a
}

fn node(mut a: Vec<String>, rank: usize, port: u16, timeout: &str) -> Child {
    a.extend([
        "--nodes".to_string(),
        "2".into(),
        "--node-rank".into(),
        rank.to_string(),
        "--coordinator".into(),
        format!("127.0.0.1:{port}"),
        "--node-timeout".into(),
        timeout.into(),
    ]);
    Command::new(env!("CARGO_BIN_EXE_imface"))
        .args(&a)
        .env_remove("IMFACE_ICT")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn finish(child: Child, limit: Duration) -> std::process::Output {
    let start = Instant::now();
    let mut child = child;
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            child.kill().ok();
            panic!("a node hung for more than {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

/// (total, terms) per epoch of a run.
fn losses(run: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            let m = v.as_object().unwrap();
            // Every number but the timings: the total and each term.
            m.iter()
                .filter(|(k, _)| {
                    !["epoch", "lr", "seconds", "points_per_second"].contains(&k.as_str())
                })
                .map(|(_, v)| v.as_f64().unwrap())
                .collect()
        })
        .collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-5 * a.abs().max(b.abs()).max(1e-3)
}

#[test]
fn two_processes_train_as_one_and_fail_and_resume_together() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(&d.join("scans"), "2", "neutral,smile");
    let config = small_config(d);
    let o = imface(&[
        "preprocess",
        "--input",
        d.join("scans").to_str().unwrap(),
        "--out",
        d.join("samples").to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let data = d.join("samples");

    // One process.
    let one: Vec<String> = args(&data, &d.join("one"), "3");
    let one: Vec<&str> = one.iter().map(String::as_str).collect();
    let o = imface(&one);
    assert!(o.status.success(), "{}", text(&o));

    // Two processes: rank 1 first (it waits for rank 0), rank 1 given its own --out.
    let port = free_port();
    let r1 = node(args(&data, &d.join("rank1"), "3"), 1, port, "60");
    let r0 = node(args(&data, &d.join("two"), "3"), 0, port, "60");
    let (o0, o1) = (
        finish(r0, Duration::from_secs(300)),
        finish(r1, Duration::from_secs(60)),
    );
    assert!(o0.status.success(), "rank 0: {}", text(&o0));
    assert!(o1.status.success(), "rank 1: {}", text(&o1));
    assert!(!d.join("rank1").exists(), "only rank 0 writes the run");
    let (a, b) = (losses(&d.join("one")), losses(&d.join("two")));
    assert_eq!(a.len(), 3);
    for (ra, rb) in a.iter().zip(&b) {
        for (x, y) in ra.iter().zip(rb) {
            assert!(close(*x, *y), "losses {ra:?} vs {rb:?}");
        }
    }
    // The weights agree to 1e-5 through what they compute: SDF values (in units of the crop
    // radius, 100 mm) at points through the unit ball.
    let scans = ["001/neutral", "001/smile", "002/neutral", "002/smile"];
    let two = training_sdf(&d.join("two"), &scans);
    for (x, y) in training_sdf(&d.join("one"), &scans).iter().zip(two) {
        assert!((x - y).abs() < 1e-5, "sdf {x} vs {y}");
    }

    // Rank 1 killed after rank 0's first epoch: rank 0 fails by name within the timeout.
    let port = free_port();
    let mut r1 = node(args(&data, &d.join("rank1"), "400"), 1, port, "5");
    let r0 = node(args(&data, &d.join("killed"), "400"), 0, port, "5");
    let start = Instant::now();
    while !d.join("killed/metrics.jsonl").is_file() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no epoch finished"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    r1.kill().unwrap();
    r1.wait().unwrap();
    let o0 = finish(r0, Duration::from_secs(30));
    assert_eq!(o0.status.code(), Some(1), "{}", text(&o0));
    assert!(
        text(&o0).contains("rank 1 closed the connection"),
        "{}",
        text(&o0)
    );

    // Both resume from rank 0's checkpoint and finish.
    let resume = |rank: usize| {
        let mut a: Vec<String> = ["train", "--resume"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        a.push(d.join("killed").display().to_string());
        a.extend(["--epochs".into(), "3".into()]);
        node(a, rank, port, "60")
    };
    let done = json_epochs(&d.join("killed"));
    assert!(done < 3, "the kill came after epoch {done}");
    // The epochs finished before the kill, as written then (with their wall times): a resume
    // keeps them, a restart would write them anew.
    let before: Vec<String> = std::fs::read_to_string(d.join("killed/metrics.jsonl"))
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    let r1 = resume(1);
    let r0 = resume(0);
    let (o0, o1) = (
        finish(r0, Duration::from_secs(120)),
        finish(r1, Duration::from_secs(60)),
    );
    assert!(o0.status.success(), "rank 0: {}", text(&o0));
    assert!(o1.status.success(), "rank 1: {}", text(&o1));
    assert_eq!(losses(&d.join("killed")).len(), 3);
    // Resumed on two processes, the run is the one-process run never interrupted: the same
    // losses epoch by epoch and the same weights, to what two processes' sums round to (the
    // learning-rate schedule does not depend on the epochs asked for before its decay starts).
    // (Their records are read back and written again, so compare their wall times, which a
    // rerun of those epochs could not reproduce.)
    let after = std::fs::read_to_string(d.join("killed/metrics.jsonl")).unwrap();
    let seconds = |line: &str| -> f64 {
        serde_json::from_str::<serde_json::Value>(line).unwrap()["seconds"]
            .as_f64()
            .unwrap()
    };
    for (b, a) in before.iter().zip(after.lines()) {
        assert_eq!(
            seconds(b),
            seconds(a),
            "the resume ran an epoch before the kill again"
        );
    }
    let resumed = losses(&d.join("killed"));
    for (ra, rb) in a.iter().zip(&resumed) {
        for (x, y) in ra.iter().zip(rb) {
            assert!(close(*x, *y), "one process {ra:?} vs resumed on two {rb:?}");
        }
    }
    let resumed = training_sdf(&d.join("killed"), &scans);
    for (x, y) in training_sdf(&d.join("one"), &scans).iter().zip(resumed) {
        assert!(
            (x - y).abs() < 1e-5,
            "sdf {x} one process vs {y} resumed on two"
        );
    }
}

/// Epochs in a run's metrics so far.
fn json_epochs(run: &Path) -> usize {
    losses(run).len()
}
