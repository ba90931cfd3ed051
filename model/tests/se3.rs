//! The SE(3) exponential map against an independent reference: the axis-angle Rodrigues
//! formula R = cos(theta) I + sin(theta) [k]x + (1 - cos theta) k k^T, and t = V v with
//! V = integral_0^1 R(s w) ds by Simpson's rule (the closed form in the model is neither).

#![allow(clippy::needless_range_loop)] // 3x3 matrices read best with explicit indices

mod common;

use common::f64_device;
use imface_model::se3::exp_map;

type Mat = [[f64; 3]; 3];

fn rodrigues(w: [f64; 3]) -> Mat {
    let theta = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    if theta == 0.0 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let k = w.map(|x| x / theta);
    let (s, c) = theta.sin_cos();
    let skew = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let eye = if i == j { 1.0 } else { 0.0 };
            r[i][j] = c * eye + s * skew[i][j] + (1.0 - c) * k[i] * k[j];
        }
    }
    r
}

/// V v with V = int_0^1 R(s w) ds (Simpson, 2000 intervals).
fn reference_translation(w: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    let n = 2000;
    let mut t = [0.0; 3];
    for i in 0..=n {
        let s = i as f64 / n as f64;
        let weight = if i == 0 || i == n {
            1.0
        } else if i % 2 == 1 {
            4.0
        } else {
            2.0
        };
        let r = rodrigues(w.map(|x| x * s));
        for a in 0..3 {
            t[a] += weight * (r[a][0] * v[0] + r[a][1] * v[1] + r[a][2] * v[2]);
        }
    }
    t.map(|x| x / (3.0 * n as f64))
}

fn assert_close(name: &str, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol,
        "{name}: got {got}, want {want} (tol {tol})"
    );
}

fn check(w: [f64; 3], v: [f64; 3], tol: f64) {
    let device = f64_device();
    let (r, t) = exp_map([w[0], w[1], w[2], v[0], v[1], v[2]], &device);
    let r_ref = rodrigues(w);
    let t_ref = reference_translation(w, v);
    for i in 0..3 {
        for j in 0..3 {
            assert_close(
                &format!("R[{i}][{j}] for w = {w:?}"),
                r[i][j],
                r_ref[i][j],
                tol,
            );
        }
        assert_close(&format!("t[{i}] for w = {w:?}"), t[i], t_ref[i], tol);
    }
}

#[test]
fn matches_rodrigues_over_the_range() {
    let v = [0.3, -0.2, 0.5];
    for w in [
        [0.3, -0.4, 0.2], // theta^2 < 1: the series branch
        [0.7, 0.7, 0.0],  // theta^2 = 0.98
        [0.6, 0.8, 0.1],  // just above 1: the closed form
        [1.0, -2.0, 0.5], // large rotation
        [0.0, 0.0, 3.1],  // near pi
    ] {
        check(w, v, 1e-10);
    }
}

#[test]
fn identity_at_theta_zero() {
    let device = f64_device();
    let v = [0.3, -0.2, 0.5];
    let (r, t) = exp_map([0.0, 0.0, 0.0, v[0], v[1], v[2]], &device);
    for i in 0..3 {
        for j in 0..3 {
            assert_eq!(r[i][j], if i == j { 1.0 } else { 0.0 }, "R = I exactly");
        }
        assert_eq!(t[i], v[i], "t = v exactly");
    }
}

#[test]
fn tiny_angles_are_accurate() {
    // 1 - cos and theta - sin cancel catastrophically in closed form here.
    check([1e-9, -2e-9, 3e-9], [1.0, 2.0, 3.0], 1e-12);
    check([1e-4, 0.0, 0.0], [1.0, 2.0, 3.0], 1e-12);
}

#[test]
fn continuous_across_the_branch_switch() {
    // theta^2 = 1 -/+ 1e-9 along the same axis.
    let k = [0.6, 0.0, 0.8];
    let device = f64_device();
    let side = |scale: f64| exp_map([k[0] * scale, 0.0, k[2] * scale, 0.1, 0.2, 0.3], &device);
    let (ra, ta) = side((1.0f64 - 1e-9).sqrt());
    let (rb, tb) = side((1.0f64 + 1e-9).sqrt());
    for i in 0..3 {
        for j in 0..3 {
            assert_close("R", ra[i][j], rb[i][j], 1e-8);
        }
        assert_close("t", ta[i], tb[i], 1e-8);
    }
}
