//! Where scans come from. Every source yields [`ScanRecord`]s: a mesh file,
//! its identity and expression, and where its landmarks are; preprocessing
//! reads them the same way whatever their origin.
pub mod facescape;
pub mod generic;
pub mod ict_synth;

use crate::{error::DataError, error::Result, io::read_mesh, landmarks::Landmarks};
use imface_geometry::TriMesh;
use std::path::{Path, PathBuf};

/// Where a scan's landmarks come from.
#[derive(Debug, Clone, PartialEq)]
pub enum LandmarkSource {
    /// Vertex indices into the scan's own mesh (shared topology).
    Vertices {
        /// The landmark vertices (5 or 68).
        indices: Vec<usize>,
        /// The index file they were read from, for messages.
        file: PathBuf,
    },
    /// A sidecar text file of `x y z` lines.
    Coordinates(PathBuf),
    /// No landmarks found; preprocessing reports the scan as failed.
    Missing(String),
}

/// One scan a source found: its mesh file, person, expression and landmarks.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanRecord {
    /// The person.
    pub identity: String,
    /// The expression.
    pub expression: String,
    /// The mesh file (OBJ or PLY).
    pub mesh: PathBuf,
    /// Where its landmarks are.
    pub landmarks: LandmarkSource,
    /// Millimetres per unit of the mesh and its landmarks: 1 for scans in mm (every source's
    /// default); the landmark-free fit sets it from the size of the face it finds.
    pub mm_per_unit: f64,
}

impl ScanRecord {
    /// Its person and expression.
    pub fn scan_id(&self) -> crate::scan_id::ScanId {
        crate::scan_id::ScanId::new(&self.identity, &self.expression)
    }

    /// A stable name, `<identity>/<expression>` (its directory is [`crate::scan_id::ScanId::dir`]).
    pub fn id(&self) -> String {
        self.scan_id().to_string()
    }

    /// Reads the mesh and its landmarks, in the scan's own units.
    pub fn load(&self) -> Result<(TriMesh, Landmarks)> {
        let mesh = read_mesh(&self.mesh)?;
        let landmarks = match &self.landmarks {
            LandmarkSource::Vertices { indices, file } => {
                Landmarks::from_vertices(&mesh, indices, file)
                    .map_err(|e| DataError::invalid(&self.mesh, format!("landmarks from {e}")))?
            }
            LandmarkSource::Coordinates(p) => Landmarks::read_coordinates(p)?,
            LandmarkSource::Missing(why) => {
                return Err(DataError::invalid(
                    &self.mesh,
                    format!("missing landmarks: {why}"),
                ));
            }
        };
        landmarks.five(&self.mesh)?;
        Ok((mesh, landmarks))
    }
}

/// Which directory layout to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Layout {
    /// FaceScape when some `<id>/models_reg` folder exists, else generic.
    #[default]
    Auto,
    /// `<id>/models_reg/<k>_<expression>.obj` with a landmark vertex-index file.
    FaceScape,
    /// Meshes with sidecar landmarks, named by a manifest or a file-name pattern.
    Generic,
}

/// How [`discover_with`] reads a scan directory.
#[derive(Debug, Clone, Default)]
pub struct DiscoverOptions {
    /// Which layout to read.
    pub layout: Layout,
    /// Generic layout: file-stem pattern (default `{identity}_{expression}`).
    pub pattern: Option<String>,
    /// FaceScape layout: the landmark vertex-index file.
    pub landmark_indices: Option<PathBuf>,
}

/// Finds the scans under `input` with the default options.
pub fn discover(input: &Path) -> Result<Vec<ScanRecord>> {
    discover_with(input, &DiscoverOptions::default())
}

/// Finds the scans under `input`: a FaceScape-layout tree
/// (`<id>/models_reg/<k>_<expression>.obj`, which `imface synth` writes too)
/// or a generic directory of meshes with sidecar landmarks.
pub fn discover_with(input: &Path, opts: &DiscoverOptions) -> Result<Vec<ScanRecord>> {
    if !input.is_dir() {
        return Err(DataError::invalid(input, "input is not a directory"));
    }
    let facescape = match opts.layout {
        Layout::Auto => facescape::looks_like(input),
        Layout::FaceScape => true,
        Layout::Generic => false,
    };
    let scans = if facescape {
        facescape::discover(input, opts.landmark_indices.as_deref())?
    } else {
        let mut g = generic::GenericOptions::default();
        if let Some(p) = &opts.pattern {
            g.pattern = p.clone();
        }
        generic::discover(input, &g)?
    };
    if scans.is_empty() {
        return Err(DataError::invalid(
            input,
            "no scans found (expected <id>/models_reg/<k>_<expression>.obj, a manifest.csv, \
             or OBJ/PLY files with sidecar landmarks)",
        ));
    }
    Ok(scans)
}

/// Sorted directory entries, with errors naming the directory.
pub(crate) fn read_dir_sorted(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DataError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    Ok(entries)
}
