//! Refinement (`--refine`, `refine.*`): fitting the generated weights (or the whole network)
//! after the codes or jointly with them, which flags switch it on, what it moves, that its
//! network fits the scan closer, and a diverging refinement failing without harm to the
//! earlier fit.

use crate::common::{imface, json, text};
use crate::{fit, fit_as_given, fit_with, fixture, model, parameters, path};
use imface_data::io::npy::read_npy;
use imface_infer::codes::FaceCodes;
use imface_infer::trained::TrainedModel;
use imface_model::parallel::sdf_many;
use std::path::Path;

/// Mean |f| of `model` with `codes` over every 13th surface sample of `scan`.
fn surface_gap(model: &TrainedModel, codes: &FaceCodes, scan: &Path) -> f64 {
    let arr = read_npy(&scan.join("surface.npy")).unwrap();
    let points: Vec<[f32; 3]> = (0..arr.rows)
        .step_by(13)
        .map(|r| {
            let row = arr.row(r);
            [row[0], row[1], row[2]]
        })
        .collect();
    let cond = model.condition(&[codes]);
    let f = sdf_many(&model.net, &cond, &points, 8192, &model.device);
    f.iter().map(|x| x.abs() as f64).sum::<f64>() / f.len() as f64
}

/// `--refine`: the network fine-tuned on the fitted scan passes closer to its surface than the
/// shared one with the same codes; the refined network is a model directory of its own that
/// its codes (and mesh) belong to, and the shared model refuses those codes by naming it. A
/// refit without refinement takes the refined network away with the codes it belonged to.
#[test]
fn a_refined_fit_is_closer_and_its_codes_belong_to_its_own_network() {
    let scan = fixture().join("samples/002/smile");
    let plain_out = path("refine_off");
    let o = fit(scan.to_str().unwrap(), &plain_out, "20");
    assert!(o.status.success(), "{}", text(&o));
    let refined_out = path("refine_on");
    let extra = ["--refine", "40", "--set", "refine.lr=3e-4", "--mesh", "16"];
    let o = fit_with(scan.to_str().unwrap(), &refined_out, "20", &extra);
    assert!(o.status.success(), "{}", text(&o));
    let dir = fixture().join("refine_on/002/smile");
    let shared = model();
    let plain = FaceCodes::read(&fixture().join("refine_off/002/smile/codes.json"), &shared);
    let plain = plain.unwrap();
    let refined = TrainedModel::load(&dir.join("model"), &shared.device).unwrap();
    let codes = FaceCodes::read(&dir.join("codes.json"), &refined).unwrap();
    // The codes are the fit's, unchanged; only the network moved.
    assert_eq!(codes.z_exp, plain.z_exp);
    assert_eq!(codes.z_id, plain.z_id);
    assert_ne!(refined.fingerprint, shared.fingerprint);
    let (before, after) = (
        surface_gap(&shared, &plain, &scan),
        surface_gap(&refined, &codes, &scan),
    );
    eprintln!("mean |f| on the surface: {before:.5} shared, {after:.5} refined");
    assert!(
        after < 0.8 * before,
        "mean |f| on the surface: {before:.5} shared, {after:.5} refined"
    );
    let record = &json(&dir.join("fit.json"))["refined"];
    let (first, last) = (
        record["initial_loss"].as_f64().unwrap(),
        record["loss"].as_f64().unwrap(),
    );
    assert!(last < first, "refinement loss {first} -> {last}");
    assert!(dir.join("mesh.obj").is_file(), "no mesh of the refined fit");
    // Moved elsewhere, a rerun finds the scan done and meshes it with the network beside its
    // codes (not the path recorded when it was written).
    let moved = path("refine_moved");
    std::fs::rename(&refined_out, &moved).unwrap();
    let moved_mesh = fixture().join("refine_moved/002/smile/mesh.obj");
    std::fs::remove_file(&moved_mesh).unwrap();
    let o = fit_with(scan.to_str().unwrap(), &moved, "20", &extra);
    assert!(
        o.status.success() && text(&o).contains("1 already done"),
        "{}",
        text(&o)
    );
    assert!(moved_mesh.is_file(), "the moved refined fit was not meshed");
    std::fs::rename(&moved, &refined_out).unwrap();
    // --model naming the model they were refined from reads them with their own network.
    let o = imface(&[
        "mesh",
        "--model",
        &path("run"),
        "--codes",
        dir.join("codes.json").to_str().unwrap(),
        "--out",
        &path("refine_named.ply"),
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("refined beside them"),
        "not read with their own network: {}",
        text(&o)
    );
    // Another model refuses the refined codes and says where their network is.
    let o = imface(&[
        "mesh",
        "--model",
        imface_infer::shipped::DEFAULT_MODEL,
        "--codes",
        dir.join("codes.json").to_str().unwrap(),
        "--out",
        &path("refine_wrong.ply"),
        "--resolution",
        "16",
    ]);
    assert!(!o.status.success(), "{}", text(&o));
    let model_dir = dir.join("model");
    assert!(
        text(&o).contains(model_dir.to_str().unwrap()) && !text(&o).contains("panicked"),
        "{}",
        text(&o)
    );
    // Without --model, the codes are read with the network beside them.
    let o = imface(&[
        "mesh",
        "--codes",
        dir.join("codes.json").to_str().unwrap(),
        "--out",
        &path("refine_implicit.ply"),
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    // Refitted without refinement: the network of the old codes goes with them.
    let o = fit_with(scan.to_str().unwrap(), &refined_out, "20", &["--force"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!model_dir.exists(), "a stale refined network was left");
    FaceCodes::read(&dir.join("codes.json"), &shared).unwrap();
}

/// A refinement whose loss overflows fails its scan by name (exit status 3) and leaves the
/// scan's earlier refined fit (codes, network, mesh) as it was.
#[test]
fn a_diverging_refinement_fails_by_name_and_keeps_the_earlier_fit() {
    let scan = fixture().join("samples/001/smile");
    let out = path("refine_diverging");
    let ok = ["--refine", "3", "--mesh", "16"];
    let o = fit_with(scan.to_str().unwrap(), &out, "5", &ok);
    assert!(o.status.success(), "{}", text(&o));
    let dir = fixture().join("refine_diverging/001/smile");
    let files = ["codes.json", "mesh.obj", "model/generated.bpk", "fit.json"];
    let read = || files.map(|f| std::fs::read(dir.join(f)).unwrap());
    // Refined again with another lr: the new network replaces the old, its codes follow it,
    // and no temporary directory is left beside them.
    let first = read();
    let again = [
        "--refine",
        "3",
        "--set",
        "refine.lr=3e-4",
        "--mesh",
        "16",
        "--force",
    ];
    let o = fit_with(scan.to_str().unwrap(), &out, "5", &again);
    assert!(o.status.success(), "{}", text(&o));
    let before = read();
    assert_ne!(first[2], before[2], "the refined network was not replaced");
    let refined = TrainedModel::load(&dir.join("model"), &model().device).unwrap();
    FaceCodes::read(&dir.join("codes.json"), &refined).unwrap();
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with(".imface")), "{names:?}");
    // Adam moves every weight by ~lr in its first step: 1e30 overflows the SDF's gradient.
    let bad = ["--refine", "3", "--set", "refine.lr=1e30", "--force"];
    let o = fit_with(scan.to_str().unwrap(), &out, "5", &bad);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(
        text(&o).contains("001/smile")
            && text(&o).contains("refinement's loss became")
            && !text(&o).contains("panicked"),
        "{}",
        text(&o)
    );
    assert!(before == read(), "the earlier refined fit was changed");
    let summary = json(&fixture().join("refine_diverging/summary.json"));
    assert_eq!(summary["scans"][0]["status"], "failed", "{summary}");
}

/// The default fit, and `--refine` without a number, fit the generated weights with the codes
/// (`refine.joint`), no steps after them; with a number, that many steps after the codes and no
/// joint fit; `--codes-only` and `--refine 0` fit the codes alone (no refinement in the
/// settings' record, no network of the scan's own); `--set refine.*` counts over the flags.
#[test]
fn a_bare_refine_flag_fits_the_generated_weights_with_the_codes() {
    let scan = fixture().join("samples/001/neutral");
    for (out, extra, joint, steps) in [
        ("refine_default", vec![], true, 0),
        ("refine_bare", vec!["--refine"], true, 0),
        ("refine_after", vec!["--refine", "2"], false, 2),
        ("refine_none", vec!["--codes-only"], false, 0),
        ("refine_zero", vec!["--refine", "0"], false, 0),
        // A refine key given with --set counts over what the flags switch off.
        (
            "refine_joint_then",
            vec!["--set", "refine.joint=true", "--refine", "2"],
            true,
            2,
        ),
        (
            "refine_codes_then",
            vec!["--codes-only", "--set", "refine.steps=2"],
            false,
            2,
        ),
    ] {
        let o = fit_as_given(scan.to_str().unwrap(), &path(out), "2", &extra);
        assert!(o.status.success(), "{}", text(&o));
        let summary = json(&fixture().join(out).join("summary.json"));
        let network = fixture().join(out).join("001/neutral/model");
        if !joint && steps == 0 {
            assert!(
                summary["config"].get("refine").is_none(),
                "{out}: {summary}"
            );
            assert!(
                summary["scans"][0].get("refined").is_none(),
                "{out}: {summary}"
            );
            assert!(!network.exists(), "{out}: a network of the scan's own");
            continue;
        }
        let refine = &summary["config"]["refine"];
        assert_eq!(refine["steps"], steps, "{out}: {summary}");
        assert_eq!(
            refine["joint"].as_bool().unwrap_or(false),
            joint,
            "{out}: {summary}"
        );
        assert!(
            summary["scans"][0]["refined"]["loss"].is_number(),
            "{out}: {summary}"
        );
        assert!(network.join("refined.json").is_file(), "{out}: no network");
    }
    // --codes-only and --refine N say opposite things.
    let o = fit_as_given(
        scan.to_str().unwrap(),
        &path("refine_conflict"),
        "2",
        &["--codes-only", "--refine", "2"],
    );
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("--codes-only"), "{}", text(&o));
}

/// The default refinement moves the hypernetworks' output biases (the scan's generated
/// mini-net weights) and nothing else; `refine.weights = "network"` moves the rest too.
#[test]
fn the_default_refinement_moves_only_the_generated_weights() {
    let scan = fixture().join("samples/001/mouth_stretch");
    let shared = model();
    // Two hypernets (weight and bias) per generated layer, of IDNet and of ExpNet.
    let exp_layers = shared
        .net
        .exp_net
        .as_ref()
        .map_or(0, |e| e.hypernet.layers.len());
    let last_biases = 2 * (shared.net.id_net.hypernet.layers.len() + exp_layers);
    let changed = |out: &str, extra: &[&str]| {
        let o = fit_with(scan.to_str().unwrap(), &path(out), "5", extra);
        assert!(o.status.success(), "{}", text(&o));
        let dir = fixture().join(out).join("001/mouth_stretch/model");
        let refined = TrainedModel::load(&dir, &shared.device).unwrap();
        let (a, b) = (parameters(&shared.net), parameters(&refined.net));
        assert_eq!(a.len(), b.len());
        a.iter().zip(&b).filter(|(x, y)| x != y).count()
    };
    let f32s = ["--set", "refine.precision=f32"];
    let generated = changed("refine_generated", &["--refine", "10", f32s[0], f32s[1]]);
    assert_eq!(
        generated, last_biases,
        "tensors changed by the default refinement"
    );
    let all = [
        "--refine",
        "10",
        f32s[0],
        f32s[1],
        "--set",
        "refine.weights=network",
    ];
    let network = changed("refine_network", &all);
    assert!(network > 3 * last_biases, "{network} tensors changed");
}

/// A joint fit (`refine.joint`) moves the generated weights with the codes within the
/// fit's own steps, a shift per scan of the group: every scan gets a network of its own,
/// differing from the shared one in the hypernetworks' output biases alone and from its
/// groupmates', that passes closer to its scan than the codes alone do after as many steps.
#[test]
fn a_joint_fit_gives_each_scan_of_a_group_its_own_generated_weights() {
    // The three scans of identity 002, one group.
    let root = fixture().join("joint_in");
    std::fs::create_dir_all(&root).unwrap();
    let input = root.join("002");
    if !input.exists() {
        std::os::unix::fs::symlink(fixture().join("samples/002"), &input).unwrap();
    }
    let shared = model();
    let o = fit(root.to_str().unwrap(), &path("joint_off"), "20");
    assert!(o.status.success(), "{}", text(&o));
    let extra = [
        "--set",
        "refine.joint=true",
        "--set",
        "refine.lr=3e-4",
        "--set",
        "refine.precision=f32",
    ];
    let o = fit_with(root.to_str().unwrap(), &path("joint_on"), "20", &extra);
    assert!(o.status.success(), "{}", text(&o));
    let summary = json(&fixture().join("joint_on/summary.json"));
    assert_eq!(summary["config"]["refine"]["joint"], true, "{summary}");
    let exp_layers = shared
        .net
        .exp_net
        .as_ref()
        .map_or(0, |e| e.hypernet.layers.len());
    let last_biases = 2 * (shared.net.id_net.hypernet.layers.len() + exp_layers);
    let mut networks = vec![];
    for expression in ["mouth_stretch", "neutral", "smile"] {
        let scan = input.join(expression);
        let dir = fixture().join("joint_on/002").join(expression);
        let refined = TrainedModel::load(&dir.join("model"), &shared.device).unwrap();
        let codes = FaceCodes::read(&dir.join("codes.json"), &refined).unwrap();
        let plain_codes = fixture()
            .join("joint_off/002")
            .join(expression)
            .join("codes.json");
        let plain = FaceCodes::read(&plain_codes, &shared).unwrap();
        let (a, b) = (parameters(&shared.net), parameters(&refined.net));
        let changed = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        // A neutral scan skips ExpNet, so only IDNet's biases move for it.
        let expected = if expression == "neutral" {
            2 * shared.net.id_net.hypernet.layers.len()
        } else {
            last_biases
        };
        assert_eq!(changed, expected, "{expression}: tensors changed");
        let (before, after) = (
            surface_gap(&shared, &plain, &scan),
            surface_gap(&refined, &codes, &scan),
        );
        eprintln!(
            "{expression}: mean |f| on the surface {before:.5} codes alone, {after:.5} joint"
        );
        assert!(
            after < 0.8 * before,
            "{expression}: {before:.5} -> {after:.5}"
        );
        networks.push(b);
    }
    assert!(
        networks[0] != networks[2],
        "two scans of a group got the same network"
    );
}

/// `average_tail` in a joint fit (`--refine`): the network returned is the mean of the last
/// steps' networks, as its codes are the mean of their codes (the shifts of the generated
/// weights averaged like the codes; the last step's shifts with averaged codes would pair a
/// network with codes it never saw).
#[test]
fn an_averaged_joint_fit_returns_the_mean_of_its_last_networks() {
    let scan = fixture().join("samples/002/smile");
    let m = model();
    let network = |out: &str, steps: &str, extra: &[&str]| {
        let mut args = vec![
            "--refine",
            "--set",
            "final_lr_fraction=1",
            "--set",
            "refine.precision=f32",
        ];
        args.extend_from_slice(extra);
        let o = fit_with(scan.to_str().unwrap(), &path(out), steps, &args);
        assert!(o.status.success(), "{}", text(&o));
        let dir = fixture().join(out).join("002/smile");
        let net = TrainedModel::load(&dir.join("model"), &m.device).unwrap();
        FaceCodes::read(&dir.join("codes.json"), &net).unwrap();
        parameters(&net.net)
    };
    let seven = network("javg_7", "7", &[]);
    let eight = network("javg_8", "8", &[]);
    let averaged = network("javg_8_tail", "8", &["--set", "average_tail=0.25"]);
    let mut moved = 0f32;
    for ((a, b), mean) in seven.iter().zip(&eight).zip(&averaged) {
        for ((x, y), z) in a.iter().zip(b).zip(mean) {
            assert!((z - (x + y) / 2.0).abs() <= 1e-6, "{z} vs ({x} + {y}) / 2");
            moved = moved.max((x - y).abs());
        }
    }
    assert!(
        moved > 5e-5,
        "the 8th step moved no generated weight ({moved})"
    );
}
