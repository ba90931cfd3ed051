//! Refinement (`[refine]` of the fit config, `imface fit --refine STEPS`): after a scan's
//! codes are fitted, the network is fine-tuned on that one scan, its codes held where the fit
//! left them, on the fit's terms and weights. (`refine.joint`, `imface fit`'s default and bare `--refine`,
//! moves the same generated weights with the codes during their fit instead: `generated.rs`, `fit_group`.)
//! By default only the hypernetworks' output biases move: the mini-net weights generated for
//! this scan's codes (~45k numbers), shifted as the scan asks; the template, the fusion and
//! landmark nets stay the shared model's.
//!
//! Why: a codes-only fit reaches what the shared network spans. The shipped model's held-out
//! fits keep a faint texture on cheeks and forehead and lose the finest detail, and both are
//! where its training stopped, not the architecture's limit: trained 3,000 more steps on one
//! identity alone, its scans came down from 0.398 to 0.334 mm and the texture faded
//! (QUALITY.md, "One face trained far enough"). A few hundred steps on one scan buy that for a
//! new face, at the price of a network of its own: the result is a model directory per scan
//! (`<out>/<name>/model/`, loadable wherever a model is), and its codes mean that face only
//! with that network. The codes stay fixed so that the face keeps its place in the model's
//! code space (the nearest training faces, the expression and identity axes); only the
//! weights move, by a small lr over few steps, so the refined network stays close to the one
//! every other face is read with. Refining the generated weights alone came within 0.005 mm
//! of refining every weight on 24 held-out scans (QUALITY.md), in 60 % of the time, and
//! leaves the template net (and the fusion and landmark nets) the shared model's.
use super::{
    FitConfig, FitTerms, ScanPart, StepBatch, TermRow, draw, fit_terms, named_terms, objective,
    weighted, weights,
};
use crate::fit::targets::FitTarget;
use crate::trained::TrainedModel;
use burn::module::Module;
use burn::optim::AdamConfig;
use burn::tensor::{Tensor, TensorData};
use imface_model::imface::ImFace;
use imface_model::parallel::{plan_scan_parts, threads};
use imface_run::error::{Result, bail};
use imface_run::export::WeightPrecision;
use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};

/// Where a refined scan's network goes, under its output directory.
pub const REFINED_MODEL: &str = "model";

/// The refined network in the scan directory `dir` (`<out>/<name>`), if one is there.
pub fn refined_model_in(dir: &std::path::Path) -> Option<std::path::PathBuf> {
    let model = dir.join(REFINED_MODEL);
    // Its weights: a full model's, or (the generated weights refined) a base's and its own.
    let weights = [imface_run::files::MODEL, imface_run::files::REFINED];
    weights
        .iter()
        .any(|f| model.join(f).is_file())
        .then_some(model)
}

/// The refined network beside the codes file `codes` (written by a refined `imface fit`, the
/// default), if one is there.
pub fn refined_model_beside(codes: &std::path::Path) -> Option<std::path::PathBuf> {
    codes.parent().and_then(refined_model_in)
}

/// Refinement settings (`[refine]` in `configs/fit.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RefineConfig {
    /// Adam steps on the network's weights after the codes are fitted; 0: none (with `joint`
    /// off too, no refinement: the paper's fit, the codes alone).
    pub steps: usize,
    /// Adam's learning rate for the weights.
    pub lr: f64,
    /// The learning rate decays geometrically to `lr * final_lr_fraction` at the last step.
    pub final_lr_fraction: f64,
    /// Points drawn per step.
    pub points_per_scan: usize,
    /// How the refined network's weights are stored: "f16" (half the file, as the shipped
    /// model) or "f32".
    pub precision: WeightPrecision,
    /// Which weights move: "generated" (the hypernetworks' output biases: the scan's mini-net
    /// weights) or "network" (every weight).
    pub weights: RefinedWeights,
    /// Every step of the codes' fit also moves the generated weights, a shift per scan
    /// (`generated.rs`), at `lr` times the codes' schedule over their lr (so from `lr` down to
    /// `lr * final_lr_fraction` of the fit's); `steps` refinement steps may follow. Only with
    /// `weights = "generated"`. Left out of the settings' record while off, so refined fits
    /// made before it keep their fingerprints.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub joint: bool,
}

/// The weights a refinement moves ([`RefineConfig::weights`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RefinedWeights {
    /// The last-layer biases of ExpNet's and IDNet's hypernetworks: a shift of the mini-net
    /// weights generated from the codes.
    Generated,
    /// Every weight of the network.
    Network,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            steps: 0,
            lr: 2e-4,
            final_lr_fraction: 0.2,
            points_per_scan: 1024,
            precision: WeightPrecision::F16,
            weights: RefinedWeights::Generated,
            joint: false,
        }
    }
}

impl RefineConfig {
    /// Whether refinement runs at all (after the codes, or with them).
    pub fn enabled(&self) -> bool {
        self.steps > 0 || self.joint
    }

    /// Whether it does not (for serde's `skip_serializing_if`).
    pub fn is_off(&self) -> bool {
        !self.enabled()
    }

    /// Every setting against its range; each message starts with its key (for blame).
    pub(super) fn validate(&self) -> Result<()> {
        if !(self.lr.is_finite() && self.lr > 0.0) {
            bail!("refine.lr must be positive and finite, not {}", self.lr);
        }
        let f = self.final_lr_fraction;
        if !(f > 0.0 && f <= 1.0) {
            bail!("refine.final_lr_fraction must be in (0, 1], not {f}");
        }
        if self.points_per_scan == 0 {
            bail!("refine.points_per_scan must be at least 1");
        }
        if self.joint && self.weights != RefinedWeights::Generated {
            bail!(
                "refine.joint moves the generated weights with the codes, a shift per scan; \
                 with refine.weights = \"network\" set refine.joint=false and use refine.steps \
                 (`imface fit --refine N` turns refine.joint off)"
            );
        }
        Ok(())
    }

    /// The learning rate of step `k`.
    pub fn lr_at(&self, k: usize) -> f64 {
        let t = k as f64 / (self.steps.max(2) - 1) as f64;
        self.lr * self.final_lr_fraction.powf(t)
    }
}

/// A scan's refined network and its loss before and after.
pub struct Refined {
    /// The network, on the model's plain device.
    pub net: ImFace,
    /// The weighted loss at the first step (the fitted codes on the shared network).
    pub initial_loss: f64,
    /// The weighted loss at the last step.
    pub loss: f64,
    /// The unweighted terms at the last step.
    pub terms: FitTerms,
}

/// Fine-tunes `start` (`model`'s network, or its scan's after a joint fit) on `target` with its
/// fitted codes `z_exp, z_id` held fixed (`cfg.refine`); `bar` advances a step at a time.
pub fn refine(
    model: &TrainedModel,
    start: ImFace,
    target: &FitTarget,
    z_exp: &[f32],
    z_id: &[f32],
    cfg: &FitConfig,
    bar: &ProgressBar,
) -> Result<Refined> {
    let r = &cfg.refine;
    let w = weights(model, cfg).loss_weights();
    let plain = model.device.clone();
    let d = model.code_dim();
    // The codes as constants on the plain device, as the points are: no gradient reaches them.
    let code = |z: &[f32]| Tensor::<2>::from_data(TensorData::new(z.to_vec(), [1, d]), &plain);
    let (z_exp, z_id) = (code(z_exp), code(z_id));
    // What the refinement starts from, kept where the scan has no data (`support.rs`).
    let base = start.clone();
    let mut net = trainable(start, r.weights).train();
    let mut optim = AdamConfig::new().init();
    let parts = plan_scan_parts(1, r.points_per_scan, threads());
    let mut draw_cfg = cfg.clone();
    draw_cfg.points_per_scan = r.points_per_scan;
    let group = [target];
    let evaluate = |net: &ImFace, batch: &StepBatch| {
        objective(net, &parts, batch, 1, &w, |m: &ImFace, b, _: ScanPart| {
            // The embedding term is a constant here (the codes do not move), so the isotropic
            // one stands in for a `codes` prior: only the reported loss differs by it.
            fit_terms(m, z_exp.clone(), z_id.clone(), b, None)
        })
    };
    let mut initial_loss = f64::NAN;
    let mut last: TermRow = [0.0; super::TERM_COUNT];
    for k in 0..r.steps {
        crate::interrupt::check()?;
        // Points the codes' fit did not draw (its steps are 0..cfg.steps).
        let mut batch = draw(&group, cfg.steps + k, &draw_cfg, &plain);
        batch.anchor_to(
            &base,
            z_exp.clone(),
            z_id.clone(),
            cfg.support.anchor,
            &plain,
        );
        let (grads, total, rows) = evaluate(&net, &batch);
        if !total.is_finite() {
            bail!(
                "the refinement's loss became {total} at step {k}; lower refine.lr (--set refine.lr=...)"
            );
        }
        if k == 0 {
            initial_loss = weighted(&rows[0], &w);
        }
        last = rows[0];
        net = optim.step(r.lr_at(k), net, grads);
        bar.inc(1);
        bar.set_message(format!("refining, loss {total:.4e}"));
    }
    Ok(Refined {
        net: net.valid(),
        initial_loss,
        loss: weighted(&last, &w),
        terms: named_terms(&last),
    })
}

/// `net` with only the weights `which` names requiring a gradient: backward then computes no
/// other weight's, and Adam steps only those.
fn trainable(net: ImFace, which: RefinedWeights) -> ImFace {
    if which == RefinedWeights::Network {
        return net;
    }
    let mut net = net.no_grad();
    for bias in net.generated_biases_mut() {
        *bias = bias.clone().set_require_grad(true);
    }
    net
}

#[cfg(test)]
mod tests {
    use super::*;
    use imface_data::config_file::Override;

    fn parsed(sets: &[&str]) -> std::result::Result<FitConfig, String> {
        let overrides: Vec<Override> = sets.iter().map(|s| (*s).into()).collect();
        FitConfig::embedded(&overrides).map_err(|e| e.to_string())
    }

    #[test]
    fn the_embedded_fit_refines_jointly_and_a_file_without_the_table_does_not() {
        let cfg = parsed(&[]).unwrap();
        assert!(
            cfg.refine.joint && cfg.refine.steps == 0,
            "{:?}",
            cfg.refine
        );
        assert_eq!(cfg.refine.weights, RefinedWeights::Generated);
        let bare = "steps = 10\nlr = 0.003\nfinal_lr_fraction = 0.2\npoints_per_scan = 64\n\
                    surface_fraction = 0.8\nscans_per_group = 1\ninit_std = 0.01\nseed = 0\n";
        let own = FitConfig::parse(bare, "own.toml", &[]).unwrap();
        assert!(!own.refine.enabled(), "{:?}", own.refine);
        let on = parsed(&["refine.steps=300", "refine.precision=f32"]).unwrap();
        assert_eq!(
            (on.refine.steps, on.refine.precision),
            (300, WeightPrecision::F32)
        );
        for (set, key) in [
            ("refine.lr=-1", "refine.lr"),
            ("refine.final_lr_fraction=0", "refine.final_lr_fraction"),
            ("refine.points_per_scan=0", "refine.points_per_scan"),
            ("refine.stepz=3", "stepz"),
            ("refine.precision=f8", "f8"),
            ("refine.weights=all", "all"),
        ] {
            let e = parsed(&[set]).unwrap_err();
            assert!(e.contains(key), "{set}: {e}");
        }
        // A joint fit shifts the generated weights per scan; every weight cannot be.
        assert!(!parsed(&["refine.joint=false"]).unwrap().refine.enabled());
        let e = parsed(&["refine.weights=network"]).unwrap_err();
        assert!(e.contains("refine.joint=false"), "{e}");
        let network = parsed(&[
            "refine.joint=false",
            "refine.weights=network",
            "refine.steps=3",
        ]);
        assert_eq!(network.unwrap().refine.weights, RefinedWeights::Network);
    }

    #[test]
    fn the_refinement_lr_decays_from_lr_to_its_final_fraction() {
        let r = RefineConfig {
            steps: 5,
            lr: 1e-4,
            final_lr_fraction: 0.25,
            ..RefineConfig::default()
        };
        assert!((r.lr_at(0) - 1e-4).abs() < 1e-15);
        assert!((r.lr_at(2) - 0.5e-4).abs() < 1e-15);
        assert!((r.lr_at(4) - 0.25e-4).abs() < 1e-15);
    }

    #[test]
    fn a_fit_without_refinement_records_the_settings_it_recorded_before() {
        // Fits made before refinement existed keep their fingerprints (no `refine` key).
        let off = parsed(&["refine.joint=false"]).unwrap();
        let off = serde_json::to_string(&off).unwrap();
        assert!(!off.contains("refine"), "{off}");
        let on = serde_json::to_string(&parsed(&[]).unwrap()).unwrap();
        assert!(on.contains("\"refine\""), "{on}");
        assert!(on.contains("\"joint\":true"), "{on}");
    }
}
