//! The preprocessing config (`configs/preprocess.toml`): `PreprocessConfig::parse`.
use imface_data::preprocess::config::PreprocessConfig;
use std::path::Path;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        let _ = PreprocessConfig::parse(text, Path::new(imface_fuzz::PATH));
    });
}
