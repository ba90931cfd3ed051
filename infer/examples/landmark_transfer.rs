//! Experiment: landmarks of fitted codes by eta(z) against by transfer through the template.
use glam::DVec3;
use imface_data::io::npy::read_npy;
use imface_geometry::registration::align::Similarity;
use imface_infer::codes::FaceCodes;
use imface_infer::fit::landmarks::generated_landmarks;
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use std::path::PathBuf;

fn read_lm(p: &std::path::Path) -> Vec<DVec3> {
    imface_data::Landmarks::read_coordinates(p).unwrap().0
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let (fit, pre, truth) = (PathBuf::from(&a[0]), PathBuf::from(&a[1]), PathBuf::from(&a[2]));
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    let model = TrainedModel::load(&PathBuf::from("models/ict-v5"), &dev).unwrap();
    let tl: Vec<f32> = model.net.template_landmarks.val().into_data().to_vec().unwrap();
    let tl: Vec<DVec3> = (0..5).map(|i| DVec3::new(tl[3*i] as f64, tl[3*i+1] as f64, tl[3*i+2] as f64)).collect();
    let (mut se, mut st, mut n) = (0.0, 0.0, 0);
    for id in std::fs::read_dir(&fit).unwrap().flatten() {
        if !id.path().is_dir() || id.file_name() == "preprocessed" { continue; }
        for ex in std::fs::read_dir(id.path()).unwrap().flatten() {
            let codes_p = ex.path().join("codes.json");
            if !codes_p.is_file() { continue; }
            let own = imface_infer::fit::refine::refined_model_beside(&codes_p)
                .filter(|_| std::env::var("OWN").is_ok())
                .map(|d| TrainedModel::load(&d, &dev).unwrap());
            let model = own.as_ref().unwrap_or(&model);
            let codes = FaceCodes::read(&codes_p, model).unwrap();
            let name = format!("{}_{}", id.file_name().to_string_lossy(), ex.file_name().to_string_lossy());
            let sd = pre.join(id.file_name()).join(ex.file_name());
            let frame: Similarity = serde_json::from_str(&std::fs::read_to_string(sd.join("transform.json")).unwrap()).unwrap();
            let back = frame.inverse();
            let unit: f64 = std::fs::read_to_string(truth.join(format!("{name}.unit"))).unwrap().trim().parse().unwrap();
            let tr = read_lm(&truth.join(format!("{name}.landmarks.txt")));
            let err = |lm: &[DVec3]| lm.iter().zip(&tr).map(|(a, b)| back.apply(*a).distance(*b)).sum::<f64>() / 5.0 / unit;
            let eta = generated_landmarks(model, &codes);
            let surf = read_npy(&sd.join("surface.npy")).unwrap();
            let pts: Vec<DVec3> = (0..surf.rows).step_by(std::env::var("STEP").map_or(4, |v| v.parse().unwrap())).map(|r| { let x = surf.row(r); DVec3::new(x[0] as f64, x[1] as f64, x[2] as f64) }).collect();
            let mesh = imface_data::TriMesh::new(pts.clone(), vec![]);
            let temp = imface_infer::correspond::to_template(model, &codes, &mesh);
            let transfer: Vec<DVec3> = tl.iter().map(|l| {
                // Mean of the 8 nearest in template space.
                let mut d: Vec<(f64, usize)> = temp.iter().enumerate().map(|(i, t)| (t.distance_squared(*l), i)).collect();
                d.sort_by(|a, b| a.0.total_cmp(&b.0));
                { let k: usize = std::env::var("K").map_or(8, |v| v.parse().unwrap()); d[..k].iter().map(|(_, i)| pts[*i]).sum::<DVec3>() / k as f64 }
            }).collect();
            let (e1, e2) = (err(&eta), err(&transfer));
            println!("{name}: eta {e1:.2} transfer {e2:.2}");
            se += e1; st += e2; n += 1;
        }
    }
    println!("mean over {n}: eta {:.2} transfer {:.2}", se / n as f64, st / n as f64);
}
