//! Codes files (`codes.json`): `imface_infer::codes::FaceCodes::read`, against a small
//! untrained model (the demo config's architecture, codes of length 4) whose fingerprint is `0123456789abcdef`,
//! so inputs naming it reach the length and finiteness checks. Needs the `burn` feature.
use imface_infer::codes::FaceCodes;
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::{embeddings::Embeddings, imface::ImFace};
use imface_run::config::TrainConfig;
use imface_run::code_names::CodeNames;

fn main() {
    let device = device(BackendKind::Flex, Precision::F32).expect("the flex backend");
    let text = include_str!("../../../configs/demo.toml");
    let config = TrainConfig::parse(
        text,
        "configs/demo.toml",
        &["model.embeddings.dim=4".into()],
    )
    .expect("the demo config");
    let model = TrainedModel {
        run: "fuzz-run".into(),
        net: ImFace::new(&config.model, &device),
        codes: Embeddings::new(&config.model, &device),
        config,
        names: CodeNames {
            identities: vec![],
            scans: vec![],
            expressions: vec![],
        },
        fingerprint: "0123456789abcdef".into(),
        // A model of its own: its base is itself.
        base_fingerprint: "0123456789abcdef".into(),
        base_dir: "fuzz-run".into(),
        device,
    };
    // afl aborts on a panic, so nothing observes the model after one.
    let model = std::panic::AssertUnwindSafe(model);
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = dir.path().join("codes.json");
    afl::fuzz!(|data: &[u8]| {
        std::fs::write(&path, data).expect("write the input");
        if let Ok(c) = FaceCodes::read(&path, &model) {
            assert_eq!(c.z_exp.len(), model.code_dim());
        }
    });
}
