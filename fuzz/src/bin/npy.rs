//! NumPy `.npy` (sample files): `imface_data::io::npy::parse_npy`.
use std::path::Path;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        if let Ok(a) = imface_data::io::npy::parse_npy(data, Path::new(imface_fuzz::PATH)) {
            assert_eq!(Some(a.data.len()), a.rows.checked_mul(a.cols), "shape");
            if a.cols > 0 {
                for r in 0..a.rows {
                    let _ = a.row(r);
                }
            }
        }
    });
}
