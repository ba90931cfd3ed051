//! Training throughput of the real loop (batching, the loss terms with
//! input Jacobians, backward, Adam, metrics) on ICT synth scans: the demo's
//! shape (`configs/demo.toml`) and the paper's per-scan point count.
//!
//! `IMFACE_ICT=$PWD/../shared/ict-facekit cargo bench -p imface-train --bench train`
use imface_data::expressions::ExpressionTable;
use imface_data::ict::IctKit;
use imface_data::preprocess::{config::PreprocessConfig, run::RunOptions, run::run};
use imface_data::sources::discover;
use imface_data::sources::ict_synth::{SynthOptions, synthesize};
use imface_run::config::DEMO_CONFIG;
use imface_run::config::TrainConfig;
use imface_train::{trainer::TrainOptions, trainer::train};

fn main() {
    let kit_dir = imface_data::ict::workspace_kit_dir();
    let kit = IctKit::load(&kit_dir).unwrap_or_else(|e| panic!("{e} (set IMFACE_ICT)"));
    let dir = tempfile::tempdir().unwrap();
    let opts = SynthOptions {
        identities: 2,
        first_identity: 1,
        seed: 0,
        expressions: "train".into(),
        table: ExpressionTable::default_table(),
    };
    synthesize(&kit, &opts, &dir.path().join("scans")).unwrap();
    let mut pre = PreprocessConfig::default();
    pre.samples.surface = 50_000;
    let samples = dir.path().join("samples");
    run(
        &discover(&dir.path().join("scans")).unwrap(),
        &samples,
        &pre,
        &RunOptions::default(),
    )
    .unwrap();
    println!(
        "{:<28} {:>6} {:>7} {:>10} {:>12} {:>10}",
        "shape", "B", "N", "s/epoch", "points/s", "s/step"
    );
    for (name, b, n, epochs) in [
        ("demo (configs/demo.toml)", 8usize, 1024usize, 2usize),
        ("paper points per scan", 8, 16384, 1),
    ] {
        let out = dir.path().join(format!("run-{n}"));
        let sets = [
            format!("data.dir={:?}", samples.display().to_string()),
            format!("output.dir={:?}", out.display().to_string()),
            format!("data.points_per_scan={n}"),
            format!("optim.batch_scans={b}"),
            format!("optim.epochs={epochs}"),
        ];
        let sets = sets.map(imface_data::config_file::Override::from);
        let cfg = TrainConfig::parse(DEMO_CONFIG, "configs/demo.toml", &sets).unwrap();
        let s = train(&cfg, &TrainOptions::default()).unwrap();
        let per_epoch = s.seconds / s.epochs as f64;
        println!(
            "{name:<28} {b:>6} {n:>7} {per_epoch:>10.1} {:>12.0} {:>10.2}",
            s.points_per_second,
            s.seconds / s.steps as f64
        );
    }
}
