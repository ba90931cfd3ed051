//! The warps, reverse mode. For the SE(3) map
//!   x' = x + A wx + B wwx + v + B wv + C wwv,  wx = w x x, wwx = w x wx, wv = w x v, wwv = w x wv,
//! with A, B, C functions of s = w.w ([`crate::se3`]), the adjoint of x' = (x_bar' rows) gives
//! x_bar, w_bar and v_bar by the rules of a cross product c = a x b (a_bar = b x c_bar,
//! b_bar = c_bar x a) and of a scalar times a vector, in the reverse order of the forward.

use crate::config::WarpKind;
use crate::jet::cross;
use crate::se3::Coefficient;
use burn::tensor::Tensor;

/// What the adjoint needs of a forward pass (`[B, 1, N, 3]` vectors, `[B, 1, N, 1]` scalars).
/// One tape per block and batch part: the size difference of the variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum WarpTape {
    /// The SE(3) warp's inputs and cross products.
    Se3 {
        /// The input point x.
        x: Tensor<4>,
        /// The rotation vector w.
        w: Tensor<4>,
        /// The translation part v.
        v: Tensor<4>,
        /// w x x.
        wx: Tensor<4>,
        /// w x (w x x).
        wwx: Tensor<4>,
        /// w x v.
        wv: Tensor<4>,
        /// w x (w x v).
        wwv: Tensor<4>,
        /// (value, slope d/ds) of A, B and C.
        coefficients: [(Tensor<4>, Tensor<4>); 3],
    },
    /// x' = x + v: the adjoint needs nothing.
    Translation,
}

fn dot(a: Tensor<4>, b: Tensor<4>) -> Tensor<4> {
    (a * b).sum_dim(3)
}

/// x' `[B, 1, N, 3]` of `x [B, 1, N, 3]` by the first channels of `field [B, 1, N, C]`, and
/// what the adjoint needs.
pub fn forward(kind: WarpKind, x: Tensor<4>, field: &Tensor<4>) -> (Tensor<4>, WarpTape) {
    match kind {
        WarpKind::Translation => (x + field.clone().narrow(3, 0, 3), WarpTape::Translation),
        WarpKind::Se3 => {
            let w = field.clone().narrow(3, 0, 3);
            let v = field.clone().narrow(3, 3, 3);
            let s = dot(w.clone(), w.clone());
            let [a, b, c] =
                [Coefficient::A, Coefficient::B, Coefficient::C].map(|k| k.eval(s.clone()));
            let wx = cross(w.clone(), x.clone());
            let wwx = cross(w.clone(), wx.clone());
            let wv = cross(w.clone(), v.clone());
            let wwv = cross(w.clone(), wv.clone());
            let warped = x.clone()
                + a.0.clone() * wx.clone()
                + b.0.clone() * (wwx.clone() + wv.clone())
                + v.clone()
                + c.0.clone() * wwv.clone();
            let tape = WarpTape::Se3 {
                x,
                w,
                v,
                wx,
                wwx,
                wv,
                wwv,
                coefficients: [a, b, c],
            };
            (warped, tape)
        }
    }
}

/// (x_bar `[B, R, N, 3]`, the cotangent of the field's warp channels `[B, R, N, 6 or 3]`) from
/// that of x' `[B, R, N, 3]`.
pub fn adjoint(tape: &WarpTape, out: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
    let WarpTape::Se3 {
        x,
        w,
        v,
        wx,
        wwx,
        wv,
        wwv,
        coefficients: [a, b, c],
    } = tape
    else {
        return (out.clone(), out);
    };
    // The scalar factors: A_bar = <o, wx>, B_bar = <o, wwx + wv>, C_bar = <o, wwv>, all
    // through s: s_bar = A_bar A' + B_bar B' + C_bar C'.
    let s_bar = dot(out.clone(), wx.clone()) * a.1.clone()
        + dot(out.clone(), wwx.clone() + wv.clone()) * b.1.clone()
        + dot(out.clone(), wwv.clone()) * c.1.clone();
    let wwv_bar = out.clone() * c.0.clone();
    let b_out = out.clone() * b.0.clone();
    // wwv = w x wv
    let mut w_bar = cross(wv.clone(), wwv_bar.clone());
    let wv_bar = b_out.clone() + cross(wwv_bar, w.clone());
    // wv = w x v
    w_bar = w_bar + cross(v.clone(), wv_bar.clone());
    let v_bar = out.clone() + cross(wv_bar, w.clone());
    // wwx = w x wx
    w_bar = w_bar + cross(wx.clone(), b_out.clone());
    let wx_bar = out.clone() * a.0.clone() + cross(b_out, w.clone());
    // wx = w x x
    w_bar = w_bar + cross(x.clone(), wx_bar.clone());
    let x_bar = out + cross(wx_bar, w.clone());
    // s = w.w
    w_bar = w_bar + w.clone() * s_bar.mul_scalar(2.0);
    (x_bar, Tensor::cat(vec![w_bar, v_bar], 3))
}
