//! Editing faces in code space: give face A the expression of face B (swap
//! z_exp, keep z_id), or blend two faces' codes linearly.
use crate::codes::{FaceCodes, Origin};
use imface_run::error::{Result, ensure};

/// A's identity with B's expression (and B's neutral flag: a neutral B makes
/// A neutral).
pub fn transfer_expression(a: &FaceCodes, b: &FaceCodes) -> Result<FaceCodes> {
    ensure!(
        a.model == b.model,
        "{} and {} belong to different models",
        a.name,
        b.name
    );
    Ok(FaceCodes {
        name: format!("{}+expression_of_{}", a.name, b.name).replace('/', "_"),
        neutral: b.neutral,
        origin: Origin::Edit,
        z_exp: b.z_exp.clone(),
        z_id: a.z_id.clone(),
        ..a.clone()
    })
}

/// (1 - t) A + t B for both codes. ExpNet runs unless both faces are neutral
/// (a neutral face's E is the identity, which the blend cannot express).
pub fn interpolate(a: &FaceCodes, b: &FaceCodes, t: f32) -> Result<FaceCodes> {
    ensure!(
        a.model == b.model,
        "{} and {} belong to different models",
        a.name,
        b.name
    );
    let mix = |x: &[f32], y: &[f32]| -> Vec<f32> {
        x.iter()
            .zip(y)
            .map(|(x, y)| (1.0 - t) * x + t * y)
            .collect()
    };
    let neutral = match (a.neutral, b.neutral) {
        (true, true) => true,
        _ => (t == 0.0 && a.neutral) || (t == 1.0 && b.neutral),
    };
    Ok(FaceCodes {
        name: format!("{}_to_{}_t{t:.2}", a.name, b.name).replace('/', "_"),
        neutral,
        origin: Origin::Edit,
        z_exp: mix(&a.z_exp, &b.z_exp),
        z_id: mix(&a.z_id, &b.z_id),
        ..a.clone()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face(name: &str, neutral: bool, e: f32, i: f32) -> FaceCodes {
        FaceCodes {
            format: crate::codes::FORMAT.into(),
            model: "m".into(),
            name: name.into(),
            neutral,
            origin: Origin::Fit,
            z_exp: vec![e; 4],
            z_id: vec![i; 4],
        }
    }

    #[test]
    fn transfer_keeps_identity_takes_expression() {
        let a = face("1/neutral", true, 1.0, 2.0);
        let b = face("2/smile", false, 3.0, 4.0);
        let c = transfer_expression(&a, &b).unwrap();
        assert_eq!(c.z_id, a.z_id);
        assert_eq!(c.z_exp, b.z_exp);
        assert!(!c.neutral);
        let mut other = b.clone();
        other.model = "n".into();
        assert!(transfer_expression(&a, &other).is_err());
    }

    #[test]
    fn interpolation_hits_both_ends_and_the_middle() {
        let a = face("1/smile", false, 0.0, 2.0);
        let b = face("2/anger", false, 4.0, 6.0);
        assert_eq!(interpolate(&a, &b, 0.0).unwrap().z_exp, a.z_exp);
        assert_eq!(interpolate(&a, &b, 1.0).unwrap().z_id, b.z_id);
        let m = interpolate(&a, &b, 0.25).unwrap();
        assert_eq!(m.z_exp, vec![1.0; 4]);
        assert_eq!(m.z_id, vec![3.0; 4]);
        let n = face("2/neutral", true, 0.0, 0.0);
        assert!(interpolate(&n, &n, 0.5).unwrap().neutral);
        assert!(!interpolate(&n, &a, 0.5).unwrap().neutral);
        assert!(interpolate(&n, &a, 0.0).unwrap().neutral);
    }
}
