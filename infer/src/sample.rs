//! New faces from the learnt code distributions (supplement, "sampling"):
//! a Gaussian fitted to the training codes, one for z_id (one code per
//! identity) and one for z_exp (one per non-neutral scan), with its
//! principal components from the eigen-decomposition of the small Gram
//! matrix (there are far fewer codes than dimensions).
use crate::baseline::linalg::symmetric_eigen;
use crate::codes::{FaceCodes, Origin};
use crate::trained::TrainedModel;
use anyhow::{Result, bail};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// mean + sum_k sigma_k c_k u_k.
#[derive(Debug, Clone)]
pub struct CodeGaussian {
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
    pub identity: CodeGaussian,
    pub expression: CodeGaussian,
}

impl CodeSpace {
    pub fn of(model: &TrainedModel) -> Result<Self> {
        let all = model.all_training_codes()?;
        let mut ids: Vec<(String, Vec<f32>)> = vec![];
        for c in &all {
            let id = c.name.split('/').next().unwrap_or_default().to_string();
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
                .map_err(|e| anyhow::anyhow!("identity codes of {}: {e}", model.run.display()))?,
            expression: CodeGaussian::fit(&exps)
                .map_err(|e| anyhow::anyhow!("expression codes of {}: {e}", model.run.display()))?,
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
}
