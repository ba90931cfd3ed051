//! Training on a few preprocessed ICT synth scans with a tiny network.
//! The kit comes from $IMFACE_ICT or ../shared/ict-facekit.
use burn::module::Module;
use burn::tensor::{Tensor, TensorData};
use imface_data::expressions::ExpressionTable;
use imface_data::ict::IctKit;
use imface_data::io::npy::read_npy;
use imface_data::preprocess::{config::PreprocessConfig, run::RunOptions, run::run};
use imface_data::sources::discover;
use imface_data::sources::ict_synth::{SynthOptions, synthesize};
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::{config::ModelConfig, imface::ImFace};
use imface_run::code_names::CodeNames;
use imface_run::config::TrainConfig;
use imface_run::load::{load_trained, seeded};
use imface_train::metrics::TERMS;
use imface_train::warm_start::warm_start;
use imface_train::{trainer::TrainOptions, trainer::Trainer, trainer::train};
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
            group: Default::default(),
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
                group: Default::default(),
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

#[test]
fn a_warm_start_takes_the_network_and_the_codes_it_shares() {
    let out = tempfile::tempdir().unwrap();
    // The source: identity 001 alone, trained a little.
    let source_dir = out.path().join("source");
    let mut source_cfg = config(&source_dir, 10);
    source_cfg.data.identities = vec!["001".into()];
    train(&source_cfg, &TrainOptions::default()).unwrap();
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    let (_, source) = load_trained(&source_dir, &dev).unwrap();

    // Both identities, warm-started from it; and the same run started cold.
    let warm_cfg = |dir: &str, epochs| {
        let mut c = config(&out.path().join(dir), epochs);
        c.optim.init_from = Some(source_dir.clone());
        c
    };
    let warm = Trainer::open(&warm_cfg("warm", 1), &TrainOptions::default()).unwrap();
    let cold = Trainer::open(
        &config(&out.path().join("cold"), 1),
        &TrainOptions::default(),
    )
    .unwrap();
    let (warm_model, cold_model) = (warm.model().valid(), cold.model().valid());
    let names = |dir: &Path| -> CodeNames {
        serde_json::from_str(&std::fs::read_to_string(dir.join("codes.json")).unwrap()).unwrap()
    };
    let (source_names, run_names) = (names(&source_dir), names(&out.path().join("warm")));
    assert_eq!(source_names.identities, ["001"]);
    assert_eq!(run_names.identities, ["001", "002"]);
    let row = |n: &CodeNames, scan: &str| n.scans.iter().position(|s| s == scan).unwrap();
    let points = Tensor::<3>::from_data(
        TensorData::new(
            (0..300)
                .map(|i| ((i * 37) % 101) as f32 / 101.0 - 0.5)
                .collect::<Vec<_>>(),
            [1, 100, 3],
        ),
        &dev,
    );
    let sdf = |m: &imface_run::trainable::Trainable, scan: usize, id: usize| {
        let (z_exp, z_id) = m.codes.lookup(&[scan], &[id]);
        to_vec(m.net.sdf(points.clone(), z_exp, z_id, &[false]))
    };
    // A shared scan: the warm model computes exactly what the source computes.
    assert_eq!(
        sdf(&warm_model, row(&run_names, "001/smile"), 0),
        sdf(&source, row(&source_names, "001/smile"), 0),
        "the shared scan's SDF"
    );
    // A new identity's codes are the cold start's draw, seen through the source's network.
    let (new_scan, new_id) = (row(&run_names, "002/smile"), 1);
    let (warm_codes, cold_codes) = (
        warm_model.codes.lookup(&[new_scan], &[new_id]),
        cold_model.codes.lookup(&[new_scan], &[new_id]),
    );
    assert_eq!(to_vec(warm_codes.0.clone()), to_vec(cold_codes.0));
    assert_eq!(to_vec(warm_codes.1.clone()), to_vec(cold_codes.1));
    let mixed = imface_run::trainable::Trainable {
        net: source.net.clone(),
        codes: warm_model.codes.clone(),
    };
    assert_eq!(
        sdf(&warm_model, new_scan, new_id),
        sdf(&mixed, new_scan, new_id)
    );
    assert_ne!(
        sdf(&warm_model, new_scan, new_id),
        sdf(&cold_model, new_scan, new_id),
        "the warm network is not the cold one"
    );
    // The run records the template the network carries: the source's.
    let read = |d: &Path| std::fs::read_to_string(d.join("template_landmarks.json")).unwrap();
    let values = |t: String| -> Vec<f64> {
        let v: Vec<[f64; 3]> = serde_json::from_str(&t).unwrap();
        v.into_iter().flatten().collect()
    };
    for (a, b) in values(read(&out.path().join("warm")))
        .iter()
        .zip(values(read(&source_dir)))
    {
        assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    }
    // A source whose scans were cropped otherwise is used, but reported (and warned about).
    let recropped = out.path().join("recropped");
    std::fs::create_dir_all(&recropped).unwrap();
    for f in std::fs::read_dir(&source_dir).unwrap() {
        let f = f.unwrap().path();
        if f.is_file() {
            std::fs::copy(&f, recropped.join(f.file_name().unwrap())).unwrap();
        }
    }
    let mut pre = imface_data::preprocess::config::PreprocessConfig::load(
        &source_dir.join("preprocess.toml"),
    )
    .unwrap();
    let report = |data: &imface_data::preprocess::config::PreprocessConfig| {
        let model = cold.model().clone();
        warm_start(
            model,
            &ModelConfig::tiny(),
            &run_names,
            data,
            &recropped,
            &dev,
        )
        .unwrap()
        .1
    };
    let same = report(&pre);
    assert!(
        same.framing_differs.is_empty(),
        "{:?}",
        same.framing_differs
    );
    assert_eq!(same.identities, (1, 1));
    assert_eq!(same.expressions, (3, 3));
    pre.crop.radius_mm += 10.0;
    assert_eq!(report(&pre).framing_differs, ["[crop]"]);
    drop((warm, cold));

    // Trained, the warm start's first epoch fits better than the cold start's.
    let first_total =
        |c: &TrainConfig| train(c, &TrainOptions::default()).unwrap().history[0].total;
    let (warm_total, cold_total) = (
        first_total(&warm_cfg("warm-trained", 1)),
        first_total(&config(&out.path().join("cold-trained"), 1)),
    );
    assert!(
        warm_total < 0.8 * cold_total,
        "first epoch: warm {warm_total}, cold {cold_total}"
    );

    // Another network, or no run at all: refused, naming the source, nothing written.
    // How the network is computed is not the network: the forward jets instead of the
    // reverse sweep start warm too.
    let mut jets = warm_cfg("jets", 1);
    jets.model.input_gradients = imface_model::config::InputGradients::Forward;
    assert!(Trainer::open(&jets, &TrainOptions::default()).is_ok());
    let mut other = warm_cfg("other", 1);
    other.model.siren.width += 8;
    let err = format!("{:#}", train(&other, &TrainOptions::default()).unwrap_err());
    assert!(
        err.contains(&source_dir.display().to_string()) && err.contains("model.siren.width"),
        "{err}"
    );
    assert!(!out.path().join("other").exists());
    let mut missing = warm_cfg("missing", 1);
    missing.optim.init_from = Some(out.path().join("no-such-run"));
    let err = format!(
        "{:#}",
        train(&missing, &TrainOptions::default()).unwrap_err()
    );
    assert!(
        err.contains("no-such-run") && err.contains("no such run directory"),
        "{err}"
    );
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().unwrap()
}

#[test]
fn the_code_lr_factor_scales_the_codes_steps_only() {
    let out = tempfile::tempdir().unwrap();
    let first_step = |dir: &str, factor: f64| {
        let mut c = config(&out.path().join(dir), 1);
        c.optim.code_lr_factor = factor;
        let mut t = Trainer::open(&c, &TrainOptions::default()).unwrap();
        let before = t.model().valid();
        let plan = t.epoch_plan(0);
        t.step(0, 0, &plan[0]).unwrap();
        (before, t.model().valid(), c.to_toml())
    };
    let (start, one, one_toml) = first_step("one", 1.0);
    let (start_ten, ten, ten_toml) = first_step("ten", 10.0);
    // The default leaves the recorded config as it was; another factor is recorded.
    assert!(!one_toml.contains("code_lr_factor"), "{one_toml}");
    assert!(ten_toml.contains("code_lr_factor = 10.0"), "{ten_toml}");
    let table = |m: &imface_run::trainable::Trainable| {
        [
            to_vec(m.codes.expression.val()),
            to_vec(m.codes.identity.val()),
        ]
        .concat()
    };
    assert_eq!(table(&start), table(&start_ten), "the same start");
    // Adam's first step is lr * m / (sqrt(v) + eps) with the same m and v in both runs: the
    // codes move exactly 10x as far.
    let (s, a, b) = (table(&start), table(&one), table(&ten));
    let mut moved = 0;
    for ((s, a), b) in s.iter().zip(&a).zip(&b) {
        let (d1, d10) = (a - s, b - s);
        if d1.abs() > 1e-7 {
            moved += 1;
            assert!(
                (d10 - 10.0 * d1).abs() <= 1e-3 * (10.0 * d1).abs() + 1e-7,
                "code step {d1} at factor 1, {d10} at factor 10"
            );
        } else {
            assert!(
                d10.abs() <= 1e-6,
                "a code the batch did not touch moved by {d10}"
            );
        }
    }
    assert!(moved > 0, "the step moved no code");
    // The network took the same step in both.
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    let points = Tensor::<3>::from_data(
        TensorData::new(
            (0..150)
                .map(|i| ((i * 29) % 53) as f32 / 53.0 - 0.5)
                .collect::<Vec<_>>(),
            [1, 50, 3],
        ),
        &dev,
    );
    let sdf = |m: &imface_run::trainable::Trainable| {
        let (z_exp, z_id) = start.codes.lookup(&[0], &[0]);
        to_vec(m.net.sdf(points.clone(), z_exp, z_id, &[false]))
    };
    assert_eq!(sdf(&one), sdf(&ten));
    assert_ne!(sdf(&one), sdf(&start), "the network took a step");
}
