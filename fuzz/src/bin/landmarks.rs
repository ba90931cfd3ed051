//! Landmark coordinate sidecars (`x y z` per line): `Landmarks::parse_coordinates`.
use imface_data::landmarks::Landmarks;
use std::path::Path;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        // `read_coordinates` reads the file as UTF-8 text; other bytes are an I/O error.
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        let path = Path::new(imface_fuzz::PATH);
        if let Ok(lm) = Landmarks::parse_coordinates(text, path) {
            lm.five(path)
                .expect("an accepted file has 5 or 68 landmarks");
        }
    });
}
