//! The training config and its `--set` overrides: `imface_run::config::TrainConfig::parse`.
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
        if let Ok(c) = imface_run::config::TrainConfig::parse(toml, imface_fuzz::PATH, &overrides)
        {
            let _ = c.to_toml();
            let _ = c.optim.schedule();
        }
    });
}
