//! Jets: values carried together with their derivatives with respect to a 3-D point.
//!
//! Burn has no higher-order autodiff, yet the normal and eikonal losses need grad_p f inside the
//! loss. So every layer maps (value, d value / d p) to (value, d value / d p) with ordinary tensor
//! ops, and first-order autodiff differentiates the whole thing.
//!
//! Layout: the value and the derivatives are two tensors of the same rank with a row axis, of
//! size 1 in the value and 3 (d/dp_x, d/dp_y, d/dp_z) in the derivatives: `[B, R, N, C]` for
//! points, `[B, G, R, N, C]` inside a group of mini-nets. Keeping them apart (rather than
//! stacking the rows in one tensor) saves the slicing and concatenation copies that dominated a
//! profile; putting the row axis before the points makes each broadcast of a value-sized slope
//! over the three rows a run of N C contiguous elements. Derivatives may also be broadcast
//! (size 1 on some axes, e.g. the seed's identity): they grow to full size at the first op that
//! needs it. Without derivatives (`None`) the same code is the plain evaluation, for meshing.

use burn::tensor::Tensor;

/// A value and, optionally, its derivatives with respect to the point.
#[derive(Clone, Debug)]
pub struct Jet<const D: usize> {
    /// The value, row axis of size 1 (e.g. `[B, 1, N, C]`).
    pub value: Tensor<D>,
    /// d value / d p, row axis of size 3 (possibly broadcast); `None`: plain evaluation.
    pub derivatives: Option<Tensor<D>>,
}

impl<const D: usize> Jet<D> {
    /// A jet of this value and derivatives.
    pub fn new(value: Tensor<D>, derivatives: Option<Tensor<D>>) -> Self {
        Self { value, derivatives }
    }

    /// A quantity that does not depend on the point (derivatives zero, not stored).
    pub fn constant(value: Tensor<D>) -> Self {
        Self::new(value, None)
    }

    /// Whether the jet carries derivatives.
    pub fn has_derivatives(&self) -> bool {
        self.derivatives.is_some()
    }

    /// Applies the same shape operation to value and derivatives (given its row count).
    pub fn map_parts<const D2: usize>(self, f: impl Fn(Tensor<D>, usize) -> Tensor<D2>) -> Jet<D2> {
        Jet::new(f(self.value, 1), self.derivatives.map(|d| f(d, 3)))
    }

    /// Channels `start..start + len`.
    pub fn channels(&self, start: usize, len: usize) -> Self {
        let narrow = |t: &Tensor<D>| t.clone().narrow(D - 1, start, len);
        Self::new(narrow(&self.value), self.derivatives.as_ref().map(narrow))
    }

    /// Concatenation along the channels (derivatives broadcast to full size where needed).
    pub fn cat_channels(jets: Vec<Self>) -> Self {
        let any = jets.iter().any(|j| j.has_derivatives());
        let derivatives = any.then(|| {
            let full = full_derivative_dims(&jets);
            let parts = jets
                .iter()
                .map(|j| {
                    let mut dims = full;
                    dims[D - 1] = j.value.dims()[D - 1];
                    match &j.derivatives {
                        Some(d) => d.clone().expand(dims),
                        None => Tensor::zeros(dims, &j.value.device()),
                    }
                })
                .collect();
            Tensor::cat(parts, D - 1)
        });
        Self::new(
            Tensor::cat(jets.into_iter().map(|j| j.value).collect(), D - 1),
            derivatives,
        )
    }

    /// Applies a scalar function elementwise: `f` returns (f(u), f'(u)) from the value u.
    /// Derivatives follow the chain rule: f'(u) du.
    pub fn map(self, f: impl FnOnce(Tensor<D>) -> (Tensor<D>, Tensor<D>)) -> Self {
        let (value, slope) = f(self.value);
        let derivatives = self.derivatives.map(|d| d * slope);
        Self::new(value, derivatives)
    }

    /// Applies a scalar function: only f without derivatives (the plain evaluation), else (f, f').
    fn map_lazy(
        self,
        value_only: impl FnOnce(Tensor<D>) -> Tensor<D>,
        with_slope: impl FnOnce(Tensor<D>) -> (Tensor<D>, Tensor<D>),
    ) -> Self {
        if self.has_derivatives() {
            self.map(with_slope)
        } else {
            Self::new(value_only(self.value), None)
        }
    }

    /// sin(omega u) by the fused op ([`crate::sine`]) or, `fused = false`, Burn's sin and cos.
    pub fn sine_with(self, omega: f64, fused: bool) -> Self {
        if !fused {
            return self.sine(omega);
        }
        let scaled = if omega == 1.0 {
            self
        } else {
            self.scale(omega)
        };
        // d sin(omega u) = cos(omega u) d(omega u): the scaled jet carries d(omega u).
        scaled.map_lazy(crate::sine::sine, crate::sine::sine_and_cosine)
    }

    /// sin(omega u): the SIREN activation. sin and cos are computed once, on the value only.
    pub fn sine(self, omega: f64) -> Self {
        if omega == 1.0 {
            return self.map_lazy(|u| u.sin(), |u| (u.clone().sin(), u.cos()));
        }
        self.map_lazy(
            |u| u.mul_scalar(omega).sin(),
            |u| {
                let a = u.mul_scalar(omega);
                (a.clone().sin(), a.cos().mul_scalar(omega))
            },
        )
    }

    /// max(u, 0); derivative 1 or 0.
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
        let w = burn::tensor::activation::softmax(self.value, D - 1);
        let derivatives = self.derivatives.map(|d| {
            let inner = (d.clone() * w.clone()).sum_dim(D - 1);
            w.clone() * (d - inner)
        });
        Self::new(w, derivatives)
    }

    /// Layer normalisation over the channels, with per-channel gain `gamma` and `beta` (`[C]`,
    /// broadcast). Derivative: gamma / sigma (du - mean(du) - y mean(y du)).
    pub fn layer_norm(self, gamma: Tensor<1>, beta: Tensor<1>, eps: f64) -> Self {
        let channels = self.value.dims()[D - 1];
        let mut shape = [1; D];
        shape[D - 1] = channels;
        let gamma = gamma.reshape(shape);
        let beta = beta.reshape(shape);
        let u = self.value;
        let centred = u.clone() - u.mean_dim(D - 1);
        let variance = centred.clone().square().mean_dim(D - 1);
        let inv_sigma = variance.add_scalar(eps).sqrt().recip();
        let y = centred * inv_sigma.clone();
        let derivatives = self.derivatives.map(|d| {
            let mean_d = d.clone().mean_dim(D - 1);
            let mean_yd = (d.clone() * y.clone()).mean_dim(D - 1);
            (d - mean_d - y.clone() * mean_yd) * (inv_sigma * gamma.clone())
        });
        Self::new(y * gamma + beta, derivatives)
    }

    /// `factor` u, value and derivatives alike.
    pub fn scale(self, factor: f64) -> Self {
        Self::new(
            self.value.mul_scalar(factor),
            self.derivatives.map(|d| d.mul_scalar(factor)),
        )
    }

    /// Sum over an axis other than the row axis (broadcast derivatives are expanded first).
    pub fn sum_dim(self, dim: usize) -> Self {
        let full = self.value.dims()[dim];
        let derivatives = self.derivatives.map(|d| {
            let mut dims = d.dims();
            if dims[dim] != full {
                dims[dim] = full;
                d.expand(dims).sum_dim(dim)
            } else {
                d.sum_dim(dim)
            }
        });
        Self::new(self.value.sum_dim(dim), derivatives)
    }

    /// Cross product of two 3-vector jets (channels = 3), with the product rule.
    pub fn cross(self, other: Self) -> Self {
        let (a, b) = (self.value, other.value);
        let derivatives = match (self.derivatives, other.derivatives) {
            (Some(da), Some(db)) => Some(cross(da, b.clone()) + cross(a.clone(), db)),
            (Some(da), None) => Some(cross(da, b.clone())),
            (None, Some(db)) => Some(cross(a.clone(), db)),
            (None, None) => None,
        };
        Self::new(cross(a, b), derivatives)
    }

    /// Inner product over the channels: a scalar jet (channels = 1).
    pub fn dot(self, other: Self) -> Self {
        (self * other).sum_channels()
    }

    /// The sum of the channels (channels = 1), added one narrowed channel at a time.
    ///
    /// Not `sum_dim`, because of a bug of Burn 0.22.1's CubeCL backend (wgpu): `sum_dim` over an
    /// axis of size 1 reads the wrong elements when that axis is not innermost in memory, e.g.
    /// `[1, 2, 2, 3].permute([1, 3, 2, 0]).sum_dim(3)` (`tests/wgpu_minimal.rs`). Autodiff's
    /// backward of `sum_dim` is such a sum over the kept axis of its incoming gradient, and on
    /// wgpu that gradient often has that layout: an elementwise op with a permuted operand (the
    /// `swap_dims` of the input gradients) writes in that operand's memory order, size-1 axes
    /// outermost. Through the template sphere's |p - c| this made wgpu's parameter gradients of
    /// the normal and eikonal losses wrong by more than 100% (`tests/backends.rs`).
    pub fn sum_channels(self) -> Self {
        let channels = self.value.dims()[D - 1];
        (1..channels).fold(self.channels(0, 1), |sum, i| sum + self.channels(i, 1))
    }
}

/// The broadcast shape of the derivatives of several jets (with derivatives).
fn full_derivative_dims<const D: usize>(jets: &[Jet<D>]) -> [usize; D] {
    let mut dims = [1; D];
    for j in jets {
        let shape = match &j.derivatives {
            Some(d) => d.dims(),
            None => continue,
        };
        for (a, s) in dims.iter_mut().zip(shape) {
            *a = (*a).max(s);
        }
    }
    // Non-row axes follow the values.
    for j in jets {
        for (i, (a, v)) in dims.iter_mut().zip(j.value.dims()).enumerate() {
            if i != D - 1 && v > *a && v > 1 {
                *a = v;
            }
        }
    }
    dims
}

/// Adds two optional derivatives (None: zero).
fn add_derivatives<const D: usize>(
    a: Option<Tensor<D>>,
    b: Option<Tensor<D>>,
) -> Option<Tensor<D>> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a + b),
        (a, None) => a,
        (None, b) => b,
    }
}

impl<const D: usize> std::ops::Mul for Jet<D> {
    type Output = Self;
    /// Product rule, with broadcasting: value a b, derivatives a' b + a b'.
    fn mul(self, other: Self) -> Self {
        let (a, b) = (self.value, other.value);
        let derivatives = add_derivatives(
            self.derivatives.map(|da| da * b.clone()),
            other.derivatives.map(|db| db * a.clone()),
        );
        Self::new(a * b, derivatives)
    }
}

impl<const D: usize> std::ops::Add for Jet<D> {
    type Output = Self;
    fn add(self, other: Self) -> Self {
        Self::new(
            self.value + other.value,
            add_derivatives(self.derivatives, other.derivatives),
        )
    }
}

impl<const D: usize> std::ops::Sub for Jet<D> {
    type Output = Self;
    fn sub(self, other: Self) -> Self {
        let negated = other.derivatives.map(|d| d.neg());
        Self::new(
            self.value - other.value,
            add_derivatives(self.derivatives, negated),
        )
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

/// The jet of the point itself, `[B, 1, N, 3]`, with derivatives the identity (broadcast,
/// `[1, 3, 1, 3]`). Seeds a block's Jacobian at its input.
pub fn seed(points: Tensor<3>, with_derivatives: bool) -> Jet<4> {
    let value = points.unsqueeze_dim::<4>(1);
    let derivatives =
        with_derivatives.then(|| Tensor::<2>::eye(3, &value.device()).reshape([1, 3, 1, 3]));
    Jet::new(value, derivatives)
}
