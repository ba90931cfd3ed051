//! The `--model` argument of every command that needs a trained network: a run directory or
//! a shipped model's name (`imface_infer::shipped`), the default model when left out.
use anyhow::Result;
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};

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
}
