//! `imface check-grad` through the real binary: both input-gradient modes are checked.

mod common;

use common::{imface, text};

#[test]
fn check_grad_checks_both_modes_and_passes() {
    let o = imface(&["check-grad", "--preset", "tiny", "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let reports: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let modes: Vec<&str> = reports
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["input_gradients"].as_str().unwrap())
        .collect();
    assert_eq!(modes, ["reverse", "forward"]);
    for r in reports.as_array().unwrap() {
        let report = &r["report"];
        assert_eq!(report["passed"], true, "{report}");
        assert!(report["input_gradient_error"].as_f64().unwrap() < 1e-5);
    }
    let o = imface(&["check-grad", "--preset", "tiny", "--mode", "sideways"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("sideways"), "{}", text(&o));
}

/// Printing into a closed pipe (`imface model-info | head -0`) ends the program as SIGPIPE
/// ends any command-line tool, after its file is written; Rust's default would panic.
#[cfg(unix)]
#[test]
fn a_closed_pipe_ends_quietly_after_the_outputs_are_written() {
    use std::os::unix::process::ExitStatusExt;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("info.json");
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_imface"))
        .args(["model-info", "--preset", "tiny", "--out"])
        .arg(&out)
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(o.status.signal(), Some(13), "{:?}: {stderr}", o.status);
    assert!(out.is_file());
}
