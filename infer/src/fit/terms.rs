//! The fit's loss terms: which of the training losses' terms a fit weighs, a scan's terms as a
//! row and its weighted total, and the terms of a step (the training losses, with the codes'
//! Gaussian prior for the embedding term where one is given).
use super::batch::StepBatch;
use super::prior::PriorTensors;
use burn::tensor::Tensor;
use imface_model::losses::{LossWeights, ScanTerms, TERM_COUNT, TERM_TABLE, Term, scan_terms};
use std::collections::BTreeMap;

/// The fitting terms of one scan (unweighted) at the last step, by the model's term names
/// (`imface_model::losses::Term`); the terms fitting does not compute are left out.
pub type FitTerms = BTreeMap<String, f64>;

/// One scan's terms as numbers, in the order of [`Term::ALL`] (0 where not computed).
pub(super) type TermRow = [f32; TERM_COUNT];

/// The terms a fit weighs (`TermSpec::fitted` of the term table; [`FitWeights::loss_weights`]
/// maps its weights onto them, the others concern the network, not the codes), in the table's
/// order. Reported even when a weight is set to 0.
pub(super) fn fit_terms_list() -> impl Iterator<Item = Term> {
    TERM_TABLE.iter().filter(|s| s.fitted).map(|s| s.term)
}

/// The named terms of `row` that fitting weighs.
pub(super) fn named_terms(row: &TermRow) -> FitTerms {
    fit_terms_list()
        .map(|t| (t.name().to_string(), row[t.index()] as f64))
        .collect()
}

/// `sum_i lambda_i L_i` of one scan's row.
pub(super) fn weighted(row: &TermRow, w: &LossWeights) -> f64 {
    Term::ALL
        .into_iter()
        .map(|t| row[t.index()] as f64 * t.weight(w))
        .sum()
}

/// The training losses' terms of a step per scan (`imface_model::losses::scan_terms`), with the
/// embedding term under the codes' Gaussian `prior` where one is given.
pub(super) fn fit_terms(
    net: &imface_model::imface::ImFace,
    z_exp: Tensor<2>,
    z_id: Tensor<2>,
    step: &StepBatch,
    prior: Option<&PriorTensors>,
) -> ScanTerms {
    let mut terms = scan_terms(
        net,
        z_exp.clone(),
        z_id.clone(),
        &step.batch,
        Some(&step.weights),
    );
    if let Some(p) = prior {
        terms.set(
            Term::Embedding,
            p.expression.term(z_exp) + p.identity.term(z_id),
        );
    }
    terms
}
