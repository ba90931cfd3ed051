//! One group's fit: every scan's codes (and, in a joint fit, its shift of the generated
//! weights) stepped together by Adam over the group's summed objective, the last steps' codes
//! averaged; a scan whose loss stops being finite is named so that the group is fitted again
//! without it. The codes' starting values come from here too.
use super::batch::{StepBatch, draw, initial_code};
use super::generated::{GeneratedShift, ShiftSums};
use super::prior::{GaussianTensors, PriorTensors};
use super::targets::FitTarget;
use super::terms::{TermRow, fit_terms, named_terms, weighted};
use super::{FitCodes, FitConfig, FitOutcome, objective, weights};
use crate::codes::{FaceCodes, Origin};
use crate::trained::{TrainedModel, to_vec};
use burn::module::Module;
use burn::optim::AdamConfig;
use burn::tensor::Device;
use imface_model::losses::TERM_COUNT;
use imface_model::parallel::plan_scan_parts;
use imface_model::parallel::threads;
use imface_run::error::{Result, bail};
use indicatif::ProgressBar;
use std::time::Instant;

/// A group's fit: every scan fitted, or the scans (group index, loss) whose loss stopped
/// being finite at `step`.
pub(super) enum GroupFit {
    Done(Vec<FitOutcome>),
    Diverged {
        scans: Vec<(usize, f64)>,
        step: usize,
    },
}

/// A scan's codes (z_exp, z_id) to start from (`init = "nearest"`), or `None` for the
/// configured start.
pub(super) type Start = Option<(Vec<f32>, Vec<f32>)>;

/// Fits one group of scans that share each step, each from its `starts` entry.
pub(super) fn fit_group(
    model: &TrainedModel,
    group: &[&FitTarget],
    starts: &[Start],
    cfg: &FitConfig,
    prior: Option<&PriorTensors>,
    bar: &ProgressBar,
) -> Result<GroupFit> {
    let w = weights(model, cfg).loss_weights();
    let plain = model.device.clone();
    let ad = plain.clone().autodiff();
    // Frozen weights: no gradient is computed for them, only through them.
    let net = model.net.clone().no_grad();
    let d = model.code_dim();
    let start = Instant::now();
    let s = group.len();
    let mut codes = initial_codes(group, starts, cfg, d, prior, &ad);
    if cfg.refine.joint {
        codes.shift = Some(GeneratedShift::zeros(&model.net, s, &ad));
    }
    // One optimiser for both: its state is kept per parameter, and each is stepped at its lr.
    let mut optim = AdamConfig::new().init();
    let mut first_loss = vec![f64::NAN; s];
    let mut last_terms: Vec<TermRow> = vec![[0.0; TERM_COUNT]; s];
    let parts = plan_scan_parts(s, cfg.points_per_scan, threads());
    // One evaluation of every scan's terms at `codes` on `batch`: the gradient of the group's
    // objective, its value, and each scan's unweighted terms.
    let evaluate = |codes: &FitCodes, batch: &StepBatch| {
        objective(codes, &parts, batch, s, &w, |m: &FitCodes, b, part| {
            let z_exp = m.z_exp.val().narrow(0, part.first, part.len);
            let z_id = m.z_id.val().narrow(0, part.first, part.len);
            let net = match &m.shift {
                Some(shift) => shift.apply(net.clone().train(), part.first, part.len),
                None => net.clone().train(),
            };
            fit_terms(&net, z_exp, z_id, b, prior)
        })
    };
    // The scans whose loss is not finite, by group index.
    let diverged = |rows: &[TermRow]| -> Vec<(usize, f64)> {
        rows.iter()
            .map(|r| weighted(r, &w))
            .enumerate()
            .filter(|(_, loss)| !loss.is_finite())
            .collect()
    };
    let average_from = cfg.average_from();
    let mut sum = CodeSums::new(s * d);
    let mut batch = None;
    for step in 0..cfg.steps {
        crate::interrupt::check()?;
        let mut drawn = draw(group, step, cfg, &plain);
        if codes.shift.is_some() {
            // The refined network keeps the shared one's surface where the scan has no data.
            drawn.anchor_to(
                &model.net,
                codes.z_exp.val(),
                codes.z_id.val(),
                cfg.support.anchor,
                &plain,
            );
        }
        let (mut grads, total, rows) = evaluate(&codes, &drawn);
        let scans = diverged(&rows);
        if !scans.is_empty() {
            return Ok(GroupFit::Diverged { scans, step });
        }
        if !total.is_finite() {
            bail!(
                "the fitting loss became {total} at step {step}; lower the fitting lr (--set lr=...)"
            );
        }
        if step == 0 {
            for (f, r) in first_loss.iter_mut().zip(&rows) {
                *f = weighted(r, &w);
            }
        }
        last_terms = rows;
        let shift_grads = codes.shift.as_ref().map(|sh| sh.take_grads(&mut grads));
        codes = optim.step(cfg.lr_at(step), codes, grads);
        if let Some(g) = shift_grads {
            // The generated weights follow the codes' schedule, scaled to their own lr.
            let lr = cfg.lr_at(step) * cfg.refine.lr / cfg.lr;
            let shift = codes.shift.take().expect("a joint fit");
            codes.shift = Some(optim.step(lr, shift, g));
        }
        if step >= average_from {
            sum.add(&codes);
        }
        batch = Some(drawn);
        bar.inc(s as u64);
        bar.set_message(format!("loss {:.4e}", total / s as f64));
    }
    if sum.count > 0 {
        // The result is the average (of the shifts too, in a joint fit); its terms are measured
        // on the last step's points, so the loss reported is that of the codes returned.
        codes = sum.mean(s, d, codes.shift.is_some(), &ad);
        let (_, _, rows) = evaluate(&codes, batch.as_ref().expect("at least one step"));
        let scans = diverged(&rows);
        if !scans.is_empty() {
            return Ok(GroupFit::Diverged {
                scans,
                step: cfg.steps,
            });
        }
        last_terms = rows;
    }
    let seconds = start.elapsed().as_secs_f64() / s as f64;
    let (z_exp, z_id) = (to_vec(codes.z_exp.val()), to_vec(codes.z_id.val()));
    let outcome = |(i, t): (usize, &&FitTarget)| FitOutcome {
        codes: FaceCodes::new(
            model,
            &t.name,
            t.neutral,
            z_exp[i * d..(i + 1) * d].to_vec(),
            z_id[i * d..(i + 1) * d].to_vec(),
            Origin::Fit,
        ),
        loss: weighted(&last_terms[i], &w),
        terms: named_terms(&last_terms[i]),
        initial_loss: first_loss[i],
        seconds,
        generated: codes.shift.as_ref().map(|sh| sh.scan(i, &plain)),
    };
    Ok(GroupFit::Done(
        group.iter().enumerate().map(outcome).collect(),
    ))
}

/// The running sums of a group's codes over the averaged steps (`FitConfig::average_tail`), in
/// f64 so that a long tail adds no rounding of its own; in a joint fit, of the shifts too.
pub(super) struct CodeSums {
    pub(super) z_exp: Vec<f64>,
    pub(super) z_id: Vec<f64>,
    pub(super) shifts: ShiftSums,
    pub(super) count: usize,
}

impl CodeSums {
    pub(super) fn new(len: usize) -> Self {
        Self {
            z_exp: vec![0.0; len],
            z_id: vec![0.0; len],
            shifts: ShiftSums::default(),
            count: 0,
        }
    }

    pub(super) fn add(&mut self, codes: &FitCodes) {
        for (sum, code) in [
            (&mut self.z_exp, &codes.z_exp),
            (&mut self.z_id, &codes.z_id),
        ] {
            for (a, v) in sum.iter_mut().zip(to_vec(code.val())) {
                *a += v as f64;
            }
        }
        if let Some(shift) = &codes.shift {
            self.shifts.add(shift);
        }
        self.count += 1;
    }

    /// The mean codes `[s, d]` (and shifts, `joint`), fresh parameters on the autodiff device
    /// `ad`.
    pub(super) fn mean(&self, s: usize, d: usize, joint: bool, ad: &Device) -> FitCodes {
        let mean = |sum: &[f64]| sum.iter().map(|a| (a / self.count as f64) as f32).collect();
        let mut codes = FitCodes::new(mean(&self.z_exp), mean(&self.z_id), s, d, ad);
        codes.shift = joint.then(|| self.shifts.mean(self.count, ad));
        codes
    }
}

/// The starting codes of a group on the autodiff device `ad`: each scan's `start` where it has
/// one (`init = "nearest"`), else its seeded noise ([`initial_code`]), around the training
/// codes' mean face under the codes prior.
pub(super) fn initial_codes(
    group: &[&FitTarget],
    starts: &[Start],
    cfg: &FitConfig,
    d: usize,
    prior: Option<&PriorTensors>,
    ad: &Device,
) -> FitCodes {
    let s = group.len();
    let init = |which: u64, mean: Option<&GaussianTensors>| -> Vec<f32> {
        group
            .iter()
            .zip(starts)
            .flat_map(|(t, start)| {
                if let Some((z_exp, z_id)) = start {
                    return if which == 0 {
                        z_exp.clone()
                    } else {
                        z_id.clone()
                    };
                }
                let noise = initial_code(&t.name, which, d, cfg);
                match mean {
                    Some(g) => noise.iter().zip(&g.mean_row).map(|(n, m)| n + m).collect(),
                    None => noise,
                }
            })
            .collect()
    };
    FitCodes::new(
        init(0, prior.map(|p| &p.expression)),
        init(1, prior.map(|p| &p.identity)),
        s,
        d,
        ad,
    )
}
