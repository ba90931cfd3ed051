//! New faces from the learnt code distributions (supplement, "sampling"):
//! a Gaussian fitted to the training codes, one for z_id (one code per
//! identity) and one for z_exp (one per non-neutral scan), with its
//! principal components from the eigen-decomposition of the small Gram
//! matrix (there are far fewer codes than dimensions).
use crate::codes::{FaceCodes, Origin};
use crate::trained::TrainedModel;
use imface_eval::baseline::linalg::symmetric_eigen;
use imface_run::error::{Result, bail};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// mean + sum_k sigma_k c_k u_k.
#[derive(Debug, Clone)]
pub struct CodeGaussian {
    /// The codes' mean.
    pub mean: Vec<f64>,
    /// Unit principal directions, by decreasing variance.
    pub components: Vec<Vec<f64>>,
    /// Standard deviation along each component.
    pub sigmas: Vec<f64>,
}

impl CodeGaussian {
    /// The Gaussian of `codes` (rows of equal length), keeping components
    /// whose variance exceeds 1e-12 of the largest.
    pub fn fit(codes: &[Vec<f32>]) -> Result<Self> {
        let n = codes.len();
        if n < 2 {
            bail!("a Gaussian needs at least 2 codes, got {n}");
        }
        let d = codes[0].len();
        let mut mean = vec![0.0; d];
        for c in codes {
            for (m, x) in mean.iter_mut().zip(c) {
                *m += *x as f64 / n as f64;
            }
        }
        let centred: Vec<Vec<f64>> = codes
            .iter()
            .map(|c| c.iter().zip(&mean).map(|(x, m)| *x as f64 - m).collect())
            .collect();
        if n > d {
            return Ok(Self::from_covariance(mean, &centred));
        }
        // Gram matrix G = X X^T / (n - 1); its eigenvectors v give the covariance's u = X^T v / |.|.
        let mut gram = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..=i {
                let g: f64 = centred[i].iter().zip(&centred[j]).map(|(a, b)| a * b).sum();
                gram[i * n + j] = g / (n - 1) as f64;
                gram[j * n + i] = g / (n - 1) as f64;
            }
        }
        let (values, vectors) = symmetric_eigen(gram, n);
        let top = values.first().copied().unwrap_or(0.0).max(0.0);
        let mut components = vec![];
        let mut sigmas = vec![];
        for (value, v) in values.iter().zip(&vectors) {
            if *value <= 1e-12 * top || *value <= 0.0 {
                continue;
            }
            let mut u = vec![0.0; d];
            for (vi, row) in v.iter().zip(&centred) {
                for (uk, x) in u.iter_mut().zip(row) {
                    *uk += vi * x;
                }
            }
            let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm == 0.0 {
                continue;
            }
            components.push(u.into_iter().map(|x| x / norm).collect());
            sigmas.push(value.sqrt());
        }
        Ok(Self {
            mean,
            components,
            sigmas,
        })
    }

    /// More codes than dimensions (a model trained on thousands of scans): the `d x d`
    /// covariance is the smaller matrix to decompose.
    fn from_covariance(mean: Vec<f64>, centred: &[Vec<f64>]) -> Self {
        let (n, d) = (centred.len(), mean.len());
        let mut cov = vec![0.0; d * d];
        for row in centred {
            for i in 0..d {
                for j in 0..=i {
                    cov[i * d + j] += row[i] * row[j] / (n - 1) as f64;
                }
            }
        }
        for i in 0..d {
            for j in 0..i {
                cov[j * d + i] = cov[i * d + j];
            }
        }
        let (values, vectors) = symmetric_eigen(cov, d);
        let top = values.first().copied().unwrap_or(0.0).max(0.0);
        let (mut components, mut sigmas) = (vec![], vec![]);
        for (value, u) in values.into_iter().zip(vectors) {
            if value > 1e-12 * top && value > 0.0 {
                components.push(u);
                sigmas.push(value.sqrt());
            }
        }
        Self {
            mean,
            components,
            sigmas,
        }
    }

    /// Mean variance per dimension, trace(Sigma) / d.
    pub fn mean_variance(&self) -> f64 {
        self.sigmas.iter().map(|s| s * s).sum::<f64>() / self.mean.len() as f64
    }

    /// The row-major `d x d` matrix `M = v^2 (Sigma_s)^-1` of the shrunk covariance
    /// `Sigma_s = (1 - shrinkage) Sigma + shrinkage v^2 I`, `v^2` the mean variance, so that
    /// `(z - mean)^T M (z - mean) / d` is a Mahalanobis prior on the scale of the isotropic
    /// `|z|^2 / d` (the two agree when the codes are isotropic around 0). Shrinkage keeps it
    /// finite where there are fewer codes than dimensions (every identity code of a model
    /// trained on fewer than 128 people), `0 < shrinkage <= 1`.
    pub fn precision(&self, shrinkage: f64) -> Vec<f64> {
        let d = self.mean.len();
        let v2 = self.mean_variance().max(1e-30);
        let floor = shrinkage * v2;
        let mut m = vec![0.0; d * d];
        for i in 0..d {
            m[i * d + i] = v2 / floor;
        }
        // Along each component the eigenvalue is (1 - s) sigma^2 + s v^2 instead of s v^2.
        for (u, s) in self.components.iter().zip(&self.sigmas) {
            let c = v2 / ((1.0 - shrinkage) * s * s + floor) - v2 / floor;
            for i in 0..d {
                for j in 0..d {
                    m[i * d + j] += c * u[i] * u[j];
                }
            }
        }
        m
    }

    /// mean + sum_k coefficients[k] sigma_k u_k (missing coefficients are 0).
    pub fn at(&self, coefficients: &[f64]) -> Vec<f32> {
        let mut z = self.mean.clone();
        for ((c, u), s) in coefficients.iter().zip(&self.components).zip(&self.sigmas) {
            for (zk, uk) in z.iter_mut().zip(u) {
                *zk += c * s * uk;
            }
        }
        z.into_iter().map(|x| x as f32).collect()
    }

    /// A random code: standard normal coefficients on every component.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> Vec<f32> {
        let c: Vec<f64> = (0..self.components.len())
            .map(|_| StandardNormal.sample(rng))
            .collect();
        self.at(&c)
    }
}

/// The Gaussians of a model's identity and expression codes.
pub struct CodeSpace {
    /// Of z_id, one code per training identity.
    pub identity: CodeGaussian,
    /// Of z_exp, one code per non-neutral training scan.
    pub expression: CodeGaussian,
}

impl CodeSpace {
    /// The Gaussians of `model`'s training codes.
    pub fn of(model: &TrainedModel) -> Result<Self> {
        let all = model.all_training_codes()?;
        let mut ids: Vec<(String, Vec<f32>)> = vec![];
        for c in &all {
            let id = imface_data::scan_id::ScanId::identity_of(&c.name).to_string();
            if !ids.iter().any(|(i, _)| *i == id) {
                ids.push((id, c.z_id.clone()));
            }
        }
        let exps: Vec<Vec<f32>> = all
            .iter()
            .filter(|c| !c.neutral)
            .map(|c| c.z_exp.clone())
            .collect();
        let ids: Vec<Vec<f32>> = ids.into_iter().map(|(_, z)| z).collect();
        Ok(Self {
            identity: CodeGaussian::fit(&ids)
                .map_err(|e| imface_run::err!("identity codes of {}: {e}", model.run.display()))?,
            expression: CodeGaussian::fit(&exps).map_err(|e| {
                imface_run::err!("expression codes of {}: {e}", model.run.display())
            })?,
        })
    }

    /// A face from coefficients on the two Gaussians.
    pub fn face(
        &self,
        model: &TrainedModel,
        name: &str,
        identity: &[f64],
        expression: &[f64],
    ) -> FaceCodes {
        FaceCodes::new(
            model,
            name,
            false,
            self.expression.at(expression),
            self.identity.at(identity),
            Origin::Sample,
        )
    }

    /// `count` random faces, seeded.
    pub fn random_faces(&self, model: &TrainedModel, count: usize, seed: u64) -> Vec<FaceCodes> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|i| {
                let z_id = self.identity.sample(&mut rng);
                let z_exp = self.expression.sample(&mut rng);
                FaceCodes::new(
                    model,
                    &format!("sample_{i:03}"),
                    false,
                    z_exp,
                    z_id,
                    Origin::Sample,
                )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_covariance() {
        // Codes spread along two known orthogonal directions with sigmas 3 and 1.
        let d = 6;
        let u1: Vec<f64> = vec![0.6, 0.8, 0.0, 0.0, 0.0, 0.0];
        let u2: Vec<f64> = vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let mean = [1.0, -1.0, 0.5, 0.0, 2.0, 0.0];
        let coeffs = [(-3.0, 1.0), (3.0, 1.0), (-3.0, -1.0), (3.0, -1.0)];
        let codes: Vec<Vec<f32>> = coeffs
            .iter()
            .map(|(a, b)| {
                (0..d)
                    .map(|k| (mean[k] + a * u1[k] + b * u2[k]) as f32)
                    .collect()
            })
            .collect();
        let g = CodeGaussian::fit(&codes).unwrap();
        assert_eq!(g.components.len(), 2);
        // Sample std with n - 1: sqrt(4 * 9 / 3) and sqrt(4 / 3).
        assert!((g.sigmas[0] - 12f64.sqrt()).abs() < 1e-5, "{:?}", g.sigmas);
        assert!((g.sigmas[1] - (4.0f64 / 3.0).sqrt()).abs() < 1e-5);
        let dot: f64 = g.components[0].iter().zip(&u1).map(|(a, b)| a * b).sum();
        assert!((dot.abs() - 1.0).abs() < 1e-6);
        for (m, e) in g.mean.iter().zip(mean) {
            assert!((m - e).abs() < 1e-6);
        }
        let at = g.at(&[1.0]);
        let expect: Vec<f64> = (0..d)
            .map(|k| mean[k] + g.sigmas[0] * g.components[0][k])
            .collect();
        for (a, e) in at.iter().zip(expect) {
            assert!((*a as f64 - e).abs() < 1e-5);
        }
        assert!(CodeGaussian::fit(&codes[..1]).is_err());
    }

    /// Codes from a fixed pseudo-random stream (a linear congruential generator, so the test
    /// depends on nothing else), `n` of dimension `d`, spread more along the first axes.
    fn lcg_codes(n: usize, d: usize) -> Vec<Vec<f32>> {
        let mut state = 12345u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        (0..n)
            .map(|_| {
                (0..d)
                    .map(|k| (next() * (d - k) as f64 + 0.1) as f32)
                    .collect()
            })
            .collect()
    }

    #[test]
    fn many_codes_give_the_covariance_that_few_codes_give() {
        // n > d takes the d x d covariance, n <= d the Gram matrix; both must give the same
        // Gaussian of the same codes. Checked through the covariance they rebuild.
        let d = 5;
        let codes = lcg_codes(9, d);
        let by_cov = CodeGaussian::fit(&codes).unwrap();
        let padded: Vec<Vec<f32>> = codes
            .iter()
            .map(|c| {
                c.iter()
                    .copied()
                    .chain(std::iter::repeat_n(0.0, 20))
                    .collect()
            })
            .collect();
        let by_gram = CodeGaussian::fit(&padded).unwrap();
        let cov = |g: &CodeGaussian, i: usize, j: usize| -> f64 {
            g.components
                .iter()
                .zip(&g.sigmas)
                .map(|(u, s)| s * s * u[i] * u[j])
                .sum()
        };
        // Direct sample covariance, the independent reference.
        let n = codes.len() as f64;
        let mean: Vec<f64> = (0..d)
            .map(|k| codes.iter().map(|c| c[k] as f64).sum::<f64>() / n)
            .collect();
        for i in 0..d {
            for j in 0..d {
                let direct: f64 = codes
                    .iter()
                    .map(|c| (c[i] as f64 - mean[i]) * (c[j] as f64 - mean[j]))
                    .sum::<f64>()
                    / (n - 1.0);
                assert!((cov(&by_cov, i, j) - direct).abs() < 1e-5, "cov {i} {j}");
                assert!((cov(&by_gram, i, j) - direct).abs() < 1e-5, "gram {i} {j}");
            }
        }
    }

    #[test]
    fn precision_inverts_the_shrunk_covariance() {
        // Fewer codes than dimensions: Sigma is singular, the shrunk one is not.
        let d = 6;
        let codes = lcg_codes(4, d);
        let g = CodeGaussian::fit(&codes).unwrap();
        assert!(g.components.len() < d);
        let shrinkage = 0.2;
        let m = g.precision(shrinkage);
        let v2 = g.mean_variance();
        let sigma_s = |i: usize, j: usize| -> f64 {
            let cov: f64 = g
                .components
                .iter()
                .zip(&g.sigmas)
                .map(|(u, s)| s * s * u[i] * u[j])
                .sum();
            (1.0 - shrinkage) * cov + if i == j { shrinkage * v2 } else { 0.0 }
        };
        for i in 0..d {
            for j in 0..d {
                let prod: f64 = (0..d).map(|k| m[i * d + k] * sigma_s(k, j)).sum();
                let expect = if i == j { v2 } else { 0.0 };
                assert!(
                    (prod - expect).abs() < 1e-9 * v2.max(1.0),
                    "{i} {j}: {prod}"
                );
            }
        }
        // Isotropic codes around 0 give the isotropic prior: M = I for any shrinkage.
        let iso: Vec<Vec<f32>> = (0..2 * d)
            .map(|k| {
                (0..d)
                    .map(|i| {
                        if i == k % d {
                            if k < d { 1.0 } else { -1.0 }
                        } else {
                            0.0
                        }
                    })
                    .collect()
            })
            .collect();
        let m = CodeGaussian::fit(&iso).unwrap().precision(0.3);
        for i in 0..d {
            for j in 0..d {
                let expect = if i == j { 1.0 } else { 0.0 };
                assert!(
                    (m[i * d + j] - expect).abs() < 1e-9,
                    "iso {i} {j}: {}",
                    m[i * d + j]
                );
            }
        }
    }
}
