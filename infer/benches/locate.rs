//! Timing of the landmark-free search (`cargo bench -p imface-infer --bench locate`): the
//! shipped model's mean face searched for in ICT-FaceKit faces of random identities
//! (`$IMFACE_ICT` or the workspace's kit), each turned by a random rotation, moved and put in
//! a random unit (x1, x0.1, x0.001), as `imface fit` searches a raw scan without landmarks
//! (sampling the scan, the search, the second-face check). Prints the mean seconds a scan and
//! the landmarks' distance from the true ones.
use glam::DVec3;
use imface_data::ict::{FIVE_LANDMARK_VERTICES, IctKit};
use imface_geometry::TriMesh;
use imface_geometry::registration::align::Similarity;
use imface_geometry::registration::global::shoemake;
use imface_infer::locate::{LocateConfig, locate_face, template::FaceTemplate};
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use std::time::Instant;

const SCANS: usize = 16;

fn main() {
    let root = imface_data::ict::workspace_root();
    let kit_dir = std::env::var_os(imface_data::ict::ENV_VAR)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(imface_data::ict::workspace_kit_dir);
    let kit = IctKit::load(&kit_dir).expect("the ICT-FaceKit ($IMFACE_ICT)");
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    let model = TrainedModel::load(&root.join("models/ict-v5"), &dev).unwrap();
    let t = Instant::now();
    let template = FaceTemplate::of_model(&model).unwrap();
    println!(
        "threads: {}; mean face: {:.2} s, {} points",
        rayon::current_num_threads(),
        t.elapsed().as_secs_f64(),
        template.points.len()
    );
    let cfg = LocateConfig::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let (mut seconds, mut errors, mut failed) = (vec![], vec![], 0);
    for _ in 0..SCANS {
        let a: Vec<f64> = (0..kit.identity_deltas.len())
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        // The kit is in cm.
        let mm: Vec<DVec3> = kit.shape(&a, &[]).into_iter().map(|p| p * 10.0).collect();
        let rotation = shoemake([rng.random(), rng.random(), rng.random()]);
        let unit = [1.0, 0.1, 0.001][rng.random_range(0..3)];
        let pose = Similarity {
            rotation,
            translation: DVec3::new(300.0, -200.0, 100.0) * unit,
            scale: unit,
        };
        let truth: Vec<DVec3> = FIVE_LANDMARK_VERTICES
            .iter()
            .map(|&i| pose.apply(mm[i]))
            .collect();
        let mesh = TriMesh::new(
            mm.iter().map(|p| pose.apply(*p)).collect(),
            kit.neutral.triangles.clone(),
        );
        let t = Instant::now();
        let found = locate_face(&mesh, &template, &cfg, 100.0);
        seconds.push(t.elapsed().as_secs_f64());
        let found = match found {
            Ok(f) => f,
            Err(e) => {
                println!("not found: {e}");
                failed += 1;
                continue;
            }
        };
        errors.push(
            found
                .landmarks
                .iter()
                .zip(&truth)
                .map(|(a, b)| a.distance(*b))
                .sum::<f64>()
                / 5.0
                / unit,
        );
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    println!(
        "locate {SCANS} turned ICT faces: {:.2} s a scan (slowest {:.2}), {failed} not found, landmarks {:.2} mm from the true ones (before the fit refines them)",
        mean(&seconds),
        seconds.iter().copied().fold(0.0, f64::max),
        mean(&errors)
    );
}
