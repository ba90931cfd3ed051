//! Timing of the network-side inference (`cargo bench -p imface-infer --bench
//! network`): meshing a face at 256^3 and 128^3 through the network (sparse
//! grid, analytic normals), and fitting one scan and a batch of eight with the
//! default fitting config (configs/fit.toml: the joint fit, `refine.joint=false` the codes
//! alone; $IMFACE_BENCH_FIT_SET, space-separated
//! `key=value` overrides such as `init=noise lr=0.01`, changes it). Arguments after
//! `--` pick rows (`mesh`, `fit`); none: all.
//!
//! The model is a finished run when $IMFACE_BENCH_MODEL names one (e.g. the
//! demo's `out/demo/run`); else a freshly initialised network of the demo's
//! shape (configs/demo.toml), whose zero set is its template sphere plus the
//! initial fields: the cost per point is the same, the surface area similar.
use glam::DVec3;
use imface_data::config_file::Override;
use imface_data::io::npy::Array2;
use imface_geometry::meshing::MeshOptions;
use imface_infer::codes::{FaceCodes, Origin};
use imface_infer::face_mesh::mesh_face;
use imface_infer::fit::{FitConfig, fit, targets::FitTarget};
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::{embeddings::Embeddings, imface::ImFace};
use imface_run::code_names::CodeNames;
use imface_run::config::DEMO_CONFIG;
use imface_run::config::TrainConfig;
use std::time::Instant;

fn model() -> TrainedModel {
    imface_model::backend::tune_allocator();
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    if let Some(run) = std::env::var_os("IMFACE_BENCH_MODEL") {
        return TrainedModel::load(std::path::Path::new(&run), &dev).unwrap();
    }
    let config = TrainConfig::parse(DEMO_CONFIG, "configs/demo.toml", &[]).unwrap();
    let mut m = config.model.clone();
    m.embeddings.identities = 1;
    m.embeddings.scans = 1;
    m.embeddings.expressions = 1;
    dev.seed(0);
    TrainedModel {
        run: "untrained".into(),
        net: ImFace::new(&m, &dev),
        codes: Embeddings::new(&m, &dev),
        config,
        names: CodeNames {
            identities: vec!["000".into()],
            scans: vec!["000/smile".into()],
            expressions: vec!["smile".into()],
        },
        fingerprint: "bench".into(),
        base_fingerprint: "bench".into(),
        base_dir: "untrained".into(),
        device: dev,
    }
}

/// Samples of a face-sized sphere cap (the template sphere's front half):
/// surface points with normals and free points with their exact SDF.
fn target(name: &str) -> FitTarget {
    let (c, r) = (DVec3::new(0.0, 0.0, -0.24), 0.64);
    let n = 20_000;
    let mut surface = Vec::with_capacity(n * 6);
    let mut free = Vec::with_capacity(n * 7);
    for i in 0..n {
        let t = (i as f64 / n as f64).sqrt() * 1.2;
        let phi = i as f64 * 2.399_963;
        let dir = DVec3::new(t.sin() * phi.cos(), t.sin() * phi.sin(), t.cos());
        let p = c + r * dir;
        surface.extend([p.x, p.y, p.z, dir.x, dir.y, dir.z].map(|x| x as f32));
        let off = 0.3 * ((i as f64 * 0.618).fract() - 0.5);
        let q = c + (r + off) * dir;
        free.extend([q.x, q.y, q.z, off, dir.x, dir.y, dir.z].map(|x| x as f32));
    }
    FitTarget {
        name: name.into(),
        neutral: false,
        surface: Array2::new(n, 6, surface),
        free: Some(Array2::new(n, 7, free)),
        landmarks: None,
        source: "bench".into(),
        support: Default::default(),
        frame: None,
        located: false,
    }
}

fn main() {
    let picks: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let wanted = |row: &str| picks.is_empty() || picks.iter().any(|p| p == row);
    let model = model();
    println!(
        "model: {}; threads: {}",
        model.run.display(),
        imface_model::parallel::threads()
    );
    let d = model.code_dim();
    let codes = FaceCodes::new(
        &model,
        "bench",
        false,
        vec![0.0; d],
        vec![0.0; d],
        Origin::Sample,
    );
    for resolution in [256, 128].into_iter().filter(|_| wanted("mesh")) {
        let opts = MeshOptions {
            resolution,
            ..MeshOptions::default()
        };
        let t = Instant::now();
        let (mesh, stats) = mesh_face(&model, &codes, &opts).unwrap();
        let secs = t.elapsed().as_secs_f64();
        println!(
            "mesh {resolution}^3 through the network: {secs:.2} s; {} SDF evaluations ({:.1}% of the {} corners in the ball), {} vertices with analytic normals",
            stats.sdf_evaluations,
            100.0 * stats.sdf_evaluations as f64 / stats.corners_in_ball as f64,
            stats.corners_in_ball,
            mesh.vertices.len()
        );
    }
    let sets: Vec<Override> = std::env::var("IMFACE_BENCH_FIT_SET")
        .unwrap_or_default()
        .split_whitespace()
        .map(Override::from)
        .collect();
    let cfg = FitConfig::embedded(&sets).expect("valid $IMFACE_BENCH_FIT_SET overrides");
    let bar = indicatif::ProgressBar::hidden();
    for scans in [1usize, 8].into_iter().filter(|_| wanted("fit")) {
        let targets: Vec<FitTarget> = (0..scans).map(|i| target(&format!("bench/{i}"))).collect();
        let t = Instant::now();
        let out = fit(&model, &targets, &cfg, &bar).unwrap();
        let first = out[0].as_ref().expect("the bench scan fits");
        let secs = t.elapsed().as_secs_f64();
        println!(
            "fit {scans} scan(s), {} steps x {} points from {:?}, {}: {secs:.1} s ({:.1} s per scan); loss {:.1} -> {:.1}",
            cfg.steps,
            cfg.points_per_scan,
            cfg.init,
            if cfg.refine.joint {
                "the generated weights with the codes"
            } else {
                "the codes alone"
            },
            secs / scans as f64,
            first.initial_loss,
            first.loss
        );
    }
}
