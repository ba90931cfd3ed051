//! Rotations: the super-Fibonacci spiral the search starts from, uniform random rotations
//! for test poses, and the angle between two rotations.
use glam::DQuat;

/// `n` rotations spread evenly over SO(3): the super-Fibonacci spiral.
pub fn super_fibonacci(n: usize) -> Vec<DQuat> {
    const PHI: f64 = std::f64::consts::SQRT_2;
    const PSI: f64 = 1.533_751_168_755_204_3;
    (0..n)
        .map(|i| {
            let s = i as f64 + 0.5;
            let r = (s / n as f64).sqrt();
            let big_r = (1.0 - s / n as f64).sqrt();
            let alpha = std::f64::consts::TAU * s / PHI;
            let beta = std::f64::consts::TAU * s / PSI;
            DQuat::from_xyzw(
                r * alpha.sin(),
                r * alpha.cos(),
                big_r * beta.sin(),
                big_r * beta.cos(),
            )
            .normalize()
        })
        .collect()
}

/// The rotation of three uniform numbers in [0, 1): uniform over SO(3) when they are
/// (Shoemake 1992), for drawing test poses.
pub fn shoemake(u: [f64; 3]) -> DQuat {
    let tau = std::f64::consts::TAU;
    DQuat::from_xyzw(
        (1.0 - u[0]).sqrt() * (tau * u[1]).sin(),
        (1.0 - u[0]).sqrt() * (tau * u[1]).cos(),
        u[0].sqrt() * (tau * u[2]).sin(),
        u[0].sqrt() * (tau * u[2]).cos(),
    )
}

/// The angle between two rotations, in degrees.
pub fn rotation_degrees(a: DQuat, b: DQuat) -> f64 {
    let dot = a.dot(b).abs().min(1.0);
    (2.0 * dot.acos()).to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn super_fibonacci_covers_the_rotations() {
        let rs = super_fibonacci(192);
        // Every rotation of a fine set lies within 40 degrees of a sample (the coarse rounds
        // converge from farther on a face).
        let mut worst: f64 = 0.0;
        for q in super_fibonacci(5000) {
            let q = q * DQuat::from_rotation_x(0.1);
            let near = rs
                .iter()
                .map(|r| rotation_degrees(*r, q))
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(near);
        }
        assert!(
            worst < 40.0,
            "a rotation {worst:.1} degrees from every sample"
        );
        assert!(rs.iter().all(|q| (q.length() - 1.0).abs() < 1e-12));
    }
}
