//! Tests on real ICT-FaceKit data: synthesis and the preprocessing pipeline.
//! The kit comes from $IMFACE_ICT (CI sets it) or ../shared/ict-facekit.
use glam::{DQuat, DVec3};
use imface_data::expressions::ExpressionTable;
use imface_data::ict::{FIVE_LANDMARK_VERTICES, IctKit};
use imface_data::io::npy::read_npy;
use imface_data::io::obj::{read_obj, write_obj};
use imface_data::landmarks::Landmarks;
use imface_data::preprocess::scan::normalising_transform;
use imface_data::preprocess::{
    config::PreprocessConfig, run::RunOptions, run::run, scan::preprocess_scan,
};
use imface_data::sources::ict_synth::{SynthManifest, SynthOptions, regenerate, synthesize};
use imface_data::sources::{LandmarkSource, ScanRecord, discover};
use imface_geometry::TriMesh;
use std::path::Path;
use std::sync::OnceLock;

fn kit() -> &'static IctKit {
    static KIT: OnceLock<IctKit> = OnceLock::new();
    KIT.get_or_init(|| {
        let dir = imface_data::ict::workspace_kit_dir();
        IctKit::load(&dir).unwrap_or_else(|e| panic!("these tests need the kit: {e}"))
    })
}

fn synth(out: &Path, identities: usize, seed: u64, expressions: &str) -> SynthManifest {
    let opts = SynthOptions {
        identities,
        first_identity: 1,
        seed,
        expressions: expressions.into(),
        table: ExpressionTable::default_table(),
    };
    synthesize(kit(), &opts, out).unwrap()
}

fn small_config() -> PreprocessConfig {
    let mut cfg = PreprocessConfig::default();
    cfg.samples.surface = 20_000;
    cfg.samples.free = 3_000;
    cfg
}

#[test]
fn synth_counts_landmarks_determinism_and_regeneration() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let c = tempfile::tempdir().unwrap();
    let ma = synth(a.path(), 2, 7, "neutral,smile,jaw_left");
    let mb = synth(b.path(), 2, 7, "neutral,smile,jaw_left");
    synth(c.path(), 2, 8, "neutral,smile,jaw_left");
    assert_eq!(ma.scans.len(), 6);
    assert_eq!(ma, mb);
    for scan in &ma.scans {
        let bytes_a = std::fs::read(a.path().join(&scan.file)).unwrap();
        let bytes_b = std::fs::read(b.path().join(&scan.file)).unwrap();
        let bytes_c = std::fs::read(c.path().join(&scan.file)).unwrap();
        assert_eq!(bytes_a, bytes_b, "{} differs for the same seed", scan.file);
        assert_ne!(bytes_a, bytes_c, "{} equal for another seed", scan.file);
        let mesh = read_obj(&a.path().join(&scan.file)).unwrap();
        assert_eq!(mesh.vertices.len(), 9409);
        assert_eq!(mesh.triangles.len(), kit().neutral.triangles.len());
        // The landmark sidecar holds the 68 landmark vertices (mm).
        let lm_path = a.path().join(scan.file.replace(".obj", ".landmarks.txt"));
        let lm = Landmarks::read_coordinates(&lm_path).unwrap();
        assert_eq!(lm.0.len(), 68);
        for (p, &v) in lm.0.iter().zip(&kit().landmarks68) {
            assert!((*p - mesh.vertices[v]).length() < 1e-3);
        }
        let five = lm.five(&lm_path).unwrap();
        for (p, v) in five.iter().zip(FIVE_LANDMARK_VERTICES) {
            assert!((*p - mesh.vertices[v]).length() < 1e-3);
        }
        // synth.json rebuilds the scan.
        let again = regenerate(kit(), &ma, scan).unwrap();
        for (x, y) in again.vertices.iter().zip(&mesh.vertices) {
            assert!(
                (*x - *y).length() < 1e-3,
                "regenerated vertex off by {}",
                (*x - *y).length()
            );
        }
    }
    // Neutral scans are exactly the identity; expressions move the face.
    let neutral = read_obj(&a.path().join("001/models_reg/1_neutral.obj")).unwrap();
    let smile = read_obj(&a.path().join("001/models_reg/2_smile.obj")).unwrap();
    let moved = neutral
        .vertices
        .iter()
        .zip(&smile.vertices)
        .map(|(p, q)| (*p - *q).length())
        .fold(0.0, f64::max);
    assert!(moved > 3.0, "a smile moves some vertex by {moved} mm only");
    // Two people smile differently (the weights are jittered per identity).
    let w1 = &ma.scans[1].weights;
    let w2 = &ma.scans[4].weights;
    assert_eq!(ma.scans[1].expression, "smile");
    assert_eq!(ma.scans[4].expression, "smile");
    assert_ne!(w1, w2);
    // Adding expressions does not change the others.
    let d = tempfile::tempdir().unwrap();
    let md = synth(d.path(), 1, 7, "smile");
    assert_eq!(md.scans[0].weights, ma.scans[1].weights);
}

fn transformed(mesh: &TriMesh, rot: DQuat, t: DVec3) -> TriMesh {
    let mut m = mesh.clone();
    m.map_vertices(|v| rot * v + t);
    m
}

#[test]
fn alignment_recovers_a_known_rigid_motion_of_an_ict_scan() {
    let dir = tempfile::tempdir().unwrap();
    synth(dir.path(), 1, 3, "anger");
    let mesh = read_obj(&dir.path().join("001/models_reg/4_anger.obj")).unwrap();
    let lm = kit().landmarks_of(&mesh).unwrap();
    let five = lm.five(Path::new("x")).unwrap();
    let cfg = PreprocessConfig::default();
    let base = normalising_transform(&five, &cfg);
    for (axis, angle, t) in [
        (DVec3::Y, 0.6, DVec3::new(30.0, -12.0, 400.0)),
        (
            DVec3::new(1.0, 0.5, -0.2).normalize(),
            2.5,
            DVec3::new(-80.0, 5.0, 1.0),
        ),
    ] {
        let rot = DQuat::from_axis_angle(axis, angle);
        let moved = transformed(&mesh, rot, t);
        let moved_five = five.map(|p| rot * p + t);
        let recovered = normalising_transform(&moved_five, &cfg);
        // The recovered frame undoes the motion for every vertex.
        let worst = mesh
            .vertices
            .iter()
            .zip(&moved.vertices)
            .map(|(v, w)| (recovered.apply(*w) - base.apply(*v)).length())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "vertices off by {worst}");
        // And the landmarks land on the reference up to the residual of the
        // un-moved scan.
        for (p, q) in moved_five.iter().zip(&five) {
            assert!((recovered.apply(*p) - base.apply(*q)).length() < 1e-9);
        }
        // The motion itself: recovered = base after the inverse motion.
        let r = recovered.rotation * rot;
        assert!(r.dot(base.rotation).abs() > 1.0 - 1e-12);
    }
}

#[test]
fn pipeline_on_an_ict_scan_gives_a_clean_height_field_and_consistent_samples() {
    let dir = tempfile::tempdir().unwrap();
    synth(dir.path(), 1, 5, "mouth_stretch");
    let mesh = read_obj(&dir.path().join("001/models_reg/3_mouth_stretch.obj")).unwrap();
    let lm = kit().landmarks_of(&mesh).unwrap();
    let cfg = small_config();
    let out = preprocess_scan(mesh, &lm, &cfg, 1, Path::new("scan")).unwrap();
    let c = &out.counts;
    assert!(c.cropped.vertices <= c.raw.vertices + 2000 && c.visible.vertices < c.cropped.vertices);
    assert!(c.watertight.triangles > 10_000, "{c:?}");
    // Nose tip at z = 0.4, the face inside the unit sphere, facing +z.
    assert!((out.landmarks5[2] - DVec3::new(0.0, 0.0, 0.4)).length() < 1e-12);
    for v in &out.mesh.vertices {
        assert!(v.length() <= 1.0 + 1e-12);
    }
    for t in 0..out.mesh.triangles.len() {
        assert!(out.mesh.face_normal(t).z > 0.0, "triangle {t} faces away");
    }
    // Height field: no vertex sees another triangle above it.
    let hidden = imface_data::preprocess::hidden::hidden_vertices(&out.mesh, &cfg.hidden);
    assert!(!hidden.contains(&true));
    // Surface samples lie on the mesh; free samples' distances are exact.
    let bvh = imface_geometry::partitioning::bvh::Bvh::new(&out.mesh);
    for r in (0..out.surface.rows).step_by(97) {
        let row = out.surface.row(r);
        let p = DVec3::new(row[0] as f64, row[1] as f64, row[2] as f64);
        assert!(bvh.closest(p).unwrap().distance_squared.sqrt() < 1e-6);
        assert!(row[5] >= 0.0);
    }
    let mut positive = 0;
    for r in 0..out.free.rows {
        let row = out.free.row(r);
        let p = DVec3::new(row[0] as f64, row[1] as f64, row[2] as f64);
        let d = bvh.closest(p).unwrap().distance_squared.sqrt();
        assert!((row[3].abs() as f64 - d).abs() < 1e-5);
        // The gradient points from the closest point to p (times the sign).
        let g = DVec3::new(row[4] as f64, row[5] as f64, row[6] as f64);
        assert!((g.length() - 1.0).abs() < 1e-4 && g.z >= -1e-6);
        positive += (row[3] > 0.0) as usize;
    }
    // Most of the ball lies in front of a face centred 0.4 behind its nose.
    let frac = positive as f64 / out.free.rows as f64;
    assert!(frac > 0.3 && frac < 0.9, "positive fraction {frac}");
}

fn record(dir: &Path, name: &str, landmarks: LandmarkSource) -> ScanRecord {
    ScanRecord {
        mm_per_unit: 1.0,
        identity: "bad".into(),
        expression: name.into(),
        mesh: dir.join(format!("{name}.obj")),
        landmarks,
    }
}

#[test]
fn bad_scans_fail_with_their_file_and_reason_and_the_rest_finish() {
    let src = tempfile::tempdir().unwrap();
    synth(src.path(), 1, 1, "neutral");
    let good = &discover(src.path()).unwrap()[0];
    let mesh = read_obj(&good.mesh).unwrap();
    let d = src.path();
    std::fs::write(d.join("broken.obj"), "v 0 0 0\nv 1 1\n").unwrap();
    std::fs::write(d.join("nan.obj"), "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    write_obj(&d.join("far.obj"), &mesh).unwrap();
    // Landmarks 1 m away from the face: the crop around them is empty.
    let far_lm = d.join("far.landmarks.txt");
    let lm = kit().landmarks_of(&mesh).unwrap();
    Landmarks(
        lm.0.iter()
            .map(|p| *p + DVec3::new(1000.0, 0.0, 0.0))
            .collect(),
    )
    .write(&far_lm)
    .unwrap();
    write_obj(&d.join("range.obj"), &mesh).unwrap();
    let range_file = d.join("range_indices.txt");
    std::fs::write(&range_file, "1 2 3 4 99999\n").unwrap();
    let idx = |f: &Path| LandmarkSource::Vertices {
        indices: Landmarks::read_indices(f).unwrap(),
        file: f.to_path_buf(),
    };
    let records = vec![
        good.clone(),
        record(d, "broken", LandmarkSource::Coordinates(far_lm.clone())),
        record(d, "nan", LandmarkSource::Coordinates(far_lm.clone())),
        record(d, "far", LandmarkSource::Coordinates(far_lm.clone())),
        record(d, "range", idx(&range_file)),
        record(d, "missing", LandmarkSource::Missing("no sidecar".into())),
    ];
    std::fs::copy(&good.mesh, d.join("missing.obj")).unwrap();
    let out = tempfile::tempdir().unwrap();
    let summary = run(
        &records,
        out.path(),
        &small_config(),
        &RunOptions::default(),
    )
    .unwrap();
    assert_eq!(summary.scans_ok, 1);
    assert_eq!(summary.scans_failed, 5);
    let err = |name: &str| {
        summary
            .scans
            .iter()
            .find(|s| s.expression == name)
            .unwrap()
            .error
            .clone()
            .unwrap()
    };
    let path = |n: &str| d.join(format!("{n}.obj")).display().to_string();
    assert_eq!(
        err("broken"),
        format!("{}:2: vertex needs 3 coordinates", path("broken"))
    );
    assert!(err("nan").starts_with(&format!("{}:2: vertex 2 has a non-finite", path("nan"))));
    assert!(
        err("far").starts_with(&format!("{}: landmark right_eye_outer is", path("far")))
            && err("far").contains("not on this scan"),
        "{}",
        err("far")
    );
    assert!(
        err("range").contains("landmark vertex index 99999 out of range"),
        "{}",
        err("range")
    );
    assert!(err("range").starts_with(&path("range")));
    assert_eq!(
        err("missing"),
        format!("{}: missing landmarks: no sidecar", path("missing"))
    );
    // The good scan finished; failed ones left no marker.
    let good_dir = out.path().join(&good.identity).join(&good.expression);
    assert_eq!(
        read_npy(&good_dir.join("surface.npy")).unwrap().rows,
        20_000
    );
    assert!(good_dir.join("scan.json").is_file());
    assert!(!out.path().join("bad/far/scan.json").exists());
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(written["scans_failed"], 5);
    assert_eq!(written["scans_ok"], 1);
}

/// Cargo runs this binary in `data/`: a relative `$IMFACE_ICT` typed at the workspace root
/// must still find the kit (issue 14), not be read against `data/`.
#[test]
fn relative_kit_variable_resolves_from_the_workspace_root() {
    use imface_data::ict::{kit_dir_from, model_dir, workspace_root};
    let cwd = std::env::current_dir().unwrap();
    assert_ne!(
        cwd.canonicalize().unwrap(),
        workspace_root().canonicalize().unwrap(),
        "the test runs in the package directory, as cargo runs it"
    );
    // The same relative path the README types, measured from where the kit actually is.
    let kit = imface_data::ict::workspace_kit_dir()
        .canonicalize()
        .unwrap();
    let relative = pathdiff(&kit, &workspace_root().canonicalize().unwrap());
    assert!(relative.is_relative());
    let resolved = kit_dir_from(Some(relative.clone()), &workspace_root());
    assert!(
        model_dir(&resolved).is_some(),
        "{} has no kit",
        resolved.display()
    );
    assert!(
        model_dir(&cwd.join(&relative)).is_none(),
        "read against the package directory the path must miss, or this test proves nothing"
    );
    // Absolute values pass unchanged.
    assert_eq!(
        kit_dir_from(Some(kit.clone()), Path::new("/elsewhere")),
        kit
    );
}

/// `path` relative to `base` (both absolute, canonical): `../` for every component of `base`
/// past their common prefix.
fn pathdiff(path: &Path, base: &Path) -> std::path::PathBuf {
    let p: Vec<_> = path.components().collect();
    let b: Vec<_> = base.components().collect();
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut out = std::path::PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &p[common..] {
        out.push(c);
    }
    out
}
