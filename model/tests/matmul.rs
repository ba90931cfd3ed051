//! The write-once matmul op (`imface_model::matmul`) against Burn's matmul and autodiff, in
//! f64 on flex (its gemm kernel): products and the gradients of both
//! operands, with broadcast batch dimensions on either side and transposed (strided) operands.

mod common;

use burn::tensor::{Device, Tensor};
use common::{max_error, to_vec};
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::init::normal;
use imface_model::matmul::matmul;

/// Products and gradients of L = <c, lhs rhs> by both implementations, for operands drawn
/// once (shapes `lhs`, `rhs`); `transposed`: the operands are transposed views of tensors
/// laid out the other way round.
fn compare(dev: &Device, lhs: [usize; 4], rhs: [usize; 4], transposed: bool) -> f64 {
    let ad = dev.clone().autodiff();
    let draw = |s: [usize; 4]| {
        if transposed {
            normal::<4>([s[0], s[1], s[3], s[2]], 1.0, dev).to_data()
        } else {
            normal::<4>(s, 1.0, dev).to_data()
        }
    };
    let (l, r) = (draw(lhs), draw(rhs));
    let out_shape = [lhs[0].max(rhs[0]), lhs[1].max(rhs[1]), lhs[2], rhs[3]];
    let c = normal::<4>(out_shape, 1.0, dev).to_data();
    let run = |f: &dyn Fn(Tensor<4>, Tensor<4>) -> Tensor<4>| {
        let leaf =
            |d: &burn::tensor::TensorData| Tensor::<4>::from_data(d.clone(), &ad).require_grad();
        // Strided operands: transposed views of the leaves.
        let view = |t: Tensor<4>| if transposed { t.swap_dims(2, 3) } else { t };
        let (a, b) = (leaf(&l), leaf(&r));
        let out = f(view(a.clone()), view(b.clone()));
        let loss = (out.clone() * Tensor::from_data(c.clone(), &ad)).sum();
        let grads = loss.backward();
        [
            to_vec(out.inner()),
            to_vec(a.grad(&grads).expect("lhs gradient")),
            to_vec(b.grad(&grads).expect("rhs gradient")),
        ]
    };
    let fast = run(&|a, b| matmul(a, b));
    let reference = run(&|a, b| a.matmul(b));
    fast.iter()
        .zip(&reference)
        .map(|(f, r)| max_error(f, r))
        .fold(0.0, f64::max)
}

fn check(dev: &Device) {
    let _rng = imface_model::init::seed_exclusively(dev, 21);
    let cases = [
        // Plain batches; a shared right operand (TempNet's weights); a shared left one;
        // sizes that make gemm split the work (>= 192^3) and ones that split the batch.
        ([2, 3, 7, 5], [2, 3, 5, 4]),
        ([4, 1, 33, 6], [1, 1, 6, 9]),
        ([1, 2, 5, 3], [3, 2, 3, 8]),
        ([1, 1, 300, 200], [1, 1, 200, 150]),
        ([8, 1, 64, 64], [8, 1, 64, 64]),
    ];
    for (lhs, rhs) in cases {
        for transposed in [false, true] {
            let err = compare(dev, lhs, rhs, transposed);
            assert!(
                err < 1e-12,
                "{lhs:?} x {rhs:?}, transposed {transposed}: {err:.2e} from Burn's matmul"
            );
        }
    }
}

#[test]
fn matmul_matches_burn_on_flex() {
    check(&device(BackendKind::Flex, Precision::F64).unwrap());
}

#[test]
fn an_empty_inner_dimension_gives_zeros() {
    let dev = device(BackendKind::Flex, Precision::F64).unwrap();
    let a = Tensor::<2>::zeros([3, 0], &dev);
    let b = Tensor::<2>::zeros([0, 4], &dev);
    assert_eq!(to_vec(matmul(a, b)), vec![0.0; 12]);
}
