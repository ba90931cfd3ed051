//! One scan through the whole pipeline, in memory.
use super::config::PreprocessConfig;
use super::crop::crop_to_sphere;
use super::face_frame::{check_crop, check_landmarks};
use super::hidden::{HiddenStats, remove_hidden};
use super::retriangulate::{RetriangulateStats, retriangulate};
use super::sampling::{sample_free, sample_surface};
use crate::io::npy::Array2;
use crate::landmarks::NOSE_TIP;
use crate::{error::DataError, error::Result, landmarks::Landmarks};
use glam::{DQuat, DVec3};
use imface_geometry::TriMesh;
use imface_geometry::partitioning::bvh::Bvh;
use imface_geometry::registration::align::{Similarity, fit};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// Vertex and triangle counts of a mesh.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    /// Number of vertices.
    pub vertices: usize,
    /// Number of triangles.
    pub triangles: usize,
}

impl From<&TriMesh> for Counts {
    fn from(m: &TriMesh) -> Self {
        Self {
            vertices: m.vertices.len(),
            triangles: m.triangles.len(),
        }
    }
}

/// The mesh's size after each stage.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StageCounts {
    /// The scan as read.
    pub raw: Counts,
    /// After alignment and the sphere crop.
    pub cropped: Counts,
    /// After hidden-surface removal.
    pub visible: Counts,
    /// After retriangulation into the pseudo-watertight mesh.
    pub watertight: Counts,
}

/// Seconds spent in each stage.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StageSeconds {
    /// Reading the mesh and landmarks.
    pub load: f64,
    /// Landmark checks, alignment and crop.
    pub align_crop: f64,
    /// Hidden-surface removal.
    pub hidden: f64,
    /// Retriangulation.
    pub retriangulate: f64,
    /// Sampling the surface.
    pub surface_samples: f64,
    /// Sampling free points and their signed distances.
    pub free_samples: f64,
    /// Writing the scan's files.
    pub write: f64,
}

/// One preprocessed scan in memory: its samples, mesh, landmarks and what each stage did.
pub struct ScanOutput {
    /// `surface x 6`: x y z nx ny nz.
    pub surface: Array2,
    /// `free x 7`: x y z sdf gx gy gz.
    pub free: Array2,
    /// The pseudo-watertight mesh, in normalised units.
    pub mesh: TriMesh,
    /// The five landmarks, normalised.
    pub landmarks5: [DVec3; 5],
    /// All landmarks of the scan (5 or 68), normalised.
    pub landmarks: Landmarks,
    /// Raw scan coordinates (mm) to normalised coordinates.
    pub transform: Similarity,
    /// Mesh size after each stage.
    pub counts: StageCounts,
    /// What hidden-surface removal did.
    pub hidden: HiddenStats,
    /// What retriangulation made and dropped.
    pub retriangulate: RetriangulateStats,
    /// Time per stage (`write` is filled in by the caller that writes the files).
    pub seconds: StageSeconds,
}

/// The normalising transform of a scan: alignment of its five landmarks to
/// the reference, then the origin `nose_depth_mm` behind the aligned nose
/// tip, then division by `radius_mm`.
pub fn normalising_transform(five: &[DVec3; 5], cfg: &PreprocessConfig) -> Similarity {
    let align = fit(five, &cfg.align.reference(), cfg.align.scale);
    let nose = align.apply(five[NOSE_TIP]);
    let to_origin = Similarity {
        rotation: DQuat::IDENTITY,
        translation: DVec3::new(0.0, 0.0, cfg.crop.nose_depth_mm) - nose,
        scale: 1.0,
    };
    let normalise = Similarity {
        rotation: DQuat::IDENTITY,
        translation: DVec3::ZERO,
        scale: 1.0 / cfg.crop.radius_mm,
    };
    align.then(&to_origin).then(&normalise)
}

/// Runs the pipeline on one scan. `source` names the scan in errors; `seed`
/// fixes its samples.
pub fn preprocess_scan(
    mut mesh: TriMesh,
    landmarks: &Landmarks,
    cfg: &PreprocessConfig,
    seed: u64,
    source: &Path,
) -> Result<ScanOutput> {
    let mut seconds = StageSeconds::default();
    let mut counts = StageCounts {
        raw: Counts::from(&mesh),
        ..Default::default()
    };
    if let Some(i) = mesh.first_non_finite() {
        return Err(DataError::invalid(
            source,
            format!("vertex {i} is not finite"),
        ));
    }
    if mesh.triangles.is_empty() {
        return Err(DataError::invalid(source, "the mesh has no triangles"));
    }
    let t = Instant::now();
    let five = landmarks.five(source)?;
    check_landmarks(&five, &mesh, cfg).map_err(|m| DataError::invalid(source, m))?;
    let transform = normalising_transform(&five, cfg);
    mesh.map_vertices(|v| transform.apply(v));
    let cropped = crop_to_sphere(&mesh, 1.0);
    counts.cropped = Counts::from(&cropped);
    seconds.align_crop = t.elapsed().as_secs_f64();
    if cropped.triangles.is_empty() {
        return Err(DataError::invalid(
            source,
            format!(
                "nothing left after the crop to {} mm around the point {} mm behind the nose tip \
                 (is the scan in mm, are the landmarks on it?)",
                cfg.crop.radius_mm, cfg.crop.nose_depth_mm
            ),
        ));
    }

    let t = Instant::now();
    let mut visible = cropped.clone();
    let hidden = remove_hidden(&mut visible, &cfg.hidden);
    counts.visible = Counts::from(&visible);
    seconds.hidden = t.elapsed().as_secs_f64();
    if visible.triangles.is_empty() {
        return Err(DataError::invalid(
            source,
            "no surface is visible from +z after hidden-surface removal",
        ));
    }
    check_crop(&visible).map_err(|m| DataError::invalid(source, m))?;

    let t = Instant::now();
    let (watertight, retri) = retriangulate(&visible, &cropped, &cfg.retriangulate)
        .map_err(|e| DataError::invalid(source, e))?;
    counts.watertight = Counts::from(&watertight);
    seconds.retriangulate = t.elapsed().as_secs_f64();
    if watertight.triangles.is_empty() {
        return Err(DataError::invalid(
            source,
            "re-triangulation left no triangles",
        ));
    }

    let t = Instant::now();
    let surface = sample_surface(&watertight, cfg.samples.surface, seed);
    seconds.surface_samples = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let bvh = Bvh::new(&watertight);
    let free = sample_free(&watertight, &bvh, cfg.samples.free, seed);
    seconds.free_samples = t.elapsed().as_secs_f64();

    Ok(ScanOutput {
        surface,
        free,
        mesh: watertight,
        landmarks5: five.map(|p| transform.apply(p)),
        landmarks: Landmarks(landmarks.0.iter().map(|p| transform.apply(*p)).collect()),
        transform,
        counts,
        hidden,
        retriangulate: retri,
        seconds,
    })
}
