//! End-to-end tests of `imface synth`, `imface preprocess` and `imface demo`
//! through the real binary. The kit comes from $IMFACE_ICT or
//! ../shared/ict-facekit.
mod common;

use common::{imface, json, kit, small_config, synth, text};
use std::path::Path;

#[test]
fn synth_then_preprocess_writes_the_documented_outputs_and_skips_finished_scans() {
    let dir = tempfile::tempdir().unwrap();
    let (scans, samples) = (dir.path().join("scans"), dir.path().join("samples"));
    let kit = kit();
    let o = imface(&[
        "synth",
        "--ict",
        kit.to_str().unwrap(),
        "--identities",
        "2",
        "--seed",
        "3",
        "--expressions",
        "neutral,smile",
        "--out",
        scans.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(scans.join("002/models_reg/2_smile.obj").is_file());
    assert_eq!(
        json(&scans.join("synth.json"))["scans"]
            .as_array()
            .unwrap()
            .len(),
        4
    );
    let cfg = small_config(dir.path());
    let args = [
        "preprocess",
        "--input",
        scans.to_str().unwrap(),
        "--out",
        samples.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--jobs",
        "2",
    ];
    let o = imface(&args);
    assert!(o.status.success(), "{}", text(&o));
    let summary = json(&samples.join("summary.json"));
    assert_eq!(summary["scans_ok"], 4);
    assert_eq!(summary["scans_failed"], 0);
    let scan = &summary["scans"][0];
    for key in [
        "id",
        "identity",
        "expression",
        "status",
        "counts",
        "surface_samples",
        "free_samples",
        "seconds",
    ] {
        assert!(!scan[key].is_null(), "summary lacks {key}");
    }
    let d = samples.join("001/smile");
    for f in [
        "surface.npy",
        "free.npy",
        "mesh.obj",
        "landmarks.txt",
        "transform.json",
        "scan.json",
    ] {
        assert!(d.join(f).is_file(), "missing {f}");
    }
    let surface = imface_npy_rows(&d.join("surface.npy"));
    assert_eq!(surface, (5000, 6));
    assert_eq!(imface_npy_rows(&d.join("free.npy")), (1000, 7));
    // A second run skips the finished scans and leaves their files alone.
    let before = std::fs::metadata(d.join("surface.npy"))
        .unwrap()
        .modified()
        .unwrap();
    let o = imface(&args);
    assert!(o.status.success());
    assert_eq!(json(&samples.join("summary.json"))["scans_skipped"], 4);
    assert_eq!(
        std::fs::metadata(d.join("surface.npy"))
            .unwrap()
            .modified()
            .unwrap(),
        before
    );
    // --force redoes them, with the same samples (seeded per scan).
    let bytes = std::fs::read(d.join("free.npy")).unwrap();
    let mut forced = args.to_vec();
    forced.push("--force");
    assert!(imface(&forced).status.success());
    assert_eq!(json(&samples.join("summary.json"))["scans_skipped"], 0);
    assert_eq!(std::fs::read(d.join("free.npy")).unwrap(), bytes);
}

/// Shape of a `.npy` file, read from its header by hand.
fn imface_npy_rows(path: &Path) -> (usize, usize) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..6], b"\x93NUMPY");
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    let header = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
    assert!(header.contains("'descr': '<f4'"));
    let shape = header
        .split("'shape': (")
        .nth(1)
        .unwrap()
        .split(')')
        .next()
        .unwrap();
    let dims: Vec<usize> = shape
        .split(',')
        .map(|s| s.trim().parse().unwrap())
        .collect();
    assert_eq!(b.len() - 10 - hlen, dims[0] * dims[1] * 4);
    (dims[0], dims[1])
}

#[test]
fn a_bad_scan_fails_by_name_while_the_others_finish_with_exit_status_3() {
    let dir = tempfile::tempdir().unwrap();
    let scans = dir.path().join("scans");
    std::fs::create_dir_all(&scans).unwrap();
    // A generic directory: one good scan with sidecar landmarks, one broken.
    let src = dir.path().join("src");
    synth(&src, "1", "neutral");
    std::fs::copy(
        src.join("001/models_reg/1_neutral.obj"),
        scans.join("ann_neutral.obj"),
    )
    .unwrap();
    std::fs::copy(
        src.join("001/models_reg/1_neutral.landmarks.txt"),
        scans.join("ann_neutral.landmarks.txt"),
    )
    .unwrap();
    std::fs::write(scans.join("bob_smile.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 9\n").unwrap();
    std::fs::copy(
        src.join("001/models_reg/1_neutral.landmarks.txt"),
        scans.join("bob_smile.landmarks.txt"),
    )
    .unwrap();
    let out = dir.path().join("out");
    let cfg = small_config(dir.path());
    let o = imface(&[
        "preprocess",
        "--input",
        scans.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    let msg = text(&o);
    assert!(
        msg.contains("bob_smile.obj:3: face index 9 out of range"),
        "{msg}"
    );
    assert!(out.join("ann/neutral/scan.json").is_file());
    let summary = json(&out.join("summary.json"));
    assert_eq!(
        (
            summary["scans_ok"].as_u64(),
            summary["scans_failed"].as_u64()
        ),
        (Some(1), Some(1))
    );
}

#[test]
fn configuration_and_kit_errors_are_clear() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("typo.toml");
    let text_cfg = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/preprocess.toml"),
    )
    .unwrap()
    .replace("nose_depth_mm", "nose_dept_mm");
    std::fs::write(&cfg, text_cfg).unwrap();
    let o = imface(&[
        "preprocess",
        "--input",
        dir.path().to_str().unwrap(),
        "--out",
        dir.path().join("o").to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let msg = text(&o);
    assert!(
        msg.contains("typo.toml") && msg.contains("nose_dept_mm"),
        "{msg}"
    );
    let missing = dir.path().join("nowhere");
    let o = imface(&[
        "synth",
        "--ict",
        missing.to_str().unwrap(),
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let msg = text(&o);
    assert!(
        msg.contains("nowhere") && msg.contains("git clone") && msg.contains("ICT-FaceKit"),
        "{msg}"
    );
    let o = imface(&[
        "preprocess",
        "--input",
        missing.to_str().unwrap(),
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(
        text(&o).contains("nowhere: input is not a directory"),
        "{}",
        text(&o)
    );
}

/// The binary reads a relative `--ict` or `$IMFACE_ICT` against the directory it runs in, and
/// a miss names the absolute path it tried (issue 14).
#[test]
fn relative_kit_paths_are_read_from_the_current_directory() {
    let dir = tempfile::tempdir().unwrap();
    let kit = kit().canonicalize().unwrap();
    // A working directory whose relative path to the kit is known: the kit's parent.
    let parent = kit.parent().unwrap();
    let name = kit.file_name().unwrap().to_str().unwrap();
    let run = |args: &[&str], env: Option<&str>| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_imface"));
        c.args(args).current_dir(parent).env_remove("IMFACE_ICT");
        if let Some(v) = env {
            c.env("IMFACE_ICT", v);
        }
        c.output().unwrap()
    };
    let synth = |out: &str, extra: &[&str], env: Option<&str>| {
        let mut args = vec!["synth", "--identities", "1", "--expressions", "neutral"];
        args.extend_from_slice(extra);
        args.extend(["--out", out]);
        run(&args, env)
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let o = synth(a.to_str().unwrap(), &["--ict", name], None);
    assert!(o.status.success(), "{}", text(&o));
    let o = synth(b.to_str().unwrap(), &[], Some(name));
    assert!(o.status.success(), "{}", text(&o));
    let o = synth(b.to_str().unwrap(), &[], Some("no-such-kit"));
    assert_eq!(o.status.code(), Some(1));
    let tried = parent.join("no-such-kit");
    assert!(text(&o).contains(tried.to_str().unwrap()), "{}", text(&o));
}
