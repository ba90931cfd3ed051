//! Refined networks as model directories: what a refinement stores (its generated weights
//! beside its base's path and fingerprint), loading after a move with or without its base,
//! and `mesh`, `correspond` and `edit` reading each refined face with its own network.

use crate::common::{copy_files, imface, json, text};
use crate::{fit_with, fixture, model, parameters, path};
use imface_data::io::npy::read_npy;
use imface_infer::codes::FaceCodes;
use imface_infer::trained::TrainedModel;
use std::path::Path;

/// Total size of the files directly in `dir`.
fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum()
}

/// A refinement of the generated weights stores only them, beside its base model's path and
/// fingerprint: a refined directory of a fraction of a full model's size that loads as the
/// network it was written from, exports as a model that stands alone, and names its base when
/// the base is gone or has changed, instead of reading other weights.
#[test]
fn a_refined_network_stores_only_its_generated_weights_and_names_its_base() {
    let scan = fixture().join("samples/002/neutral");
    // A copy of the shared model to take away afterwards.
    let base = fixture().join("refine_base");
    copy_files(&fixture().join("run"), &base);
    let base_str = base.to_string_lossy().into_owned();
    let out = path("refine_small");
    let args = [
        "fit",
        "--model",
        &base_str,
        "--input",
        scan.to_str().unwrap(),
        "--out",
        &out,
        "--steps",
        "5",
        "--refine",
        "--set",
        "refine.precision=f32",
    ];
    let o = imface(&args);
    assert!(o.status.success(), "{}", text(&o));
    let dir = fixture().join("refine_small/002/neutral/model");
    assert!(
        !dir.join("model.bpk").exists(),
        "a full copy of the weights"
    );
    assert!(dir.join("generated.bpk").is_file() && dir.join("refined.json").is_file());
    let (small, full) = (dir_bytes(&dir), dir_bytes(&base));
    assert!(
        small * 5 < full,
        "refined {small} bytes against the model's {full}"
    );
    let shared = model();
    let refined = TrainedModel::load(&dir, &shared.device).unwrap();
    assert_ne!(refined.fingerprint, shared.fingerprint);
    FaceCodes::read(&dir.parent().unwrap().join("codes.json"), &refined).unwrap();
    // Exported, it stands alone with the same weights (and so the same fingerprint's network).
    let exported = path("refine_small_export");
    let dir_str = dir.to_string_lossy().into_owned();
    let o = imface(&["export", "--model", &dir_str, "--out", &exported]);
    assert!(o.status.success(), "{}", text(&o));
    let standalone = TrainedModel::load(Path::new(&exported), &shared.device).unwrap();
    assert!(
        parameters(&standalone.net) == parameters(&refined.net),
        "the export's weights differ"
    );
    assert!(Path::new(&exported).join("model.bpk").is_file());
    let mesh = |to: &str| {
        let codes = dir.parent().unwrap().join("codes.json");
        imface(&[
            "mesh",
            "--codes",
            codes.to_str().unwrap(),
            "--resolution",
            "16",
            "--out",
            &path(to),
        ])
    };
    assert!(mesh("refine_small.ply").status.success());
    // Its own weights truncated: named.
    let generated = dir.join("generated.bpk");
    let bytes = std::fs::read(&generated).unwrap();
    std::fs::write(&generated, &bytes[..bytes.len() / 2]).unwrap();
    let o = mesh("refine_small_truncated.ply");
    assert!(!o.status.success());
    assert!(text(&o).contains("generated.bpk"), "{}", text(&o));
    std::fs::write(&generated, &bytes).unwrap();
    // The base changed: named, with both fingerprints.
    let weights = base.join("model.bpk");
    let original = std::fs::read(&weights).unwrap();
    let mut changed = original.clone();
    let k = changed.len() - 1;
    changed[k] ^= 1;
    std::fs::write(&weights, &changed).unwrap();
    let o = mesh("refine_small_changed.ply");
    assert!(!o.status.success());
    assert!(
        text(&o).contains(&base_str) && text(&o).contains("changed since"),
        "{}",
        text(&o)
    );
    // The base gone: named.
    std::fs::remove_file(&weights).unwrap();
    let o = mesh("refine_small_gone.ply");
    assert!(!o.status.success());
    assert!(
        text(&o).contains(&base_str) && text(&o).contains("not there"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_refined_network_moved_together_with_its_base_still_loads() {
    let scan = fixture().join("samples/002/neutral");
    // A project directory: the model and the fits beside it, moved as one afterwards.
    let project = fixture().join("refine_project");
    let moved = fixture().join("refine_project_moved");
    copy_files(&fixture().join("run"), &project.join("models/base"));
    let base = project.join("models/base");
    let out = project.join("fits");
    let o = imface(&[
        "fit",
        "--model",
        base.to_str().unwrap(),
        "--input",
        scan.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--steps",
        "3",
        "--refine",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let shared = model();
    let before = TrainedModel::load(&out.join("002/neutral/model"), &shared.device).unwrap();
    std::fs::rename(&project, &moved).unwrap();
    let after = TrainedModel::load(&moved.join("fits/002/neutral/model"), &shared.device)
        .unwrap_or_else(|e| panic!("after the move: {e}"));
    assert_eq!(after.fingerprint, before.fingerprint);
    assert!(parameters(&after.net) == parameters(&before.net));
    // Another model where the base was (retrained there): the copy that moved along is still
    // the one with the recorded weights.
    copy_files(&fixture().join("run"), &base);
    let weights = base.join("model.bpk");
    let mut changed = std::fs::read(&weights).unwrap();
    let k = changed.len() - 1;
    changed[k] ^= 1;
    std::fs::write(&weights, &changed).unwrap();
    let again = TrainedModel::load(&moved.join("fits/002/neutral/model"), &shared.device)
        .unwrap_or_else(|e| panic!("with a changed model at the old place: {e}"));
    assert_eq!(again.fingerprint, before.fingerprint);
    // An edit of the moved faces writes networks that name the base where it is now.
    let codes = moved.join("fits/002/neutral/codes.json");
    let edit = fixture().join("refine_project_edit");
    let o = imface(&[
        "edit",
        "--codes",
        codes.to_str().unwrap(),
        "--expression-of",
        codes.to_str().unwrap(),
        "--out",
        edit.to_str().unwrap(),
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let record = json(&edit.join("002_neutral/model/refined.json"));
    let moved_base = moved.join("models/base").canonicalize().unwrap();
    assert_eq!(Path::new(record["base"].as_str().unwrap()), moved_base);
    std::fs::remove_dir_all(project.join("models")).unwrap();
    // The fits moved without their base: named, with both places looked in.
    let alone = fixture().join("refine_fits_alone");
    std::fs::rename(moved.join("fits"), &alone).unwrap();
    let err = TrainedModel::load(&alone.join("002/neutral/model"), &shared.device)
        .err()
        .expect("a refined network without its base");
    let msg = format!("{err:#}");
    assert!(
        msg.contains(base.to_str().unwrap()) && msg.matches("no model.bpk").count() == 2,
        "{msg}"
    );
    // A broken record: named.
    let record = alone.join("002/neutral/model/refined.json");
    std::fs::write(&record, "{\"base\": 3").unwrap();
    let err = TrainedModel::load(&alone.join("002/neutral/model"), &shared.device)
        .err()
        .expect("a broken refined.json");
    let msg = format!("{err:#}");
    assert!(msg.contains(record.to_str().unwrap()), "{msg}");
}

/// Two scans fitted with `--refine` have two networks of one model: `mesh` of their directory,
/// `correspond` and `edit` read each face with its own network, and an edit's mixed network
/// (IDNet's generated weights from A's, ExpNet's from B's) is written beside its codes, so that
/// they mesh again without `--model`.
#[test]
fn faces_of_two_refined_networks_mesh_correspond_and_edit() {
    let scans = path("refined_pair_scans");
    for scan in ["001/smile", "002/mouth_stretch"] {
        copy_files(
            &fixture().join("samples").join(scan),
            &Path::new(&scans).join(scan),
        );
    }
    let out = path("refined_pair");
    let extra = [
        "--refine",
        "--set",
        "refine.lr=3e-3",
        "--set",
        "refine.precision=f32",
    ];
    let o = fit_with(&scans, &out, "10", &extra);
    assert!(o.status.success(), "{}", text(&o));
    let codes = |scan: &str| format!("{out}/{scan}/codes.json");
    let (a, b) = (codes("001/smile"), codes("002/mouth_stretch"));
    let shared = model();
    let net_a = TrainedModel::load(
        &fixture().join("refined_pair/001/smile/model"),
        &shared.device,
    )
    .unwrap();
    let net_b = TrainedModel::load(
        &fixture().join("refined_pair/002/mouth_stretch/model"),
        &shared.device,
    )
    .unwrap();
    assert_ne!(net_a.fingerprint, net_b.fingerprint);
    // Their directory meshes, each face with its network.
    let meshes = path("refined_pair_meshes");
    let o = imface(&[
        "mesh",
        "--codes",
        &out,
        "--out",
        &meshes,
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for scan in ["001/smile", "002/mouth_stretch"] {
        assert!(
            Path::new(&meshes).join(scan).join("mesh.obj").is_file(),
            "{scan}"
        );
    }
    // A refined face with itself corresponds exactly; with the other, every vertex matched.
    let correspond = |x: &str, y: &str, to: &str| {
        imface(&[
            "correspond",
            "--codes",
            x,
            y,
            "--out",
            &path(to),
            "--resolution",
            "32",
        ])
    };
    let o = correspond(&a, &a, "corr_refined_self");
    assert!(o.status.success(), "{}", text(&o));
    let c = read_npy(&fixture().join("corr_refined_self/correspondence.npy")).unwrap();
    assert!(c.rows > 100);
    assert!((0..c.rows).all(|r| c.row(r)[0] as usize == r && c.row(r)[1] == 0.0));
    let o = correspond(&a, &b, "corr_refined");
    assert!(o.status.success(), "{}", text(&o));
    let mesh_b = imface_data::io::read_mesh(&fixture().join("corr_refined/b.ply")).unwrap();
    let c = read_npy(&fixture().join("corr_refined/correspondence.npy")).unwrap();
    assert_eq!(c.rows, mesh_b.vertices.len());
    // A's identity with B's expression.
    let edit = path("edit_refined");
    let o = imface(&[
        "edit",
        "--codes",
        &a,
        "--expression-of",
        &b,
        "--out",
        &edit,
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let face = fixture().join("edit_refined/001_smile+expression_of_002_mouth_stretch");
    let mixed = TrainedModel::load(&face.join("model"), &shared.device).unwrap();
    let e = FaceCodes::read(&face.join("codes.json"), &mixed).unwrap();
    let fitted_a = FaceCodes::read(Path::new(&a), &net_a).unwrap();
    let fitted_b = FaceCodes::read(Path::new(&b), &net_b).unwrap();
    assert_eq!((&e.z_id, &e.z_exp), (&fitted_a.z_id, &fitted_b.z_exp));
    let (mut m, mut na, mut nb) = (mixed.net.clone(), net_a.net.clone(), net_b.net.clone());
    let value = |b: &mut burn::module::Param<burn::tensor::Tensor<3>>| {
        b.val().try_into_vec_as::<f32>().unwrap()
    };
    let (got, of_a, of_b): (Vec<_>, Vec<_>, Vec<_>) = (
        m.generated_biases_by_warp()
            .into_iter()
            .map(|(w, b)| (w, value(b)))
            .collect(),
        na.generated_biases_mut().into_iter().map(value).collect(),
        nb.generated_biases_mut().into_iter().map(value).collect(),
    );
    for (((w, g), x), y) in got.iter().zip(&of_a).zip(&of_b) {
        let want = match w {
            imface_model::imface::Warp::Identity => x,
            imface_model::imface::Warp::Expression => y,
        };
        assert!(
            g == want,
            "{w:?}'s generated weights are not the right face's"
        );
    }
    assert!(of_a != of_b, "the two refined networks are alike");
    // The edit's faces, A's own too, mesh again from their codes alone.
    for dir in ["001_smile", "001_smile+expression_of_002_mouth_stretch"] {
        let codes = fixture().join("edit_refined").join(dir).join("codes.json");
        let o = imface(&[
            "mesh",
            "--codes",
            codes.to_str().unwrap(),
            "--out",
            &path(&format!("edit_refined_{dir}.ply")),
            "--resolution",
            "16",
        ]);
        assert!(o.status.success(), "{dir}: {}", text(&o));
    }
    // The edit's output as a directory: its faces, not its networks' code names.
    let o = imface(&[
        "mesh",
        "--codes",
        &edit,
        "--out",
        &path("edit_refined_meshes"),
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).matches("vertices").count() >= 3, "{}", text(&o));
    // The same edit of the shared model's faces in its place: no network is left to claim them.
    let o = imface(&[
        "edit",
        "--model",
        &path("run"),
        "--codes",
        "001/smile",
        "--expression-of",
        "002/mouth_stretch",
        "--out",
        &edit,
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        !face.join("model").exists(),
        "a stale mixed network was left"
    );
    FaceCodes::read(&face.join("codes.json"), &shared).unwrap();
    // A scan refined in every weight has a full network of its own; an edit copies it along.
    let whole = path("refined_whole");
    let o = fit_with(
        &scans,
        &whole,
        "3",
        &["--refine", "2", "--set", "refine.weights=network"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let whole_codes = format!("{whole}/001/smile/codes.json");
    let whole_edit = path("edit_whole");
    let o = imface(&[
        "edit",
        "--codes",
        &whole_codes,
        "--expression-of",
        &whole_codes,
        "--out",
        &whole_edit,
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let copied = fixture().join("edit_whole/001_smile/model");
    assert!(
        copied.join("model.bpk").is_file(),
        "the full network was not copied"
    );
    let o = imface(&[
        "mesh",
        "--codes",
        copied
            .parent()
            .unwrap()
            .join("codes.json")
            .to_str()
            .unwrap(),
        "--out",
        &path("edit_whole.ply"),
        "--resolution",
        "16",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    // The model they were refined from, named explicitly, reads them with their own networks;
    // another model refuses them, naming their network.
    let o = imface(&[
        "correspond",
        "--model",
        &path("run"),
        "--codes",
        &a,
        &b,
        "--out",
        &path("corr_named"),
        "--resolution",
        "16",
    ]);
    assert!(
        o.status.success() && text(&o).matches("refined beside them").count() == 2,
        "{}",
        text(&o)
    );
    let o = imface(&[
        "correspond",
        "--model",
        imface_infer::shipped::DEFAULT_MODEL,
        "--codes",
        &a,
        &b,
        "--out",
        &path("corr_wrong"),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("refined_pair/001/smile/model"),
        "{}",
        text(&o)
    );
}
