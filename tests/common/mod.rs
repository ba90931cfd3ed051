//! Helpers shared by the end-to-end tests: the kit, and running the binary.
#![allow(dead_code)] // each test file uses its own subset

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn kit() -> PathBuf {
    imface_data::ict::workspace_kit_dir()
}

/// Runs `imface` with `args`, without the caller's $IMFACE_ICT (tests pass `--ict`).
pub fn imface(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_imface"))
        .args(args)
        .env_remove("IMFACE_ICT")
        .output()
        .expect("the imface binary runs")
}

/// stdout then stderr.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The files directly in `from` copied into `to` (created): a model or scan directory to alter.
pub fn copy_files(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        if entry.file_type().unwrap().is_file() {
            std::fs::copy(entry.path(), to.join(entry.file_name())).unwrap();
        }
    }
}

/// `imface synth` of the kit into `out`, asserting that it succeeds.
pub fn synth(out: &Path, identities: &str, expressions: &str) {
    let kit = kit();
    let o = imface(&[
        "synth",
        "--ict",
        kit.to_str().unwrap(),
        "--identities",
        identities,
        "--expressions",
        expressions,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
}

/// Held-out identity 901's neutral scan (never trained on by the shipped model), synthesised
/// under `<dir>/synth`; returns its mesh file, whose `.landmarks.txt` sidecar lies beside it.
pub fn held_out_neutral(dir: &Path) -> PathBuf {
    let synth = dir.join("synth");
    let o = imface(&[
        "synth",
        "--ict",
        kit().to_str().unwrap(),
        "--identities",
        "1",
        "--first-identity",
        "901",
        "--expressions",
        "neutral",
        "--out",
        synth.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    synth.join("901/models_reg/1_neutral.obj")
}

/// configs/preprocess.toml with few samples (5,000 surface, 1,000 free), written into `dir`.
pub fn small_config(dir: &Path) -> PathBuf {
    let cfg = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/preprocess.toml"),
    )
    .unwrap()
    .replace("surface = 250000", "surface = 5000")
    .replace("free = 15000", "free = 1000");
    let path = dir.join("small.toml");
    std::fs::write(&path, cfg).unwrap();
    path
}

/// `--set` values of a tiny network (width 8, one hidden SIREN layer), for tests that train
/// through the binary in seconds.
pub const TINY_MODEL: [&str; 6] = [
    "model.siren.width=8",
    "model.siren.hidden_layers=1",
    "model.fusion.width=8",
    "model.hypernet.width=8",
    "model.landmark_net.width=8",
    "model.embeddings.dim=8",
];

/// A run's SDF for each of `scans`' training codes at 512 fixed points through the unit ball:
/// how tests compare weights (burnpack files carry random parameter ids, so bytes differ).
pub fn training_sdf(run: &Path, scans: &[&str]) -> Vec<f32> {
    use imface_model::backend::{BackendKind, Precision, device};
    let device = device(BackendKind::Flex, Precision::F32).unwrap();
    let model = imface_infer::trained::TrainedModel::load(run, &device).unwrap();
    let points: Vec<[f32; 3]> = (0..512)
        .map(|i| {
            let t = i as f32 / 512.0;
            [
                (t * 37.0).sin() * 0.8,
                (t * 23.0).cos() * 0.8,
                t * 1.6 - 0.8,
            ]
        })
        .collect();
    let mut out = vec![];
    for scan in scans {
        let codes = model.training_codes(scan).unwrap();
        let cond = model.condition(&[&codes]);
        out.extend(imface_model::parallel::sdf_many(
            &model.net, &cond, &points, 512, &device,
        ));
    }
    out
}
