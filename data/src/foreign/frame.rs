//! The face frame of a scan, in which every region of a foreign variant is defined: the
//! preprocessing's normalised frame of the five landmarks, scaled back to millimetres, so
//! that a region means the same part of the face on every scan.
use crate::landmarks::NOSE_TIP;
use crate::preprocess::config::PreprocessConfig;
use crate::preprocess::scan::normalising_transform;
use crate::{error::Result, landmarks::Landmarks};
use glam::DVec3;
use imface_geometry::registration::align::Similarity;
use std::path::Path;

/// The preprocessing's face frame in millimetres: the crop centre (40 mm behind the nose
/// tip) at the origin, +y up, +z towards the viewer, +x the face's left side.
pub(super) struct FaceFrame {
    /// Raw scan (mm) to the frame: the normalising transform times the crop radius.
    pub(super) to_frame: Similarity,
    /// Raw scan (mm) to the normalised frame (1 unit = the crop radius).
    pub(super) to_normalised: Similarity,
    /// The five landmarks in the frame.
    pub(super) five: [DVec3; 5],
    /// Every landmark (5 or 68) in the frame.
    pub(super) all: Vec<DVec3>,
    /// The preprocessing crop's radius.
    pub(super) crop_radius_mm: f64,
}

impl FaceFrame {
    pub(super) fn new(
        landmarks: &Landmarks,
        cfg: &PreprocessConfig,
        source: &Path,
    ) -> Result<Self> {
        let raw_five = landmarks.five(source)?;
        let to_normalised = normalising_transform(&raw_five, cfg);
        let to_frame = to_normalised.then(&Similarity {
            scale: cfg.crop.radius_mm,
            ..Similarity::IDENTITY
        });
        Ok(Self {
            to_frame,
            to_normalised,
            five: raw_five.map(|p| to_frame.apply(p)),
            all: landmarks.0.iter().map(|p| to_frame.apply(*p)).collect(),
            crop_radius_mm: cfg.crop.radius_mm,
        })
    }

    pub(super) fn nose_tip(&self) -> DVec3 {
        self.five[NOSE_TIP]
    }
}
