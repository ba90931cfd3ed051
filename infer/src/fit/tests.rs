//! Unit tests of the fit: its weights under the training keys, a step's terms against
//! training's, the scan's support and anchors, the joint fit of a narrow scan, the schedule and
//! the averaged tail, the config's range checks, and the parts a group's batch is cut into; on
//! a small network and a synthetic scan whose every target is known.
use super::{FitConfig, FitTarget, StepBatch, draw, fit_terms, weighted};
use burn::tensor::{Tensor, TensorData};
use imface_data::io::npy::Array2;
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::losses::{Batch, TERM_COUNT, Term, loss_terms};
use imface_model::{config::ModelConfig, imface::ImFace};

/// A scan with every target known: surface points with normals, free-space samples with
/// their SDF and gradient, landmarks.
fn target(name: &str, neutral: bool) -> FitTarget {
    let wave = |k: usize, f: f32| ((k as f32) * f).sin() * 0.4;
    let surface: Vec<f32> = (0..40)
        .flat_map(|k| {
            let n = [wave(k, 0.3), wave(k, 0.7), 0.8];
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            [
                wave(k, 1.1),
                wave(k, 1.7),
                wave(k, 2.3),
                n[0] / len,
                n[1] / len,
                n[2] / len,
            ]
        })
        .collect();
    let free: Vec<f32> = (0..40)
        .flat_map(|k| {
            [
                wave(k, 0.9),
                wave(k, 1.3),
                wave(k, 0.5),
                wave(k, 3.1),
                0.0,
                0.6,
                0.8,
            ]
        })
        .collect();
    FitTarget {
        name: name.into(),
        neutral,
        surface: Array2::new(40, 6, surface),
        free: Some(Array2::new(40, 7, free)),
        landmarks: Some(std::array::from_fn(|i| {
            std::array::from_fn(|c| wave(3 * i + c, 0.8))
        })),
        source: "test".into(),
        support: Default::default(),
        frame: None,
        located: false,
    }
}

#[test]
fn a_fit_weighs_the_fitted_terms_of_the_table_under_their_training_keys() {
    use imface_model::losses::{FITTED_WEIGHT_KEYS, LossWeights, TERM_TABLE, Term, WEIGHT_KEYS};
    let cfg = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[]).unwrap();
    let w = cfg.weights.clone().unwrap();
    // The fit's weight keys are the fitted terms' keys, each a key of training's [losses].
    let json = serde_json::to_value(&w).unwrap();
    let mut keys: Vec<&str> = json
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.as_str())
        .collect();
    let mut fitted = FITTED_WEIGHT_KEYS.to_vec();
    keys.sort();
    fitted.sort();
    assert_eq!(keys, fitted);
    for spec in &TERM_TABLE {
        assert!(WEIGHT_KEYS.contains(&spec.weight_key));
        let lambda = spec.term.weight(&w.loss_weights());
        match spec.fitted {
            true => assert_eq!(Some(lambda), w.get(spec.weight_key), "{}", spec.name),
            false => assert_eq!(lambda, 0.0, "{} is not the codes' concern", spec.name),
        }
    }
    // The training lambdas, read for a fit, give back the fitted ones.
    let training = LossWeights::default().with(Term::LandmarkGeneration, 42.0);
    let from = super::FitWeights::from_training(&training);
    assert_eq!(from.get("landmark_generation"), Some(42.0));
    assert_eq!(from.loss_weights().get("landmark_consistency"), Some(0.0));
    // The fit's old name of the landmark weight still reads, as the new one.
    let old = super::DEFAULT_CONFIG.replace("landmark_generation = 100.0", "landmark = 77.0");
    assert_ne!(old, super::DEFAULT_CONFIG);
    let cfg = FitConfig::parse(&old, "old.toml", &[]).unwrap();
    assert_eq!(cfg.weights.unwrap().get("landmark_generation"), Some(77.0));
    // Both names at once are one weight given twice; a weight left out or unknown is named.
    let both = old.replace(
        "landmark = 77.0",
        "landmark = 77.0\nlandmark_generation = 1.0",
    );
    let e = FitConfig::parse(&both, "both.toml", &[]).unwrap_err();
    assert!(
        format!("{e:#}").contains("duplicate field `landmark_generation`"),
        "{e:#}"
    );
    let without = super::DEFAULT_CONFIG.replace("residual = 100.0", "");
    assert_ne!(without, super::DEFAULT_CONFIG);
    let e = FitConfig::parse(&without, "without.toml", &[]).unwrap_err();
    assert!(
        format!("{e:#}").contains("missing field `residual`"),
        "{e:#}"
    );
    let typo = super::DEFAULT_CONFIG.replace("residual = 100.0", "residal = 100.0");
    let e = FitConfig::parse(&typo, "typo.toml", &[]).unwrap_err();
    assert!(
        format!("{e:#}").contains("unknown field `residal`"),
        "{e:#}"
    );
    // Every fitted weight is range-checked under its key.
    for key in FITTED_WEIGHT_KEYS {
        let o = [imface_data::config_file::Override::from(
            format!("weights.{key}=-1").as_str(),
        )];
        let e = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &o).unwrap_err();
        assert!(
            e.to_string().contains(&format!("weights.{key} must be")),
            "{key}: {e}"
        );
    }
}

#[test]
fn a_narrow_scan_of_a_joint_fit_has_its_codes_fitted_first_then_its_network_refined() {
    let cfg = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[]).unwrap();
    assert!(cfg.refine.joint && cfg.refine.steps == 0);
    // 40 free samples, `over_nothing` of them with their closest scan point on its edge.
    let with_edge = |over_nothing: usize| {
        let mut t = target("a/neutral", true);
        let free = (0..40).map(|k| k >= over_nothing).collect();
        t.support.free = Some(std::sync::Arc::new(free));
        t
    };
    let share = cfg.support.narrow_share;
    let (wide, narrow) = (
        with_edge((share * 40.0).floor() as usize),
        with_edge((share * 40.0).floor() as usize + 1),
    );
    assert!(matches!(cfg.for_scan(&wide), std::borrow::Cow::Borrowed(_)));
    let c = cfg.for_scan(&narrow);
    assert!(!c.refine.joint);
    assert_eq!(c.refine.steps, cfg.support.narrow_steps);
    assert_eq!(c.refine.points_per_scan, cfg.support.narrow_points);
    assert_eq!(
        (c.steps, c.lr, &c.support),
        (cfg.steps, cfg.lr, &cfg.support)
    );
    // Off, or a fit that is not joint (the codes alone, `--refine N`): as configured.
    for set in ["support.narrow_share=0", "refine.joint=false"] {
        let o = [imface_data::config_file::Override::from(set)];
        let off = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &o).unwrap();
        assert_eq!(*off.for_scan(&narrow), off, "{set}");
    }
}

#[test]
fn a_fit_step_has_the_training_terms_of_the_same_codes() {
    let dev = device(BackendKind::Flex, Precision::F64).unwrap();
    let net = ImFace::new(&ModelConfig::tiny(), &dev);
    let cfg = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[]).unwrap();
    let targets = [target("a/smile", false), target("a/neutral", true)];
    let group: Vec<&FitTarget> = targets.iter().collect();
    let step: StepBatch = draw(&group, 3, &cfg, &dev);
    let d = net.config.embeddings.dim;
    let code = |k: usize| {
        let v: Vec<f64> = (0..2 * d)
            .map(|i| ((i + k) as f64 * 0.37).sin() * 0.3)
            .collect();
        Tensor::<2>::from_data(TensorData::new(v, [2, d]), &dev)
    };
    let (z_exp, z_id) = (code(0), code(7));
    let fitted = fit_terms(&net, z_exp.clone(), z_id.clone(), &step, None);
    let (names, stacked) = fitted.stacked();
    let values = stacked.try_into_vec_as::<f64>().unwrap();
    // The training losses of each scan alone, on the same points and codes, with no neutral
    // landmarks known (as for any new scan).
    for scan in 0..2 {
        let b = &step.batch;
        let one = Batch {
            points: b.points.clone().narrow(0, scan, 1),
            sdf: b.sdf.clone().narrow(0, scan, 1),
            normals: b.normals.clone().narrow(0, scan, 1),
            landmarks: b.landmarks.clone().narrow(0, scan, 1),
            neutral_landmarks: None,
            neutral: vec![targets[scan].neutral],
        };
        let training = loss_terms(
            &net,
            z_exp.clone().narrow(0, scan, 1),
            z_id.clone().narrow(0, scan, 1),
            &one,
        );
        let mut row = [0f32; TERM_COUNT];
        for (k, term) in names.iter().enumerate() {
            let fit_value = values[scan * names.len() + k];
            let train_value = training.get(*term).clone().into_scalar::<f64>();
            assert!(
                (fit_value - train_value).abs() <= 1e-12 * train_value.abs().max(1.0),
                "{}: fit {fit_value} vs training {train_value}",
                term.name()
            );
            row[term.index()] = fit_value as f32;
        }
        // The fit weighs the terms with the training lambdas it was given: its objective
        // is the training total under those weights.
        let w = cfg.weights.clone().unwrap().loss_weights();
        let train_total = training.total(&w).into_scalar::<f64>();
        let fit_total = weighted(&row, &w);
        assert!(
            (fit_total - train_total).abs() <= 1e-5 * train_total.abs(),
            "{fit_total} vs {train_total}"
        );
    }
    // Every term a fit needs was computed; the consistency term, which needs the person's
    // neutral scan, was not.
    for t in [
        Term::Sdf,
        Term::Normal,
        Term::Eikonal,
        Term::EikonalCanonical,
        Term::Embedding,
    ] {
        assert!(names.contains(&t), "{}", t.name());
    }
    assert!(!names.contains(&Term::LandmarkConsistency));
    // The terms a fit reports are exactly those its weights reach.
    let w = cfg.weights.clone().unwrap().loss_weights();
    for t in Term::ALL {
        let weighed = t.weight(&w) != 0.0;
        assert_eq!(t.spec().fitted, weighed, "{}", t.name());
    }
}

/// The values of `t` as f64 numbers.
fn values<const D: usize>(t: &Tensor<D>) -> Vec<f64> {
    t.clone().try_into_vec_as::<f64>().unwrap()
}

#[test]
fn free_samples_the_scan_does_not_support_leave_the_sdf_and_normal_terms() {
    let dev = device(BackendKind::Flex, Precision::F64).unwrap();
    // Every third free sample is over no data (its closest scan point on a boundary).
    let mut t = target("a/smile", false);
    let flags: Vec<bool> = (0..40).map(|r| r % 3 != 0).collect();
    t.support = super::support::ScanSupport {
        free: Some(std::sync::Arc::new(flags.clone())),
        free_distance: None,
        scan: None,
    };
    let cfg = FitConfig::parse(
        super::DEFAULT_CONFIG,
        "fit.toml",
        &["support.keep_within=0.1".into()],
    )
    .unwrap();
    let keep = FitConfig::parse(
        super::DEFAULT_CONFIG,
        "fit.toml",
        &["support.drop_unsupported=false".into()],
    )
    .unwrap();
    let group = [&t];
    let (dropped, kept) = (draw(&group, 5, &cfg, &dev), draw(&group, 5, &keep, &dev));
    // Which row each point came from: the free rows' sdf values are all distinct.
    let free = t.free.as_ref().unwrap();
    let sdf = values(&dropped.batch.sdf);
    let (w, nw, m) = (
        values(&dropped.weights.sdf),
        values(&dropped.weights.normal),
        values(&dropped.unsupported),
    );
    let (kw, knw) = (values(&kept.weights.sdf), values(&kept.weights.normal));
    let mut seen = [0usize; 2];
    let n_surface = (cfg.points_per_scan as f64 * cfg.surface_fraction).round() as usize;
    for k in n_surface..cfg.points_per_scan {
        let row = (0..free.rows)
            .find(|&r| (free.row(r)[3] as f64 - sdf[k]).abs() < 1e-7)
            .expect("a free row");
        let supported = flags[row];
        seen[supported as usize] += 1;
        let want = if supported { 1.0 } else { 0.0 };
        assert_eq!(
            (w[k], nw[k], m[k]),
            (want, want, 1.0 - want),
            "point {k}, row {row}"
        );
        assert_eq!((kw[k], knw[k]), (1.0, 1.0), "kept: point {k}");
    }
    assert!(seen[0] > 10 && seen[1] > 10, "{seen:?}");
    // Within `keep_within` of the scan they count after all: rows under 20 at 0.05 from
    // it, the others at 0.5, against a threshold of 0.1.
    let mut near = t.clone();
    near.support.free_distance = Some(std::sync::Arc::new(
        (0..40).map(|r| if r < 20 { 0.05 } else { 0.5 }).collect(),
    ));
    let near_group = [&near];
    let kept_near = draw(&near_group, 5, &cfg, &dev);
    let kw = values(&kept_near.weights.sdf);
    for k in n_surface..cfg.points_per_scan {
        let row = (0..free.rows)
            .find(|&r| (free.row(r)[3] as f64 - sdf[k]).abs() < 1e-7)
            .unwrap();
        let want = if flags[row] || row < 20 { 1.0 } else { 0.0 };
        assert_eq!(kw[k], want, "near: point {k}, row {row}");
    }
    // The surface points are all supported and weighed.
    assert!(m[..n_surface].iter().all(|&x| x == 0.0));
    assert!(w[..n_surface].iter().all(|&x| x == 1.0));
    assert!(dropped.any_unsupported);
    // The loss sees none of them: the SDF term is the mean over the supported points only,
    // so changing an unsupported sample's target changes nothing.
    let net = ImFace::new(&ModelConfig::tiny(), &dev);
    let d = net.config.embeddings.dim;
    let z = Tensor::<2>::zeros([1, d], &dev);
    let mut moved = draw(&group, 5, &cfg, &dev);
    let unsupported = moved.unsupported.clone();
    moved.batch.sdf = moved.batch.sdf.clone() + unsupported.mul_scalar(0.37);
    let term = |b: &StepBatch| {
        let t = fit_terms(&net, z.clone(), z.clone(), b, None);
        t.get(Term::Sdf).unwrap().clone().into_scalar::<f64>()
    };
    assert_eq!(term(&dropped), term(&moved));
    let mut kept_moved = draw(&group, 5, &keep, &dev);
    kept_moved.batch.sdf = kept_moved.batch.sdf.clone() + kept.unsupported.clone().mul_scalar(0.37);
    assert!(term(&kept) != term(&kept_moved));
}

#[test]
fn an_anchored_point_is_tied_to_the_shared_networks_sdf() {
    let dev = device(BackendKind::Flex, Precision::F64).unwrap();
    let net = ImFace::new(&ModelConfig::tiny(), &dev);
    let mut t = target("a/smile", false);
    // Half the free samples over no data, at distances 0, 0.01, ... 0.39 from the scan:
    // the anchor is off within 0.05 and full from 0.2 on (the embedded ramp).
    t.support = super::support::ScanSupport {
        free: Some(std::sync::Arc::new((0..40).map(|r| r % 2 == 0).collect())),
        free_distance: Some(std::sync::Arc::new(
            (0..40).map(|r| r as f32 * 0.01).collect(),
        )),
        scan: None,
    };
    let cfg = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[]).unwrap();
    let group = [&t];
    let mut step = draw(&group, 2, &cfg, &dev);
    let before = (values(&step.batch.sdf), values(&step.weights.sdf));
    let d = net.config.embeddings.dim;
    let code = |f: f64| {
        let v: Vec<f64> = (0..d)
            .map(|i| ((i as f64 + 1.0) * f).sin() * 0.05)
            .collect();
        Tensor::<2>::from_data(TensorData::new(v, [1, d]), &dev)
    };
    let (z_exp, z_id) = (code(0.3), code(0.7));
    step.anchor_to(&net, z_exp.clone(), z_id.clone(), 0.25, &dev);
    let base = values(&net.sdf(step.batch.points.clone(), z_exp, z_id, &[false]));
    let (sdf, w, nw, m) = (
        values(&step.batch.sdf),
        values(&step.weights.sdf),
        values(&step.weights.normal),
        values(&step.unsupported),
    );
    let free = t.free.as_ref().unwrap();
    let (mut anchored, mut ramped) = (0, 0);
    for k in 0..sdf.len() {
        if m[k] == 1.0 {
            anchored += 1;
            let row = (0..free.rows)
                .find(|&r| (free.row(r)[3] as f64 - before.0[k]).abs() < 1e-7)
                .expect("a free row");
            // By hand: the ramp from 0.05 to 0.2 at distance row / 100.
            let ramp = ((row as f64 * 0.01 - 0.05) / 0.15).clamp(0.0, 1.0);
            ramped += usize::from(ramp > 0.0 && ramp < 1.0);
            assert!((sdf[k] - base[k]).abs() < 1e-12, "point {k}");
            assert!(
                (w[k] - 0.25 * ramp).abs() < 1e-6 && nw[k] == 0.0,
                "point {k}, row {row}: {}",
                w[k]
            );
        } else {
            assert_eq!((sdf[k], w[k]), (before.0[k], before.1[k]), "point {k}");
        }
    }
    assert!(anchored > 10 && ramped > 3, "{anchored}, {ramped}");
}

#[test]
fn out_of_range_settings_are_errors_that_name_the_key() {
    let parse = |o: &str| {
        FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[o.into()])
            .map(|_| ())
            .map_err(|e| format!("{e:#}"))
    };
    for (o, key) in [
        ("init_std=nan", "init_std"),
        ("init_std=-1", "init_std"),
        ("init_std=inf", "init_std"),
        ("lr=inf", "lr"),
        ("weights.sdf=-1", "weights.sdf"),
        ("weights.embedding=nan", "weights.embedding"),
        ("prior_shrinkage=0", "prior_shrinkage"),
        ("prior_shrinkage=1.5", "prior_shrinkage"),
        ("average_tail=1", "average_tail"),
        ("average_tail=-0.1", "average_tail"),
    ] {
        let err = parse(o).expect_err(o);
        assert!(err.starts_with(&format!("--set {o}: {key} ")), "{o}: {err}");
    }
    let err = parse("prior=gaussian").expect_err("an unknown prior");
    assert!(err.contains("prior") && err.contains("codes"), "{err}");
    for o in [
        "init_std=0",
        "init_std=0.02",
        "weights.normal=0",
        "prior=codes",
        "prior_shrinkage=1",
        "average_tail=0",
        "average_tail=0.5",
    ] {
        parse(o).unwrap_or_else(|e| panic!("{o}: {e}"));
    }
}

#[test]
fn the_learning_rate_warms_up_then_decays() {
    let mut c = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[]).unwrap();
    (c.steps, c.lr, c.final_lr_fraction, c.warmup_steps) = (11, 0.01, 0.25, 4);
    // 0.25^(k / 10): the decay alone, then the warm-up's k+1 of 4 on the first steps.
    let expect = [0.0025, 0.0043528, 0.0056839, 0.0065975, 0.0057435];
    for (k, e) in expect.iter().enumerate() {
        assert!(
            (c.lr_at(k) - e).abs() < 1e-6,
            "step {k}: {} vs {e}",
            c.lr_at(k)
        );
    }
    assert!((c.lr_at(10) - 0.0025).abs() < 1e-12);
    c.warmup_steps = 0;
    assert!((c.lr_at(0) - 0.01).abs() < 1e-12);
}

#[test]
fn the_averaged_tail_is_the_last_share_of_the_steps() {
    let cfg = |steps: usize, tail: f64| {
        let mut c = FitConfig::parse(super::DEFAULT_CONFIG, "fit.toml", &[]).unwrap();
        (c.steps, c.average_tail) = (steps, tail);
        c.average_from()
    };
    assert_eq!(cfg(150, 0.5), 75);
    assert_eq!(cfg(150, 0.2), 120);
    assert_eq!(cfg(8, 0.25), 6);
    // No tail, or one too short to average (a single step is the last iterate).
    assert_eq!(cfg(150, 0.0), 150);
    assert_eq!(cfg(150, 0.003), 150);
}
