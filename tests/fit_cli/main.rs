//! End-to-end tests of `imface fit`, `mesh --codes`, `correspond`, `edit` and
//! `sample` on a small model trained once for all of them.
//!
//! One test binary, so that the model is trained once for every test: this file holds the
//! fixture (the scans, their samples and the model trained on them), the `imface fit` calls
//! the tests share and the parameter reader they compare networks with; each module beside it
//! holds the tests of one concern.
#[path = "../common/mod.rs"]
mod common;

mod codes;
mod errors;
mod faces;
mod inputs;
mod refined_networks;
mod refinement;

use common::{imface, synth, text};
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use std::path::Path;
use std::sync::OnceLock;

/// 2 identities x 3 expressions, preprocessed, and a small model trained on them.
fn fixture() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let p = |s: &str| dir.path().join(s).to_string_lossy().into_owned();
        synth(
            &dir.path().join("scans"),
            "2",
            "neutral,smile,mouth_stretch",
        );
        let o = imface(&["preprocess", "--input", &p("scans"), "--out", &p("samples")]);
        assert!(o.status.success(), "{}", text(&o));
        let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/demo.toml");
        let mut args = vec![
            "train", "--config", config, "--out", "RUN", "--data", "DATA", "--epochs", "40",
        ];
        let (run, data) = (p("run"), p("samples"));
        args[4] = &run;
        args[6] = &data;
        for s in [
            "model.siren.width=16",
            "model.siren.hidden_layers=2",
            "model.fusion.width=16",
            "model.hypernet.width=16",
            "model.landmark_net.width=16",
            "model.embeddings.dim=16",
            "data.points_per_scan=512",
            "optim.batch_scans=3",
            "optim.lr=1e-3",
            "optim.decay_start=1000",
            "optim.checkpoint_every=40",
        ] {
            args.extend(["--set", s]);
        }
        let o = imface(&args);
        assert!(o.status.success(), "{}", text(&o));
        dir
    })
    .path()
}

fn path(s: &str) -> String {
    fixture().join(s).to_string_lossy().into_owned()
}

fn model() -> TrainedModel {
    TrainedModel::load(
        &fixture().join("run"),
        &device(BackendKind::Flex, Precision::F32).unwrap(),
    )
    .unwrap()
}

fn fit(input: &str, out: &str, steps: &str) -> std::process::Output {
    fit_with(input, out, steps, &[])
}

/// `imface fit` of `input` with the test run: the codes alone (`--codes-only`), which most of
/// these tests are about, unless `extra` says how to refine (`--refine`).
fn fit_with(input: &str, out: &str, steps: &str, extra: &[&str]) -> std::process::Output {
    let refines = extra.iter().any(|a| a.starts_with("--refine"));
    let mut extra = extra.to_vec();
    if !refines {
        extra.insert(0, "--codes-only");
    }
    fit_as_given(input, out, steps, &extra)
}

/// `imface fit` of `input` with the test run and `extra` as given (the embedded
/// configs/fit.toml refines by default).
fn fit_as_given(input: &str, out: &str, steps: &str, extra: &[&str]) -> std::process::Output {
    let run = path("run");
    let mut args = vec![
        "fit",
        "--model",
        &run,
        "--input",
        input,
        "--out",
        out,
        "--steps",
        steps,
        "--set",
        "points_per_scan=512",
    ];
    args.extend_from_slice(extra);
    imface(&args)
}

/// Every float parameter of `net` as numbers, in the module's visiting order.
fn parameters(net: &imface_model::imface::ImFace) -> Vec<Vec<f32>> {
    use burn::module::{Module, ModuleVisitor, Param};
    struct Collect(Vec<Vec<f32>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, p: &Param<burn::tensor::Tensor<D>>) {
            self.0.push(p.val().try_into_vec_as::<f32>().unwrap());
        }
    }
    let mut c = Collect(vec![]);
    net.visit(&mut c);
    c.0
}
