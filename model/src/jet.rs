//! Jets: values carried together with their derivatives with respect to a 3-D point.
//!
//! Burn has no higher-order autodiff, yet the normal and eikonal losses need grad_p f inside the
//! loss. So every layer maps (value, d value / d p) to (value, d value / d p) with ordinary tensor
//! ops, and first-order autodiff differentiates the whole thing.
//!
//! Layout: a jet is one tensor `[..., R, C]`: R rows per point, row 0 the value and rows 1..=3 the
//! partial derivatives d/dp_x, d/dp_y, d/dp_z of the C channels. Stacking the rows lets one matmul
//! apply a linear layer to the value and the three Jacobian columns at once. With R = 1 the same
//! code is the plain evaluation (no Jacobian), used for meshing.

use burn::tensor::Tensor;

/// Rows of a jet that carries the Jacobian: the value and three partial derivatives.
pub const JET_ROWS: usize = 4;

/// Values `[..., 1, C]` and derivatives `[..., R - 1, C]` stacked along axis D - 2.
#[derive(Clone, Debug)]
pub struct Jet<const D: usize> {
    pub tensor: Tensor<D>,
}

impl<const D: usize> Jet<D> {
    const ROW: usize = D - 2;

    pub fn new(tensor: Tensor<D>) -> Self {
        Self { tensor }
    }

    /// A jet from its value `[..., 1, C]` and derivatives `[..., R - 1, C]` (none: plain value).
    pub fn from_parts(value: Tensor<D>, derivatives: Option<Tensor<D>>) -> Self {
        match derivatives {
            None => Self::new(value),
            Some(d) => Self::new(Tensor::cat(vec![value, d], Self::ROW)),
        }
    }

    /// A quantity that does not depend on the point: zero derivatives in `rows - 1` rows.
    /// `value` has a row axis of size 1.
    pub fn constant(value: Tensor<D>, rows: usize) -> Self {
        if rows == 1 {
            return Self::new(value);
        }
        let mut dims = value.dims();
        dims[Self::ROW] = rows - 1;
        let zeros = Tensor::zeros(dims, &value.device());
        Self::from_parts(value, Some(zeros))
    }

    pub fn rows(&self) -> usize {
        self.tensor.dims()[Self::ROW]
    }

    pub fn has_derivatives(&self) -> bool {
        self.rows() > 1
    }

    pub fn dims(&self) -> [usize; D] {
        self.tensor.dims()
    }

    /// Row 0: the value, `[..., 1, C]`.
    pub fn value(&self) -> Tensor<D> {
        self.tensor.clone().narrow(Self::ROW, 0, 1)
    }

    /// Rows 1..R: the derivatives `[..., R - 1, C]`, if carried.
    pub fn derivatives(&self) -> Option<Tensor<D>> {
        let rows = self.rows();
        (rows > 1).then(|| self.tensor.clone().narrow(Self::ROW, 1, rows - 1))
    }

    /// Channels `start..start + len`.
    pub fn channels(&self, start: usize, len: usize) -> Self {
        Self::new(self.tensor.clone().narrow(D - 1, start, len))
    }

    /// Concatenation along the channels.
    pub fn cat_channels(jets: Vec<Self>) -> Self {
        Self::new(Tensor::cat(
            jets.into_iter().map(|j| j.tensor).collect(),
            D - 1,
        ))
    }

    /// Applies a scalar function elementwise: `f` returns (f(u), f'(u)) from the value u.
    /// Derivatives follow the chain rule: f'(u) du.
    pub fn map(self, f: impl FnOnce(Tensor<D>) -> (Tensor<D>, Tensor<D>)) -> Self {
        let (value, slope) = f(self.value());
        let derivatives = self.derivatives().map(|d| d * slope);
        Self::from_parts(value, derivatives)
    }

    /// Applies a scalar function that needs no derivative (the plain evaluation), or (f, f').
    fn map_lazy(
        self,
        value_only: impl FnOnce(Tensor<D>) -> Tensor<D>,
        with_slope: impl FnOnce(Tensor<D>) -> (Tensor<D>, Tensor<D>),
    ) -> Self {
        if self.has_derivatives() {
            self.map(with_slope)
        } else {
            Self::new(value_only(self.tensor))
        }
    }

    /// sin(omega u): the SIREN activation. sin and cos are computed once, on the value row only.
    pub fn sine(self, omega: f64) -> Self {
        self.map_lazy(
            |u| u.mul_scalar(omega).sin(),
            |u| {
                let a = u.mul_scalar(omega);
                (a.clone().sin(), a.cos().mul_scalar(omega))
            },
        )
    }

    pub fn relu(self) -> Self {
        self.leaky_relu(0.0)
    }

    /// max(u, slope u) for 0 <= slope < 1; derivative 1 or slope.
    pub fn leaky_relu(self, slope: f64) -> Self {
        self.map_lazy(
            |u| burn::tensor::activation::leaky_relu(u, slope),
            |u| {
                let positive = u.clone().greater_elem(0.0).float();
                // slope + (1 - slope) [u > 0]
                let gain = positive.mul_scalar(1.0 - slope).add_scalar(slope);
                (u * gain.clone(), gain)
            },
        )
    }

    /// Softmax over the channels. Derivative: w (du - <w, du>).
    pub fn softmax(self) -> Self {
        let w = burn::tensor::activation::softmax(self.value(), D - 1);
        let derivatives = self.derivatives().map(|d| {
            let inner = (d.clone() * w.clone()).sum_dim(D - 1);
            w.clone() * (d - inner)
        });
        Self::from_parts(w, derivatives)
    }

    /// Layer normalisation over the channels, with per-channel gain `gamma` and `beta` (`[C]`,
    /// broadcast). Derivative: gamma / sigma (du - mean(du) - y mean(y du)).
    pub fn layer_norm(self, gamma: Tensor<1>, beta: Tensor<1>, eps: f64) -> Self {
        let channels = self.dims()[D - 1];
        let mut shape = [1; D];
        shape[D - 1] = channels;
        let gamma = gamma.reshape(shape);
        let beta = beta.reshape(shape);
        let u = self.value();
        let centred = u.clone() - u.mean_dim(D - 1);
        let variance = centred.clone().square().mean_dim(D - 1);
        let inv_sigma = variance.add_scalar(eps).sqrt().recip();
        let y = centred * inv_sigma.clone();
        let derivatives = self.derivatives().map(|d| {
            let mean_d = d.clone().mean_dim(D - 1);
            let mean_yd = (d.clone() * y.clone()).mean_dim(D - 1);
            (d - mean_d - y.clone() * mean_yd) * (inv_sigma * gamma.clone())
        });
        Self::from_parts(y * gamma + beta, derivatives)
    }

    pub fn scale(self, factor: f64) -> Self {
        Self::new(self.tensor.mul_scalar(factor))
    }

    /// Sum over an axis that is neither the row nor the channel axis (or over the channels).
    pub fn sum_dim(self, dim: usize) -> Self {
        debug_assert_ne!(dim, Self::ROW);
        Self::new(self.tensor.sum_dim(dim))
    }

    /// Cross product of two 3-vector jets (channels = 3), with the product rule.
    pub fn cross(self, other: Self) -> Self {
        let (a, b) = (self.value(), other.value());
        let derivatives = match (self.derivatives(), other.derivatives()) {
            (Some(da), Some(db)) => Some(cross(da, b.clone()) + cross(a.clone(), db)),
            (Some(da), None) => Some(cross(da, b.clone())),
            (None, Some(db)) => Some(cross(a.clone(), db)),
            (None, None) => None,
        };
        Self::from_parts(cross(a, b), derivatives)
    }

    /// Inner product over the channels: a scalar jet (channels = 1).
    pub fn dot(self, other: Self) -> Self {
        (self * other).sum_dim(D - 1)
    }
}

impl<const D: usize> std::ops::Mul for Jet<D> {
    type Output = Self;
    /// Product rule, with broadcasting: value a b, derivatives a' b + a b'.
    fn mul(self, other: Self) -> Self {
        let (a, b) = (self.value(), other.value());
        let derivatives = match (self.derivatives(), other.derivatives()) {
            (Some(da), Some(db)) => Some(da * b.clone() + db * a.clone()),
            (Some(da), None) => Some(da * b.clone()),
            (None, Some(db)) => Some(db * a.clone()),
            (None, None) => None,
        };
        Self::from_parts(a * b, derivatives)
    }
}

impl<const D: usize> std::ops::Add for Jet<D> {
    type Output = Self;
    fn add(self, other: Self) -> Self {
        Self::new(self.tensor + other.tensor)
    }
}

impl<const D: usize> std::ops::Sub for Jet<D> {
    type Output = Self;
    fn sub(self, other: Self) -> Self {
        Self::new(self.tensor - other.tensor)
    }
}

/// a x b along the last axis (size 3), broadcasting the others.
pub fn cross<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> Tensor<D> {
    let c = |t: &Tensor<D>, i: usize| t.clone().narrow(D - 1, i, 1);
    let (a0, a1, a2) = (c(&a, 0), c(&a, 1), c(&a, 2));
    let (b0, b1, b2) = (c(&b, 0), c(&b, 1), c(&b, 2));
    Tensor::cat(
        vec![
            a1.clone() * b2.clone() - a2.clone() * b1.clone(),
            a2 * b0.clone() - a0.clone() * b2,
            a0 * b1 - a1 * b0,
        ],
        D - 1,
    )
}

/// The jet of the point itself: value p and derivatives the identity, `[B, N, 4, 3]`
/// (or `[B, N, 1, 3]` without derivatives). Seeds a block's Jacobian at its input.
pub fn seed(points: Tensor<3>, with_derivatives: bool) -> Jet<4> {
    let [b, n, _] = points.dims();
    let value = points.unsqueeze_dim::<4>(2);
    if !with_derivatives {
        return Jet::new(value);
    }
    let eye = Tensor::<2>::eye(3, &value.device())
        .reshape([1, 1, 3, 3])
        .expand([b, n, 3, 3]);
    Jet::from_parts(value, Some(eye))
}
