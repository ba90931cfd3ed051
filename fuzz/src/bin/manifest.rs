//! A generic scan directory's `manifest.csv`: `sources::generic::parse_manifest`, against a
//! directory holding a few meshes (`a_neutral.obj`, `b_smile.ply`, `sub/c.obj`) so that rows
//! naming them get past the existence check.
use imface_data::sources::generic::parse_manifest;

fn main() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    for f in ["a_neutral.obj", "b_smile.ply", "sub/c.obj", "a_neutral.bnd"] {
        let p = dir.path().join(f);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, "v 0 0 0\n").unwrap();
    }
    let manifest = dir.path().join("manifest.csv");
    afl::fuzz!(|data: &[u8]| {
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        let _ = parse_manifest(text, dir.path(), &manifest);
    });
}
