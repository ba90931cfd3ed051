//! The `--model` argument of every command that needs a trained network: a run directory or
//! a shipped model's name (`imface_infer::shipped`), the default model when left out (or, for
//! codes written by `imface fit --refine`, the network refined beside them).
use anyhow::{Result, bail};
use imface_infer::fit::refine::refined_model_beside;
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct ModelArg {
    /// A training run directory (`imface train --out`) or a shipped model's name
    /// [default: ict-v5, the model in the repository's models/]
    #[arg(long)]
    pub model: Option<String>,
}

impl ModelArg {
    /// Finds the model and loads it onto a device of `kind` (f32).
    pub fn load(&self, kind: BackendKind) -> Result<TrainedModel> {
        let run = imface_infer::shipped::resolve(self.model.as_deref())?;
        Ok(TrainedModel::load(&run, &device(kind, Precision::F32)?)?)
    }

    /// [`ModelArg::load`] for commands that read codes `specs`: without `--model`, codes
    /// files that `imface fit --refine` wrote beside their scan's own network are read with
    /// that network (all of them the same one), where the default model would refuse them.
    pub fn load_for(&self, kind: BackendKind, specs: &[&Path]) -> Result<TrainedModel> {
        if self.model.is_some() {
            return self.load(kind);
        }
        let refined: Vec<PathBuf> = specs
            .iter()
            .filter(|s| s.is_file())
            .filter_map(|s| refined_model_beside(s))
            .collect();
        match refined.as_slice() {
            [] => self.load(kind),
            [first, rest @ ..] => {
                if let Some(other) = rest.iter().find(|m| *m != first) {
                    bail!(
                        "the codes belong to two refined networks, {} and {}; give --model, \
                         or use codes fitted without --refine (the shared model's)",
                        first.display(),
                        other.display()
                    );
                }
                tracing::info!(model = %first.display(), "reading the codes with the network refined beside them");
                Ok(TrainedModel::load(first, &device(kind, Precision::F32)?)?)
            }
        }
    }
}
