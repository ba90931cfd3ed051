//! Wavefront OBJ reading and writing.
//!
//! Written by hand rather than with `tobj`: tobj re-indexes vertices in the
//! order faces first use them and drops unused ones, which silently breaks
//! landmark vertex indices of a shared topology (FaceScape TU models, the
//! ICT-FaceKit). This reader keeps the file's vertex order exactly, accepts
//! `v/vt/vn` face corners and negative (relative) indices, fan-triangulates
//! polygons, and reports every problem with the file and line.
use crate::{error::DataError, error::Result};
use glam::DVec3;
use imface_geometry::TriMesh;
use std::fmt::Write as _;
use std::path::Path;

/// Reads an OBJ file. Vertex colours (`v x y z r g b`, r/g/b in [0, 1]) are
/// kept when every vertex has them.
pub fn read_obj(path: &Path) -> Result<TriMesh> {
    let text = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let text = String::from_utf8_lossy(&text);
    parse_obj(&text, path)
}

/// Parses OBJ text; `path` only names the source in errors.
pub fn parse_obj(text: &str, path: &Path) -> Result<TriMesh> {
    // A UTF-8 byte-order mark (Windows editors write one) would glue itself to the first
    // keyword and drop that line.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut vertices = Vec::new();
    let mut colors: Vec<[u8; 3]> = Vec::new();
    let mut triangles = Vec::new();
    let mut corners: Vec<u32> = Vec::with_capacity(8);
    for (lineno, line) in text.lines().enumerate() {
        let line_no = lineno + 1;
        let line = line.split('#').next().unwrap_or("");
        let mut fields = line.split_ascii_whitespace();
        match fields.next() {
            Some("v") => {
                let nums: Vec<&str> = fields.collect();
                if nums.len() < 3 {
                    return Err(DataError::parse(
                        path,
                        line_no,
                        "vertex needs 3 coordinates",
                    ));
                }
                let mut xyz = [0.0; 3];
                for (k, s) in nums[..3].iter().enumerate() {
                    xyz[k] = parse_f64(s, path, line_no)?;
                }
                let v = DVec3::from(xyz);
                if !v.is_finite() {
                    return Err(DataError::parse(
                        path,
                        line_no,
                        format!(
                            "vertex {} has a non-finite coordinate ({} {} {})",
                            // 1-based, as the file's face lines count vertices.
                            vertices.len() + 1,
                            nums[0],
                            nums[1],
                            nums[2]
                        ),
                    ));
                }
                vertices.push(v);
                if nums.len() >= 6 {
                    let mut rgb = [0u8; 3];
                    for (k, s) in nums[3..6].iter().enumerate() {
                        let c = parse_f64(s, path, line_no)?;
                        rgb[k] = (c.clamp(0.0, 1.0) * 255.0).round() as u8;
                    }
                    colors.push(rgb);
                }
            }
            Some("f") => {
                corners.clear();
                for corner in fields {
                    let idx = corner.split('/').next().unwrap_or("");
                    let i: i64 = idx.parse().map_err(|_| {
                        DataError::parse(path, line_no, format!("bad face index '{corner}'"))
                    })?;
                    let n = vertices.len() as i64;
                    let resolved = if i > 0 { i - 1 } else { n + i };
                    if i == 0 || resolved < 0 || resolved >= n {
                        return Err(DataError::parse(
                            path,
                            line_no,
                            format!("face index {i} out of range (1..={n} defined so far)"),
                        ));
                    }
                    corners.push(resolved as u32);
                }
                if corners.len() < 3 {
                    return Err(DataError::parse(path, line_no, "face needs 3 vertices"));
                }
                for k in 1..corners.len() - 1 {
                    triangles.push([corners[0], corners[k], corners[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if vertices.is_empty() {
        return Err(DataError::invalid(path, "no vertices (not an OBJ mesh?)"));
    }
    let mut mesh = TriMesh::new(vertices, triangles);
    if colors.len() == mesh.vertices.len() {
        mesh.colors = Some(colors);
    }
    Ok(mesh)
}

fn parse_f64(s: &str, path: &Path, line: usize) -> Result<f64> {
    s.parse()
        .map_err(|_| DataError::parse(path, line, format!("bad number '{s}'")))
}

/// Writes an OBJ file atomically, with vertex colours and normals if present.
pub fn write_obj(path: &Path, mesh: &TriMesh) -> Result<()> {
    let text = obj_text(mesh);
    super::atomic::write_bytes(path, text.as_bytes())
}

/// The OBJ text of a mesh.
pub fn obj_text(mesh: &TriMesh) -> String {
    let mut s = String::with_capacity(mesh.vertices.len() * 40 + mesh.triangles.len() * 24);
    s.push_str("# written by imface\n");
    for (i, v) in mesh.vertices.iter().enumerate() {
        let _ = write!(s, "v {} {} {}", v.x as f32, v.y as f32, v.z as f32);
        if let Some(c) = &mesh.colors {
            let c = c[i];
            let _ = write!(
                s,
                " {:.4} {:.4} {:.4}",
                c[0] as f32 / 255.0,
                c[1] as f32 / 255.0,
                c[2] as f32 / 255.0
            );
        }
        s.push('\n');
    }
    if let Some(normals) = &mesh.normals {
        for n in normals {
            let _ = writeln!(s, "vn {} {} {}", n.x as f32, n.y as f32, n.z as f32);
        }
        for t in &mesh.triangles {
            let _ = writeln!(
                s,
                "f {0}//{0} {1}//{1} {2}//{2}",
                t[0] + 1,
                t[1] + 1,
                t[2] + 1
            );
        }
    } else {
        for t in &mesh.triangles {
            let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_vertex_order_with_unused_vertices_and_triangulates_quads() {
        let text = "v 0 0 0\nv 9 9 9\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 5/1/1 4/2/2 3 1\n";
        let m = parse_obj(text, Path::new("t.obj")).unwrap();
        assert_eq!(m.vertices.len(), 5);
        assert_eq!(m.vertices[1], DVec3::splat(9.0));
        assert_eq!(m.triangles, vec![[4, 3, 2], [4, 2, 0]]);
    }

    #[test]
    fn negative_indices_resolve_relative_to_the_end() {
        let m = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n", Path::new("t")).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
    }

    #[test]
    fn errors_name_the_file_and_line() {
        let cases = [
            ("v 0 0 0\nv 1 0\n", "t.obj:2: vertex needs 3 coordinates"),
            ("v 0 0 nan\n", "t.obj:1: vertex 1 has a non-finite"),
            ("v 0 0 0\nv 1 inf 0\n", "t.obj:2: vertex 2 has a non-finite"),
            ("v 0 0 0\nf 1 2 3\n", "t.obj:2: face index 2 out of range"),
            ("v 0 0 x\n", "t.obj:1: bad number 'x'"),
            ("# nothing\n", "t.obj: no vertices"),
        ];
        for (text, want) in cases {
            let err = parse_obj(text, Path::new("t.obj")).unwrap_err().to_string();
            assert!(err.starts_with(want), "{err:?} should start with {want:?}");
        }
    }

    #[test]
    fn a_byte_order_mark_does_not_drop_the_first_vertex() {
        let text = "\u{feff}v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
        let m = parse_obj(text, Path::new("bom.obj")).unwrap();
        assert_eq!(m.vertices.len(), 3);
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
    }

    #[test]
    fn write_then_read_round_trips_positions_colours_and_faces() {
        let mut m = TriMesh::new(
            vec![DVec3::new(0.5, -1.25, 3.0), DVec3::X, DVec3::Y],
            vec![[0, 1, 2]],
        );
        m.colors = Some(vec![[255, 0, 10], [0, 255, 0], [1, 2, 3]]);
        m.normals = Some(vec![DVec3::Z; 3]);
        let back = parse_obj(&obj_text(&m), Path::new("t")).unwrap();
        assert_eq!(back.vertices, m.vertices);
        assert_eq!(back.triangles, m.triangles);
        assert_eq!(back.colors, m.colors);
    }
}
