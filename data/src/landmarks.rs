//! Facial landmarks: 5 or 68 points per scan, given either as vertex indices
//! of a shared topology or as 3-D coordinates in a sidecar text file (one
//! `x y z` per line, like FaceScape's `.bnd`).
//!
//! ImFace uses five: the two outer eye corners, the nose tip and the two mouth
//! corners, in that order (68-point Multi-PIE indices 36, 45, 30, 48, 54).
use crate::{error::DataError, error::Result};
use glam::DVec3;
use imface_geometry::TriMesh;
use std::path::Path;

/// The 68-point indices of the five ImFace landmarks, in ImFace order.
pub const FIVE_OF_68: [usize; 5] = [36, 45, 30, 48, 54];
/// Index of the nose tip among the five.
pub const NOSE_TIP: usize = 2;
/// Names of the five ImFace landmarks, in ImFace order.
pub const FIVE_NAMES: [&str; 5] = [
    "right_eye_outer",
    "left_eye_outer",
    "nose_tip",
    "right_mouth_corner",
    "left_mouth_corner",
];

/// A scan's landmarks as 3-D points (5 or 68 of them), in the scan's units.
#[derive(Debug, Clone, PartialEq)]
pub struct Landmarks(pub Vec<DVec3>);

impl Landmarks {
    /// The five ImFace landmarks of a 5- or 68-point set.
    pub fn five(&self, source: &Path) -> Result<[DVec3; 5]> {
        match self.0.len() {
            5 => Ok([self.0[0], self.0[1], self.0[2], self.0[3], self.0[4]]),
            68 => Ok(FIVE_OF_68.map(|i| self.0[i])),
            n => Err(DataError::invalid(
                source,
                format!("expected 5 or 68 landmarks, found {n}"),
            )),
        }
    }

    /// Landmarks at the given vertices of a mesh.
    pub fn from_vertices(mesh: &TriMesh, indices: &[usize], source: &Path) -> Result<Self> {
        indices
            .iter()
            .map(|&i| {
                mesh.vertices.get(i).copied().ok_or_else(|| {
                    DataError::invalid(
                        source,
                        format!(
                            "landmark vertex index {i} out of range (mesh has {} vertices)",
                            mesh.vertices.len()
                        ),
                    )
                })
            })
            .collect::<Result<_>>()
            .map(Self)
    }

    /// Reads `x y z` per line (blank lines and `#` comments ignored).
    pub fn read_coordinates(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::parse_coordinates(&text, path)
    }

    /// Parses the text of a coordinates sidecar; `path` only names the source in errors.
    pub fn parse_coordinates(text: &str, path: &Path) -> Result<Self> {
        let mut points = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let nums: Vec<f64> = line
                .split(|c: char| c.is_ascii_whitespace() || c == ',')
                .filter(|s| !s.is_empty())
                .map(|s| s.parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| {
                    DataError::parse(path, i + 1, format!("bad landmark line '{line}'"))
                })?;
            let p = match nums[..] {
                [x, y, z] => DVec3::new(x, y, z),
                _ => {
                    return Err(DataError::parse(
                        path,
                        i + 1,
                        format!("expected 3 numbers, found {}", nums.len()),
                    ));
                }
            };
            if !p.is_finite() {
                return Err(DataError::parse(path, i + 1, "non-finite landmark"));
            }
            points.push(p);
        }
        let lm = Self(points);
        lm.five(path)?;
        Ok(lm)
    }

    /// Reads vertex indices (integers separated by whitespace or commas).
    pub fn read_indices(path: &Path) -> Result<Vec<usize>> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::parse_indices(&text, path)
    }

    /// Parses the text of a landmark index file; `path` only names the source in errors.
    pub fn parse_indices(text: &str, path: &Path) -> Result<Vec<usize>> {
        let idx: Vec<usize> = text
            .split(|c: char| c.is_ascii_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .map(|s| {
                s.parse()
                    .map_err(|_| DataError::invalid(path, format!("bad vertex index '{s}'")))
            })
            .collect::<Result<_>>()?;
        if idx.len() != 5 && idx.len() != 68 {
            return Err(DataError::invalid(
                path,
                format!("expected 5 or 68 landmark indices, found {}", idx.len()),
            ));
        }
        Ok(idx)
    }

    /// The text form read by [`Landmarks::read_coordinates`].
    pub fn to_text(&self) -> String {
        self.0
            .iter()
            .map(|p| format!("{} {} {}\n", p.x, p.y, p.z))
            .collect()
    }

    /// Writes [`Landmarks::to_text`] to `path`, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        crate::io::atomic::write_bytes(path, self.to_text().as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn five_of_68_picks_the_imface_points() {
        let lm = Landmarks((0..68).map(|i| DVec3::splat(i as f64)).collect());
        let five = lm.five(Path::new("x")).unwrap();
        assert_eq!(five.map(|p| p.x as usize), FIVE_OF_68);
        let err = Landmarks(vec![DVec3::ZERO; 4]).five(Path::new("x.bnd"));
        assert_eq!(
            err.unwrap_err().to_string(),
            "x.bnd: expected 5 or 68 landmarks, found 4"
        );
    }

    #[test]
    fn coordinates_round_trip_and_errors_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        let lm = Landmarks((0..5).map(|i| DVec3::new(i as f64, 0.5, -1.0)).collect());
        lm.write(&p).unwrap();
        assert_eq!(Landmarks::read_coordinates(&p).unwrap(), lm);
        std::fs::write(&p, "1 2 3\n1 2\n").unwrap();
        let err = Landmarks::read_coordinates(&p).unwrap_err().to_string();
        assert!(
            err.ends_with("a.txt:2: expected 3 numbers, found 2"),
            "{err}"
        );
    }

    #[test]
    fn vertex_landmarks_check_the_range() {
        let m = TriMesh::new(vec![DVec3::ZERO; 3], vec![]);
        let err = Landmarks::from_vertices(&m, &[0, 3], Path::new("s.obj")).unwrap_err();
        assert!(err.to_string().contains("index 3 out of range"));
    }
}
