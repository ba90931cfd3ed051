//! Preprocessing settings (`configs/preprocess.toml` documents each). Every
//! section and key is checked: a typo is an error that names it.
use crate::{DataError, error::Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const DEFAULT_CONFIG: &str = include_str!("../../../configs/preprocess.toml");

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PreprocessConfig {
    pub align: AlignConfig,
    pub crop: CropConfig,
    pub hidden: HiddenConfig,
    pub retriangulate: RetriangulateConfig,
    pub samples: SampleConfig,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AlignConfig {
    /// Also fit a uniform scale (off: scans keep their metric size).
    pub scale: bool,
    /// The frontal reference of the five landmarks in mm, nose tip at the
    /// origin, +y up, +z towards the viewer.
    pub reference_mm: [[f64; 3]; 5],
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CropConfig {
    /// The origin lies this far behind the nose tip (along -z).
    pub nose_depth_mm: f64,
    /// Radius of the kept sphere; also the unit of the output coordinates.
    pub radius_mm: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HiddenConfig {
    /// Upper bound on the remove-and-retest rounds.
    pub max_iterations: usize,
    /// Barycentric tolerance of the ray-triangle test.
    pub barycentric_tolerance: f64,
    /// Hits closer than this (output units) to the ray's start are ignored.
    pub min_distance: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RetriangulateConfig {
    /// Drop Delaunay triangles with an x-y edge longer than this many times
    /// the median edge of the visible mesh.
    pub max_edge_factor: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SampleConfig {
    pub surface: usize,
    pub free: usize,
    /// Base seed; each scan's stream also depends on its identity/expression.
    pub seed: u64,
}

impl Default for PreprocessConfig {
    fn default() -> Self {
        Self::parse(DEFAULT_CONFIG, Path::new("configs/preprocess.toml"))
            .expect("the embedded preprocessing config is valid")
    }
}

impl PreprocessConfig {
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::parse(&text, path)
    }

    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let c: Self = toml::from_str(text).map_err(|e| DataError::invalid(path, e.to_string()))?;
        let bad = |m: &str| Err(DataError::invalid(path, m.to_string()));
        if c.crop.radius_mm.is_nan() || c.crop.radius_mm <= 0.0 {
            return bad("crop.radius_mm must be positive");
        }
        if c.samples.surface == 0 {
            return bad("samples.surface must be at least 1");
        }
        if c.retriangulate.max_edge_factor.is_nan() || c.retriangulate.max_edge_factor <= 0.0 {
            return bad("retriangulate.max_edge_factor must be positive");
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typos_are_errors_that_name_the_key_and_file() {
        let text = DEFAULT_CONFIG.replace("radius_mm", "raduis_mm");
        let err = PreprocessConfig::parse(&text, Path::new("my.toml")).unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("my.toml:"), "{msg}");
        assert!(msg.contains("raduis_mm"), "{msg}");
        let c = PreprocessConfig::default();
        assert_eq!(c.samples.surface, 250_000);
        assert_eq!(c.samples.free, 15_000);
        assert_eq!(c.crop.radius_mm, 100.0);
    }
}
