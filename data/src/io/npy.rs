//! NumPy `.npy` (format 1.0) for 2-D little-endian float32 arrays: the sample
//! files of the preprocessing pipeline, readable with `numpy.load`. The format
//! is a fixed magic, a Python-dict header padded to 64 bytes, then raw data,
//! so owning it costs less than a dependency: npyz and ndarray-npy were
//! measured slower to read (5.5 and 2.2 ms against 1.5 ms for 250,000 x 6),
//! bring a pest parser (11 crates, ~70 s of build), name no file in their
//! errors, and npyz accepts trailing bytes and overflowing shapes.
use crate::{error::DataError, error::Result};
use std::path::Path;

/// A row-major 2-D float32 array.
#[derive(Debug, Clone, PartialEq)]
pub struct Array2 {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// `rows * cols` values, row by row.
    pub data: Vec<f32>,
}

impl Array2 {
    /// The `rows x cols` array of `data` (panics unless the length matches).
    pub fn new(rows: usize, cols: usize, data: Vec<f32>) -> Self {
        assert_eq!(rows * cols, data.len(), "array shape does not match data");
        Self { rows, cols, data }
    }
    /// Row `r`, `cols` values.
    pub fn row(&self, r: usize) -> &[f32] {
        &self.data[r * self.cols..(r + 1) * self.cols]
    }
}

const MAGIC: &[u8] = b"\x93NUMPY\x01\x00";

/// The bytes of `a` as a `.npy` file (`<f4`, C order).
pub fn npy_bytes(a: &Array2) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}), }}",
        a.rows, a.cols
    );
    // Total header (magic + 2-byte length + dict + newline) is a multiple of 64.
    let unpadded = MAGIC.len() + 2 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(MAGIC.len() + 2 + header.len() + a.data.len() * 4);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in &a.data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Writes an `.npy` file atomically.
pub fn write_npy(path: &Path, a: &Array2) -> Result<()> {
    super::atomic::write_bytes(path, &npy_bytes(a))
}

/// Reads a 2-D `<f4` C-order `.npy` file (what [`write_npy`] writes).
pub fn read_npy(path: &Path) -> Result<Array2> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    parse_npy(&bytes, path)
}

/// [`read_npy`] for sample files (points, distances, normals): every value must be finite,
/// else the error names the file, the row and the column (a NaN would otherwise surface
/// steps later as a diverging loss that names no scan).
pub fn read_samples(path: &Path) -> Result<Array2> {
    let a = read_npy(path)?;
    if let Some(i) = a.data.iter().position(|v| !v.is_finite()) {
        let cols = a.cols.max(1);
        return Err(DataError::invalid(
            path,
            format!(
                "row {}, column {} is {}: sample files hold finite numbers",
                i / cols,
                i % cols,
                a.data[i]
            ),
        ));
    }
    Ok(a)
}

/// Parses the bytes of a 2-D `<f4` C-order `.npy` file; `path` names it in errors.
pub fn parse_npy(bytes: &[u8], path: &Path) -> Result<Array2> {
    let bad = |m: &str| DataError::invalid(path, format!("npy: {m}"));
    if bytes.len() < 10 || &bytes[..8] != MAGIC {
        return Err(bad("not a version-1.0 .npy file"));
    }
    let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = bytes
        .get(10..10 + hlen)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| bad("truncated header"))?;
    if !header.contains("'descr': '<f4'") || !header.contains("'fortran_order': False") {
        return Err(bad("expected a little-endian float32 C-order array"));
    }
    let shape = header
        .split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| bad("no shape"))?;
    let dims: Vec<usize> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| bad("bad shape")))
        .collect::<Result<_>>()?;
    let [rows, cols] = dims[..] else {
        return Err(bad("expected a 2-D array"));
    };
    let body = &bytes[10 + hlen..];
    // The shape comes from the file: its byte count may not even fit a usize.
    let needed = rows.checked_mul(cols).and_then(|n| n.checked_mul(4));
    if needed != Some(body.len()) {
        let needed = needed.map_or_else(|| "more than usize::MAX".into(), |n| n.to_string());
        return Err(bad(&format!(
            "data holds {} bytes, shape ({rows}, {cols}) needs {needed} (truncated file?)",
            body.len(),
        )));
    }
    let data = body
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    Ok(Array2 { rows, cols, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_files_with_a_non_finite_value_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("surface.npy");
        let mut a = Array2::new(3, 2, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        write_npy(&p, &a).unwrap();
        assert_eq!(read_samples(&p).unwrap(), a);
        a.data[3] = f32::NAN;
        write_npy(&p, &a).unwrap();
        let err = read_samples(&p).unwrap_err().to_string();
        assert!(
            err.contains("surface.npy") && err.contains("row 1, column 1 is NaN"),
            "{err}"
        );
    }

    #[test]
    fn header_is_64_byte_aligned_and_round_trips() {
        let a = Array2::new(2, 3, vec![1.0, -2.5, 3.0, 0.0, f32::MIN_POSITIVE, 7.0]);
        let b = npy_bytes(&a);
        let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        assert_eq!(b[10 + hlen - 1], b'\n');
        assert_eq!(parse_npy(&b, Path::new("a.npy")).unwrap(), a);
        let err = parse_npy(&b[..b.len() - 1], Path::new("a.npy")).unwrap_err();
        assert!(err.to_string().contains("truncated file"), "{err}");
    }
}
