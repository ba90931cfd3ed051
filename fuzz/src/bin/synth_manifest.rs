//! The synthesiser's `synth.json` (read back by `regenerate`): `SynthManifest::parse`.
use imface_data::sources::ict_synth::SynthManifest;
use std::path::Path;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        let _ = SynthManifest::parse(text, Path::new(imface_fuzz::PATH));
    });
}
