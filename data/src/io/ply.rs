//! PLY reading and writing. Writes binary little-endian PLY with optional
//! per-vertex normals and colours; reads ASCII and binary little-endian PLY
//! with any scalar vertex properties and a `vertex_indices` face list (what
//! MeshLab, Open3D and this writer produce). Small enough to own rather than
//! pull in a general PLY crate.
use crate::{error::DataError, error::Result};
use glam::DVec3;
use imface_geometry::TriMesh;
use std::path::Path;

/// Writes a binary little-endian PLY atomically.
pub fn write_ply(path: &Path, mesh: &TriMesh) -> Result<()> {
    let bytes = ply_bytes(mesh);
    super::atomic::write_bytes(path, &bytes)
}

/// The bytes of a binary little-endian PLY.
pub fn ply_bytes(mesh: &TriMesh) -> Vec<u8> {
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by imface\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n",
        mesh.vertices.len()
    );
    if mesh.normals.is_some() {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if mesh.colors.is_some() {
        header.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    header.push_str(&format!(
        "element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.triangles.len()
    ));
    let mut out = header.into_bytes();
    out.reserve(mesh.vertices.len() * 27 + mesh.triangles.len() * 13);
    for (i, v) in mesh.vertices.iter().enumerate() {
        for c in v.to_array() {
            out.extend_from_slice(&(c as f32).to_le_bytes());
        }
        if let Some(n) = &mesh.normals {
            for c in n[i].to_array() {
                out.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
        if let Some(col) = &mesh.colors {
            out.extend_from_slice(&col[i]);
        }
    }
    for t in &mesh.triangles {
        out.push(3);
        for &v in t {
            out.extend_from_slice(&(v as i32).to_le_bytes());
        }
    }
    out
}

#[derive(Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }
    fn read_le(self, b: &[u8]) -> f64 {
        match self {
            Self::I8 => b[0] as i8 as f64,
            Self::U8 => b[0] as f64,
            Self::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Self::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Self::I32 => i32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Self::U32 => u32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Self::F32 => f32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Self::F64 => f64::from_le_bytes(b[..8].try_into().unwrap()),
        }
    }
}

enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

/// Reads a PLY mesh (ASCII or binary little-endian).
pub fn read_ply(path: &Path) -> Result<TriMesh> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    parse_ply(&bytes, path)
}

/// Parses the bytes of a PLY file (ASCII or binary little-endian); `path` names it in errors.
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<TriMesh> {
    let bad = |msg: &str| DataError::invalid(path, format!("PLY: {msg}"));
    let (binary, elements, body) = parse_header(bytes, path)?;
    let mut reader = Reader {
        binary,
        body,
        pos: 0,
        unparsed: None,
        tokens: if binary {
            Vec::new()
        } else {
            std::str::from_utf8(body)
                .map_err(|_| bad("ASCII body is not text"))?
                .split_ascii_whitespace()
                .rev()
                .collect()
        },
    };
    let mut items = Items::default();
    for el in &elements {
        // A count from the file is trusted only as far as the body can hold that many items
        // (each property takes at least one byte or token); an element without properties
        // holds nothing to read, and a vertex without coordinates is no vertex.
        if el.props.is_empty() {
            if el.count > 0 && (el.name == "vertex" || el.name == "face") {
                return Err(bad(&format!(
                    "element {} has {} items but no properties",
                    el.name, el.count
                )));
            }
            continue;
        }
        if el.count.saturating_mul(el.props.len()) > reader.remaining() {
            return Err(bad(&format!(
                "element {} claims {} items, more than the {} {} left in the file",
                el.name,
                el.count,
                reader.remaining(),
                if binary { "bytes" } else { "values" }
            )));
        }
        for item in 0..el.count {
            read_item(el, item, &mut reader, &mut items, &bad)?;
        }
    }
    let Items {
        mut mesh,
        normals,
        colors,
    } = items;
    let n = mesh.vertices.len();
    if let Some(t) = mesh.triangles.iter().flatten().find(|&&i| i as usize >= n) {
        return Err(bad(&format!("face index {t} out of range ({n} vertices)")));
    }
    if normals.len() == n && n > 0 {
        mesh.normals = Some(normals);
    }
    if colors.len() == n && n > 0 {
        mesh.colors = Some(colors);
    }
    Ok(mesh)
}

/// What the body's items add up to: the mesh, and the per-vertex normals and colours read.
#[derive(Default)]
struct Items {
    mesh: TriMesh,
    normals: Vec<DVec3>,
    colors: Vec<[u8; 3]>,
}

/// Reads item `item` of element `el` into `items`.
fn read_item(
    el: &Element,
    item: usize,
    reader: &mut Reader,
    items: &mut Items,
    bad: &dyn Fn(&str) -> DataError,
) -> Result<()> {
    // Body errors name the element, the item and where the reader stood.
    let truncated = |reader: &Reader| {
        bad(&format!(
            "{} {item} of {}: {}",
            el.name,
            el.count,
            reader.failure()
        ))
    };
    let (mut p, mut n, mut c) = ([0.0; 3], [0.0; 3], [0u8; 3]);
    let (mut has_n, mut has_c) = (false, false);
    for prop in &el.props {
        match prop {
            Property::Scalar(name, t) => {
                let v = reader.scalar(*t).ok_or_else(|| truncated(reader))?;
                match name.as_str() {
                    "x" => p[0] = v,
                    "y" => p[1] = v,
                    "z" => p[2] = v,
                    "nx" => (n[0], has_n) = (v, true),
                    "ny" => n[1] = v,
                    "nz" => n[2] = v,
                    "red" => (c[0], has_c) = (v as u8, true),
                    "green" => c[1] = v as u8,
                    "blue" => c[2] = v as u8,
                    _ => {}
                }
            }
            Property::List(name, ct, it) => {
                let at = || format!("{} {item}, {name}", el.name);
                let count = reader.scalar(*ct).ok_or_else(|| truncated(reader))?;
                // A count from the file is trusted only as far as the body can hold
                // that many items (each takes at least one byte or token).
                if !(count >= 0.0 && count.fract() == 0.0) || count > reader.remaining() as f64 {
                    return Err(bad(&format!(
                        "{}: list count {count} is not a count of the items left in the file",
                        at()
                    )));
                }
                let mut idx = Vec::with_capacity(count as usize);
                for _ in 0..count as usize {
                    idx.push(reader.scalar(*it).ok_or_else(|| truncated(reader))?);
                }
                if el.name == "face" && name == "vertex_indices" {
                    let at = at();
                    push_polygon(&mut items.mesh.triangles, idx, &|m: &str| {
                        bad(&format!("{at}: {m}"))
                    })?;
                }
            }
        }
    }
    if el.name == "vertex" {
        let v = DVec3::from(p);
        if !v.is_finite() {
            return Err(bad(&format!(
                "vertex {} (0-based, as PLY faces count) has a non-finite coordinate",
                items.mesh.vertices.len()
            )));
        }
        items.mesh.vertices.push(v);
        if has_n {
            items.normals.push(DVec3::from(n));
        }
        if has_c {
            items.colors.push(c);
        }
    }
    Ok(())
}

/// The header of a PLY file: whether its body is binary, its elements, and the body's bytes.
fn parse_header<'a>(bytes: &'a [u8], path: &Path) -> Result<(bool, Vec<Element>, &'a [u8])> {
    let bad = |msg: &str| DataError::invalid(path, format!("PLY: {msg}"));
    let end = find(bytes, b"end_header\n").ok_or_else(|| bad("no end_header"))?;
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| bad("header is not text"))?;
    let body = &bytes[end + b"end_header\n".len()..];
    let mut lines = header.lines().enumerate();
    if lines.next().map(|(_, l)| l.trim()) != Some("ply") {
        return Err(bad("missing 'ply' magic"));
    }
    let mut binary = None;
    let mut elements: Vec<Element> = Vec::new();
    for (lineno, line) in lines {
        // Header errors name their line (1-based, as editors count).
        let bad = |msg: &str| DataError::parse(path, lineno + 1, format!("PLY header: {msg}"));
        let f: Vec<&str> = line.split_ascii_whitespace().collect();
        match f.as_slice() {
            ["format", "ascii", ..] => binary = Some(false),
            ["format", "binary_little_endian", ..] => binary = Some(true),
            ["format", other, ..] => return Err(bad(&format!("unsupported format {other}"))),
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count
                    .parse()
                    .map_err(|_| bad(&format!("bad element count '{count}'")))?,
                props: vec![],
            }),
            ["property", "list", c, t, name] => {
                let (c, t) = (Scalar::parse(c), Scalar::parse(t));
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad("property before element"))?;
                el.props.push(Property::List(
                    name.to_string(),
                    c.ok_or_else(|| bad("bad list count type"))?,
                    t.ok_or_else(|| bad("bad list item type"))?,
                ));
            }
            ["property", t, name] => {
                let t = Scalar::parse(t).ok_or_else(|| bad(&format!("bad property type {t}")))?;
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad("property before element"))?;
                el.props.push(Property::Scalar(name.to_string(), t));
            }
            _ => {}
        }
    }
    let binary = binary.ok_or_else(|| bad("no format line"))?;
    Ok((binary, elements, body))
}

/// Appends the fan of triangles of a face's vertex list; `bad` makes the error of a value that
/// is no vertex number.
fn push_polygon(
    triangles: &mut Vec<[u32; 3]>,
    idx: Vec<f64>,
    bad: &dyn Fn(&str) -> DataError,
) -> Result<()> {
    let vertex = |v: f64| {
        (v >= 0.0 && v.fract() == 0.0 && v <= f64::from(u32::MAX))
            .then_some(v as u32)
            .ok_or_else(|| bad(&format!("{v} is not a vertex number")))
    };
    let idx: Vec<u32> = idx.into_iter().map(vertex).collect::<Result<_>>()?;
    for k in 1..idx.len().saturating_sub(1) {
        triangles.push([idx[0], idx[k], idx[k + 1]]);
    }
    Ok(())
}

struct Reader<'a> {
    binary: bool,
    body: &'a [u8],
    pos: usize,
    tokens: Vec<&'a str>,
    /// The ASCII token that did not parse as a number, for the error.
    unparsed: Option<&'a str>,
}

impl Reader<'_> {
    /// Bytes (binary) or tokens (ASCII) not read yet.
    fn remaining(&self) -> usize {
        if self.binary {
            self.body.len() - self.pos
        } else {
            self.tokens.len()
        }
    }

    fn scalar(&mut self, t: Scalar) -> Option<f64> {
        if self.binary {
            let b = self.body.get(self.pos..self.pos + t.size())?;
            self.pos += t.size();
            Some(t.read_le(b))
        } else {
            let token = self.tokens.pop()?;
            let value = token.parse().ok();
            if value.is_none() {
                self.unparsed = Some(token);
            }
            value
        }
    }

    /// Why the last `scalar` gave nothing: a token that is not a number, or the end of the
    /// body (with the byte offset after the header, for binary files).
    fn failure(&self) -> String {
        match (self.binary, self.unparsed) {
            (false, Some(token)) => format!("'{token}' is not a number"),
            (false, None) => "truncated body (the file ends early)".into(),
            (true, _) => format!(
                "truncated body at byte {} after the header (the file ends early)",
                self.pos
            ),
        }
    }
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_round_trip_with_normals_and_colours() {
        let mut m = TriMesh::new(
            vec![DVec3::new(0.5, -1.0, 2.0), DVec3::X, DVec3::Y, DVec3::Z],
            vec![[0, 1, 2], [1, 2, 3]],
        );
        m.normals = Some(vec![DVec3::Z, DVec3::X, DVec3::Y, DVec3::Z]);
        m.colors = Some(vec![[1, 2, 3], [4, 5, 6], [7, 8, 9], [255, 0, 0]]);
        let back = parse_ply(&ply_bytes(&m), Path::new("m.ply")).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn reads_ascii_quads_and_rejects_truncation() {
        let text = "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\n\
                    property double z\nelement face 1\nproperty list uchar uint vertex_indices\n\
                    end_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
        let m = parse_ply(text.as_bytes(), Path::new("a.ply")).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        let bytes = ply_bytes(&m);
        let err = parse_ply(&bytes[..bytes.len() - 3], Path::new("cut.ply")).unwrap_err();
        assert_eq!(
            err.to_string(),
            "cut.ply: PLY: face 1 of 2: truncated body at byte 70 after the header (the file ends early)"
        );
    }

    fn one_face(face: &str) -> String {
        format!(
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\n\
             property double z\nelement face 1\nproperty list uchar int vertex_indices\n\
             end_header\n0 0 0\n1 0 0\n1 1 0\n{face}\n"
        )
    }

    #[test]
    fn huge_list_counts_are_errors_not_allocations() {
        for count in [
            "100000000000000000000",
            "1000000000000",
            "4",
            "-1",
            "2.5",
            "nan",
        ] {
            let text = one_face(&format!("{count} 0 1 2"));
            let err = parse_ply(text.as_bytes(), Path::new("h.ply")).unwrap_err();
            assert!(
                err.to_string()
                    .contains("h.ply: PLY: face 0, vertex_indices: list count"),
                "{count}: {err}"
            );
        }
        // Binary (float vertices, a uchar count): a count of 255 with 12 bytes left.
        let m = TriMesh::new(vec![DVec3::X, DVec3::Y, DVec3::Z], vec![[0, 1, 2]]);
        let mut bytes = ply_bytes(&m);
        let body = find(&bytes, b"end_header\n").unwrap() + b"end_header\n".len();
        assert!(String::from_utf8_lossy(&bytes[..body]).contains("list uchar int"));
        bytes[body + 3 * 3 * 4] = 0xff;
        let err = parse_ply(&bytes, Path::new("b.ply")).unwrap_err();
        assert!(err.to_string().contains("list count"), "{err}");
    }

    #[test]
    fn face_indices_must_be_vertex_numbers() {
        for bad_index in ["-1", "1.7", "nan", "inf"] {
            let text = one_face(&format!("3 0 {bad_index} 2"));
            let err = parse_ply(text.as_bytes(), Path::new("i.ply")).unwrap_err();
            assert_eq!(
                err.to_string(),
                format!(
                    "i.ply: PLY: face 0, vertex_indices: {} is not a vertex number",
                    bad_index.parse::<f64>().unwrap()
                )
            );
        }
        let ok = parse_ply(one_face("3 0 1 2").as_bytes(), Path::new("ok.ply")).unwrap();
        assert_eq!(ok.triangles, vec![[0, 1, 2]]);
    }

    #[test]
    fn errors_name_their_position() {
        let text = one_face("3 0 1 2").replace("1 1 0\n", "1 one 0\n");
        let err = parse_ply(text.as_bytes(), Path::new("t.ply")).unwrap_err();
        assert_eq!(
            err.to_string(),
            "t.ply: PLY: vertex 2 of 3: 'one' is not a number"
        );
        let text = one_face("3 0 1 2").replace("element face 1", "element face many");
        let err = parse_ply(text.as_bytes(), Path::new("h.ply")).unwrap_err();
        assert_eq!(
            err.to_string(),
            "h.ply:7: PLY header: bad element count 'many'"
        );
    }

    #[test]
    fn element_counts_beyond_the_body_are_errors_not_loops() {
        for (header, want) in [
            (
                "element vertex 1000000000000\nend_header\n",
                "no properties",
            ),
            (
                "element junk 1000000000000\nproperty float a\nend_header\n1\n",
                "claims",
            ),
            (
                "element vertex 1000000000000\nproperty float x\nproperty float y\n\
                 property float z\nend_header\n0 0 0\n",
                "claims 1000000000000 items",
            ),
        ] {
            let text = format!("ply\nformat ascii 1.0\n{header}");
            let err = parse_ply(text.as_bytes(), Path::new("e.ply")).unwrap_err();
            assert!(err.to_string().contains(want), "{header}: {err}");
        }
        // Elements without properties and no items are harmless.
        let text = one_face("3 0 1 2").replace("element face 1", "element empty 5\nelement face 1");
        assert_eq!(
            parse_ply(text.as_bytes(), Path::new("ok.ply"))
                .unwrap()
                .triangles,
            vec![[0, 1, 2]]
        );
    }
}
