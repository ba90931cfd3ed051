//! The ICT-FaceKit light model (MIT licence, built from light-stage scans):
//! a linear face model with 100 identity shapes and 53 ARKit-named expression
//! blendshapes over one topology, in centimetres. imface uses its face area
//! (vertices 0-9408), which comes first in the original files, so both the
//! original kit and the cropped copy shipped beside this project load.
use crate::{error::DataError, error::Result, io::obj::read_obj, landmarks::Landmarks};
use glam::DVec3;
use imface_geometry::TriMesh;
use rayon::prelude::*;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Vertices of the face area.
pub const FACE_VERTICES: usize = 9409;
/// The five ImFace landmarks as kit vertex indices, in ImFace order
/// (right / left outer eye corner, nose tip, right / left mouth corner).
pub const FIVE_LANDMARK_VERTICES: [usize; 5] = [1507, 3721, 4857, 5708, 6213];
/// Identity shapes of the kit.
pub const IDENTITY_SHAPES: usize = 100;
/// Where to get the kit, for error messages.
pub const KIT_SOURCE: &str = "https://github.com/ICT-VGL/ICT-FaceKit (MIT licence)";

/// The loaded kit: the neutral face and the identity and expression offsets from it.
pub struct IctKit {
    /// The kit's directory.
    pub dir: PathBuf,
    /// The generic neutral face (cm), face area only.
    pub neutral: TriMesh,
    /// identity_i - neutral, per identity shape.
    pub identity_deltas: Vec<Vec<DVec3>>,
    /// Blendshape names, in the kit's order.
    pub expression_names: Vec<String>,
    /// expression_j - neutral, per blendshape.
    pub expression_deltas: Vec<Vec<DVec3>>,
    /// The 68 Multi-PIE landmark vertices.
    pub landmarks68: Vec<usize>,
}

#[derive(Deserialize)]
struct VertexIndices {
    expressions: Vec<String>,
    idx_to_landmark_verts: Vec<usize>,
}

/// The environment variable naming the kit's directory.
pub const ENV_VAR: &str = "IMFACE_ICT";

/// Finds the kit: `explicit` (a `--ict` flag), else `$IMFACE_ICT`, else
/// `<user data dir>/imface/ict-facekit`. A relative path means relative to where the user
/// typed it, the current directory; the returned path is absolute, and so is the one the
/// error names, with how to get the kit.
pub fn locate(explicit: Option<&Path>) -> Result<PathBuf> {
    let (dir, origin) = if let Some(d) = explicit {
        (d.to_path_buf(), "--ict")
    } else if let Some(d) = std::env::var_os(ENV_VAR) {
        (PathBuf::from(d), ENV_VAR)
    } else {
        (default_dir(), "the default location")
    };
    let dir = absolute(&dir);
    if model_dir(&dir).is_some() {
        return Ok(dir);
    }
    Err(DataError::invalid(
        &dir,
        format!(
            "no ICT-FaceKit found (from {origin}). Get it from {KIT_SOURCE}:\n  \
             git clone --depth 1 https://github.com/ICT-VGL/ICT-FaceKit {}\n\
             then pass --ict DIR or set {ENV_VAR}=DIR (DIR holds FaceXModel/).",
            default_dir().display()
        ),
    ))
}

/// `path` made absolute against the current directory (unchanged if that cannot be read).
fn absolute(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

/// The workspace root of this source tree (the `data` crate sits one level below it).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// The kit for this workspace's own tests and benchmarks: `$IMFACE_ICT`, else
/// `../shared/ict-facekit` beside the checkout (where CI lays it). Cargo runs each test binary
/// in its own package's directory, so a relative `$IMFACE_ICT` is taken relative to the
/// workspace root, where `cargo test` is typed, not to that directory.
pub fn workspace_kit_dir() -> PathBuf {
    kit_dir_from(
        std::env::var_os(ENV_VAR).map(PathBuf::from),
        &workspace_root(),
    )
}

/// [`workspace_kit_dir`] for a given `$IMFACE_ICT` value and workspace root.
pub fn kit_dir_from(env: Option<PathBuf>, root: &Path) -> PathBuf {
    let dir = env.unwrap_or_else(|| PathBuf::from("../shared/ict-facekit"));
    if dir.is_relative() {
        root.join(dir)
    } else {
        dir
    }
}

/// `<user data dir>/imface/ict-facekit`.
pub fn default_dir() -> PathBuf {
    dirs::data_dir()
        .unwrap_or_else(|| PathBuf::from("."))
        .join("imface")
        .join("ict-facekit")
}

/// The model directory inside `dir`: `dir/FaceXModel` or `dir` itself.
pub fn model_dir(dir: &Path) -> Option<PathBuf> {
    [dir.join("FaceXModel"), dir.to_path_buf()]
        .into_iter()
        .find(|d| d.join("generic_neutral_mesh.obj").is_file())
}

impl IctKit {
    /// Loads the kit from `dir` (the repository root or its `FaceXModel`).
    pub fn load(dir: &Path) -> Result<Self> {
        let model = model_dir(dir).ok_or_else(|| {
            DataError::invalid(
                dir,
                format!(
                    "no ICT-FaceKit here (expected FaceXModel/generic_neutral_mesh.obj); get it from {KIT_SOURCE}"
                ),
            )
        })?;
        let index_path = model.join("vertex_indices.json");
        let text =
            std::fs::read_to_string(&index_path).map_err(|e| DataError::io(&index_path, e))?;
        let index: VertexIndices = serde_json::from_str(&text)
            .map_err(|e| DataError::invalid(&index_path, e.to_string()))?;
        let neutral = face_area(read_obj(&model.join("generic_neutral_mesh.obj"))?, &model)?;
        let deltas = |names: Vec<String>| -> Result<Vec<Vec<DVec3>>> {
            names
                .par_iter()
                .map(|name| {
                    let path = model.join(format!("{name}.obj"));
                    let m = read_obj(&path)?;
                    if m.vertices.len() < FACE_VERTICES {
                        return Err(DataError::invalid(
                            &path,
                            format!(
                                "{} vertices, the face area needs {FACE_VERTICES}",
                                m.vertices.len()
                            ),
                        ));
                    }
                    Ok(m.vertices[..FACE_VERTICES]
                        .iter()
                        .zip(&neutral.vertices)
                        .map(|(v, n)| *v - *n)
                        .collect())
                })
                .collect()
        };
        let identity_deltas = deltas(
            (0..IDENTITY_SHAPES)
                .map(|i| format!("identity{i:03}"))
                .collect(),
        )?;
        let expression_deltas = deltas(index.expressions.clone())?;
        if let Some(&bad) = index
            .idx_to_landmark_verts
            .iter()
            .find(|&&i| i >= FACE_VERTICES)
        {
            return Err(DataError::invalid(
                &index_path,
                format!("landmark vertex {bad} is outside the face area"),
            ));
        }
        Ok(Self {
            dir: model,
            neutral,
            identity_deltas,
            expression_names: index.expressions,
            expression_deltas,
            landmarks68: index.idx_to_landmark_verts,
        })
    }

    /// The kit's shape for identity coefficients `a` and blendshape weights
    /// `w` (by blendshape index), in centimetres.
    pub fn shape(&self, a: &[f64], w: &[(usize, f64)]) -> Vec<DVec3> {
        let mut v = self.neutral.vertices.clone();
        let terms = a
            .iter()
            .zip(&self.identity_deltas)
            .map(|(c, d)| (*c, d))
            .chain(w.iter().map(|(j, c)| (*c, &self.expression_deltas[*j])));
        for (c, d) in terms {
            if c != 0.0 {
                for (v, d) in v.iter_mut().zip(d) {
                    *v += c * *d;
                }
            }
        }
        v
    }

    /// The position of the blendshape of this ARKit name in `expression_names`.
    pub fn blendshape_index(&self, name: &str) -> Option<usize> {
        self.expression_names.iter().position(|n| n == name)
    }

    /// The 68 landmarks of a shape.
    pub fn landmarks_of(&self, mesh: &TriMesh) -> Result<Landmarks> {
        Landmarks::from_vertices(mesh, &self.landmarks68, &self.dir)
    }
}

/// Crops a kit mesh to the face area: the first `FACE_VERTICES` vertices and
/// the polygons among them.
fn face_area(mut mesh: TriMesh, dir: &Path) -> Result<TriMesh> {
    if mesh.vertices.len() < FACE_VERTICES {
        return Err(DataError::invalid(
            dir.join("generic_neutral_mesh.obj"),
            format!(
                "{} vertices, the face area needs {FACE_VERTICES}",
                mesh.vertices.len()
            ),
        ));
    }
    let keep: Vec<bool> = (0..mesh.vertices.len())
        .map(|i| i < FACE_VERTICES)
        .collect();
    mesh.keep_vertices(&keep);
    Ok(mesh)
}
