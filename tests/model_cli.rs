//! `imface check-grad` through the real binary: both input-gradient modes are checked.

mod common;

use common::{imface, text};

#[test]
fn check_grad_checks_both_modes_and_passes() {
    let o = imface(&["check-grad", "--preset", "tiny", "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let reports: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let modes: Vec<&str> = reports
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["input_gradients"].as_str().unwrap())
        .collect();
    assert_eq!(modes, ["reverse", "forward"]);
    for r in reports.as_array().unwrap() {
        let report = &r["report"];
        assert_eq!(report["passed"], true, "{report}");
        assert!(report["input_gradient_error"].as_f64().unwrap() < 1e-5);
    }
    let o = imface(&["check-grad", "--preset", "tiny", "--mode", "sideways"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("sideways"), "{}", text(&o));
}
