//! Fitting without landmarks (issue 35): scans in any pose and unit, found, fitted and given
//! their landmarks back; what is not one face fails alone, with its reason.
mod common;

use common::{held_out_neutral, imface, json, text};
use glam::{DQuat, DVec3, EulerRot};
use imface_data::io::{read_mesh, write_mesh};
use imface_data::landmarks::Landmarks;
use imface_geometry::TriMesh;
use imface_geometry::registration::align::Similarity;
use std::path::{Path, PathBuf};

/// Held-out identity 901's neutral scan (mm) and its five landmarks.
fn held_out_face(dir: &Path) -> (TriMesh, [DVec3; 5], PathBuf) {
    let src = held_out_neutral(dir);
    let mesh = read_mesh(&src).unwrap();
    let lm = Landmarks::read_coordinates(&src.with_extension("landmarks.txt")).unwrap();
    (mesh, lm.five(&src).unwrap(), src)
}

fn moved(mesh: &TriMesh, t: &Similarity) -> TriMesh {
    let mut m = mesh.clone();
    m.map_vertices(|p| t.apply(p));
    m.normals = None;
    m
}

/// The mesh reflected through its x = 0 plane, wound the other way so that its triangles
/// keep facing out: another face, the mirror image of this one.
fn mirrored(mesh: &TriMesh) -> TriMesh {
    let mut m = mesh.clone();
    m.map_vertices(|p| DVec3::new(-p.x, p.y, p.z));
    m.triangles.iter_mut().for_each(|t| t.swap(1, 2));
    m.normals = None;
    m
}

/// A ball of radius `r` about `c`: no face.
fn ball(c: DVec3, r: f64) -> TriMesh {
    let (rings, segments) = (40u32, 80u32);
    let mut vertices = vec![];
    for i in 0..=rings {
        let theta = std::f64::consts::PI * i as f64 / rings as f64;
        for j in 0..segments {
            let phi = std::f64::consts::TAU * j as f64 / segments as f64;
            vertices.push(
                c + r * DVec3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                ),
            );
        }
    }
    let mut triangles = vec![];
    for i in 0..rings {
        for j in 0..segments {
            let a = i * segments + j;
            let b = i * segments + (j + 1) % segments;
            let (c, d) = (a + segments, b + segments);
            triangles.push([a, c, b]);
            triangles.push([b, c, d]);
        }
    }
    TriMesh::new(vertices, triangles)
}

fn read_five(path: &Path) -> Vec<DVec3> {
    Landmarks::read_coordinates(path).unwrap().0
}

/// Mean distance between two landmark sets, over `per_mm` units per mm.
fn mean_mm(a: &[DVec3], b: &[DVec3], units_per_mm: f64) -> f64 {
    a.iter().zip(b).map(|(p, q)| p.distance(*q)).sum::<f64>() / a.len() as f64 / units_per_mm
}

/// `imface eval`'s Chamfer distance (mm) of a fit against its own preprocessed scans.
fn chamfer(fit: &str) -> f64 {
    let o = imface(&[
        "eval",
        "--pred",
        fit,
        "--gt",
        &format!("{fit}/preprocessed"),
        "--points",
        "20000",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let m = json(&Path::new(fit).join("metrics.json"));
    m["mean"]["chamfer_mm"]
        .as_f64()
        .unwrap_or_else(|| panic!("{m}"))
}

/// The fit's settings of these tests: the codes alone, few steps (`--force` last: a rerun drops
/// it).
const QUICK: [&str; 8] = [
    "--codes-only",
    "--steps",
    "120",
    "--set",
    "locate.pose_steps=100",
    "--mesh",
    "64",
    "--force",
];

#[test]
fn a_turned_scan_in_metres_fits_as_with_its_landmarks_and_a_ball_fails_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let (mesh, five, _) = held_out_face(tmp.path());
    let p = |s: &str| tmp.path().join(s).to_string_lossy().into_owned();
    // The scan as given, with its landmarks, in mm.
    let given = tmp.path().join("given");
    write_mesh(&given.join("901_neutral.obj"), &mesh).unwrap();
    Landmarks(five.to_vec())
        .write(&given.join("901_neutral.landmarks.txt"))
        .unwrap();
    // The same scan turned upside down and away, in metres, far from the origin; its mirror
    // image, turned otherwise, in cm; a ball. None has landmarks.
    let turned = Similarity {
        rotation: DQuat::from_euler(EulerRot::YXZ, 2.5, -1.1, 2.9),
        translation: DVec3::new(0.3, -1.2, 0.5),
        scale: 0.001,
    };
    let turned_mirror = Similarity {
        rotation: DQuat::from_euler(EulerRot::ZYX, -1.9, 0.4, 1.3),
        translation: DVec3::new(-40.0, 7.0, 12.0),
        scale: 0.1,
    };
    let raw = tmp.path().join("raw");
    write_mesh(&raw.join("901_turned.obj"), &moved(&mesh, &turned)).unwrap();
    write_mesh(
        &raw.join("901_mirror.obj"),
        &moved(&mirrored(&mesh), &turned_mirror),
    )
    .unwrap();
    write_mesh(
        &raw.join("ball_round.obj"),
        &ball(DVec3::new(5.0, 1.0, 0.0), 90.0),
    )
    .unwrap();

    let (given_s, fit_given) = (given.to_string_lossy().into_owned(), p("fit_given"));
    let mut args = vec!["fit", "--input", &given_s, "--out", &fit_given];
    args.extend(QUICK);
    let o = imface(&args);
    assert!(o.status.success(), "{}", text(&o));
    let fit_raw = p("fit_raw");
    let raw_s = raw.to_string_lossy().into_owned();
    let mut args = vec!["fit", "--input", &raw_s, "--out", &fit_raw];
    args.extend(QUICK);
    let o = imface(&args);
    // The ball fails alone; the two faces are fitted.
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    let summary = json(&tmp.path().join("fit_raw/summary.json"));
    let scans = summary["scans"].as_array().unwrap();
    let of = |name: &str| {
        scans
            .iter()
            .find(|s| s["name"] == name)
            .unwrap_or_else(|| panic!("{name} in {summary}"))
    };
    let why = of("ball/round")["error"].as_str().unwrap().to_string();
    assert_eq!(of("ball/round")["status"], "failed");
    assert!(
        why.contains("no face found")
            && why.contains("% of the mean face")
            && why.contains("ball_round.obj"),
        "{why}"
    );
    assert_eq!(of("901/turned")["status"], "ok");
    assert_eq!(of("901/mirror")["status"], "ok");

    // The units were told from the face's size, and the landmarks written for a scan that had
    // none lie on its face, in its frame and units.
    let dir = tmp.path().join("fit_raw/901/turned");
    let located = json(&dir.join("located.json"));
    assert_eq!(located["search"]["unit"]["name"], "m", "{located}");
    // The pose was refined once from the scan's own fit, and the landmarks moved with it.
    assert_eq!(located["passes"], 1, "{located}");
    assert_ne!(located["landmarks"], located["search"]["landmarks"]);
    let truth: Vec<DVec3> = five.iter().map(|p| turned.apply(*p)).collect();
    let found = read_five(&dir.join("landmarks.txt"));
    let mm = mean_mm(&found, &truth, 0.001);
    assert!(
        mm < 4.0,
        "the turned scan's landmarks {mm:.2} mm from the true ones"
    );
    // The face given with its landmarks gets them back from the fit, and how far they are.
    let given_fit = json(&tmp.path().join("fit_given/summary.json"));
    let record = &given_fit["scans"][0]["landmarks"];
    assert_eq!(record["located"], false);
    let off = record["given_mean_mm"].as_f64().unwrap();
    assert!(off < 4.0, "{record}");
    let back = read_five(&tmp.path().join("fit_given/901/neutral/landmarks.txt"));
    assert!((mean_mm(&back, &five, 1.0) - off).abs() < 0.01, "{record}");

    // The mirror image is fitted as the other face it is, not flipped back: its right eye is
    // the mirror of the original's left one.
    let m = |p: DVec3| turned_mirror.apply(DVec3::new(-p.x, p.y, p.z));
    let mirror_truth: Vec<DVec3> = [five[1], five[0], five[2], five[4], five[3]]
        .into_iter()
        .map(m)
        .collect();
    let unswapped: Vec<DVec3> = five.into_iter().map(m).collect();
    let found = read_five(&tmp.path().join("fit_raw/901/mirror/landmarks.txt"));
    let (right, wrong) = (
        mean_mm(&found, &mirror_truth, 0.1),
        mean_mm(&found, &unswapped, 0.1),
    );
    assert!(
        right < 4.0 && wrong > 20.0,
        "{right:.2} mm, swapped {wrong:.2}"
    );

    // The turned scan's fit is as close to its scan as the fit with its landmarks is to its.
    let (c_raw, c_given) = (
        chamfer(&fit_raw_only(&fit_raw, tmp.path())),
        chamfer(&fit_given),
    );
    assert!(
        c_raw < 1.1 * c_given,
        "Chamfer {c_raw:.3} mm found against {c_given:.3} with landmarks"
    );
}

/// The turned scan's fit alone (the mirror image is another face; the ball has no fit), for
/// `imface eval`.
fn fit_raw_only(fit_raw: &str, tmp: &Path) -> String {
    let only = tmp.join("fit_turned");
    let to = only.join("901/turned");
    common::copy_files(&Path::new(fit_raw).join("901/turned"), &to);
    common::copy_files(
        &Path::new(fit_raw).join("preprocessed/901/turned"),
        &only.join("preprocessed/901/turned"),
    );
    only.to_string_lossy().into_owned()
}

#[test]
fn two_faces_fail_alone_and_a_turned_cloud_is_found() {
    let tmp = tempfile::tempdir().unwrap();
    let (mesh, five, _) = held_out_face(tmp.path());
    let p = |s: &str| tmp.path().join(s).to_string_lossy().into_owned();
    // Two faces side by side in one mesh, and the face alone with its landmarks, which
    // --ignore-landmarks leaves unread.
    let raw = tmp.path().join("raw");
    let mut two = mesh.clone();
    let beside = moved(
        &mesh,
        &Similarity {
            translation: DVec3::new(250.0, 0.0, 0.0),
            ..Similarity::IDENTITY
        },
    );
    let offset = two.vertices.len() as u32;
    two.vertices.extend(beside.vertices);
    two.triangles
        .extend(beside.triangles.iter().map(|t| t.map(|i| i + offset)));
    two.normals = None;
    write_mesh(&raw.join("pair_faces.obj"), &two).unwrap();
    // The face with a ball behind it in one mesh, as a head with its skull apart: the ball's
    // piece holds no face, the face's piece is the face.
    let mut with_ball = mesh.clone();
    let skull = ball(DVec3::new(0.0, 0.0, -150.0), 90.0);
    let offset = with_ball.vertices.len() as u32;
    with_ball.vertices.extend(skull.vertices);
    with_ball
        .triangles
        .extend(skull.triangles.iter().map(|t| t.map(|i| i + offset)));
    with_ball.normals = None;
    write_mesh(&raw.join("face_ball.obj"), &with_ball).unwrap();
    write_mesh(&raw.join("901_neutral.obj"), &mesh).unwrap();
    Landmarks(five.to_vec())
        .write(&raw.join("901_neutral.landmarks.txt"))
        .unwrap();
    let raw_s = raw.to_string_lossy().into_owned();
    let out = p("fit_raw");
    let mut args = vec![
        "fit",
        "--input",
        &raw_s,
        "--out",
        &out,
        "--ignore-landmarks",
    ];
    args.extend(QUICK);
    let o = imface(&args);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    let summary = json(&tmp.path().join("fit_raw/summary.json"));
    let scans = summary["scans"].as_array().unwrap();
    let pair = scans.iter().find(|s| s["name"] == "pair/faces").unwrap();
    let why = pair["error"].as_str().unwrap();
    assert!(why.contains("two faces"), "{why}");
    // The face beside the ball is found where its landmarks are.
    let found = read_five(&tmp.path().join("fit_raw/face/ball/landmarks.txt"));
    assert!(mean_mm(&found, &five, 1.0) < 4.0);
    // The face with landmarks was searched all the same, and found where they say.
    let located = json(&tmp.path().join("fit_raw/901/neutral/located.json"));
    assert_eq!(located["search"]["unit"]["name"], "mm");
    let found = read_five(&tmp.path().join("fit_raw/901/neutral/landmarks.txt"));
    assert!(mean_mm(&found, &five, 1.0) < 4.0);

    // A point cloud, in cm, turned, without a sidecar.
    let pose = Similarity {
        rotation: DQuat::from_euler(EulerRot::XYZ, 1.7, 2.2, -0.6),
        translation: DVec3::new(3.0, 20.0, -5.0),
        scale: 0.1,
    };
    let clouds = tmp.path().join("clouds");
    std::fs::create_dir_all(&clouds).unwrap();
    let samples = imface_geometry::sampling::sample_with_normals(&mesh, 30_000, 3).unwrap();
    let cloud: String = samples
        .points
        .iter()
        .zip(&samples.normals)
        .map(|(p, n)| {
            let (q, m) = (pose.apply(*p), pose.rotation * *n);
            format!("{} {} {} {} {} {}\n", q.x, q.y, q.z, m.x, m.y, m.z)
        })
        .collect();
    std::fs::write(clouds.join("face.xyz"), cloud).unwrap();
    let clouds_s = clouds.to_string_lossy().into_owned();
    let out = p("fit_cloud");
    let mut args = vec!["fit", "--input", &clouds_s, "--out", &out];
    args.extend(QUICK);
    let o = imface(&args);
    assert!(o.status.success(), "{}", text(&o));
    let found = read_five(&tmp.path().join("fit_cloud/face/landmarks.txt"));
    let truth: Vec<DVec3> = five.iter().map(|p| pose.apply(*p)).collect();
    let mm = mean_mm(&found, &truth, 0.1);
    assert!(
        mm < 4.0,
        "the cloud's landmarks {mm:.2} mm from the true ones"
    );
    // A rerun reads what the search found instead of searching again.
    let record = tmp.path().join("fit_cloud/face/located.json");
    let before = (
        std::fs::read_to_string(&record).unwrap(),
        std::fs::metadata(&record).unwrap().modified().unwrap(),
    );
    // The same settings, without --force.
    let mut args = vec!["fit", "--input", &clouds_s, "--out", &out];
    args.extend(&QUICK[..QUICK.len() - 1]);
    let o = imface(&args);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("1 already done"), "{}", text(&o));
    let after = (
        std::fs::read_to_string(&record).unwrap(),
        std::fs::metadata(&record).unwrap().modified().unwrap(),
    );
    assert_eq!(before, after);
    // Its observed part is told in the frame it was found in.
    let support =
        imface_data::io::npy::read_npy(&tmp.path().join("fit_cloud/face/support.npy")).unwrap();
    let observed = (0..support.rows)
        .filter(|&r| support.row(r)[1] == 1.0)
        .count();
    assert!(
        observed * 2 > support.rows,
        "{observed} of {} observed",
        support.rows
    );
}
