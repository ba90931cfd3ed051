//! How far a fit's landmarks lie from the true ones: for every fitted scan of `FIT`, the
//! landmarks `imface fit` writes (`imface_infer::fit::landmarks::fit_landmarks`: through the
//! template space of the network its codes belong to) and eta(z), the Landmark-Net's output for
//! its codes, both carried into the scan's frame by its `transform.json` under `PREPROCESSED`,
//! against `TRUTH/<identity>_<expression>.landmarks.txt` (five `x y z` lines in the scan's frame)
//! and `TRUTH/<identity>_<expression>.unit` (the scan's units per mm), as `locate_study`
//! writes them with `LOCATE_WRITE`. Per landmark it also prints the mean offset of the true
//! landmark from the found one in the model's normalised frame and its spread (a bias of the
//! method would show as a mean well above the spread); `LANDMARK_OFFSETS=1` prints every
//! scan's offsets on standard error.
//!
//! ```sh
//! cargo run -p imface-infer --example landmark_truth -- FIT PREPROCESSED TRUTH
//! ```
use glam::DVec3;
use imface_geometry::registration::align::Similarity;
use imface_infer::codes::FaceCodes;
use imface_infer::fit::landmarks::{fit_landmarks, generated_landmarks};
use imface_infer::fit::refine::refined_model_beside;
use imface_infer::fit::targets::read_scan_dir;
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use std::path::{Path, PathBuf};

fn read_five(p: &Path) -> Result<Vec<DVec3>, String> {
    Ok(imface_data::landmarks::Landmarks::read_coordinates(p)
        .map_err(|e| e.to_string())?
        .0)
}

fn main() -> Result<(), String> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() < 3 {
        return Err("usage: landmark_truth FIT PREPROCESSED TRUTH".into());
    }
    let (fit, pre, truth) = (
        PathBuf::from(&a[0]),
        PathBuf::from(&a[1]),
        PathBuf::from(&a[2]),
    );
    let dev = device(BackendKind::Flex, Precision::F32).map_err(|e| e.to_string())?;
    let shared = TrainedModel::load(Path::new("models/ict-v5"), &dev).map_err(|e| e.to_string())?;
    let (mut eta_sum, mut fit_sum, mut n) = (0.0, 0.0, 0);
    let mut per = [0.0f64; 5];
    // Per landmark, the sum of (true - found) in the model's normalised frame, in mm: a bias
    // of the method shows as a mean offset well above its spread.
    let mut offset = [DVec3::ZERO; 5];
    let mut offset_sq = [0.0f64; 5];
    for codes_file in imface_infer::codes::codes_files(&fit).map_err(|e| e.to_string())? {
        let dir = codes_file.parent().ok_or("a codes file in a directory")?;
        let id = imface_data::preprocess::layout::scan_id_of_dir(dir);
        let stem = format!("{}_{}", id.identity, id.expression);
        let truth_file = truth.join(format!("{stem}.landmarks.txt"));
        if !truth_file.is_file() {
            continue;
        }
        let own = match refined_model_beside(&codes_file) {
            Some(d) => Some(TrainedModel::load(&d, &dev).map_err(|e| e.to_string())?),
            None => None,
        };
        let model = own.as_ref().unwrap_or(&shared);
        let codes = FaceCodes::read(&codes_file, model).map_err(|e| e.to_string())?;
        let scan_dir = id.dir(&pre);
        let target = read_scan_dir(&scan_dir, &id.to_string(), id.is_neutral())
            .map_err(|e| e.to_string())?;
        let frame: Similarity = target
            .frame
            .ok_or("a preprocessed scan with its transform")?;
        let back = frame.inverse();
        let unit: f64 = std::fs::read_to_string(truth.join(format!("{stem}.unit")))
            .map_err(|e| e.to_string())?
            .trim()
            .parse()
            .map_err(|e| format!("{e}"))?;
        let true_five = read_five(&truth_file)?;
        let mm = |lm: &[DVec3; 5]| -> [f64; 5] {
            std::array::from_fn(|k| back.apply(lm[k]).distance(true_five[k]) / unit)
        };
        let eta = mm(&generated_landmarks(model, &codes));
        let found_normalised = fit_landmarks(model, &codes, &target);
        let found = mm(&found_normalised);
        // One mm is `unit` units of the scan, `unit * scale` normalised ones.
        let per_mm = unit * frame.scale;
        for k in 0..5 {
            let d = (frame.apply(true_five[k]) - found_normalised[k]) / per_mm;
            offset[k] += d;
            if std::env::var_os("LANDMARK_OFFSETS").is_some() {
                eprintln!("offset {id} {k} {} {} {}", d.x, d.y, d.z);
            }
            offset_sq[k] += d.length_squared();
        }
        let mean = |v: &[f64; 5]| v.iter().sum::<f64>() / 5.0;
        println!(
            "{}: fit {:.2} mm, eta {:.2} mm",
            id,
            mean(&found),
            mean(&eta)
        );
        eta_sum += mean(&eta);
        fit_sum += mean(&found);
        per.iter_mut().zip(found).for_each(|(p, f)| *p += f);
        n += 1;
    }
    let n = n.max(1) as f64;
    for k in 0..5 {
        let mean = offset[k] / n;
        let spread = (offset_sq[k] / n - mean.length_squared()).max(0.0).sqrt();
        println!(
            "landmark {k}: mean offset (true - found) {:.2} {:.2} {:.2} mm (length {:.2}), spread {:.2} mm",
            mean.x,
            mean.y,
            mean.z,
            mean.length(),
            spread
        );
    }
    println!(
        "mean over the scans: the fit's landmarks {:.2} mm (per landmark {:?}), eta {:.2} mm",
        fit_sum / n,
        per.map(|p| (100.0 * p / n).round() / 100.0),
        eta_sum / n
    );
    Ok(())
}
