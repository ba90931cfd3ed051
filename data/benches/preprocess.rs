//! Preprocessing one ICT synth scan, stage by stage, on one thread.
//!
//! `IMFACE_ICT=../shared/ict-facekit cargo bench -p imface-data --bench preprocess`
//! (set `BENCH_REPS` to change the 5 repetitions; the median is reported).
use imface_data::expressions::ExpressionTable;
use imface_data::ict::IctKit;
use imface_data::preprocess::{config::PreprocessConfig, scan::preprocess_scan};
use imface_data::sources::ict_synth::{SynthOptions, synthesize};
use imface_data::sources::{ScanRecord, discover};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let kit_dir = imface_data::ict::workspace_kit_dir();
    let kit = IctKit::load(&kit_dir).unwrap_or_else(|e| panic!("{e} (set IMFACE_ICT)"));
    let dir = tempfile::tempdir().unwrap();
    let opts = SynthOptions {
        identities: 1,
        first_identity: 1,
        seed: 0,
        expressions: "smile".into(),
        table: ExpressionTable::default_table(),
    };
    synthesize(&kit, &opts, dir.path()).unwrap();
    let record: ScanRecord = discover(dir.path()).unwrap().remove(0);
    let cfg = PreprocessConfig::default();
    let reps: usize = std::env::var("BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut stages: Vec<Vec<f64>> = vec![Vec::new(); 7];
    let mut counts = None;
    pool.install(|| {
        for _ in 0..reps + 1 {
            let t = Instant::now();
            let (mesh, lm) = record.load().unwrap();
            let load = t.elapsed().as_secs_f64();
            let r = preprocess_scan(mesh, &lm, &cfg, 1, &record.mesh).unwrap();
            let t = Instant::now();
            let bytes = imface_data::io::npy::npy_bytes(&r.surface).len()
                + imface_data::io::npy::npy_bytes(&r.free).len()
                + imface_data::io::obj::obj_text(&r.mesh).len();
            let encode = t.elapsed().as_secs_f64();
            std::hint::black_box(bytes);
            let s = &r.seconds;
            for (k, v) in [
                load,
                s.align_crop,
                s.hidden,
                s.retriangulate,
                s.surface_samples,
                s.free_samples,
                encode,
            ]
            .into_iter()
            .enumerate()
            {
                stages[k].push(v);
            }
            counts = Some(r.counts);
        }
    });
    for s in &mut stages {
        s.remove(0); // warm-up
    }
    let names = [
        "load OBJ + landmarks",
        "align + crop",
        "hidden-surface removal",
        "Delaunay + filter",
        "250k surface samples",
        "15k free samples (SDF)",
        "encode outputs",
    ];
    println!("preprocess one ICT synth scan, 1 thread, median of {reps}");
    println!("{:<26} {:>10}", "stage", "ms");
    let mut total = 0.0;
    for (n, s) in names.iter().zip(stages) {
        let m = median(s);
        total += m;
        println!("{n:<26} {:>10.1}", m * 1e3);
    }
    println!("{:<26} {:>10.1}", "total", total * 1e3);
    println!("counts: {:?}", counts.unwrap());
}
