//! The generated weights of a scan: the last-layer biases of ExpNet's and IDNet's
//! hypernetworks, whose output is the mini-net weights generated from the codes. Shifting those
//! biases shifts the weights every code generates, so a per-scan shift is a per-scan change of
//! the mini-nets that leaves the template, fusion and landmark nets the shared model's.
//!
//! A refinement (`refine.rs`) moves them on one scan after its codes are fitted. A joint fit
//! (`refine.joint`) moves them together with the codes at every step of the fit, a shift per
//! scan of the group, [`GeneratedShift`]: a bank bias is `[G, 1, out]` and its hypernet's
//! output `[G, B, out]` for B scans, so a bias of `[G, B, out]` broadcasts the same way and
//! gives each scan its own, with no change to the network's forward. Which biases, in which
//! order: [`ImFace::generated_biases_mut`].
use burn::module::{Module, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use imface_model::imface::ImFace;

/// `net` with `shifts` (one `[G, 1, out]` per bias of [`ImFace::generated_biases_mut`]) added to its
/// generated-weight biases: a scan's network after a joint fit.
pub(crate) fn shifted(mut net: ImFace, shifts: &[Tensor<3>]) -> ImFace {
    for (bias, shift) in net.generated_biases_mut().into_iter().zip(shifts) {
        let value = bias.val() + shift.clone();
        *bias = Param::initialized(bias.id, value);
    }
    net
}

/// One shift of the generated-weight biases per scan of a group, trained with its codes:
/// `[G, S, out]` per bias of [`ImFace::generated_biases_mut`], zero at first (the shared network).
#[derive(Module, Debug)]
pub(crate) struct GeneratedShift {
    shifts: Vec<Param<Tensor<3>>>,
}

impl GeneratedShift {
    /// Zero shifts for `scans` scans of `net`'s biases, trainable on the autodiff device `ad`.
    pub(crate) fn zeros(net: &ImFace, scans: usize, ad: &Device) -> Self {
        let mut net = net.clone();
        let shifts = net
            .generated_biases_mut()
            .into_iter()
            .map(|b| {
                let [g, _, out] = b.val().dims();
                Param::from_tensor(Tensor::<3>::zeros([g, scans, out], ad))
            })
            .collect();
        Self { shifts }.train()
    }

    /// `net` (on the autodiff device) with scans `first..first + len` of the shifts added to
    /// its biases: the network a part of the group's step runs, its biases `[G, len, out]`.
    pub(crate) fn apply(&self, mut net: ImFace, first: usize, len: usize) -> ImFace {
        for (bias, shift) in net.generated_biases_mut().into_iter().zip(&self.shifts) {
            let value = bias.val() + shift.val().narrow(1, first, len);
            // A fresh id: the sum is not a parameter of the network, only what it reads.
            *bias = Param::initialized(ParamId::new(), value);
        }
        net
    }

    /// Scan `i`'s shifts, `[G, 1, out]` each, on the plain device `plain`.
    pub(crate) fn scan(&self, i: usize, plain: &Device) -> Vec<Tensor<3>> {
        self.shifts
            .iter()
            .map(|s| Tensor::from_data(s.val().narrow(1, i, 1).into_data(), plain))
            .collect()
    }

    /// The shifts' values, each with its shape, for a running sum (`ShiftSums`).
    fn values(&self) -> impl Iterator<Item = (Vec<f32>, [usize; 3])> + '_ {
        self.shifts.iter().map(|s| {
            let v = s.val();
            let dims = v.dims();
            (v.try_into_vec_as::<f32>().expect("float data"), dims)
        })
    }

    /// The shifts' gradients, taken out of `grads` (which then holds the codes' alone).
    pub(crate) fn take_grads(&self, grads: &mut GradientsParams) -> GradientsParams {
        let mut own = GradientsParams::new();
        for s in &self.shifts {
            if let Some(g) = grads.remove::<3>(s.id) {
                own.register::<3>(s.id, g);
            }
        }
        own
    }
}

/// The running sums of a joint fit's shifts over the averaged steps (`average_tail`), in f64
/// like the codes' (`CodeSums`), so that the network returned is the average's as its codes are.
#[derive(Default)]
pub(crate) struct ShiftSums {
    sums: Vec<(Vec<f64>, [usize; 3])>,
}

impl ShiftSums {
    /// Adds `shift`'s values.
    pub(crate) fn add(&mut self, shift: &GeneratedShift) {
        let first = self.sums.is_empty();
        for (k, (v, dims)) in shift.values().enumerate() {
            if first {
                self.sums.push((vec![0.0; v.len()], dims));
            }
            for (a, x) in self.sums[k].0.iter_mut().zip(v) {
                *a += x as f64;
            }
        }
    }

    /// The mean of `count` added shifts, trainable on the autodiff device `ad`.
    pub(crate) fn mean(&self, count: usize, ad: &Device) -> GeneratedShift {
        let shifts = self
            .sums
            .iter()
            .map(|(sum, dims)| {
                let mean: Vec<f32> = sum.iter().map(|a| (a / count as f64) as f32).collect();
                Param::from_tensor(Tensor::<3>::from_data(TensorData::new(mean, *dims), ad))
            })
            .collect();
        GeneratedShift { shifts }.train()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imface_model::backend::{BackendKind, Precision, device};
    use imface_model::config::ModelConfig;

    /// Deterministic values in (-a, a) of `shape`.
    fn wave<const D: usize>(shape: [usize; D], f: f64, a: f64, dev: &Device) -> Tensor<D> {
        let n: usize = shape.iter().product();
        let v: Vec<f64> = (0..n).map(|k| a * ((k as f64 + 1.0) * f).sin()).collect();
        Tensor::from_data(TensorData::new(v, shape), dev)
    }

    /// The point of a per-scan shift: a group whose biases carry one shift per scan reads
    /// every scan as that scan's own shifted network does alone, and a part of the group
    /// (`apply`'s `first, len`) reads its scans the same way.
    #[test]
    fn a_group_with_a_shift_per_scan_reads_each_scan_with_its_own_shifted_network() {
        let dev = device(BackendKind::Flex, Precision::F64).unwrap();
        let net = ImFace::new(&ModelConfig::tiny(), &dev);
        let (s, n, d) = (3, 7, 4);
        let mut plain = net.clone();
        let shifts = plain
            .generated_biases_mut()
            .into_iter()
            .enumerate()
            .map(|(k, b)| {
                let [g, _, out] = b.val().dims();
                Param::from_tensor(wave([g, s, out], 0.37 + 0.11 * k as f64, 0.3, &dev))
            })
            .collect::<Vec<_>>();
        assert!(
            shifts.len() >= 4,
            "IDNet and ExpNet each generate weights and biases"
        );
        let shift = GeneratedShift { shifts };
        let points = wave([s, n, 3], 0.71, 0.6, &dev);
        let z_exp = wave([s, d], 1.3, 0.05, &dev);
        let z_id = wave([s, d], 0.9, 0.05, &dev);
        let neutral = [false, true, false];
        let values = |t: Tensor<2>| t.try_into_vec_as::<f64>().unwrap();
        let group = values(shift.apply(net.clone(), 0, s).sdf(
            points.clone(),
            z_exp.clone(),
            z_id.clone(),
            &neutral,
        ));
        let unshifted = values(net.sdf(points.clone(), z_exp.clone(), z_id.clone(), &neutral));
        let moved = group
            .iter()
            .zip(&unshifted)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(moved > 1e-3, "the shifts should change the field ({moved})");
        let part = values(shift.apply(net.clone(), 1, 2).sdf(
            points.clone().narrow(0, 1, 2),
            z_exp.clone().narrow(0, 1, 2),
            z_id.clone().narrow(0, 1, 2),
            &neutral[1..],
        ));
        for i in 0..s {
            let alone = values(shifted(net.clone(), &shift.scan(i, &dev)).sdf(
                points.clone().narrow(0, i, 1),
                z_exp.clone().narrow(0, i, 1),
                z_id.clone().narrow(0, i, 1),
                &neutral[i..=i],
            ));
            for k in 0..n {
                let g = group[i * n + k];
                assert!(
                    (g - alone[k]).abs() < 1e-12,
                    "scan {i}: {g} in the group, {} alone",
                    alone[k]
                );
                if i > 0 {
                    let p = part[(i - 1) * n + k];
                    assert!((p - alone[k]).abs() < 1e-12, "scan {i}: {p} in a part");
                }
            }
        }
    }
}
