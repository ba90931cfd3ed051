//! The landmarks a fit gives back: the five landmarks of the model (it has no more than
//! these five) found on the scan through the fitted face's template space ([`fit_landmarks`]),
//! carried from the normalised frame into the scan's own frame and units through the inverse
//! of its alignment, and written to `<out>/<name>/landmarks.txt` for every fitted scan, with or
//! without landmarks given. Where landmarks were given, the fit's record says how far the
//! model's lie from them.
use super::targets::FitTarget;
use crate::codes::FaceCodes;
use crate::trained::{TrainedModel, to_vec};
use glam::DVec3;
use imface_data::landmarks::Landmarks;
use imface_geometry::registration::align::Similarity;
use imface_run::error::Result;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A fitted scan's landmarks, in its own frame and units, beside its codes.
pub const LANDMARKS_FILE: &str = "landmarks.txt";

/// What a fit says of its scan's landmarks (`fit.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LandmarksRecord {
    /// The landmarks were found by the fit (the scan came without), not given.
    pub located: bool,
    /// With landmarks given: the distance of each of the model's five from the given one, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub given_mm: Option<[f64; 5]>,
    /// Their mean.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub given_mean_mm: Option<f64>,
}

/// Surface samples of a scan carried to the template space to find its landmarks.
const TRANSFER_POINTS: usize = 100_000;
/// Each landmark is the mean of this many samples nearest to it in the template space (of 1,
/// 2, 4, 8 and 16, and an affine fit to 32 or 64, two came closest: QUALITY.md, "Fitting
/// without landmarks").
const TRANSFER_NEAREST: usize = 2;

/// The five landmarks of the face `codes` fit to the surface samples of `target`, in the
/// normalised frame: transferred through the template space. The network was trained to warp
/// each scan's landmarks onto the template's, l'' (the landmark consistency term), so the
/// scan samples whose template points lie nearest to each of l'' sit at its landmarks; each is
/// the mean of [`TRANSFER_NEAREST`] such samples. (eta(z), the Landmark-Net's own output for the
/// fitted codes, lies two to three times farther from the true landmarks when no landmark term
/// held the codes: QUALITY.md, "Fitting without landmarks".) A target without surface samples
/// gets eta(z).
pub fn fit_landmarks(model: &TrainedModel, codes: &FaceCodes, target: &FitTarget) -> [DVec3; 5] {
    let s = &target.surface;
    if s.rows == 0 {
        return generated_landmarks(model, codes);
    }
    let stride = s.rows.div_ceil(TRANSFER_POINTS).max(1);
    let points: Vec<DVec3> = (0..s.rows)
        .step_by(stride)
        .map(|r| {
            let p = s.row(r);
            DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
        })
        .collect();
    let template = crate::correspond::to_template(
        model,
        codes,
        &imface_geometry::TriMesh::new(points.clone(), vec![]),
    );
    let l: Vec<f32> = model
        .net
        .template_landmarks
        .val()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap_or_default();
    std::array::from_fn(|k| {
        let Some(lk) = l.get(3 * k..3 * k + 3) else {
            return generated_landmarks(model, codes)[k];
        };
        let lk = DVec3::new(lk[0] as f64, lk[1] as f64, lk[2] as f64);
        let mut by_distance: Vec<(f64, usize)> = template
            .iter()
            .enumerate()
            .map(|(i, t)| (t.distance_squared(lk), i))
            .collect();
        let n = TRANSFER_NEAREST.min(by_distance.len());
        by_distance.select_nth_unstable_by(n.saturating_sub(1), |a, b| a.0.total_cmp(&b.0));
        by_distance[..n]
            .iter()
            .map(|(_, i)| points[*i])
            .sum::<DVec3>()
            / n as f64
    })
}

/// eta(z) of `codes`, in the normalised frame.
pub fn generated_landmarks(model: &TrainedModel, codes: &FaceCodes) -> [DVec3; 5] {
    let eta = to_vec(model.condition(&[codes]).landmarks.reshape([1, 15]));
    std::array::from_fn(|i| {
        DVec3::new(
            eta[3 * i] as f64,
            eta[3 * i + 1] as f64,
            eta[3 * i + 2] as f64,
        )
    })
}

/// Normalised landmarks in the frame and units of a scan whose alignment is `frame`
/// (`None`: the scan was given normalised).
pub fn in_scan_frame(frame: Option<&Similarity>, five: [DVec3; 5]) -> [DVec3; 5] {
    match frame {
        Some(f) => {
            let back = f.inverse();
            five.map(|p| back.apply(p))
        }
        None => five,
    }
}

/// Writes `<dir>/landmarks.txt` for the fitted `codes` of `target` and says how far they lie
/// from its given landmarks; `radius_mm`: mm per normalised unit.
pub fn write_landmarks(
    dir: &Path,
    model: &TrainedModel,
    target: &FitTarget,
    codes: &FaceCodes,
    radius_mm: f64,
) -> Result<LandmarksRecord> {
    let eta = fit_landmarks(model, codes, target);
    Landmarks(in_scan_frame(target.frame.as_ref(), eta).to_vec())
        .write(&dir.join(LANDMARKS_FILE))?;
    let given_mm = target.landmarks.map(|given| {
        std::array::from_fn(|i| {
            let g = given[i];
            eta[i].distance(DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64)) * radius_mm
        })
    });
    Ok(LandmarksRecord {
        located: target.located,
        given_mean_mm: given_mm.map(|d: [f64; 5]| d.iter().sum::<f64>() / 5.0),
        given_mm,
    })
}
