//! How well the landmark-free search finds faces: every scan of a raw input (any layout
//! `imface preprocess` reads, with its true landmarks) is given a random rotation from all of
//! SO(3), a random translation and a random unit (x 1, x 0.1, x 0.001 of its mm), its landmarks
//! withheld, and located (`imface_infer::locate`); the landmarks found are compared with the
//! true ones, in mm. `LOCATE_VARIANT=crop70` (any name of the robustness suite's variants)
//! makes each scan foreign first. With `LOCATE_WRITE=DIR` the posed scans are also written there
//! (`<identity>_<expression>.obj`, no landmarks: an input for `imface fit`) with their true
//! landmarks and units in `DIR/truth/`.
//!
//! ```sh
//! cargo run -p imface-infer --example locate_study -- SCANS [MODEL] [SEED]
//! ```
use glam::DVec3;
use imface_data::sources::discover;
use imface_geometry::registration::align::Similarity;
use imface_geometry::registration::global::shoemake;
use imface_infer::locate::{LocateConfig, locate_face, template::FaceTemplate};
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use std::time::Instant;

/// A random pose and unit: rotation uniform over SO(3), translation within 1 m, unit x1, x0.1
/// or x0.001.
pub fn random_pose(rng: &mut impl Rng) -> Similarity {
    let q = shoemake([rng.random(), rng.random(), rng.random()]);
    let unit = [1.0, 0.1, 0.001][rng.random_range(0..3)];
    let t = DVec3::new(
        rng.random_range(-1000.0..1000.0),
        rng.random_range(-1000.0..1000.0),
        rng.random_range(-1000.0..1000.0),
    );
    Similarity {
        rotation: q,
        translation: t * unit,
        scale: unit,
    }
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scans = PathBuf::from(
        args.first()
            .ok_or("usage: locate_study SCANS [MODEL] [SEED]")?,
    );
    let model = args.get(1).map_or("models/ict-v5", String::as_str);
    let seed: u64 = args
        .get(2)
        .map_or(Ok(0), |s| s.parse())
        .map_err(|e| format!("{e}"))?;
    let dev = device(BackendKind::Flex, Precision::F32).map_err(|e| e.to_string())?;
    let model = TrainedModel::load(&PathBuf::from(model), &dev).map_err(|e| e.to_string())?;
    let t = Instant::now();
    let template = FaceTemplate::of_model(&model).map_err(|e| e.to_string())?;
    println!(
        "template: {} points in {:.2} s",
        template.points.len(),
        t.elapsed().as_secs_f64()
    );
    let radius = imface_infer::fit::run::training_preprocess_config(&model)
        .crop
        .radius_mm;
    let cfg = LocateConfig::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut errors = vec![];
    let mut seconds = vec![];
    println!(
        "| scan | unit | found unit | score | face | scan | nose | rival | landmarks mm | s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for r in discover(&scans).map_err(|e| e.to_string())? {
        let (mesh, landmarks) = r.load().map_err(|e| e.to_string())?;
        // A variant of the robustness suite first (`LOCATE_VARIANT`: full, crop85, crop70,
        // mask, holes_eye, noise0.3, decimate4000, ...).
        let (mut mesh, landmarks) = match std::env::var("LOCATE_VARIANT") {
            Ok(name) => {
                let v = imface_data::foreign::Variant::suite()
                    .into_iter()
                    .find(|v| v.name() == name)
                    .ok_or(format!("no variant {name}"))?;
                imface_data::foreign::make_foreign(&mesh, &landmarks, &v, seed, &r.mesh)
                    .map_err(|e| e.to_string())?
            }
            Err(_) => (mesh, landmarks),
        };
        let five = landmarks.five(&r.mesh).map_err(|e| e.to_string())?;
        let pose = random_pose(&mut rng);
        mesh.map_vertices(|p| pose.apply(p));
        let t = Instant::now();
        let found = locate_face(&mesh, &template, &cfg, radius);
        let s = t.elapsed().as_secs_f64();
        seconds.push(s);
        if std::env::var("LOCATE_TRUTH").is_ok() {
            let cfgp = imface_infer::fit::run::training_preprocess_config(&model);
            let truth = imface_data::preprocess::scan::normalising_transform(&five, &cfgp)
                .inverse()
                .then(&pose);
            let samples = imface_geometry::sampling::sample_with_normals(&mesh, 6000, 0).unwrap();
            let a = imface_geometry::registration::global::refine_alignment(
                imface_geometry::registration::global::Oriented {
                    points: &template.points,
                    normals: Some(&template.normals),
                },
                imface_geometry::registration::global::Oriented {
                    points: &samples.points,
                    normals: Some(&samples.normals),
                },
                truth,
                &Default::default(),
            )
            .unwrap();
            println!("truth-started: {a:?}");
        }
        if let Ok(dir) = std::env::var("LOCATE_WRITE") {
            let dir = PathBuf::from(dir);
            let stem = format!("{}_{}", r.identity, r.expression);
            std::fs::create_dir_all(dir.join("truth")).map_err(|e| e.to_string())?;
            imface_data::io::write_mesh(&dir.join(format!("{stem}.obj")), &mesh)
                .map_err(|e| e.to_string())?;
            imface_data::landmarks::Landmarks(five.iter().map(|p| pose.apply(*p)).collect())
                .write(&dir.join("truth").join(format!("{stem}.landmarks.txt")))
                .map_err(|e| e.to_string())?;
            std::fs::write(
                dir.join("truth").join(format!("{stem}.unit")),
                format!("{}\n", pose.scale),
            )
            .map_err(|e| e.to_string())?;
        }
        match found {
            Ok(f) => {
                let err = f
                    .landmarks
                    .iter()
                    .zip(five)
                    .map(|(a, b)| a.distance(pose.apply(b)) / pose.scale)
                    .sum::<f64>()
                    / 5.0;
                errors.push(err);
                println!(
                    "| {} | x{} | {} ({:.3}) | {:.3} | {:.2} | {:.2} | {:.2} | {} | {err:.2} | {s:.2} |",
                    r.id(),
                    pose.scale,
                    f.unit.name,
                    f.unit.found_mm_per_unit,
                    f.score,
                    f.face_share,
                    f.scan_share,
                    f.nose_share,
                    f.rival_face_share.map_or("-".into(), |v| format!("{v:.3}")),
                )
            }
            Err(e) => println!(
                "| {} | x{} | failed: {e} | | | | | | | {s:.2} |",
                r.id(),
                pose.scale
            ),
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    println!(
        "\nlocated {} scans: landmarks {:.2} mm mean (worst {:.2}), {:.2} s a scan",
        errors.len(),
        mean(&errors),
        errors.iter().copied().fold(0.0, f64::max),
        mean(&seconds)
    );
    Ok(())
}
