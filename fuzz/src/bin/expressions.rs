//! The synthesiser's expression table (`configs/expressions.toml`): `ExpressionTable::parse`.
use imface_data::expressions::ExpressionTable;
use std::path::Path;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        if let Ok(t) = ExpressionTable::parse(text, Path::new(imface_fuzz::PATH)) {
            for spec in ["all", "train", "neutral", "neutral,smile"] {
                let _ = t.select(spec);
            }
        }
    });
}
