//! The kinds of input a fit takes beyond a preprocessed run: a point cloud in the model's
//! frame, and preprocessed scans copied (or linked) out of their run.

use crate::common::{json, text};
use crate::{fit, fit_as_given, fixture, model, path};
use imface_data::io::npy::read_npy;
use imface_infer::codes::FaceCodes;
use imface_infer::trained::TrainedModel;

#[test]
fn a_point_cloud_in_the_model_frame_is_fitted() {
    // The surface samples of a preprocessed scan, without normals.
    let arr = read_npy(&fixture().join("samples/002/smile/surface.npy")).unwrap();
    let text_cloud: String = (0..arr.rows)
        .step_by(50)
        .map(|r| {
            let p = arr.row(r);
            format!("{} {} {}\n", p[0], p[1], p[2])
        })
        .collect();
    let cloud = fixture().join("clouds");
    std::fs::create_dir_all(&cloud).unwrap();
    std::fs::write(cloud.join("face.xyz"), text_cloud).unwrap();
    // As `imface fit` runs by default: the codes and the generated weights together; the
    // cloud taken as given in the model's frame (without, its face would be searched for).
    let o = fit_as_given(
        cloud.to_str().unwrap(),
        &path("fit_points"),
        "60",
        &["--set", "locate.points_in_model_frame=true"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let s = json(&fixture().join("fit_points/summary.json"));
    let scan = &s["scans"][0];
    assert_eq!(scan["name"], "face");
    assert_eq!(scan["terms"]["normal"], 0.0, "no normals, no normal term");
    assert!(scan["loss"].as_f64().unwrap() < scan["initial_loss"].as_f64().unwrap());
    let network = fixture().join("fit_points/face/model");
    let refined = TrainedModel::load(&network, &model().device).unwrap();
    FaceCodes::read(&fixture().join("fit_points/face/codes.json"), &refined).unwrap();
}

#[test]
fn some_preprocessed_scans_copied_out_of_their_run_are_fitted() {
    // Two scans of the fixture's preprocessed run, without its summary.json: one copied, one
    // a symlink to its directory.
    let dir = tempfile::tempdir().unwrap();
    let samples = fixture().join("samples");
    let copy = dir.path().join("some/002/smile");
    std::fs::create_dir_all(&copy).unwrap();
    for f in std::fs::read_dir(samples.join("002/smile")).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, copy.join(f.file_name().unwrap())).unwrap();
    }
    std::fs::create_dir_all(dir.path().join("some/001")).unwrap();
    std::os::unix::fs::symlink(
        samples.join("001/neutral"),
        dir.path().join("some/001/neutral"),
    )
    .unwrap();
    let some = dir.path().join("some");
    let out = dir.path().join("fit");
    let o = fit(some.to_str().unwrap(), out.to_str().unwrap(), "2");
    assert!(o.status.success(), "{}", text(&o));
    let s = json(&out.join("summary.json"));
    assert_eq!(s["scans_ok"], 2, "{s}");
    let names: Vec<&str> = s["scans"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["001/neutral", "002/smile"]);
    assert!(out.join("001/neutral/codes.json").is_file());
}
