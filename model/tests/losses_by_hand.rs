//! Every loss term of `losses.rs` against values worked out by hand.
//!
//! The finite-difference checks, the fit-vs-training comparison and "the loss goes down" all
//! pass with a sign error, a missing mean or an L1/L2 swap in a loss formula. Here each term is
//! evaluated on a few points whose values are known in closed form (a sphere's and a plane's
//! SDF and gradients, gradients of chosen norms, codes with a known mean of squares, weights
//! that drop points and change a mean's denominator), and compared with the hand-computed value
//! within 1e-12 relative (f64 on flex).
//!
//! Each check is a function of the loss it checks (`check_sdf(f)`, ...), so that the same
//! assertions run on the real function (`*_by_hand`: must pass) and on deliberately broken
//! variants written below (`mutants_are_rejected`: a wrong sign, reduction or norm each must
//! fail): the evidence that every check can fail on the wrong behaviour.
//!
//! The norms in the normal and eikonal terms are stabilised, |v| = sqrt(|v|^2 + 1e-12), which
//! moves a norm of 0.5 by 2e-12 relative: those two checks compute their expected values from
//! the hand-derived dot products and squared norms with that same stabiliser.
use burn::tensor::{Device, Tensor, TensorData};
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::losses::{
    self, Batch, LossWeights, ScanTerms, TERM_COUNT, TargetWeights, Term, loss_terms, scan_terms,
};
use imface_model::{config::ModelConfig, imface::ImFace};

/// The relative tolerance of every comparison (absolute below 1e-3: 1e-15).
const TOL: f64 = 1e-12;
/// `losses.rs`'s stabiliser of norms.
const NORM_EPS: f64 = 1e-12;

fn dev() -> Device {
    device(BackendKind::Flex, Precision::F64).expect("flex computes in f64")
}

fn t2(v: &[f64], shape: [usize; 2]) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), shape), &dev())
}

fn t3(v: &[f64], shape: [usize; 3]) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v.to_vec(), shape), &dev())
}

/// `[B, N, 3]` from B * N 3-vectors.
fn vectors(v: &[[f64; 3]], b: usize) -> Tensor<3> {
    let flat: Vec<f64> = v.iter().flatten().copied().collect();
    t3(&flat, [b, v.len() / b, 3])
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.try_into_vec_as::<f64>().expect("float data")
}

fn close(got: f64, want: f64) -> bool {
    (got - want).abs() <= TOL * want.abs().max(1e-3)
}

/// `got` is `[B, 1]` and holds `want`.
fn per_scan(what: &str, got: Tensor<2>, want: &[f64]) -> Result<(), String> {
    let dims = got.dims();
    if dims != [want.len(), 1] {
        return Err(format!(
            "{what}: shape {dims:?}, expected [{}, 1]",
            want.len()
        ));
    }
    let got = host(got);
    if got.iter().zip(want).all(|(g, w)| close(*g, *w)) {
        Ok(())
    } else {
        Err(format!("{what}: {got:?}, expected {want:?}"))
    }
}

fn values(what: &str, got: &[f64], want: &[f64]) -> Result<(), String> {
    if got.len() == want.len() && got.iter().zip(want).all(|(g, w)| close(*g, *w)) {
        Ok(())
    } else {
        Err(format!("{what}: {got:?}, expected {want:?}"))
    }
}

/// sqrt(|v|^2 + eps), from a hand-computed |v|^2.
fn stabilised(square: f64) -> f64 {
    (square + NORM_EPS).sqrt()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// The sphere of radius 1: f(p) = |p| - 1, grad f = p / |p|.
fn sphere(p: [f64; 3]) -> f64 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0
}

/// The plane z = 0.5: f(p) = z - 0.5, grad f = (0, 0, 1).
fn plane(p: [f64; 3]) -> f64 {
    p[2] - 0.5
}

// ---------------------------------------------------------------------------------------------
// The checks, each a function of the loss under test.

type PointLoss<'a> = &'a dyn Fn(Tensor<2>, Tensor<2>, Option<&Tensor<2>>) -> Tensor<2>;

/// |f(p) - s_gt|, the mean over each scan's points, or the weighted mean sum(v w) / max(sum w, 1).
fn check_sdf(f: PointLoss) -> Result<(), String> {
    // Scan 0, the unit sphere at (2,0,0), (0,0.5,0), (0,0,1), (0,-3,0): f = 1, -0.5, 0, 2;
    //   targets 0, 0, 0.25, 2.5: |f - s| = 1, 0.5, 0.25, 0.5, mean 2.25 / 4 = 0.5625.
    // Scan 1, the plane z = 0.5 at z = 0.5, 1.5, -0.5, 0.25: f = 0, 1, -1, -0.25;
    //   targets 0, 0.5, -1.5, 0: |f - s| = 0, 0.5, 0.5, 0.25, mean 1.25 / 4 = 0.3125.
    // Scan 2, the sphere at (0,0,0.5), (0,0,1.5), (3,0,0), (0,0,-1): f = -0.5, 0.5, 2, 0;
    //   targets 0: |f - s| = 0.5, 0.5, 2, 0, mean 3 / 4 = 0.75.
    let points = [
        [2.0, 0.0, 0.0],
        [0.0, 0.5, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, -3.0, 0.0],
        [0.0, 0.0, 0.5],
        [0.0, 0.0, 1.5],
        [0.0, 0.0, -0.5],
        [0.0, 0.0, 0.25],
        [0.0, 0.0, 0.5],
        [0.0, 0.0, 1.5],
        [3.0, 0.0, 0.0],
        [0.0, 0.0, -1.0],
    ];
    let pred: Vec<f64> = points
        .iter()
        .enumerate()
        .map(|(i, p)| if i / 4 == 1 { plane(*p) } else { sphere(*p) })
        .collect();
    let target = [
        0.0, 0.0, 0.25, 2.5, //
        0.0, 0.5, -1.5, 0.0, //
        0.0, 0.0, 0.0, 0.0,
    ];
    let (pred, target) = (t2(&pred, [3, 4]), t2(&target, [3, 4]));
    per_scan(
        "sdf unweighted",
        f(pred.clone(), target.clone(), None),
        &[0.5625, 0.3125, 0.75],
    )?;
    // Weights: scan 0 keeps points 0 and 2: (1 + 0.25) / 2 = 0.625 (not / 4);
    // scan 1 keeps point 1 only: 0.5 / 1 = 0.5; scan 2 keeps none: 0 / max(0, 1) = 0.
    let w = t2(
        &[
            1.0, 0.0, 1.0, 0.0, //
            0.0, 1.0, 0.0, 0.0, //
            0.0, 0.0, 0.0, 0.0,
        ],
        [3, 4],
    );
    per_scan(
        "sdf weighted",
        f(pred, target, Some(&w)),
        &[0.625, 0.5, 0.0],
    )
}

type NormalLoss<'a> = &'a dyn Fn(Tensor<3>, Tensor<3>, Option<&Tensor<2>>) -> Tensor<2>;

/// 1 - cos(grad f, n_gt), per scan mean or weighted mean.
fn check_normal(f: NormalLoss) -> Result<(), String> {
    // Scan 0: the unit sphere's gradients at (1,0,0), (0,1,0), (0,0,1), (0.6,0.8,0) scaled by
    // 2, 0.5, 2, 5 (cos must not depend on the gradient's norm), against normals:
    //   (2,0,0)   . (1,0,0)     = 2,    |g|^2 = 4,    cos 1     -> 0
    //   (0,0.5,0) . (0,-1,0)    = -0.5, |g|^2 = 0.25, cos -1    -> 2
    //   (0,0,2)   . (0,1,0)     = 0,    |g|^2 = 4,    cos 0     -> 1
    //   (3,4,0)   . (0,0.6,0.8) = 2.4,  |g|^2 = 25,   cos 0.48  -> 0.52
    //   mean 3.52 / 4 = 0.88; weights 1,1,0,0: (0 + 2) / 2 = 1.
    // Scan 1: the plane's gradient (0,0,1) scaled by 1, 0.5, 2 and 0 (a flat point: the
    // stabilised norm keeps cos = 0 / 1e-6 = 0, no NaN):
    //   (0,0,1)   . (0,0,1)  = 1,   |g|^2 = 1,    cos 1  -> 0
    //   (0,0,0.5) . (0,0,1)  = 0.5, |g|^2 = 0.25, cos 1  -> 0
    //   (0,0,2)   . (0,0,-1) = -2,  |g|^2 = 4,    cos -1 -> 2
    //   (0,0,0)   . (0,0,1)  = 0,   |g|^2 = 0,    cos 0  -> 1
    //   mean 3 / 4 = 0.75; weights 0,0,1,1: (2 + 1) / 2 = 1.5.
    // Every normal has |n|^2 = 1.
    let grads = [
        [2.0, 0.0, 0.0],
        [0.0, 0.5, 0.0],
        [0.0, 0.0, 2.0],
        [3.0, 4.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, 0.5],
        [0.0, 0.0, 2.0],
        [0.0, 0.0, 0.0],
    ];
    let normals = [
        [1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.6, 0.8],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
        [0.0, 0.0, 1.0],
    ];
    // (dot, |g|^2) from the table above; 1 - dot / (|g| |n|) with the stabilised norms.
    let by_hand = [
        (2.0, 4.0),
        (-0.5, 0.25),
        (0.0, 4.0),
        (2.4, 25.0),
        (1.0, 1.0),
        (0.5, 0.25),
        (-2.0, 4.0),
        (0.0, 0.0),
    ];
    let v: Vec<f64> = by_hand
        .iter()
        .map(|(dot, g2)| 1.0 - dot / (stabilised(*g2) * stabilised(1.0)))
        .collect();
    let (g, n) = (vectors(&grads, 2), vectors(&normals, 2));
    per_scan(
        "normal unweighted",
        f(g.clone(), n.clone(), None),
        &[mean(&v[..4]), mean(&v[4..])],
    )?;
    let w = t2(&[1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0], [2, 4]);
    per_scan(
        "normal weighted",
        f(g, n, Some(&w)),
        &[(v[0] + v[1]) / 2.0, (v[6] + v[7]) / 2.0],
    )
}

type GradientLoss<'a> = &'a dyn Fn(Tensor<3>) -> Tensor<2>;

/// | |grad| - 1 |, per scan mean.
fn check_eikonal(f: GradientLoss) -> Result<(), String> {
    // Scan 0: norms 1, 0.5, 2, 3 ((2,2,1): 4 + 4 + 1 = 9): | |g| - 1 | = 0, 0.5, 1, 2, mean
    //   3.5 / 4 = 0.875.
    // Scan 1: the plane's and sphere's unit gradients and a zero one (a flat point, whose
    //   stabilised norm is sqrt(1e-12) = 1e-6): 0, 0, 0, 1 - 1e-6, mean 0.25 - 2.5e-7.
    let grads = [
        [1.0, 0.0, 0.0],
        [0.0, 0.5, 0.0],
        [0.0, 0.0, -2.0],
        [2.0, 2.0, 1.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0],
    ];
    let squares = [1.0, 0.25, 4.0, 9.0, 1.0, 1.0, 1.0, 0.0];
    let v: Vec<f64> = squares
        .iter()
        .map(|s| (stabilised(*s) - 1.0).abs())
        .collect();
    per_scan(
        "eikonal",
        f(vectors(&grads, 2)),
        &[mean(&v[..4]), mean(&v[4..])],
    )
}

type CodeLoss<'a> = &'a dyn Fn(Tensor<2>, Tensor<2>) -> Tensor<2>;

/// mean(z_exp^2) + mean(z_id^2) per scan.
fn check_embedding(f: CodeLoss) -> Result<(), String> {
    // Scan 0: z_exp = (1, -1, 2, 0): squares 1, 1, 4, 0, mean 1.5; z_id = (0.5, 0.5, -0.5, 0.5):
    //   mean 0.25; 1.75.
    // Scan 1: z_exp = (3, 0, 0, 0): 9 / 4 = 2.25; z_id = (0, 0, 0, -2): 4 / 4 = 1; 3.25.
    let z_exp = t2(&[1.0, -1.0, 2.0, 0.0, 3.0, 0.0, 0.0, 0.0], [2, 4]);
    let z_id = t2(&[0.5, 0.5, -0.5, 0.5, 0.0, 0.0, 0.0, -2.0], [2, 4]);
    per_scan("embedding", f(z_exp, z_id), &[1.75, 3.25])
}

/// Landmark bases `[2, 5, 3]`, dyadic (so that `base + d - base` is exactly `d`).
fn base(shift: f64) -> Vec<f64> {
    (0..30)
        .map(|i| 0.125 * (i % 7) as f64 - 0.25 + shift)
        .collect()
}

/// Offsets whose mean |.| is 0.2 (scan 0: |1| + |-0.5| + |0.5| + |-0.75| + |0.25| = 3 over 15
/// coordinates) and 0.5 (scan 1: every coordinate -0.5).
fn offsets_a() -> Vec<f64> {
    let mut d = vec![0.0; 30];
    for (i, x) in [(0, 1.0), (1, -0.5), (4, 0.5), (6, -0.75), (11, 0.25)] {
        d[i] = x;
    }
    for x in &mut d[15..] {
        *x = -0.5;
    }
    d
}

/// Offsets whose mean |.| is 0.25 (scan 0: every coordinate 0.25) and 0.1 (scan 1: one
/// coordinate -1.5, 1.5 / 15).
fn offsets_b() -> Vec<f64> {
    let mut d = vec![0.25; 15];
    d.extend([0.0; 15]);
    d[20] = -1.5;
    d
}

fn plus(a: &[f64], b: &[f64]) -> Tensor<3> {
    let v: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + y).collect();
    t3(&v, [2, 5, 3])
}

fn landmarks(v: &[f64]) -> Tensor<3> {
    t3(v, [2, 5, 3])
}

type LandmarkLoss<'a> = &'a dyn Fn(Tensor<3>, Tensor<3>) -> Tensor<2>;

/// Mean |pred - target| over a scan's 5 x 3 coordinates.
fn check_landmark_l1(f: LandmarkLoss) -> Result<(), String> {
    let (target, d) = (base(0.0), offsets_a());
    per_scan(
        "landmark L1",
        f(plus(&target, &d), landmarks(&target)),
        &[0.2, 0.5],
    )
}

type GenerationLoss<'a> =
    &'a dyn Fn(Tensor<3>, Tensor<3>, Option<Tensor<3>>, Option<Tensor<3>>) -> Tensor<2>;

/// L1(eta, scan) + L1(eta', neutral), the second only where both are given.
fn check_landmark_generation(f: GenerationLoss) -> Result<(), String> {
    // eta = scan + offsets_a: L1 0.2, 0.5. eta' = neutral + offsets_b: L1 0.25, 0.1. The neutral
    // landmarks are the scan's shifted by 0.5, so comparing eta' with the scan's landmarks
    // instead would give other values.
    let (scan, neutral) = (base(0.0), base(0.5));
    let eta = plus(&scan, &offsets_a());
    let eta_neutral = plus(&neutral, &offsets_b());
    per_scan(
        "landmark generation with the neutral part",
        f(
            eta.clone(),
            landmarks(&scan),
            Some(eta_neutral.clone()),
            Some(landmarks(&neutral)),
        ),
        &[0.2 + 0.25, 0.5 + 0.1],
    )?;
    per_scan(
        "landmark generation without neutral landmarks",
        f(eta.clone(), landmarks(&scan), Some(eta_neutral), None),
        &[0.2, 0.5],
    )?;
    per_scan(
        "landmark generation without eta'",
        f(
            eta.clone(),
            landmarks(&scan),
            None,
            Some(landmarks(&neutral)),
        ),
        &[0.2, 0.5],
    )?;
    per_scan(
        "landmark generation without either",
        f(eta, landmarks(&scan), None, None),
        &[0.2, 0.5],
    )
}

type ConsistencyLoss<'a> = &'a dyn Fn(Tensor<3>, Tensor<3>, Tensor<3>, Tensor<3>) -> Tensor<2>;

/// L1(E(l), neutral) + L1(I(E(l)), template landmarks).
fn check_landmark_consistency(f: ConsistencyLoss) -> Result<(), String> {
    // E(l) = neutral + offsets_a: 0.2, 0.5; I(E(l)) = template + offsets_b: 0.25, 0.1; sums
    // 0.45, 0.6. The template landmarks are the neutral ones shifted by 1, so crossing the pairs
    // gives other values.
    let (neutral, template) = (base(0.0), base(1.0));
    per_scan(
        "landmark consistency",
        f(
            plus(&neutral, &offsets_a()),
            landmarks(&neutral),
            plus(&template, &offsets_b()),
            landmarks(&template),
        ),
        &[0.45, 0.6],
    )
}

/// Mean |delta| per scan.
fn check_residual(f: &dyn Fn(Tensor<2>) -> Tensor<2>) -> Result<(), String> {
    // Scan 0: 0.5, -0.5, -1, 0: mean |.| 2 / 4 = 0.5. Scan 1: -2, -2, 1, 0.25: 5.25 / 4 = 1.3125.
    let delta = t2(&[0.5, -0.5, -1.0, 0.0, -2.0, -2.0, 1.0, 0.25], [2, 4]);
    per_scan("residual", f(delta), &[0.5, 1.3125])
}

type DeformationPerScan<'a> = &'a dyn Fn(Tensor<3>, Tensor<3>, &[bool]) -> Tensor<2>;
type Deformation<'a> = &'a dyn Fn(Tensor<3>, Tensor<3>, &[bool]) -> Tensor<1>;

/// Per scan mean over points of |p' - p|^2 (0 where not neutral); the batch's value is their
/// sum over the number of neutral scans.
fn check_neutral_deformation(
    per_scan_fn: DeformationPerScan,
    total_fn: Deformation,
) -> Result<(), String> {
    // Scan 0 (neutral): displacements (1,0,0) and (0,2,2): |d|^2 = 1 and 8, mean 4.5.
    // Scan 1 (not neutral): (0.5,0.5,0.5) and (1,0,0): 0 whatever they are.
    // Scan 2 (neutral): (0.5,0,0) and 0: 0.25 and 0, mean 0.125.
    // The batch: (4.5 + 0 + 0.125) / 2 neutral scans = 2.3125 (not / 3).
    let points = [
        [0.25, 0.5, -0.75],
        [-0.5, 0.125, 0.25],
        [0.0, 0.25, 0.5],
        [0.75, -0.25, 0.0],
        [0.5, 0.5, 0.5],
        [-0.25, 0.0, 0.125],
    ];
    let d = [
        [1.0, 0.0, 0.0],
        [0.0, 2.0, 2.0],
        [0.5, 0.5, 0.5],
        [1.0, 0.0, 0.0],
        [0.5, 0.0, 0.0],
        [0.0, 0.0, 0.0],
    ];
    let canonical: Vec<[f64; 3]> = points
        .iter()
        .zip(&d)
        .map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]])
        .collect();
    let (c, p) = (vectors(&canonical, 3), vectors(&points, 3));
    let neutral = [true, false, true];
    per_scan(
        "neutral deformation per scan",
        per_scan_fn(c.clone(), p.clone(), &neutral),
        &[4.5, 0.0, 0.125],
    )?;
    values(
        "neutral deformation",
        &host(total_fn(c.clone(), p.clone(), &neutral)),
        &[2.3125],
    )?;
    // No neutral scan: every scan 0, and the batch 0 (0 / max(0, 1), no NaN).
    let none = [false; 3];
    per_scan(
        "neutral deformation per scan, no neutral scan",
        per_scan_fn(c.clone(), p.clone(), &none),
        &[0.0; 3],
    )?;
    values(
        "neutral deformation, no neutral scan",
        &host(total_fn(c, p, &none)),
        &[0.0],
    )
}

// ---------------------------------------------------------------------------------------------
// The reductions over terms and scans.

/// Distinct lambdas: sdf 1, normal 2, eikonal 3 (both eikonal terms), embedding 4, landmark
/// generation 5, consistency 6, residual 7, neutral deformation 8.
fn distinct_weights() -> LossWeights {
    let mut w = LossWeights::zero();
    for (key, lambda) in [
        ("sdf", 1.0),
        ("normal", 2.0),
        ("eikonal", 3.0),
        ("embedding", 4.0),
        ("landmark_generation", 5.0),
        ("landmark_consistency", 6.0),
        ("residual", 7.0),
        ("neutral_deformation", 8.0),
    ] {
        assert!(w.set(key, lambda), "{key} is a weight key");
    }
    w
}

/// Each term's lambda in [`distinct_weights`], in the order of [`Term::ALL`].
const LAMBDAS: [f64; TERM_COUNT] = [1.0, 2.0, 3.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];

fn check_term_weight(f: &dyn Fn(Term, &LossWeights) -> f64) -> Result<(), String> {
    let w = distinct_weights();
    let got: Vec<f64> = Term::ALL.iter().map(|t| f(*t, &w)).collect();
    values("Term::weight", &got, &LAMBDAS)
}

/// A tiny network (jittered, so that no term is trivially zero), codes for both its code inputs
/// and a batch of 2 scans of 3 points (the first neutral), with neutral landmarks or without.
fn tiny_net_and_batch(neutral_landmarks: bool) -> (ImFace, Tensor<2>, Batch) {
    let dev = dev();
    let cfg = ModelConfig::tiny();
    let net = imface_model::init::jitter(ImFace::new(&cfg, &dev), 0.3, 0.05);
    let (b, n) = (2, 3);
    let seq = |len: usize, f: &dyn Fn(usize) -> f64| -> Vec<f64> { (0..len).map(f).collect() };
    let batch = Batch {
        points: t3(
            &seq(b * n * 3, &|i| (i as f64 * 0.71).sin() * 0.6),
            [b, n, 3],
        ),
        sdf: t2(&seq(b * n, &|i| (i as f64 * 0.3).cos() * 0.1), [b, n]),
        normals: t3(&seq(b * n * 3, &|i| (i as f64 * 1.3).cos()), [b, n, 3]),
        landmarks: t3(&seq(b * 15, &|i| (i as f64 * 0.9).sin() * 0.4), [b, 5, 3]),
        neutral_landmarks: neutral_landmarks
            .then(|| t3(&seq(b * 15, &|i| (i as f64 * 0.8).sin() * 0.4), [b, 5, 3])),
        neutral: vec![true, false],
    };
    let z = t2(
        &seq(b * cfg.embeddings.dim, &|i| (i as f64 * 0.7).cos() * 0.3),
        [b, cfg.embeddings.dim],
    );
    (net, z, batch)
}

/// `ScanTerms` of 2 scans (the first neutral) with hand-set values: term t (its index in
/// [`Term::ALL`]) is 2^t in scan 0 and 2^t / 2 in scan 1, except the neutral deformation, 0 in
/// the scan that is not neutral. Built through `scan_terms` (the type has no other constructor)
/// without neutral landmarks, so the landmark consistency is absent unless `consistency`.
fn hand_scan_terms(consistency: bool) -> ScanTerms {
    let (net, z, batch) = tiny_net_and_batch(false);
    let mut terms = scan_terms(&net, z.clone(), z, &batch, None);
    assert!(
        terms.get(Term::LandmarkConsistency).is_none(),
        "no consistency term without neutral landmarks"
    );
    for t in Term::ALL {
        if t == Term::LandmarkConsistency && !consistency {
            continue;
        }
        let v = 2f64.powi(t.index() as i32);
        let second = if t == Term::NeutralDeformation {
            0.0
        } else {
            v / 2.0
        };
        terms.set(t, t2(&[v, second], [2, 1]));
    }
    terms
}

const NEUTRAL: [bool; 2] = [true, false];

/// sum_t lambda_t L_t per scan.
fn check_weighted(f: &dyn Fn(&ScanTerms, &LossWeights) -> Tensor<2>) -> Result<(), String> {
    let w = distinct_weights();
    // Scan 0: sum_t lambda_t 2^t = 1*1 + 2*2 + 3*4 + 3*8 + 4*16 + 5*32 + 6*64 + 7*128 + 8*256
    //   = 1 + 4 + 12 + 24 + 64 + 160 + 384 + 896 + 2048 = 3593.
    // Scan 1: half of the first eight, (3593 - 2048) / 2 = 772.5, and no neutral deformation.
    per_scan(
        "ScanTerms::weighted",
        f(&hand_scan_terms(true), &w),
        &[3593.0, 772.5],
    )?;
    // Without the consistency term (6 * 64 = 384 in scan 0, 192 in scan 1): 3209, 580.5.
    per_scan(
        "ScanTerms::weighted without the consistency term",
        f(&hand_scan_terms(false), &w),
        &[3209.0, 580.5],
    )
}

/// Each term's mean over the scans, the neutral deformation's over the neutral scans, 0 for an
/// absent term.
fn check_reduce(f: &dyn Fn(&ScanTerms, &[bool]) -> Vec<f64>) -> Result<(), String> {
    // (2^t + 2^t / 2) / 2 = 0.75 * 2^t; the neutral deformation (256 + 0) / 1 neutral scan = 256.
    let mut want: Vec<f64> = (0..TERM_COUNT)
        .map(|t| 0.75 * 2f64.powi(t as i32))
        .collect();
    want[Term::NeutralDeformation.index()] = 256.0;
    values(
        "ScanTerms::reduce",
        &f(&hand_scan_terms(true), &NEUTRAL),
        &want,
    )?;
    want[Term::LandmarkConsistency.index()] = 0.0;
    values(
        "ScanTerms::reduce without the consistency term",
        &f(&hand_scan_terms(false), &NEUTRAL),
        &want,
    )
}

/// sum_t lambda_t of the reduced terms.
fn check_total(f: &dyn Fn(&ScanTerms, &[bool], &LossWeights) -> f64) -> Result<(), String> {
    let w = distinct_weights();
    // 0.75 * (sum of the first eight lambda_t 2^t = 1545) + 8 * 256 = 1158.75 + 2048 = 3206.75.
    values(
        "LossTerms::total",
        &[f(&hand_scan_terms(true), &NEUTRAL, &w)],
        &[3206.75],
    )?;
    // Without the consistency term: 0.75 * (1545 - 384) + 2048 = 870.75 + 2048 = 2918.75.
    values(
        "LossTerms::total without the consistency term",
        &[f(&hand_scan_terms(false), &NEUTRAL, &w)],
        &[2918.75],
    )
}

fn reduced(s: &ScanTerms, neutral: &[bool]) -> Vec<f64> {
    let terms = s.reduce(neutral);
    Term::ALL
        .iter()
        .map(|t| host(terms.get(*t).clone())[0])
        .collect()
}

fn total(s: &ScanTerms, neutral: &[bool], w: &LossWeights) -> f64 {
    host(s.reduce(neutral).total(w))[0]
}

// ---------------------------------------------------------------------------------------------
// The real functions pass.

#[test]
fn sdf_by_hand() {
    check_sdf(&losses::sdf).unwrap();
}

#[test]
fn normal_by_hand() {
    check_normal(&losses::normal).unwrap();
}

#[test]
fn eikonal_by_hand() {
    check_eikonal(&losses::eikonal).unwrap();
}

#[test]
fn embedding_by_hand() {
    check_embedding(&losses::embedding).unwrap();
}

#[test]
fn landmark_l1_by_hand() {
    check_landmark_l1(&losses::landmark_l1).unwrap();
}

#[test]
fn landmark_generation_by_hand() {
    check_landmark_generation(&losses::landmark_generation).unwrap();
}

#[test]
fn landmark_consistency_by_hand() {
    check_landmark_consistency(&losses::landmark_consistency).unwrap();
}

#[test]
fn residual_by_hand() {
    check_residual(&losses::residual).unwrap();
}

#[test]
fn neutral_deformation_by_hand() {
    check_neutral_deformation(
        &losses::neutral_deformation_per_scan,
        &losses::neutral_deformation,
    )
    .unwrap();
}

#[test]
fn reductions_by_hand() {
    check_term_weight(&|t, w| t.weight(w)).unwrap();
    check_weighted(&|s, w| s.weighted(w)).unwrap();
    check_reduce(&reduced).unwrap();
    check_total(&total).unwrap();
    // The computed terms are listed in order, the absent one left out.
    let listed: Vec<Term> = hand_scan_terms(false).iter().map(|(t, _)| t).collect();
    let expected: Vec<Term> = Term::ALL
        .into_iter()
        .filter(|t| *t != Term::LandmarkConsistency)
        .collect();
    assert_eq!(listed, expected);
}

/// The real path: `scan_terms` of a tiny network is each loss function applied to one forward's
/// outputs (and the weights to the points and landmarks they weigh), and `loss_terms`' total is
/// sum_t lambda_t of its terms.
#[test]
fn scan_terms_are_the_loss_functions_of_one_forward() {
    let (net, z, batch) = tiny_net_and_batch(true);
    let [b, n, _] = batch.points.dims();
    // Fitting's weights: scan 0 knows its first two SDF targets and its last normal, scan 1 all
    // of them; only scan 1 knows its landmarks.
    let weights = TargetWeights {
        sdf: t2(&[1.0, 1.0, 0.0, 1.0, 1.0, 1.0], [b, n]),
        normal: t2(&[0.0, 0.0, 1.0, 1.0, 1.0, 1.0], [b, n]),
        landmarks: t2(&[0.0, 1.0], [b, 1]),
    };
    let cond = net.condition(z.clone(), z.clone(), &batch.neutral);
    let out = net.forward_conditioned(&cond, batch.points.clone());
    let (canonical, template) = net.warp_points(&cond, batch.landmarks.clone());
    let template_landmarks = net
        .template_landmarks
        .val()
        .unsqueeze_dim::<3>(0)
        .repeat_dim(0, b);
    let neutral_landmarks = batch.neutral_landmarks.clone().unwrap();
    let generation = losses::landmark_generation(
        out.landmarks.clone(),
        batch.landmarks.clone(),
        out.landmarks_neutral.clone(),
        Some(neutral_landmarks.clone()),
    );
    let expect = |w: Option<&TargetWeights>| -> Vec<(Term, Tensor<2>)> {
        vec![
            (
                Term::Sdf,
                losses::sdf(out.sdf.clone(), batch.sdf.clone(), w.map(|w| &w.sdf)),
            ),
            (
                Term::Normal,
                losses::normal(
                    out.grad_sdf.clone(),
                    batch.normals.clone(),
                    w.map(|w| &w.normal),
                ),
            ),
            (Term::Eikonal, losses::eikonal(out.grad_sdf.clone())),
            (
                Term::EikonalCanonical,
                losses::eikonal(out.grad_canonical.clone()),
            ),
            (Term::Embedding, losses::embedding(z.clone(), z.clone())),
            (
                Term::LandmarkGeneration,
                match w {
                    Some(w) => generation.clone() * w.landmarks.clone(),
                    None => generation.clone(),
                },
            ),
            (
                Term::LandmarkConsistency,
                losses::landmark_consistency(
                    canonical.clone(),
                    neutral_landmarks.clone(),
                    template.clone(),
                    template_landmarks.clone(),
                ),
            ),
            (Term::Residual, losses::residual(out.delta.clone())),
            (
                Term::NeutralDeformation,
                losses::neutral_deformation_per_scan(
                    out.canonical.clone(),
                    batch.points.clone(),
                    &batch.neutral,
                ),
            ),
        ]
    };
    for w in [None, Some(&weights)] {
        let terms = scan_terms(&net, z.clone(), z.clone(), &batch, w);
        for (t, want) in expect(w) {
            let got = terms.get(t).unwrap_or_else(|| panic!("{t:?} computed"));
            per_scan(t.name(), got.clone(), &host(want)).unwrap();
        }
    }
    // The weights matter: scan 0's landmark generation is zeroed, its SDF mean changes.
    let plain = scan_terms(&net, z.clone(), z.clone(), &batch, None);
    let weighed = scan_terms(&net, z.clone(), z.clone(), &batch, Some(&weights));
    let get = |s: &ScanTerms, t: Term| host(s.get(t).unwrap().clone());
    assert_eq!(get(&weighed, Term::LandmarkGeneration)[0], 0.0);
    assert!(get(&plain, Term::LandmarkGeneration)[0] > 0.0);
    assert_ne!(get(&weighed, Term::Sdf)[0], get(&plain, Term::Sdf)[0]);
    // loss_terms reduces scan_terms, and its total is sum_t lambda_t L_t.
    let w = LossWeights::default();
    let terms = loss_terms(&net, z.clone(), z.clone(), &batch);
    values(
        "loss_terms",
        &Term::ALL
            .iter()
            .map(|t| host(terms.get(*t).clone())[0])
            .collect::<Vec<_>>(),
        &reduced(&plain, &batch.neutral),
    )
    .unwrap();
    let by_parts: f64 = Term::ALL
        .iter()
        .map(|t| t.weight(&w) * host(terms.get(*t).clone())[0])
        .sum();
    values("LossTerms::total", &host(terms.total(&w)), &[by_parts]).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Mutants: each a plausible mistake in one formula; the checks above must reject every one.

/// The real weighted mean, for the mutants whose mistake is elsewhere.
fn point_mean(v: Tensor<2>, w: Option<&Tensor<2>>) -> Tensor<2> {
    match w {
        None => v.mean_dim(1),
        Some(w) => (v * w.clone()).sum_dim(1) / w.clone().sum_dim(1).clamp_min(1.0),
    }
}

fn norm3(v: Tensor<3>) -> Tensor<2> {
    v.square()
        .sum_dim(2)
        .add_scalar(NORM_EPS)
        .sqrt()
        .squeeze_dim(2)
}

fn cosine(g: Tensor<3>, n: Tensor<3>) -> Tensor<2> {
    let dot = (g.clone() * n.clone()).sum_dim(2).squeeze_dim(2);
    dot / (norm3(g) * norm3(n))
}

fn sdf_squared(p: Tensor<2>, t: Tensor<2>, w: Option<&Tensor<2>>) -> Tensor<2> {
    point_mean((p - t).square(), w)
}

fn sdf_without_mean(p: Tensor<2>, t: Tensor<2>, w: Option<&Tensor<2>>) -> Tensor<2> {
    match w {
        None => (p - t).abs().sum_dim(1),
        Some(w) => ((p - t).abs() * w.clone()).sum_dim(1),
    }
}

fn sdf_signed(p: Tensor<2>, t: Tensor<2>, w: Option<&Tensor<2>>) -> Tensor<2> {
    point_mean(p - t, w)
}

/// Weighted, but divided by all N points.
fn sdf_weights_over_n(p: Tensor<2>, t: Tensor<2>, w: Option<&Tensor<2>>) -> Tensor<2> {
    match w {
        None => (p - t).abs().mean_dim(1),
        Some(w) => ((p - t).abs() * w.clone()).mean_dim(1),
    }
}

fn sdf_ignores_weights(p: Tensor<2>, t: Tensor<2>, _: Option<&Tensor<2>>) -> Tensor<2> {
    (p - t).abs().mean_dim(1)
}

/// sum(v w) / sum(w) without the clamp: NaN for a scan with no weighted point.
fn sdf_unclamped(p: Tensor<2>, t: Tensor<2>, w: Option<&Tensor<2>>) -> Tensor<2> {
    match w {
        None => (p - t).abs().mean_dim(1),
        Some(w) => ((p - t).abs() * w.clone()).sum_dim(1) / w.clone().sum_dim(1),
    }
}

/// The batch's mean instead of one per scan (`[1, 1]`).
fn sdf_batch_mean(p: Tensor<2>, t: Tensor<2>, _: Option<&Tensor<2>>) -> Tensor<2> {
    (p - t).abs().mean().reshape([1, 1])
}

fn normal_sign_flipped(g: Tensor<3>, n: Tensor<3>, w: Option<&Tensor<2>>) -> Tensor<2> {
    point_mean(cosine(g, n).add_scalar(1.0), w)
}

/// 1 - g . n without dividing by the norms.
fn normal_unnormalised(g: Tensor<3>, n: Tensor<3>, w: Option<&Tensor<2>>) -> Tensor<2> {
    let dot = (g * n).sum_dim(2).squeeze_dim(2);
    point_mean(dot.neg().add_scalar(1.0), w)
}

/// 1 - |cos|: blind to a flipped gradient.
fn normal_abs_cos(g: Tensor<3>, n: Tensor<3>, w: Option<&Tensor<2>>) -> Tensor<2> {
    point_mean(cosine(g, n).abs().neg().add_scalar(1.0), w)
}

fn normal_ignores_weights(g: Tensor<3>, n: Tensor<3>, _: Option<&Tensor<2>>) -> Tensor<2> {
    cosine(g, n).neg().add_scalar(1.0).mean_dim(1)
}

fn eikonal_squared(g: Tensor<3>) -> Tensor<2> {
    norm3(g).sub_scalar(1.0).square().mean_dim(1)
}

fn eikonal_signed(g: Tensor<3>) -> Tensor<2> {
    norm3(g).sub_scalar(1.0).mean_dim(1)
}

/// | |g|^2 - 1 |.
fn eikonal_of_squared_norm(g: Tensor<3>) -> Tensor<2> {
    g.square()
        .sum_dim(2)
        .squeeze_dim::<2>(2)
        .sub_scalar(1.0)
        .abs()
        .mean_dim(1)
}

fn eikonal_without_mean(g: Tensor<3>) -> Tensor<2> {
    norm3(g).sub_scalar(1.0).abs().sum_dim(1)
}

fn embedding_sum_not_mean(e: Tensor<2>, i: Tensor<2>) -> Tensor<2> {
    e.square().sum_dim(1) + i.square().sum_dim(1)
}

fn embedding_l1(e: Tensor<2>, i: Tensor<2>) -> Tensor<2> {
    e.abs().mean_dim(1) + i.abs().mean_dim(1)
}

/// |z| instead of |z|^2 (over D).
fn embedding_norm_not_squared(e: Tensor<2>, i: Tensor<2>) -> Tensor<2> {
    e.square().sum_dim(1).sqrt() + i.square().sum_dim(1).sqrt()
}

fn embedding_expression_only(e: Tensor<2>, _: Tensor<2>) -> Tensor<2> {
    e.square().mean_dim(1)
}

fn flat(v: Tensor<3>) -> Tensor<2> {
    let [b, k, c] = v.dims();
    v.reshape([b, k * c])
}

fn landmark_l2(p: Tensor<3>, t: Tensor<3>) -> Tensor<2> {
    flat(p - t).square().mean_dim(1)
}

fn landmark_signed(p: Tensor<3>, t: Tensor<3>) -> Tensor<2> {
    flat(p - t).mean_dim(1)
}

/// The mean over the landmarks of their Euclidean distances.
fn landmark_euclidean(p: Tensor<3>, t: Tensor<3>) -> Tensor<2> {
    norm3(p - t).mean_dim(1)
}

/// Summed over x, y, z, a mean over the 5 landmarks only.
fn landmark_sum_over_coordinates(p: Tensor<3>, t: Tensor<3>) -> Tensor<2> {
    (p - t).abs().sum_dim(2).squeeze_dim::<2>(2).mean_dim(1)
}

fn generation_ignores_neutral(
    eta: Tensor<3>,
    scan: Tensor<3>,
    _: Option<Tensor<3>>,
    _: Option<Tensor<3>>,
) -> Tensor<2> {
    losses::landmark_l1(eta, scan)
}

/// The two L1 terms averaged instead of summed.
fn generation_halved(
    eta: Tensor<3>,
    scan: Tensor<3>,
    eta_neutral: Option<Tensor<3>>,
    neutral: Option<Tensor<3>>,
) -> Tensor<2> {
    match (eta_neutral, neutral) {
        (Some(e), Some(n)) => {
            (losses::landmark_l1(eta, scan) + losses::landmark_l1(e, n)).div_scalar(2.0)
        }
        _ => losses::landmark_l1(eta, scan),
    }
}

/// eta' compared with the scan's landmarks instead of the neutral scan's.
fn generation_neutral_against_the_scan(
    eta: Tensor<3>,
    scan: Tensor<3>,
    eta_neutral: Option<Tensor<3>>,
    neutral: Option<Tensor<3>>,
) -> Tensor<2> {
    match (eta_neutral, neutral) {
        (Some(e), Some(_)) => losses::landmark_l1(eta, scan.clone()) + losses::landmark_l1(e, scan),
        _ => losses::landmark_l1(eta, scan),
    }
}

/// Falls back to the scan's landmarks for eta' when the neutral ones are unknown.
fn generation_falls_back_to_the_scan(
    eta: Tensor<3>,
    scan: Tensor<3>,
    eta_neutral: Option<Tensor<3>>,
    neutral: Option<Tensor<3>>,
) -> Tensor<2> {
    match (eta_neutral, neutral) {
        (Some(e), n) => {
            let n = n.unwrap_or_else(|| scan.clone());
            losses::landmark_l1(eta, scan) + losses::landmark_l1(e, n)
        }
        _ => losses::landmark_l1(eta, scan),
    }
}

fn consistency_crossed(c: Tensor<3>, n: Tensor<3>, t: Tensor<3>, tl: Tensor<3>) -> Tensor<2> {
    losses::landmark_l1(c, tl) + losses::landmark_l1(t, n)
}

fn consistency_canonical_only(c: Tensor<3>, n: Tensor<3>, _: Tensor<3>, _: Tensor<3>) -> Tensor<2> {
    losses::landmark_l1(c, n)
}

fn consistency_l2(c: Tensor<3>, n: Tensor<3>, t: Tensor<3>, tl: Tensor<3>) -> Tensor<2> {
    landmark_l2(c, n) + landmark_l2(t, tl)
}

fn residual_signed(d: Tensor<2>) -> Tensor<2> {
    d.mean_dim(1)
}

fn residual_squared(d: Tensor<2>) -> Tensor<2> {
    d.square().mean_dim(1)
}

fn residual_without_mean(d: Tensor<2>) -> Tensor<2> {
    d.abs().sum_dim(1)
}

fn mask(neutral: &[bool]) -> Tensor<2> {
    let flags: Vec<f64> = neutral.iter().map(|&x| f64::from(u8::from(x))).collect();
    t2(&flags, [neutral.len(), 1])
}

/// |p' - p| instead of its square.
fn deformation_not_squared(c: Tensor<3>, p: Tensor<3>, neutral: &[bool]) -> Tensor<2> {
    norm3(c - p).mean_dim(1) * mask(neutral)
}

/// Every scan, neutral or not.
fn deformation_unmasked(c: Tensor<3>, p: Tensor<3>, _: &[bool]) -> Tensor<2> {
    (c - p).square().sum_dim(2).squeeze_dim::<2>(2).mean_dim(1)
}

/// The mean over the 3 N coordinates instead of the N points.
fn deformation_over_coordinates(c: Tensor<3>, p: Tensor<3>, neutral: &[bool]) -> Tensor<2> {
    flat(c - p).square().mean_dim(1) * mask(neutral)
}

/// The batch's mean over all scans instead of over the neutral ones.
fn deformation_over_all_scans(c: Tensor<3>, p: Tensor<3>, neutral: &[bool]) -> Tensor<1> {
    losses::neutral_deformation_per_scan(c, p, neutral).mean()
}

fn weight_canonical_eikonal_as_normal(t: Term, w: &LossWeights) -> f64 {
    match t {
        Term::EikonalCanonical => Term::Normal.weight(w),
        t => t.weight(w),
    }
}

/// The classic fold bug: the first term taken out of the iterator and then forgotten.
fn weighted_skips_first(s: &ScanTerms, w: &LossWeights) -> Tensor<2> {
    let zero = s.get(Term::Sdf).unwrap().clone().mul_scalar(0.0);
    s.iter()
        .skip(1)
        .fold(zero, |acc, (t, v)| acc + v.clone().mul_scalar(t.weight(w)))
}

fn weighted_without_lambdas(s: &ScanTerms, _: &LossWeights) -> Tensor<2> {
    let zero = s.get(Term::Sdf).unwrap().clone().mul_scalar(0.0);
    s.iter().fold(zero, |acc, (_, v)| acc + v.clone())
}

/// One eikonal term only.
fn weighted_drops_canonical_eikonal(s: &ScanTerms, w: &LossWeights) -> Tensor<2> {
    let zero = s.get(Term::Sdf).unwrap().clone().mul_scalar(0.0);
    s.iter()
        .filter(|(t, _)| *t != Term::EikonalCanonical)
        .fold(zero, |acc, (t, v)| acc + v.clone().mul_scalar(t.weight(w)))
}

/// The neutral deformation averaged over every scan, like the others.
fn reduce_neutral_over_all_scans(s: &ScanTerms, _: &[bool]) -> Vec<f64> {
    Term::ALL
        .iter()
        .map(|t| s.get(*t).map_or(0.0, |v| host(v.clone().mean())[0]))
        .collect()
}

fn reduce_sums_scans(s: &ScanTerms, neutral: &[bool]) -> Vec<f64> {
    let count = neutral.iter().filter(|&&x| x).count().max(1) as f64;
    Term::ALL
        .iter()
        .map(|t| {
            s.get(*t).map_or(0.0, |v| {
                let sum = host(v.clone().sum())[0];
                if *t == Term::NeutralDeformation {
                    sum / count
                } else {
                    sum
                }
            })
        })
        .collect()
}

fn total_without_lambdas(s: &ScanTerms, neutral: &[bool], _: &LossWeights) -> f64 {
    reduced(s, neutral).iter().sum()
}

/// Both eikonal terms read from one slot.
fn total_eikonal_twice(s: &ScanTerms, neutral: &[bool], w: &LossWeights) -> f64 {
    let r = reduced(s, neutral);
    Term::ALL
        .iter()
        .map(|t| {
            let at = if *t == Term::EikonalCanonical {
                Term::Eikonal
            } else {
                *t
            };
            t.weight(w) * r[at.index()]
        })
        .sum()
}

/// The checks reject every mutant (each line names the mutant and the assertion that caught it).
#[test]
fn mutants_are_rejected() {
    let results: Vec<(&str, Result<(), String>)> = vec![
        ("sdf_squared", check_sdf(&sdf_squared)),
        ("sdf_without_mean", check_sdf(&sdf_without_mean)),
        ("sdf_signed", check_sdf(&sdf_signed)),
        ("sdf_weights_over_n", check_sdf(&sdf_weights_over_n)),
        ("sdf_ignores_weights", check_sdf(&sdf_ignores_weights)),
        ("sdf_unclamped", check_sdf(&sdf_unclamped)),
        ("sdf_batch_mean", check_sdf(&sdf_batch_mean)),
        ("normal_sign_flipped", check_normal(&normal_sign_flipped)),
        ("normal_unnormalised", check_normal(&normal_unnormalised)),
        ("normal_abs_cos", check_normal(&normal_abs_cos)),
        (
            "normal_ignores_weights",
            check_normal(&normal_ignores_weights),
        ),
        ("eikonal_squared", check_eikonal(&eikonal_squared)),
        ("eikonal_signed", check_eikonal(&eikonal_signed)),
        (
            "eikonal_of_squared_norm",
            check_eikonal(&eikonal_of_squared_norm),
        ),
        ("eikonal_without_mean", check_eikonal(&eikonal_without_mean)),
        (
            "embedding_sum_not_mean",
            check_embedding(&embedding_sum_not_mean),
        ),
        ("embedding_l1", check_embedding(&embedding_l1)),
        (
            "embedding_norm_not_squared",
            check_embedding(&embedding_norm_not_squared),
        ),
        (
            "embedding_expression_only",
            check_embedding(&embedding_expression_only),
        ),
        ("landmark_l2", check_landmark_l1(&landmark_l2)),
        ("landmark_signed", check_landmark_l1(&landmark_signed)),
        ("landmark_euclidean", check_landmark_l1(&landmark_euclidean)),
        (
            "landmark_sum_over_coordinates",
            check_landmark_l1(&landmark_sum_over_coordinates),
        ),
        (
            "generation_ignores_neutral",
            check_landmark_generation(&generation_ignores_neutral),
        ),
        (
            "generation_halved",
            check_landmark_generation(&generation_halved),
        ),
        (
            "generation_neutral_against_the_scan",
            check_landmark_generation(&generation_neutral_against_the_scan),
        ),
        (
            "generation_falls_back_to_the_scan",
            check_landmark_generation(&generation_falls_back_to_the_scan),
        ),
        (
            "consistency_crossed",
            check_landmark_consistency(&consistency_crossed),
        ),
        (
            "consistency_canonical_only",
            check_landmark_consistency(&consistency_canonical_only),
        ),
        (
            "consistency_l2",
            check_landmark_consistency(&consistency_l2),
        ),
        ("residual_signed", check_residual(&residual_signed)),
        ("residual_squared", check_residual(&residual_squared)),
        (
            "residual_without_mean",
            check_residual(&residual_without_mean),
        ),
        (
            "deformation_not_squared",
            check_neutral_deformation(&deformation_not_squared, &losses::neutral_deformation),
        ),
        (
            "deformation_unmasked",
            check_neutral_deformation(&deformation_unmasked, &losses::neutral_deformation),
        ),
        (
            "deformation_over_coordinates",
            check_neutral_deformation(&deformation_over_coordinates, &losses::neutral_deformation),
        ),
        (
            "deformation_over_all_scans",
            check_neutral_deformation(
                &losses::neutral_deformation_per_scan,
                &deformation_over_all_scans,
            ),
        ),
        (
            "weight_canonical_eikonal_as_normal",
            check_term_weight(&weight_canonical_eikonal_as_normal),
        ),
        (
            "weighted_skips_first",
            check_weighted(&weighted_skips_first),
        ),
        (
            "weighted_without_lambdas",
            check_weighted(&weighted_without_lambdas),
        ),
        (
            "weighted_drops_canonical_eikonal",
            check_weighted(&weighted_drops_canonical_eikonal),
        ),
        (
            "reduce_neutral_over_all_scans",
            check_reduce(&reduce_neutral_over_all_scans),
        ),
        ("reduce_sums_scans", check_reduce(&reduce_sums_scans)),
        ("total_without_lambdas", check_total(&total_without_lambdas)),
        ("total_eikonal_twice", check_total(&total_eikonal_twice)),
    ];
    let mut accepted = Vec::new();
    for (name, result) in &results {
        match result {
            Ok(()) => accepted.push(*name),
            Err(why) => eprintln!("{name}: rejected by {why}"),
        }
    }
    assert!(accepted.is_empty(), "mutants accepted: {accepted:?}");
}
