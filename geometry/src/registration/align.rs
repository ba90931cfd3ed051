//! Rigid alignment to the frontal frame from the five landmarks: the
//! least-squares rotation (and translation, and optionally uniform scale)
//! taking the scan's landmarks onto the reference, by Horn's closed form
//! (the rotation is the top eigenvector of a symmetric 4x4 matrix, found by
//! Jacobi sweeps: exact, no SVD crate needed, never a reflection).
use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// x -> scale * rotation * x + translation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Similarity {
    /// Unit quaternion of the rotation.
    pub rotation: DQuat,
    /// Added after rotating and scaling.
    pub translation: DVec3,
    /// Uniform scale (1 for a rigid transform).
    pub scale: f64,
}

impl Similarity {
    /// The transform that leaves every point where it is.
    pub const IDENTITY: Self = Self {
        rotation: DQuat::IDENTITY,
        translation: DVec3::ZERO,
        scale: 1.0,
    };

    /// The transformed point, scale * rotation * p + translation.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation * p) + self.translation
    }

    /// `other` after `self`.
    pub fn then(&self, other: &Similarity) -> Similarity {
        Similarity {
            rotation: other.rotation * self.rotation,
            translation: other.apply(self.translation),
            scale: other.scale * self.scale,
        }
    }

    /// The transform that undoes this one (`inverse().apply(apply(p)) == p`).
    pub fn inverse(&self) -> Similarity {
        let rotation = self.rotation.inverse();
        Similarity {
            rotation,
            translation: -(rotation * self.translation) / self.scale,
            scale: 1.0 / self.scale,
        }
    }

    /// The linear part, scale * rotation, as a 3x3 matrix.
    pub fn matrix(&self) -> DMat3 {
        DMat3::from_quat(self.rotation) * self.scale
    }
}

/// The transform minimising sum |T(source_i) - target_i|^2.
pub fn fit(source: &[DVec3], target: &[DVec3], with_scale: bool) -> Similarity {
    assert_eq!(source.len(), target.len());
    let n = source.len() as f64;
    let cs = source.iter().copied().sum::<DVec3>() / n;
    let ct = target.iter().copied().sum::<DVec3>() / n;
    // Cross-covariance S[i][j] = sum a_i b_j of the centred points.
    let mut s = [[0.0; 3]; 3];
    for (a, b) in source.iter().zip(target) {
        let (a, b) = (*a - cs, *b - ct);
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += a[i] * b[j];
            }
        }
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let m = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let q = top_eigenvector(m);
    let rotation = DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize();
    let scale = if with_scale {
        let num: f64 = source
            .iter()
            .zip(target)
            .map(|(a, b)| (*b - ct).dot(rotation * (*a - cs)))
            .sum();
        let den: f64 = source.iter().map(|a| (*a - cs).length_squared()).sum();
        if den > 0.0 { num / den } else { 1.0 }
    } else {
        1.0
    };
    Similarity {
        rotation,
        translation: ct - scale * (rotation * cs),
        scale,
    }
}

/// Eigenvector of the largest eigenvalue of a symmetric 4x4 matrix (cyclic
/// Jacobi rotations until the off-diagonal part vanishes).
fn top_eigenvector(mut a: [[f64; 4]; 4]) -> [f64; 4] {
    let mut v = [[0.0; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..50 {
        let off: f64 = (0..4)
            .flat_map(|i| (0..4).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let scale: f64 = (0..4).map(|i| a[i][i] * a[i][i]).sum::<f64>() + off;
        if off <= 1e-30 * scale.max(1e-300) {
            break;
        }
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                let (row_p, row_q) = (a[p], a[q]);
                for k in 0..4 {
                    a[p][k] = c * row_p[k] - s * row_q[k];
                    a[q][k] = s * row_p[k] + c * row_q[k];
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let best = (0..4).max_by(|&i, &j| a[i][i].total_cmp(&a[j][j])).unwrap();
    [v[0][best], v[1][best], v[2][best], v[3][best]]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points() -> Vec<DVec3> {
        vec![
            DVec3::new(-44.6, 30.3, -44.7),
            DVec3::new(44.6, 30.3, -44.7),
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(-25.3, -39.3, -28.8),
            DVec3::new(25.3, -39.3, -28.8),
        ]
    }

    #[test]
    fn recovers_known_rotations_translations_and_scales() {
        let axes = [
            DVec3::new(0.3, -1.0, 0.2),
            DVec3::X,
            DVec3::new(1.0, 1.0, 1.0),
        ];
        for (k, axis) in axes.iter().enumerate() {
            for angle in [0.0, 0.4, 2.0, 3.1] {
                let truth = Similarity {
                    rotation: DQuat::from_axis_angle(axis.normalize(), angle),
                    translation: DVec3::new(12.0, -3.0, 250.0 * k as f64),
                    scale: if k == 2 { 1.7 } else { 1.0 },
                };
                let src = points();
                let dst: Vec<_> = src.iter().map(|p| truth.apply(*p)).collect();
                let got = fit(&src, &dst, k == 2);
                for p in &src {
                    assert!((got.apply(*p) - truth.apply(*p)).length() < 1e-9);
                }
                assert!((got.scale - truth.scale).abs() < 1e-12);
                assert!(got.rotation.dot(truth.rotation).abs() > 1.0 - 1e-12);
            }
        }
    }

    #[test]
    fn composition_applies_in_order() {
        let a = Similarity {
            rotation: DQuat::from_rotation_z(0.5),
            translation: DVec3::X,
            scale: 2.0,
        };
        let b = Similarity {
            rotation: DQuat::from_rotation_x(-1.0),
            translation: DVec3::Y,
            scale: 0.5,
        };
        let p = DVec3::new(1.0, 2.0, 3.0);
        assert!((a.then(&b).apply(p) - b.apply(a.apply(p))).length() < 1e-12);
    }
}
