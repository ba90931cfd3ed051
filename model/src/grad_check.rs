//! Derivative checks against central finite differences, on a randomly initialised model:
//! the analytic grad_p f and grad_p' T(I(p')) (the jets), and d(loss)/d(parameters) (autodiff
//! through the jets and every loss term). Used by `imface check-grad` and the tests.

use crate::config::{LANDMARKS, ModelConfig};
use crate::imface::ImFace;
use crate::init::{jitter, normal, uniform};
use crate::losses::{Batch, LossWeights, Term, loss_terms};
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::tensor::{Device, FloatDType, Gradients, Tensor, TensorData};
use serde::Serialize;

/// What to check and how.
#[derive(Clone, Debug)]
pub struct GradCheckOptions {
    /// Points per scan (two scans: one expressive, one neutral).
    pub points: usize,
    /// Parameter elements sampled for the parameter-gradient check.
    pub parameters: usize,
    /// Seed of the model's initialisation, the points and the sampled parameters.
    pub seed: u64,
}

impl Default for GradCheckOptions {
    fn default() -> Self {
        Self {
            points: 16,
            parameters: 24,
            seed: 7,
        }
    }
}

/// Input-gradient errors are max |analytic - numeric| / max |numeric| over all points and axes
/// (relative to the largest derivative, so that entries near zero do not dominate); the
/// parameter-gradient error is relative per sampled entry (see `max_relative_error`).
#[derive(Clone, Debug, Serialize)]
pub struct GradCheckReport {
    /// `f32` or `f64`.
    pub precision: String,
    /// Relative error of grad_p f.
    pub input_gradient_error: f64,
    /// Relative error of grad_p' T(I(p')).
    pub canonical_gradient_error: f64,
    /// Largest relative error of the sampled d(loss)/d(parameter) entries.
    pub parameter_gradient_error: f64,
    /// Tolerance of the two input-gradient errors.
    pub input_tolerance: f64,
    /// Tolerance of the parameter-gradient error.
    pub parameter_tolerance: f64,
    /// Parameter entries checked.
    pub checked_parameters: usize,
    /// Whether every error is within its tolerance.
    pub passed: bool,
}

/// Step and tolerances per precision. f64: h = 1e-7. Truncation (h^2 f''') stays small even for
/// the paper config, whose PE (2^5 pi) feeding omega = 30 sines makes f very high-frequency
/// (h = 1e-5 gives 1e-3 there); rounding (eps |f| / h) is ~2e-9 absolute, which against the
/// error floor of 1e-3 max |grad| is up to ~2e-6 where |f| ~ 1 (the template sphere makes f that
/// large away from the surface): hence 5e-6 for the input gradients. f32: h = 1e-3 (measured on
/// flex: tiny 1e-3 / 2e-2, code 3e-4 / 1e-2 for input / parameter gradients); the paper
/// config's fields are too high-frequency for f32 differences at any step (errors > 0.2), so
/// check it in f64.
pub fn tolerances(f64_precision: bool) -> (f64, f64, f64) {
    if f64_precision {
        (1e-7, 5e-6, 1e-5)
    } else {
        (1e-3, 5e-2, 1e-1)
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.try_into_vec_as::<f64>().expect("float data")
}

fn max_error(analytic: &[f64], numeric: &[f64]) -> f64 {
    let scale = numeric
        .iter()
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(1e-12);
    analytic
        .iter()
        .zip(numeric)
        .fold(0.0f64, |m, (a, n)| m.max((a - n).abs()))
        / scale
}

/// max_i |a_i - n_i| / max(|a_i|, |n_i|, 1e-3 max_j |n_j|): relative per entry, with a floor
/// so that entries a thousand times smaller than the largest do not blow up.
fn max_relative_error(analytic: &[f64], numeric: &[f64]) -> f64 {
    let scale = numeric
        .iter()
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(1e-12);
    analytic.iter().zip(numeric).fold(0.0f64, |m, (a, n)| {
        m.max((a - n).abs() / a.abs().max(n.abs()).max(1e-3 * scale))
    })
}

/// Adds `h` to element `index` of the parameter `id`.
struct Nudge {
    id: ParamId,
    index: usize,
    h: f64,
}

impl ModuleMapper for Nudge {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if param.id != self.id {
            return param;
        }
        let (index, h) = (self.index, self.h);
        param.map(|t| {
            let shape = t.shape();
            let mut one_hot = vec![0.0f64; shape.num_elements()];
            one_hot[index] = h;
            t.clone() + Tensor::from_data(TensorData::new(one_hot, shape), &t.device())
        })
    }
}

/// The trainable parameters: id, element count and autodiff gradient (flattened).
struct CollectGrads<'a> {
    grads: &'a Gradients,
    found: Vec<(ParamId, Vec<f64>)>,
}

impl ModuleVisitor for CollectGrads<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = param.val().grad(self.grads) {
            self.found.push((param.id, to_vec(g)));
        }
    }
}

/// A random batch: two scans (expressive, neutral) of points in the unit ball's cube.
fn synthetic_batch(points: usize, device: &Device) -> Batch {
    let b = 2;
    let unit = |t: Tensor<3>| {
        let n = t.clone().square().sum_dim(2).sqrt();
        t / n
    };
    Batch {
        points: uniform([b, points, 3], 0.7, device),
        sdf: uniform([b, points], 0.1, device),
        normals: unit(normal([b, points, 3], 1.0, device)),
        landmarks: uniform([b, LANDMARKS, 3], 0.5, device),
        neutral_landmarks: Some(uniform([b, LANDMARKS, 3], 0.5, device)),
        neutral: vec![false, true],
    }
}

/// Runs all three checks. `device` must be a plain (non-autodiff) device; its default float
/// precision decides the tolerances.
pub fn check(config: &ModelConfig, device: &Device, options: &GradCheckOptions) -> GradCheckReport {
    let f64_precision = device.settings().float_dtype == FloatDType::F64;
    let (h, input_tolerance, parameter_tolerance) = tolerances(f64_precision);
    device.seed(options.seed);
    // Jitter: TempNet's zero last layer would otherwise make several checks trivial.
    let model = jitter(ImFace::new(config, device), 0.2, 0.02);
    let d = config.embeddings.dim;
    // Codes well away from zero, so that the code-dependent paths matter.
    let z_exp = normal([2, d], 0.3, device);
    let z_id = normal([2, d], 0.3, device);
    let batch = synthetic_batch(options.points, device);

    // Input gradients.
    let cond = model.condition(z_exp.clone(), z_id.clone(), &batch.neutral);
    let out = model.forward_conditioned(&cond, batch.points.clone());
    let [b, n, _] = batch.points.dims();
    let central = |f: &dyn Fn(Tensor<3>) -> Tensor<2>, x: Tensor<3>| -> Vec<f64> {
        // [B, N, 3] of (f(x + h e_k) - f(x - h e_k)) / 2h
        let columns: Vec<Tensor<3>> = (0..3)
            .map(|k| {
                let mut e = vec![0.0f64; 3];
                e[k] = h;
                let e = Tensor::<3>::from_data(TensorData::new(e, [1, 1, 3]), device);
                let diff = f(x.clone() + e.clone()) - f(x.clone() - e);
                diff.div_scalar(2.0 * h).reshape([b, n, 1])
            })
            .collect();
        to_vec(Tensor::cat(columns, 2))
    };
    let numeric = central(&|x| model.sdf_conditioned(&cond, x), batch.points.clone());
    let input_gradient_error = max_error(&to_vec(out.grad_sdf.clone()), &numeric);
    let numeric = central(&|x| model.template_sdf(&cond, x), out.canonical.clone());
    let canonical_gradient_error = max_error(&to_vec(out.grad_canonical.clone()), &numeric);

    // Parameter gradients of the full loss.
    // The embedding term has no network parameters: leave it out, its 1e6 weight would only add
    // rounding noise to the finite differences.
    let weights = LossWeights::default().with(Term::Embedding, 0.0);
    let loss = |m: &ImFace| -> f64 {
        to_vec(loss_terms(m, z_exp.clone(), z_id.clone(), &batch).total(&weights))[0]
    };
    let trained = model.clone().train();
    let autodiff_loss = loss_terms(&trained, z_exp.clone(), z_id.clone(), &batch).total(&weights);
    let grads = autodiff_loss.backward();
    let mut collect = CollectGrads {
        grads: &grads,
        found: Vec::new(),
    };
    trained.visit(&mut collect);
    let params = collect.found;
    // Deterministic sample: cycle through the parameter tensors, pick the entry of largest
    // gradient in a pseudo-random window (random entries of hypernet outputs are often ~0).
    let mut rng = options
        .seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut analytic = Vec::new();
    let mut numeric = Vec::new();
    for s in 0..options.parameters.min(params.len() * 4) {
        let (id, g) = &params[(s * 7919) % params.len()];
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let start = (rng >> 33) as usize % g.len();
        let window = (start..g.len().min(start + 64)).collect::<Vec<_>>();
        let index = *window
            .iter()
            .max_by(|&&a, &&b| g[a].abs().total_cmp(&g[b].abs()))
            .expect("non-empty window");
        let step = |sign: f64| {
            loss(&model.clone().map(&mut Nudge {
                id: *id,
                index,
                h: sign * h,
            }))
        };
        analytic.push(g[index]);
        numeric.push((step(1.0) - step(-1.0)) / (2.0 * h));
    }
    let parameter_gradient_error = max_relative_error(&analytic, &numeric);
    let passed = input_gradient_error < input_tolerance
        && canonical_gradient_error < input_tolerance
        && parameter_gradient_error < parameter_tolerance;
    GradCheckReport {
        precision: if f64_precision { "f64" } else { "f32" }.into(),
        input_gradient_error,
        canonical_gradient_error,
        parameter_gradient_error,
        input_tolerance,
        parameter_tolerance,
        checked_parameters: analytic.len(),
        passed,
    }
}

/// How two sets of parameter gradients of `module` differ (e.g. computed on two devices).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GradientDifference {
    /// max over parameters and entries of |a - b| / max |a| of that parameter.
    pub worst_relative: f64,
    /// Parameters present in both sets.
    pub compared: usize,
    /// Parameters present in only one of them.
    pub one_sided: usize,
}

/// Compares the gradients `a` and `b` of `module`'s float parameters.
pub fn gradient_difference<M: Module>(
    module: &M,
    a: &burn::optim::GradientsParams,
    b: &burn::optim::GradientsParams,
) -> GradientDifference {
    struct Compare<'a> {
        a: &'a burn::optim::GradientsParams,
        b: &'a burn::optim::GradientsParams,
        out: GradientDifference,
    }
    impl burn::module::ModuleVisitor for Compare<'_> {
        fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<Tensor<D>>) {
            match (self.a.get::<D>(p.id), self.b.get::<D>(p.id)) {
                (Some(x), Some(y)) => {
                    let (x, y) = (to_vec(x), to_vec(y));
                    let scale = x.iter().map(|v| v.abs()).fold(1e-12, f64::max);
                    for (u, v) in x.iter().zip(&y) {
                        self.out.worst_relative =
                            self.out.worst_relative.max((u - v).abs() / scale);
                    }
                    self.out.compared += 1;
                }
                (None, None) => {}
                _ => self.out.one_sided += 1,
            }
        }
    }
    let mut c = Compare {
        a,
        b,
        out: GradientDifference {
            worst_relative: 0.0,
            compared: 0,
            one_sided: 0,
        },
    };
    module.visit(&mut c);
    c.out
}
