//! Landmark vertex-index files (`landmark_indices.txt`): `Landmarks::parse_indices`.
use imface_data::landmarks::Landmarks;
use std::path::Path;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        if let Ok(idx) = Landmarks::parse_indices(text, Path::new(imface_fuzz::PATH)) {
            assert!(idx.len() == 5 || idx.len() == 68);
        }
    });
}
