//! PLY, ASCII and binary little-endian: `imface_data::io::ply::parse_ply`.
use std::path::Path;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        if let Ok(m) = imface_data::io::ply::parse_ply(data, Path::new(imface_fuzz::PATH)) {
            imface_fuzz::check_mesh(&m);
        }
    });
}
