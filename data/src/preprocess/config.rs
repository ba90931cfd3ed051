//! Preprocessing settings (`configs/preprocess.toml` documents each). Every
//! section and key is checked: a typo is an error that names it.
use crate::{error::DataError, error::Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The text of `configs/preprocess.toml`, embedded at build time: the defaults.
pub const DEFAULT_CONFIG: &str = include_str!("../../../configs/preprocess.toml");

/// Every preprocessing setting, one section per stage.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PreprocessConfig {
    /// `[align]`: the five-landmark rigid fit.
    pub align: AlignConfig,
    /// `[crop]`: origin and sphere crop.
    pub crop: CropConfig,
    /// `[hidden]`: hidden-surface removal.
    pub hidden: HiddenConfig,
    /// `[retriangulate]`: the x-y height-field retriangulation.
    pub retriangulate: RetriangulateConfig,
    /// `[samples]`: how many SDF samples, from which seed.
    pub samples: SampleConfig,
}

/// `[align]`: the least-squares fit of the five landmarks to a frontal reference.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AlignConfig {
    /// Also fit a uniform scale (off: scans keep their metric size).
    pub scale: bool,
    /// The frontal reference of the five landmarks in mm, nose tip at the
    /// origin, +y up, +z towards the viewer.
    pub reference_mm: [[f64; 3]; 5],
}

impl AlignConfig {
    /// The reference landmarks as points (mm), in the order of the five.
    pub fn reference(&self) -> [glam::DVec3; 5] {
        self.reference_mm.map(glam::DVec3::from)
    }
}

/// `[crop]`: where the origin goes and the sphere kept around it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CropConfig {
    /// The origin lies this far behind the nose tip (along -z).
    pub nose_depth_mm: f64,
    /// Radius of the kept sphere; also the unit of the output coordinates.
    pub radius_mm: f64,
}

/// `[hidden]`: removal of surface hidden from +z, by rays against a BVH.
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

/// `[retriangulate]`: the Delaunay retriangulation on x-y.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RetriangulateConfig {
    /// Drop Delaunay triangles with an x-y edge longer than this many times
    /// the median edge of the visible mesh.
    pub max_edge_factor: f64,
}

/// `[samples]`: SDF samples per scan.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SampleConfig {
    /// Points on the surface (with normals) per scan.
    pub surface: usize,
    /// Free points in the unit ball (with signed distances) per scan.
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
    /// Reads and checks a config file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::parse(&text, path)
    }

    /// Parses and checks a config's TOML text; errors name `path`, line and key.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let origin = path.display().to_string();
        let c: Self = crate::config_file::parse(text, &origin, &[])?;
        c.check()
            .map_err(|m| crate::config_file::blame(text, &origin, &[], &m))?;
        Ok(c)
    }
}

/// Most samples of either kind one scan may ask for: 10 million rows are 240-280 MB per
/// file already; more is a typo, not a setting.
const MAX_SAMPLES: usize = 10_000_000;

impl PreprocessConfig {
    /// Every numeric setting against its range, each message naming its key.
    fn check(&self) -> std::result::Result<(), String> {
        let (crop, hidden, samples) = (&self.crop, &self.hidden, &self.samples);
        let finite = |x: f64| x.is_finite();
        let rules: [(&str, bool, &str); 9] = [
            (
                "crop.radius_mm",
                finite(crop.radius_mm) && crop.radius_mm > 0.0,
                "a positive length",
            ),
            (
                "crop.nose_depth_mm",
                finite(crop.nose_depth_mm)
                    && crop.nose_depth_mm >= 0.0
                    && crop.nose_depth_mm < crop.radius_mm,
                "a length in [0, crop.radius_mm)",
            ),
            (
                "hidden.max_iterations",
                hidden.max_iterations >= 1,
                "at least 1",
            ),
            (
                "hidden.barycentric_tolerance",
                finite(hidden.barycentric_tolerance)
                    && (0.0..0.1).contains(&hidden.barycentric_tolerance),
                "in [0, 0.1)",
            ),
            (
                "hidden.min_distance",
                finite(hidden.min_distance) && hidden.min_distance >= 0.0,
                "a finite distance >= 0",
            ),
            (
                "retriangulate.max_edge_factor",
                finite(self.retriangulate.max_edge_factor)
                    && self.retriangulate.max_edge_factor > 0.0,
                "positive",
            ),
            (
                "samples.surface",
                (1..=MAX_SAMPLES).contains(&samples.surface),
                "in 1..=10000000",
            ),
            (
                "samples.free",
                (1..=MAX_SAMPLES).contains(&samples.free),
                "in 1..=10000000 (the eikonal and free-space terms need them)",
            ),
            (
                "align.reference_mm",
                self.align
                    .reference_mm
                    .iter()
                    .flatten()
                    .all(|v| v.is_finite()),
                "finite coordinates",
            ),
        ];
        match rules.iter().find(|(_, ok, _)| !ok) {
            Some((key, _, range)) => Err(format!("{key} must be {range}")),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_written_as_toml_read_back_the_same() {
        // A training run keeps them as preprocess.toml (`toml::to_string`).
        let mut c = PreprocessConfig::default();
        c.samples.surface = 100_000;
        c.align.scale = true;
        let text = toml::to_string(&c).unwrap();
        assert_eq!(
            PreprocessConfig::parse(&text, Path::new("p.toml")).unwrap(),
            c
        );
    }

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

    #[test]
    fn out_of_range_settings_name_their_key() {
        let set = |key: &str, from: &str, to: &str| {
            let text = DEFAULT_CONFIG.replace(from, to);
            assert_ne!(text, DEFAULT_CONFIG, "{from} not in the config");
            let err = PreprocessConfig::parse(&text, Path::new("p.toml")).expect_err(to);
            let msg = err.to_string();
            let name = key.rsplit('.').next().unwrap();
            let line = 1 + text
                .lines()
                .position(|l| l.trim_start().starts_with(&format!("{name} =")))
                .unwrap();
            assert!(
                msg.starts_with(&format!("p.toml:{line}: {key} ")),
                "{to}: {msg}"
            );
        };
        set("samples.free", "free = 15000", "free = 0");
        set(
            "samples.surface",
            "surface = 250000",
            "surface = 1000000000000",
        );
        set(
            "crop.nose_depth_mm",
            "nose_depth_mm = 40.0",
            "nose_depth_mm = nan",
        );
        set(
            "crop.nose_depth_mm",
            "nose_depth_mm = 40.0",
            "nose_depth_mm = -4.0",
        );
        set(
            "crop.nose_depth_mm",
            "nose_depth_mm = 40.0",
            "nose_depth_mm = 400.0",
        );
        set("crop.radius_mm", "radius_mm = 100.0", "radius_mm = inf");
        set(
            "hidden.max_iterations",
            "max_iterations = 10",
            "max_iterations = 0",
        );
        set(
            "hidden.min_distance",
            "min_distance = 1e-7",
            "min_distance = -1.0",
        );
        set(
            "hidden.barycentric_tolerance",
            "barycentric_tolerance = 1e-9",
            "barycentric_tolerance = nan",
        );
        set(
            "retriangulate.max_edge_factor",
            "max_edge_factor = 6.0",
            "max_edge_factor = 0",
        );
        set("align.reference_mm", "[0.0, 0.0, 0.0]", "[0.0, nan, 0.0]");
    }
}
