//! OBJ text: `imface_data::io::obj::parse_obj` (bytes decoded as `read_obj` does).
use std::path::Path;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let text = String::from_utf8_lossy(data);
        if let Ok(m) = imface_data::io::obj::parse_obj(&text, Path::new(imface_fuzz::PATH)) {
            imface_fuzz::check_mesh(&m);
        }
    });
}
