//! The PCA baseline end to end on synthetic registered faces: a height-field
//! "face" in mm whose shape varies along 3 identity fields and 2 expression
//! fields; held-out identities lie in the span, so the fit must be close to
//! exact, far better than the mean face.
use glam::DVec3;
use imface_data::io::write_mesh;
use imface_data::preprocess::config::PreprocessConfig;
use imface_data::preprocess::crop::crop_to_sphere;
use imface_data::preprocess::scan::normalising_transform;
use imface_data::sources::discover;
use imface_eval::baseline::build::{BuildOptions, build_model, select_identities};
use imface_eval::baseline::fit::{FitOptions, fit_scan};
use imface_eval::baseline::model::PcaModel;
use imface_geometry::TriMesh;
use imface_geometry::partitioning::bvh::Bvh;
use imface_geometry::sampling::sample_points;
use std::path::Path;

const N: usize = 60;

/// The grid vertex nearest to (x, y) mm.
fn vertex_at(x: f64, y: f64) -> usize {
    let i = ((x + 90.0) / 180.0 * N as f64).round() as usize;
    let j = ((y + 90.0) / 180.0 * N as f64).round() as usize;
    i + j * (N + 1)
}

/// Five landmark vertices near the preprocessing reference (mm).
fn landmark_vertices() -> [usize; 5] {
    [
        (-44.6, 30.3),
        (44.6, 30.3),
        (0.0, 0.0),
        (-25.3, -39.3),
        (25.3, -39.3),
    ]
    .map(|(x, y)| vertex_at(x, y))
}

fn face(id: [f64; 3], exp: [f64; 2]) -> TriMesh {
    TriMesh::height_field([-90.0, -90.0], [90.0, 90.0], [N, N], |x, y| {
        let (u, w) = (x / 90.0, y / 90.0);
        let base = -40.0 * (u * u + w * w) + 30.0 * (-(u * u + w * w) * 20.0).exp();
        let ident =
            id[0] * 6.0 * (u * 3.0).cos() + id[1] * 5.0 * w * w + id[2] * 4.0 * (u * w * 4.0).sin();
        let expr = exp[0] * 5.0 * (-((w + 0.45) * (w + 0.45)) * 30.0).exp()
            + exp[1] * 4.0 * u * (-(w * w) * 5.0).exp();
        base + ident + expr
    })
}

fn coefficients(seed: usize) -> ([f64; 3], [[f64; 2]; 3]) {
    let r = |k: usize| (((seed * 7919 + k * 104_729) % 1000) as f64 / 500.0) - 1.0;
    (
        [r(1), r(2), r(3)],
        [[0.0, 0.0], [r(4).abs() + 0.2, 0.0], [0.0, r(5).abs() + 0.2]],
    )
}

fn write_dataset(root: &Path, identities: usize) {
    for s in 0..identities {
        let (id, exps) = coefficients(s);
        for (k, (name, e)) in ["neutral", "smile", "jaw_left"]
            .iter()
            .zip(exps)
            .enumerate()
        {
            let p = root.join(format!("id{s:02}/models_reg/{}_{name}.obj", k + 1));
            write_mesh(&p, &face(id, e)).unwrap();
        }
    }
    let lm: String = landmark_vertices()
        .iter()
        .map(|v| format!("{v}\n"))
        .collect();
    std::fs::write(root.join("landmark_indices.txt"), lm).unwrap();
}

/// The target as preprocessing would give it: normalised, cropped.
fn target(id: [f64; 3], exp: [f64; 2]) -> (TriMesh, [DVec3; 5]) {
    let mut m = face(id, exp);
    let five = landmark_vertices().map(|v| m.vertices[v]);
    let t = normalising_transform(&five, &PreprocessConfig::default());
    m.map_vertices(|v| t.apply(v));
    (crop_to_sphere(&m, 1.0), five.map(|p| t.apply(p)))
}

#[test]
fn builds_saves_and_fits_held_out_faces() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), 10);
    let records = discover(dir.path()).unwrap();
    assert_eq!(records.len(), 30);
    let test_ids = ["id08".to_string(), "id09".to_string()];
    let train = select_identities(records, &[], &test_ids).unwrap();
    assert_eq!(train.len(), 24);
    let model = build_model(&train, &BuildOptions::default()).unwrap();
    // Capped by the data: 8 identities (7 dof) span 3 fields (plus the
    // small nonlinearity of each scan's own rigid normalisation).
    assert!(
        model.identity.len() <= 7 && model.identity.len() >= 3,
        "{}",
        model.identity.len()
    );
    assert!(model.expression.len() <= 16 && model.expression.len() >= 2);
    assert!(model.identity_sigma.windows(2).all(|w| w[0] >= w[1]));
    model.save(&dir.path().join("model")).unwrap();
    let loaded = PcaModel::load(&dir.path().join("model")).unwrap();
    assert_eq!(loaded.components(), model.components());
    assert_eq!(loaded.triangles, model.triangles);
    assert!(
        loaded
            .mean
            .iter()
            .zip(&model.mean)
            .all(|(a, b)| (a - b).abs() < 1e-6)
    );

    for s in [8, 9] {
        let (id, exps) = coefficients(s);
        let (tgt, five) = target(id, exps[1]);
        let fit = fit_scan(&loaded, &tgt, &five, &FitOptions::default()).unwrap();
        // Point-to-surface both ways (no sampling floor), in mm.
        let chamfer = |m: &TriMesh| {
            let one_way = |a: &TriMesh, b: &TriMesh| {
                let bvh = Bvh::new(b);
                let p = sample_points(a, 20_000, 1).unwrap();
                let sum: f64 = p
                    .iter()
                    .map(|q| bvh.closest(*q).unwrap().distance_squared.sqrt())
                    .sum();
                100.0 * sum / p.len() as f64
            };
            (one_way(m, &tgt) + one_way(&tgt, m)) / 2.0
        };
        let fitted = chamfer(&fit.mesh);
        let mean = chamfer(&crop_to_sphere(&loaded.mesh(&[]), 1.0));
        eprintln!(
            "id{s}: fitted {fitted:.3} mm, mean face {mean:.3} mm, surface rms {:.3} mm, {} iterations",
            fit.surface_rms, fit.iterations
        );
        assert!(
            fitted < 0.1 * mean && fitted < 0.2,
            "fitted {fitted} mm vs mean face {mean} mm"
        );
        assert!(fit.landmark_rms < 2.0, "{}", fit.landmark_rms);
    }
}

#[test]
fn mixed_topologies_and_bad_models_are_errors_naming_files() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), 2);
    let mut odd = face([0.0; 3], [0.0; 2]);
    odd.triangles.pop();
    write_mesh(&dir.path().join("id01/models_reg/4_odd.obj"), &odd).unwrap();
    let e = build_model(&discover(dir.path()).unwrap(), &BuildOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("4_odd.obj") && e.contains("topology"), "{e}");
    let e = PcaModel::load(&dir.path().join("nowhere"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("pca.json"), "{e}");
    let e = select_identities(discover(dir.path()).unwrap(), &[], &["nobody".into()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("nobody"), "{e}");
}
