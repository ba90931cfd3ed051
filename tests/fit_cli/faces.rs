//! `correspond`, `edit`, `sample` and `mesh` of the shared model's training faces: the
//! identity correspondence, swapped and interpolated codes, drawn faces and their sigmas, and
//! the mesh's normals as the network's gradient.

use crate::common::{imface, text};
use crate::{fixture, model, path};
use imface_data::io::npy::read_npy;
use imface_infer::codes::FaceCodes;
use imface_model::parallel::sdf_many;
use std::path::{Path, PathBuf};

#[test]
fn correspondence_of_a_face_with_itself_is_the_identity() {
    fixture();
    let o = imface(&[
        "correspond",
        "--model",
        &path("run"),
        "--codes",
        "001/smile",
        "001/smile",
        "--out",
        &path("corr"),
        "--resolution",
        "32",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let c = read_npy(&fixture().join("corr/correspondence.npy")).unwrap();
    assert!(c.rows > 100);
    for r in 0..c.rows {
        assert_eq!(c.row(r)[0] as usize, r);
        assert_eq!(c.row(r)[1], 0.0);
    }
    let a = imface_data::io::read_mesh(&fixture().join("corr/a.ply")).unwrap();
    let b = imface_data::io::read_mesh(&fixture().join("corr/b.ply")).unwrap();
    assert_eq!(a.colors, b.colors);
    assert!(fixture().join("corr/correspondence.png").is_file());
    // Two different faces: every vertex of B gets some vertex of A.
    let o = imface(&[
        "correspond",
        "--model",
        &path("run"),
        "--codes",
        "001/smile",
        "002/mouth_stretch",
        "--out",
        &path("corr2"),
        "--resolution",
        "32",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let b = imface_data::io::read_mesh(&fixture().join("corr2/b.ply")).unwrap();
    let c = read_npy(&fixture().join("corr2/correspondence.npy")).unwrap();
    assert_eq!(c.rows, b.vertices.len());
}

#[test]
fn edit_swaps_expression_codes_and_sample_draws_faces() {
    fixture();
    let o = imface(&[
        "edit",
        "--model",
        &path("run"),
        "--codes",
        "001/neutral",
        "--expression-of",
        "002/smile",
        "--out",
        &path("edit"),
        "--resolution",
        "32",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let m = model();
    let a = m.training_codes("001/neutral").unwrap();
    let b = m.training_codes("002/smile").unwrap();
    let edited: PathBuf = fixture().join("edit/001_neutral+expression_of_002_smile/codes.json");
    let e = FaceCodes::read(&edited, &m).unwrap();
    assert_eq!(e.z_id, a.z_id);
    assert_eq!(e.z_exp, b.z_exp);
    assert!(!e.neutral);
    assert!(fixture().join("edit/edit.png").is_file());
    // Interpolation through the program: 3 frames are A, the midpoint and B, each code the
    // linear mix (1 - t) a + t b by hand.
    let o = imface(&[
        "edit",
        "--model",
        &path("run"),
        "--codes",
        "001/neutral",
        "--interpolate-to",
        "002/smile",
        "--frames",
        "3",
        "--out",
        &path("interpolate"),
        "--resolution",
        "24",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for (t, name) in [(0.0f32, "t0.00"), (0.5, "t0.50"), (1.0, "t1.00")] {
        let dir = fixture().join(format!("interpolate/001_neutral_to_002_smile_{name}"));
        let f = FaceCodes::read(&dir.join("codes.json"), &m).unwrap();
        for k in 0..f.z_id.len() {
            let want_id = (1.0 - t) * a.z_id[k] + t * b.z_id[k];
            let want_exp = (1.0 - t) * a.z_exp[k] + t * b.z_exp[k];
            assert!((f.z_id[k] - want_id).abs() < 1e-6, "t {t}: z_id[{k}]");
            assert!((f.z_exp[k] - want_exp).abs() < 1e-6, "t {t}: z_exp[{k}]");
        }
        assert!(dir.join("mesh.obj").is_file(), "{}", dir.display());
        // Only A is neutral, and only at t = 0.
        assert_eq!(f.neutral, t == 0.0, "t {t}");
    }
    let o = imface(&[
        "edit",
        "--model",
        &path("run"),
        "--codes",
        "001/neutral",
        "--interpolate-to",
        "002/smile",
        "--frames",
        "1",
        "--out",
        &path("interpolate1"),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("--frames"),
        "{}",
        text(&o)
    );
    let o = imface(&[
        "sample",
        "--model",
        &path("run"),
        "--out",
        &path("sample"),
        "--count",
        "2",
        "--components",
        "1",
        "--resolution",
        "24",
        "--size",
        "64",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for f in [
        "random.png",
        "components.png",
        "random/sample_000/mesh.obj",
        "components/id1/+30s/codes.json",
    ] {
        assert!(fixture().join("sample").join(f).is_file(), "{f}");
    }
    // The 0-sigma face of the identity row is the mean identity code.
    let mean =
        FaceCodes::read(&fixture().join("sample/components/id1/+0s/codes.json"), &m).unwrap();
    let (i1, i2) = (
        m.training_codes("001/smile").unwrap(),
        m.training_codes("002/smile").unwrap(),
    );
    for k in 0..mean.z_id.len() {
        assert!((mean.z_id[k] - 0.5 * (i1.z_id[k] + i2.z_id[k])).abs() < 1e-5);
    }
    // Other sigmas through the program: the columns are -5, -2, 0, +2, +5 sigma, and the
    // component's faces lie on one line through the mean, +5 sigma 2.5 times as far out as +2
    // and -2 the mirror of +2.
    let o = imface(&[
        "sample",
        "--model",
        &path("run"),
        "--out",
        &path("sample_sigmas"),
        "--count",
        "1",
        "--components",
        "1",
        "--sigmas",
        "2,5",
        "--resolution",
        "16",
        "--size",
        "32",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let at = |c: &str| {
        FaceCodes::read(
            &fixture().join(format!("sample_sigmas/components/id1/{c}/codes.json")),
            &m,
        )
        .unwrap()
    };
    let (zero, two, five, minus_two) = (at("+0s"), at("+2s"), at("+5s"), at("-2s"));
    let mut moved = 0.0f32;
    for k in 0..zero.z_id.len() {
        let (d2, d5, dm) = (
            two.z_id[k] - zero.z_id[k],
            five.z_id[k] - zero.z_id[k],
            minus_two.z_id[k] - zero.z_id[k],
        );
        assert!(
            (d5 - 2.5 * d2).abs() < 1e-5,
            "z_id[{k}]: {d5} vs 2.5 x {d2}"
        );
        assert!((dm + d2).abs() < 1e-5, "z_id[{k}]: {dm} vs -{d2}");
        moved = moved.max(d2.abs());
    }
    assert!(moved > 0.0, "the +2 sigma face is the mean");
    assert!(!fixture().join("sample_sigmas/components/id1/+3s").exists());
}

#[test]
fn mesh_normals_are_the_networks_gradient_by_finite_differences() {
    // `imface mesh` gives each vertex the network's analytic gradient, normalised: checked
    // against central differences of the network's own SDF (f64 arithmetic on f32 values,
    // step 1e-3 of the unit: its error, curvature x h^2 plus f32 rounding / h, is far below
    // the 1 degree allowed).
    fixture();
    // PLY: its reader keeps the normals (the OBJ reader drops `vn`).
    let out = path("mesh_normals.ply");
    let o = imface(&[
        "mesh",
        "--model",
        &path("run"),
        "--codes",
        "001/smile",
        "--out",
        &out,
        "--resolution",
        "48",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let mesh = imface_data::io::read_mesh(Path::new(&out)).unwrap();
    let normals = mesh.normals.as_ref().expect("vertex normals");
    let m = model();
    let codes = m.training_codes("001/smile").unwrap();
    let cond = m.condition(&[&codes]);
    // Central differences converge to the gradient as h shrinks until f32's rounding takes
    // over: on the toy network the worst vertex measured 2.08 degrees off at h = 3e-3, 1.58 at
    // 1e-3 and 0.10 at 3e-4 (the truncation error of a SIREN's curvature, not the normals').
    let h = 3e-4f32;
    let mut worst = 0.0f64;
    for (v, n) in mesh.vertices.iter().zip(normals).step_by(97) {
        let p = [v.x as f32, v.y as f32, v.z as f32];
        let mut probes = vec![];
        for axis in 0..3 {
            for sign in [1.0f32, -1.0] {
                let mut q = p;
                q[axis] += sign * h;
                probes.push(q);
            }
        }
        let f = sdf_many(&m.net, &cond, &probes, 64, &m.device);
        let g = glam::DVec3::new(
            (f[0] - f[1]) as f64 / (2.0 * h as f64),
            (f[2] - f[3]) as f64 / (2.0 * h as f64),
            (f[4] - f[5]) as f64 / (2.0 * h as f64),
        );
        let angle = g
            .normalize()
            .dot(n.normalize())
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        worst = worst.max(angle);
    }
    assert!(
        worst < 1.0,
        "a normal {worst:.3} degrees off the SDF's gradient"
    );
}
