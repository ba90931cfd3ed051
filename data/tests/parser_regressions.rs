//! Inputs the fuzz targets (fuzz/) found to crash a parser, kept as regression tests.
use imface_data::io::npy::parse_npy;
use std::path::Path;

/// An `.npy` header for a 2-D `<f4` array of the given shape (`rows`, `cols` as written).
fn npy_header(shape: &str) -> Vec<u8> {
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({shape}), }}");
    let unpadded = 8 + 2 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out
}

/// A shape whose byte count overflows `usize` was an overflow panic (or, without overflow
/// checks, wrapped to the body's length and gave an array whose shape did not match its data).
#[test]
fn npy_shape_whose_size_overflows_is_an_error() {
    for shape in [
        "4611686018427387904, 4",
        "18446744073709551615, 18446744073709551615",
        "4, 4611686018427387904",
    ] {
        let bytes = npy_header(shape);
        let err = parse_npy(&bytes, Path::new("big.npy"))
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("big.npy: npy: "), "{shape}: {err}");
    }
}
