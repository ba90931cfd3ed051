//! The reference for the fused LayerNorm-LeakyReLU ops (`imface_model::layer_norm`): the same
//! function composed of Burn's tensor ops and differentiated by Burn's autodiff, and a check
//! of values, the adjoint and the gradients of both with respect to every input. Used by the
//! f64 tests (`layer_norm.rs`) and the f32 ones (`fused.rs`; a process has one precision).
#![allow(dead_code)]

use burn::tensor::{Device, Tensor};
use imface_model::init::normal;
use imface_model::layer_norm::{norm_act, norm_act_adjoint};

const EPS: f64 = 1e-5;

pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.try_into_vec_as::<f64>().expect("float data")
}

/// max |a - b| / max |b|.
fn rel_error(a: Tensor<1>, b: Tensor<1>) -> f64 {
    let (a, b) = (to_vec(a), to_vec(b));
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(1e-30f64, |m, x| m.max(x.abs()));
    a.iter()
        .zip(&b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

/// y^, r and the LeakyReLU's slope of u = z + bias, composed.
fn normalise(
    z: Tensor<4>,
    bias: Tensor<1>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    slope: f64,
) -> (Tensor<4>, Tensor<4>, Tensor<4>, Tensor<4>) {
    let h = bias.dims()[0];
    let u = z + bias.reshape([1, 1, 1, h]);
    let centred = u.clone() - u.mean_dim(3);
    let r = centred
        .clone()
        .square()
        .mean_dim(3)
        .add_scalar(EPS)
        .sqrt()
        .recip();
    let yhat = centred * r.clone();
    let y = yhat.clone() * gamma.reshape([1, 1, 1, h]) + beta.reshape([1, 1, 1, h]);
    let gain = y
        .clone()
        .greater_elem(0.0)
        .float()
        .mul_scalar(1.0 - slope)
        .add_scalar(slope);
    (yhat, r, y, gain)
}

fn composed(
    z: Tensor<4>,
    bias: Tensor<1>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    slope: f64,
) -> Tensor<4> {
    let (_, _, y, gain) = normalise(z, bias, gamma, beta, slope);
    y * gain
}

fn composed_adjoint(
    g: Tensor<4>,
    z: Tensor<4>,
    bias: Tensor<1>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    slope: f64,
) -> Tensor<4> {
    let h = bias.dims()[0];
    let (yhat, r, _, gain) = normalise(z, bias, gamma.clone(), beta, slope);
    let g_hat = g * gain * gamma.reshape([1, 1, 1, h]);
    let m1 = g_hat.clone().mean_dim(3);
    let m2 = (g_hat.clone() * yhat.clone()).mean_dim(3);
    (g_hat - m1 - yhat * m2) * r
}

type Op = fn(Tensor<4>, Tensor<4>, Tensor<1>, Tensor<1>, Tensor<1>, f64) -> (Tensor<4>, Tensor<4>);

/// The inputs (z, bias, gamma, beta, g) and the loss's weights (a, c), drawn once so that
/// both implementations see the same values (tests share the device's generator).
struct Inputs {
    tensors: Vec<burn::tensor::TensorData>,
}

impl Inputs {
    fn draw(dev: &Device, [b, r, n, h]: [usize; 4]) -> Self {
        let data = |t: Tensor<4>| t.to_data();
        let data1 = |t: Tensor<1>| t.to_data();
        Self {
            tensors: vec![
                data(normal::<4>([b, 1, n, h], 1.0, dev)),
                data1(normal::<1>([h], 0.5, dev)),
                data1(normal::<1>([h], 1.0, dev)),
                data1(normal::<1>([h], 0.5, dev)),
                data(normal::<4>([b, r, n, h], 1.0, dev)),
                data(normal::<4>([b, 1, n, h], 1.0, dev)),
                data(normal::<4>([b, r, n, h], 1.0, dev)),
            ],
        }
    }
}

/// Both ops of one implementation and the gradients of
/// L = <a, x> + <c, adjoint(g)> with respect to (z, bias, gamma, beta, g), flattened.
fn values_and_gradients(
    ops: Op,
    dev: &Device,
    inputs: &Inputs,
    slope: f64,
) -> Vec<(String, Tensor<1>)> {
    let ad = dev.clone().autodiff();
    let t4 = |i: usize| Tensor::<4>::from_data(inputs.tensors[i].clone(), &ad);
    let t1 = |i: usize| Tensor::<1>::from_data(inputs.tensors[i].clone(), &ad).require_grad();
    let (z, bias, gamma, beta) = (t4(0).require_grad(), t1(1), t1(2), t1(3));
    let (g, a, c) = (t4(4).require_grad(), t4(5), t4(6));
    let (x, u_bar) = ops(
        g.clone(),
        z.clone(),
        bias.clone(),
        gamma.clone(),
        beta.clone(),
        slope,
    );
    let loss = (x.clone() * a).sum() + (u_bar.clone() * c).sum();
    let grads = loss.backward();
    let flat4 = |t: Tensor<4>| t.reshape([-1]);
    let grad = |name: &str, t: Option<Tensor<1>>| (name.to_string(), t.expect("a gradient"));
    vec![
        ("x".into(), flat4(x.inner())),
        ("adjoint".into(), flat4(u_bar.inner())),
        grad("z", z.grad(&grads).map(flat4)),
        grad("bias", bias.grad(&grads)),
        grad("gamma", gamma.grad(&grads)),
        grad("beta", beta.grad(&grads)),
        grad("g", g.grad(&grads).map(flat4)),
    ]
}

fn fused_ops(
    g: Tensor<4>,
    z: Tensor<4>,
    bias: Tensor<1>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    slope: f64,
) -> (Tensor<4>, Tensor<4>) {
    let x = norm_act(z.clone(), bias.clone(), gamma.clone(), beta.clone(), slope);
    (x, norm_act_adjoint(g, z, bias, gamma, beta, slope))
}

fn composed_ops(
    g: Tensor<4>,
    z: Tensor<4>,
    bias: Tensor<1>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    slope: f64,
) -> (Tensor<4>, Tensor<4>) {
    let x = composed(z.clone(), bias.clone(), gamma.clone(), beta.clone(), slope);
    (x, composed_adjoint(g, z, bias, gamma, beta, slope))
}

pub fn check(dev: &Device, tol: f64) {
    // Widths below, at and off the kernel's 16 lanes; more points than one tile (256); one and
    // two cotangent rows per point; the LeakyReLU and the last layer (slope 1).
    let cases = [
        ([2, 2, 300, 37], 0.01),
        ([1, 1, 5, 7], 0.01),
        ([2, 3, 9, 16], 1.0),
        ([3, 1, 20, 128], 0.2),
    ];
    for (i, (shape, slope)) in cases.into_iter().enumerate() {
        let _rng = imface_model::init::seed_exclusively(dev, 40 + i as u64);
        let inputs = Inputs::draw(dev, shape);
        let fused = values_and_gradients(fused_ops, dev, &inputs, slope);
        let reference = values_and_gradients(composed_ops, dev, &inputs, slope);
        for ((name, f), (_, r)) in fused.into_iter().zip(reference) {
            let err = rel_error(f, r);
            assert!(
                err < tol,
                "{shape:?}, slope {slope}: {name} differs by {err:.2e} (>= {tol:.0e})"
            );
        }
    }
}
