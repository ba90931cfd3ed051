//! `imface export`: a finished run as a model directory without its checkpoints, its weights
//! as trained (byte for byte: the fingerprint its codes files carry is kept) or at half
//! precision (each weight the f16 nearest it, read back as f32; the codes untouched).
mod common;

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{DType, Tensor};
use common::{TINY_MODEL, imface, small_config, synth, text};
use imface_model::backend::{BackendKind, Precision, device};
use std::path::Path;
use std::sync::OnceLock;

/// A tiny run trained for a few epochs on two identities.
fn run() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let p = |s: &str| dir.path().join(s).to_string_lossy().into_owned();
        synth(&dir.path().join("scans"), "2", "neutral,smile");
        let small = small_config(dir.path());
        let o = imface(&[
            "preprocess",
            "--input",
            &p("scans"),
            "--out",
            &p("samples"),
            "--config",
            small.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/demo.toml");
        let (run, data) = (p("run"), p("samples"));
        let mut args = vec![
            "train", "--config", config, "--out", &run, "--data", &data, "--epochs", "3",
        ];
        for s in TINY_MODEL {
            args.extend(["--set", s]);
        }
        let o = imface(&args);
        assert!(o.status.success(), "{}", text(&o));
        dir
    })
    .path()
    .join("run")
    .leak()
}

fn export(out: &Path, precision: &str) -> std::process::Output {
    export_from(run(), out, precision)
}

fn export_from(model: &Path, out: &Path, precision: &str) -> std::process::Output {
    imface(&[
        "export",
        "--model",
        model.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--precision",
        precision,
    ])
}

/// Every float parameter's values and dtype, in visiting order.
#[derive(Default)]
struct Weights(Vec<(DType, Vec<f32>)>);

impl ModuleVisitor for Weights {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        let dtype = t.dtype();
        let data = t.into_data().convert::<f32>();
        self.0.push((dtype, data.try_to_vec::<f32>().unwrap()));
    }
}

fn weights(run: &Path) -> (Weights, Weights) {
    let dev = device(BackendKind::Flex, Precision::F32).unwrap();
    let (_, trained) = imface_run::load::load_trained(run, &dev).unwrap();
    let (mut net, mut codes) = (Weights::default(), Weights::default());
    trained.net.visit(&mut net);
    trained.codes.visit(&mut codes);
    (net, codes)
}

/// A failed export leaves no temporary directory of its own in `dir`.
fn assert_no_temporaries(dir: &Path) {
    let leftovers: Vec<String> = files(dir)
        .into_iter()
        .filter(|n| n.starts_with(".imface-export-"))
        .collect();
    assert!(leftovers.is_empty(), "temporaries left: {leftovers:?}");
}

fn files(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn an_f32_export_is_the_run_without_its_checkpoints_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("model");
    let o = export(&out, "f32");
    assert!(o.status.success(), "{}", text(&o));
    for f in [
        "model.bpk",
        "config.toml",
        "codes.json",
        "template_landmarks.json",
    ] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(run().join(f)).unwrap(),
            "{f}"
        );
    }
    assert!(run().join("checkpoints").is_dir());
    let names = files(&out);
    for absent in ["checkpoints", "metrics.jsonl", "summary.json"] {
        assert!(!names.iter().any(|n| n == absent), "{absent} in {names:?}");
    }
    // Loadable wherever a model is: a mesh from a training scan's codes.
    let mesh = tmp.path().join("face.obj");
    let o = imface(&[
        "mesh",
        "--model",
        out.to_str().unwrap(),
        "--codes",
        "001/smile",
        "--out",
        mesh.to_str().unwrap(),
        "--resolution",
        "64",
    ]);
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn an_f16_export_rounds_each_weight_to_half_and_reads_it_back_as_f32() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("half");
    let o = export(&out, "f16");
    assert!(o.status.success(), "{}", text(&o));
    let (net, codes) = weights(run());
    let (half_net, half_codes) = weights(&out);
    assert_eq!(net.0.len(), half_net.0.len());
    let mut moved = 0usize;
    for ((dtype, a), (half_dtype, b)) in net.0.iter().zip(&half_net.0) {
        assert_eq!((*dtype, *half_dtype), (DType::F32, DType::F32));
        assert_eq!(a.len(), b.len());
        for (&x, &y) in a.iter().zip(b) {
            assert_eq!(y, half::f16::from_f32(x).to_f32(), "weight {x}");
            moved += (x != y) as usize;
        }
    }
    let total: usize = net.0.iter().map(|(_, v)| v.len()).sum();
    assert!(moved > total / 2, "only {moved} of {total} weights rounded");
    // The codes stay as trained, to the bit.
    assert_eq!(
        codes.0.iter().map(|(_, v)| v).collect::<Vec<_>>(),
        half_codes.0.iter().map(|(_, v)| v).collect::<Vec<_>>()
    );
    // The network's share of the file halves.
    let size = |d: &Path| std::fs::metadata(d.join("model.bpk")).unwrap().len() as f64;
    let code_bytes = 4.0 * codes.0.iter().map(|(_, v)| v.len()).sum::<usize>() as f64;
    let net_bytes = 4.0 * total as f64;
    let expected = size(run()) - net_bytes / 2.0;
    assert!(
        (size(&out) - expected).abs() < 0.05 * (net_bytes + code_bytes),
        "{} bytes against ~{expected}",
        size(&out)
    );
}

/// A model card describes the weights it was measured with: it goes along with them unchanged
/// (f32), not with weights rounded to f16, whose fingerprint and figures are others.
#[test]
fn the_model_card_goes_only_with_unchanged_weights() {
    let tmp = tempfile::tempdir().unwrap();
    let carded = tmp.path().join("carded");
    std::fs::create_dir(&carded).unwrap();
    for f in files(run()).iter().filter(|f| f.contains('.')) {
        std::fs::copy(run().join(f), carded.join(f)).unwrap();
    }
    std::fs::write(carded.join("model.json"), r#"{"name": "card"}"#).unwrap();
    for (precision, kept) in [("f32", true), ("f16", false)] {
        let out = tmp.path().join(precision);
        let o = export_from(&carded, &out, precision);
        assert!(o.status.success(), "{}", text(&o));
        assert_eq!(out.join("model.json").is_file(), kept, "{precision}");
    }
}

#[test]
fn an_export_never_overwrites_and_names_what_is_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("taken");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "finished work").unwrap();
    let o = export(&out, "f16");
    assert!(!o.status.success());
    assert!(text(&o).contains("already exists"), "{}", text(&o));
    assert_eq!(
        std::fs::read_to_string(out.join("keep.txt")).unwrap(),
        "finished work"
    );

    let half_done = tmp.path().join("unfinished");
    std::fs::create_dir(&half_done).unwrap();
    for f in ["config.toml", "codes.json", "template_landmarks.json"] {
        std::fs::copy(run().join(f), half_done.join(f)).unwrap();
    }
    // Without --precision (not through export_from): the default parses too.
    let o = imface(&[
        "export",
        "--model",
        half_done.to_str().unwrap(),
        "--out",
        tmp.path().join("x").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("model.bpk"), "{}", text(&o));
    assert!(!tmp.path().join("x").exists());
    assert_no_temporaries(tmp.path());

    // Weights but no template landmarks: refused once the export's directory exists, which
    // goes with the failure.
    let no_template = tmp.path().join("no_template");
    std::fs::create_dir(&no_template).unwrap();
    for f in ["config.toml", "codes.json", "model.bpk"] {
        std::fs::copy(run().join(f), no_template.join(f)).unwrap();
    }
    let o = export_from(&no_template, &tmp.path().join("z"), "f16");
    assert!(!o.status.success());
    assert!(text(&o).contains("template_landmarks.json"), "{}", text(&o));
    assert!(!tmp.path().join("z").exists());
    assert_no_temporaries(tmp.path());

    let o = export(&tmp.path().join("y"), "f8");
    assert!(!o.status.success());
    assert!(text(&o).contains("f32 or f16"), "{}", text(&o));
}
