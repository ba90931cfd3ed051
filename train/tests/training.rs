//! Training on a few preprocessed ICT synth scans with a tiny network.
//! The kit comes from $IMFACE_ICT or ../shared/ict-facekit.
use burn::tensor::{Tensor, TensorData};
use imface_data::expressions::ExpressionTable;
use imface_data::ict::IctKit;
use imface_data::io::npy::read_npy;
use imface_data::preprocess::{PreprocessConfig, RunOptions, run};
use imface_data::sources::discover;
use imface_data::sources::ict_synth::{SynthOptions, synthesize};
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::{ImFace, ModelConfig};
use imface_train::metrics::TERMS;
use imface_train::trainer::{load_trained, seeded};
use imface_train::{TrainConfig, TrainOptions, train};
use std::path::Path;
use std::sync::OnceLock;

/// Preprocessed data shared by the tests: 2 identities x 3 expressions.
fn data() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let kit_dir = imface_data::ict::workspace_kit_dir();
        let kit =
            IctKit::load(&kit_dir).unwrap_or_else(|e| panic!("these tests need the kit: {e}"));
        let dir = tempfile::tempdir().unwrap();
        let scans = dir.path().join("scans");
        let opts = SynthOptions {
            identities: 2,
            first_identity: 1,
            seed: 0,
            expressions: "neutral,smile,mouth_stretch".into(),
            table: ExpressionTable::default_table(),
        };
        synthesize(&kit, &opts, &scans).unwrap();
        let mut cfg = PreprocessConfig::default();
        cfg.samples.surface = 4000;
        cfg.samples.free = 1000;
        let s = run(
            &discover(&scans).unwrap(),
            &dir.path().join("samples"),
            &cfg,
            &RunOptions::default(),
        )
        .unwrap();
        assert_eq!(s.scans_ok, 6);
        dir
    })
    .path()
}

fn config(out: &Path, epochs: usize) -> TrainConfig {
    let text = format!(
        r#"
[data]
dir = {:?}
points_per_scan = 256
surface_fraction = 0.8
[optim]
lr = 3e-3
decay_start = 1000
decay_every = 10
decay_factor = 0.95
epochs = {epochs}
batch_scans = 3
seed = 4
checkpoint_every = 2
[output]
dir = {:?}
"#,
        data().join("samples").display().to_string(),
        out.display().to_string()
    );
    let mut c = TrainConfig::parse(&text, "test", &[]).unwrap();
    c.model = ModelConfig::tiny();
    c
}

#[test]
fn a_tiny_run_lowers_the_losses_and_writes_a_self_contained_run() {
    let out = tempfile::tempdir().unwrap();
    let run_dir = out.path().join("run");
    let s = train(&config(&run_dir, 100), &TrainOptions::default()).unwrap();
    assert_eq!(s.epochs, 100);
    assert_eq!(s.steps, 200);
    let (first, last) = (&s.history[0], s.history.last().unwrap());
    assert!(
        last.total < 0.5 * first.total,
        "total {} -> {}",
        first.total,
        last.total
    );
    for t in [
        "sdf",
        "normal",
        "eikonal",
        "landmark_generation",
        "landmark_consistency",
    ] {
        assert!(
            last.term(t) < first.term(t),
            "{t}: {} -> {}",
            first.term(t),
            last.term(t)
        );
    }
    for f in [
        "config.toml",
        "codes.json",
        "template_landmarks.json",
        "model.bpk",
        "metrics.jsonl",
        "loss.png",
        "summary.json",
    ] {
        assert!(run_dir.join(f).is_file(), "run lacks {f}");
    }
    let lines = std::fs::read_to_string(run_dir.join("metrics.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 100);
    let line: serde_json::Value = serde_json::from_str(lines.lines().next().unwrap()).unwrap();
    for t in TERMS {
        assert!(line[t].is_f64(), "metrics line lacks {t}");
    }
    // The trained SDF vanishes on the training surface, unlike a fresh network's.
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    let (cfg, trained) = load_trained(&run_dir, &dev).unwrap();
    // Drawn under the trainer's lock, so as not to disturb a run starting on another thread.
    let fresh = seeded(&dev, 99, || ImFace::new(&cfg.model, &dev));
    let codes: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("codes.json")).unwrap())
            .unwrap();
    let scan = codes["scans"]
        .as_array()
        .unwrap()
        .iter()
        .position(|n| n == "001/smile")
        .unwrap();
    let sdir = data().join("samples/001/smile");
    let (surface, free) = (
        read_npy(&sdir.join("surface.npy")).unwrap(),
        read_npy(&sdir.join("free.npy")).unwrap(),
    );
    let tensor = |a: &imface_data::io::npy::Array2| {
        let xyz: Vec<f32> = (0..1000).flat_map(|r| a.row(r)[..3].to_vec()).collect();
        Tensor::<3>::from_data(TensorData::new(xyz, [1, 1000, 3]), &dev)
    };
    let (on, off) = (tensor(&surface), tensor(&free));
    let off_gt: Vec<f32> = (0..1000).map(|r| free.row(r)[3]).collect();
    let off_gt = Tensor::<2>::from_data(TensorData::new(off_gt, [1, 1000]), &dev);
    let (z_exp, z_id) = trained.codes.lookup(&[scan], &[0]);
    let eval =
        |net: &ImFace, p: &Tensor<3>| net.sdf(p.clone(), z_exp.clone(), z_id.clone(), &[false]);
    let mean = |t: Tensor<2>| t.abs().mean().into_scalar::<f32>();
    // The network starts near s = 0 everywhere (TempNet's last layer is zero), so the
    // test is the free points: their error must fall, and the surface must be the
    // zero set of a field that is not flat.
    let (err_before, err_after) = (
        mean(eval(&fresh, &off) - off_gt.clone()),
        mean(eval(&trained.net, &off) - off_gt.clone()),
    );
    let (on_after, off_after) = (
        mean(eval(&trained.net, &on)),
        mean(eval(&trained.net, &off)),
    );
    println!(
        "free-point error {err_before} -> {err_after}; trained |s| on {on_after}, off {off_after}"
    );
    assert!(
        err_after < 0.5 * err_before,
        "free-point error {err_before} -> {err_after}"
    );
    assert!(
        on_after < 0.3 * off_after,
        "|s| on the surface {on_after}, off it {off_after}"
    );
    // A second plain run into the same directory is refused.
    let err = train(&config(&run_dir, 100), &TrainOptions::default()).unwrap_err();
    assert!(format!("{err:#}").contains("already holds a training run"));
}

#[test]
fn resume_matches_an_uninterrupted_run() {
    let out = tempfile::tempdir().unwrap();
    let whole = train(
        &config(&out.path().join("whole"), 6),
        &TrainOptions::default(),
    )
    .unwrap();
    let part_dir = out.path().join("part");
    let first = train(&config(&part_dir, 4), &TrainOptions::default()).unwrap();
    assert_eq!(first.epochs, 4);
    // What a run killed while writing leaves behind: a temporary in the run and in the
    // checkpoints, a half-written checkpoint directory.
    let leftovers = [
        part_dir.join(".imface-a1b2c3.tmp"),
        part_dir.join("checkpoints/.imface-d4e5f6.tmp"),
        part_dir.join("checkpoints/.epoch-000009.partial/.imface-g7h8i9.tmp"),
    ];
    for f in &leftovers {
        std::fs::create_dir_all(f.parent().unwrap()).unwrap();
        std::fs::write(f, b"half").unwrap();
    }
    let rest = train(
        &config(&part_dir, 6),
        &TrainOptions {
            resume: true,
            progress: false,
            node: None,
        },
    )
    .unwrap();
    assert_eq!(rest.history.len(), 6);
    for f in &leftovers {
        assert!(!f.exists(), "{} survived the resume", f.display());
    }
    assert!(!part_dir.join("checkpoints/.epoch-000009.partial").exists());
    // The run's config now says how far it was trained.
    let written = std::fs::read_to_string(part_dir.join("config.toml")).unwrap();
    assert!(written.contains("\nepochs = 6\n"), "{written}");
    for (a, b) in whole.history.iter().zip(&rest.history) {
        let rel = (a.total - b.total).abs() / a.total.abs();
        assert!(
            rel < 1e-5,
            "epoch {}: {} vs {} ({rel})",
            a.epoch,
            a.total,
            b.total
        );
    }
    // A truncated newest checkpoint is passed over for the one before it.
    let truncate = |epoch: &str| {
        let path = part_dir.join(format!("checkpoints/{epoch}/model.bpk"));
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    };
    let kept: Vec<String> = {
        let mut k: Vec<String> = std::fs::read_dir(part_dir.join("checkpoints"))
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .filter(|n| n.starts_with("epoch-"))
            .collect();
        k.sort();
        k
    };
    assert_eq!(kept, ["epoch-000004", "epoch-000006"]);
    truncate("epoch-000006");
    let resumed = |epochs| {
        train(
            &config(&part_dir, epochs),
            &TrainOptions {
                resume: true,
                progress: false,
                node: None,
            },
        )
    };
    let again = resumed(7).unwrap();
    assert_eq!(again.epochs, 7);
    // Epochs 5 and 6 were redone from epoch 4's checkpoint: the same losses as the first time.
    let rel = (again.history[5].total - rest.history[5].total).abs() / rest.history[5].total;
    assert!(rel < 1e-5, "{rel}");
    // With every kept checkpoint unreadable, the error names each.
    for epoch in ["epoch-000006", "epoch-000007"] {
        truncate(epoch);
    }
    let msg = format!("{:#}", resumed(8).unwrap_err());
    assert!(
        msg.contains("no usable checkpoint")
            && msg.contains("epoch-000007")
            && msg.contains("epoch-000006"),
        "{msg}"
    );
}

#[test]
fn a_missing_data_directory_is_named() {
    let out = tempfile::tempdir().unwrap();
    let mut c = config(&out.path().join("r"), 1);
    c.data.dir = out.path().join("no-such-data");
    let err = format!("{:#}", train(&c, &TrainOptions::default()).unwrap_err());
    assert!(
        err.contains("no-such-data") && err.contains("does not exist"),
        "{err}"
    );
}

#[test]
fn two_devices_train_like_one() {
    // Data parallelism over two flex devices (standing in for two GPUs): each
    // batch's parts are spread over both and the gradients summed on the first, so the loss
    // sequence is the one-device sequence up to float rounding.
    let out = tempfile::tempdir().unwrap();
    let one = train(
        &config(&out.path().join("one"), 3),
        &TrainOptions::default(),
    )
    .unwrap();
    let mut cfg = config(&out.path().join("two"), 3);
    cfg.backend.devices = vec!["flex".into(), "flex".into()];
    let two = train(&cfg, &TrainOptions::default()).unwrap();
    for (a, b) in one.history.iter().zip(&two.history) {
        let rel = (a.total - b.total).abs() / a.total.abs();
        assert!(
            rel < 1e-4,
            "epoch {}: {} vs {} ({rel})",
            a.epoch,
            a.total,
            b.total
        );
    }
    let mut bad = config(&out.path().join("bad"), 1);
    bad.backend.devices = vec!["flex:3".into()];
    let e = train(&bad, &TrainOptions::default()).unwrap_err();
    assert!(format!("{e:#}").contains("flex:3"), "{e:#}");
}
