//! The fitting config and its `--set` overrides: `imface_infer::fit::FitConfig::parse`.
//! The input is the TOML text, then optionally NUL-separated overrides (`section.key=value`).
//! Needs the `burn` feature.
fn main() {
    afl::fuzz!(|data: &[u8]| {
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        let mut parts = text.split('\0');
        let toml = parts.next().unwrap_or("");
        let overrides: Vec<imface_data::config_file::Override> = parts.map(Into::into).collect();
        if let Ok(c) = imface_infer::fit::FitConfig::parse(toml, imface_fuzz::PATH, &overrides) {
            for k in [0, 1, c.steps.saturating_sub(1), c.steps] {
                let _ = c.lr_at(k);
            }
            let _ = c.average_from();
        }
    });
}
