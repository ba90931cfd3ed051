//! The search: starts over rotations, scales and places, the coarse rounds from each, the
//! survivors' further rounds, the distinct best few refined, and the refined ranked.
use super::problem::Problem;
use super::rotations::super_fibonacci;
use super::{Alignment, GlobalAlignment, GlobalOptions, Oriented, centroid, rms_radius, strided};
use crate::registration::align::Similarity;
use glam::DVec3;
use rayon::prelude::*;

/// Aligns `template` onto `scan`, both with at least 3 points: the best alignment and its
/// best distinct rival. `None` when either has fewer than 3 points.
pub fn align_template(
    template: Oriented,
    scan: Oriented,
    opts: &GlobalOptions,
) -> Option<GlobalAlignment> {
    let problem = Problem::new(template, scan, opts)?;
    let template_centroid = problem.template_centroid;
    let scan_centroid = centroid(scan.points);
    let ratio = rms_radius(scan.points, scan_centroid)
        / rms_radius(template.points, template_centroid).max(f64::MIN_POSITIVE);
    let scan_radius = rms_radius(scan.points, scan_centroid);
    // The template's facing direction: its mean normal (sign-fixed to point away from its
    // centroid, as a face's outer normals do on average).
    let facing = template.normals.map_or(DVec3::Z, |n| {
        let away: f64 = template
            .points
            .iter()
            .zip(n)
            .map(|(p, n)| (*p - template_centroid).dot(*n))
            .sum();
        let sum: DVec3 = n.iter().copied().sum::<DVec3>() * away.signum();
        sum.try_normalize().unwrap_or(DVec3::Z)
    });

    let mut starts = vec![];
    for r in super_fibonacci(opts.rotations) {
        for &f in &opts.scale_factors {
            let s = ratio * f;
            let mut offsets = vec![DVec3::ZERO];
            if f < opts.front_below {
                offsets.push(r * facing * (opts.front_offset * scan_radius));
            }
            for o in offsets {
                starts.push(Similarity {
                    rotation: r,
                    translation: scan_centroid + o - s * (r * template_centroid),
                    scale: s,
                });
            }
        }
    }
    let coarse_idx = strided(template.points.len(), opts.coarse_points);
    let coarse_scan_idx = strided(scan.points.len(), 2 * opts.coarse_points);
    let by_score = |a: &Alignment, b: &Alignment| b.score.total_cmp(&a.score);
    let rounds = |starts: &[Similarity], n: usize| -> Vec<Alignment> {
        let mut done: Vec<Alignment> = starts
            .par_iter()
            .map(|s| problem.coarse(*s, n, &coarse_idx, &coarse_scan_idx))
            .collect();
        done.sort_by(by_score);
        done
    };
    let first = rounds(&starts, opts.coarse_iterations);
    let survivors: Vec<Similarity> = first
        .iter()
        .take(opts.survivors)
        .map(|a| a.transform)
        .collect();
    let coarse = rounds(&survivors, opts.survivor_iterations);
    let mut picked: Vec<Alignment> = vec![];
    for c in coarse {
        if picked.len() >= opts.refine_candidates {
            break;
        }
        if picked
            .iter()
            .all(|p| problem.distinct(&p.transform, &c.transform))
        {
            picked.push(c);
        }
    }
    let refine_idx = strided(template.points.len(), opts.refine_points);
    let scan_idx = strided(scan.points.len(), 2 * opts.refine_points);
    let score_idx: Vec<usize> = (0..template.points.len()).collect();
    let score_scan_idx = strided(scan.points.len(), 4 * opts.refine_points);
    let mut refined: Vec<Alignment> = picked
        .par_iter()
        .map(|c| {
            let t = problem.refine(c.transform, &refine_idx, &scan_idx);
            problem.score(&t, &score_idx, &score_scan_idx)
        })
        .collect();
    // Best score first; equal scores by the tighter fit.
    refined.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.inlier_rms.total_cmp(&b.inlier_rms))
    });
    let best = refined[0];
    let runner_up = refined[1..]
        .iter()
        .find(|a| problem.distinct(&best.transform, &a.transform))
        .copied();
    Some(GlobalAlignment {
        best,
        runner_up,
        starts: starts.len(),
        candidates: refined,
    })
}

#[cfg(test)]
mod tests {
    use super::super::rotation_degrees;
    use super::*;
    use glam::DQuat;

    /// A face-like height field over a disc: a nose, brows and a chin, not symmetric under
    /// any rotation (one cheek fuller), with its normals.
    fn face(n: usize) -> (Vec<DVec3>, Vec<DVec3>) {
        let height = |x: f64, y: f64| {
            0.35 * (-((x * x) / 0.02 + (y + 0.05) * (y + 0.05) / 0.06)).exp()
                + 0.12 * (-((x - 0.3).powi(2) + (y - 0.3).powi(2)) / 0.02).exp()
                + 0.12 * (-((x + 0.3).powi(2) + (y - 0.3).powi(2)) / 0.02).exp()
                + 0.08 * (-((x - 0.35).powi(2) + (y + 0.25).powi(2)) / 0.05).exp()
                - 0.3 * (x * x + y * y)
                + 0.05 * y
        };
        let mut points = vec![];
        let mut normals = vec![];
        let side = (n as f64).sqrt().ceil() as i64;
        for i in 0..side {
            for j in 0..side {
                let x = -0.8 + 1.6 * i as f64 / (side - 1) as f64;
                let y = -0.8 + 1.6 * j as f64 / (side - 1) as f64;
                if x * x + y * y > 0.64 {
                    continue;
                }
                let h = 1e-4;
                let dx = (height(x + h, y) - height(x - h, y)) / (2.0 * h);
                let dy = (height(x, y + h) - height(x, y - h)) / (2.0 * h);
                points.push(DVec3::new(x, y, height(x, y)));
                normals.push(DVec3::new(-dx, -dy, 1.0).normalize());
            }
        }
        (points, normals)
    }

    fn moved(t: &Similarity, p: &[DVec3], n: &[DVec3]) -> (Vec<DVec3>, Vec<DVec3>) {
        (
            p.iter().map(|p| t.apply(*p)).collect(),
            n.iter().map(|n| t.rotation * *n).collect(),
        )
    }

    #[test]
    fn finds_any_pose_and_unit() {
        let (tp, tn) = face(2500);
        let template = Oriented {
            points: &tp,
            normals: Some(&tn),
        };
        let turns = [
            DQuat::from_euler(glam::EulerRot::YXZ, 3.0, 0.4, -2.5),
            DQuat::from_rotation_x(std::f64::consts::PI),
            DQuat::from_euler(glam::EulerRot::ZYX, 1.2, -1.4, 0.3),
        ];
        for (k, (turn, scale)) in turns.iter().zip([1000.0, 0.01, 37.0]).enumerate() {
            let truth = Similarity {
                rotation: *turn,
                translation: DVec3::new(5.0, -3.0, 2.0) * scale,
                scale,
            };
            // The scan: the same surface sampled elsewhere, trimmed to a narrower disc.
            let (sp, sn) = face(3100);
            let (sp, sn): (Vec<DVec3>, Vec<DVec3>) = sp
                .into_iter()
                .zip(sn)
                .filter(|(p, _)| p.x * p.x + p.y * p.y < 0.5)
                .unzip();
            let (sp, sn) = moved(&truth, &sp, &sn);
            let found = align_template(
                template,
                Oriented {
                    points: &sp,
                    normals: Some(&sn),
                },
                &GlobalOptions::default(),
            )
            .unwrap();
            let t = found.best.transform;
            eprintln!(
                "pose {k}: {:?} vs {:?} truth {:?}",
                found.best, found.runner_up, truth
            );
            let degrees = rotation_degrees(t.rotation, truth.rotation);
            assert!(degrees < 1.0, "pose {k}: {degrees:.2} degrees off");
            assert!(
                (t.scale / scale - 1.0).abs() < 0.01,
                "pose {k}: scale {} for {scale}",
                t.scale
            );
            let off = t.apply(DVec3::ZERO).distance(truth.apply(DVec3::ZERO)) / scale;
            assert!(off < 0.01, "pose {k}: centre {off:.4} off");
            assert!(
                found.best.score > 0.7,
                "pose {k}: score {}",
                found.best.score
            );
        }
    }

    #[test]
    fn a_sphere_scores_low_and_is_ambiguous() {
        let (tp, tn) = face(2500);
        let sphere: Vec<DVec3> = super_fibonacci(3000)
            .iter()
            .map(|q| *q * DVec3::Z * 0.9)
            .collect();
        let normals: Vec<DVec3> = sphere.iter().map(|p| p.normalize()).collect();
        let found = align_template(
            Oriented {
                points: &tp,
                normals: Some(&tn),
            },
            Oriented {
                points: &sphere,
                normals: Some(&normals),
            },
            &GlobalOptions::default(),
        )
        .unwrap();
        let (face_points, face_normals) = face(3100);
        let itself = align_template(
            Oriented {
                points: &tp,
                normals: Some(&tn),
            },
            Oriented {
                points: &face_points,
                normals: Some(&face_normals),
            },
            &GlobalOptions::default(),
        )
        .unwrap();
        assert!(
            found.best.score < 0.8 * itself.best.score,
            "sphere {} vs face {}",
            found.best.score,
            itself.best.score
        );
        let rival = found.runner_up.expect("a sphere fits many ways");
        assert!(rival.score > 0.8 * found.best.score);
    }
}
