//! The `--model` argument of every command that needs a trained network: a run directory or
//! a shipped model's name (`imface_infer::shipped`), the default model when left out (or, for
//! codes of a refined fit, `imface fit`'s default, the network refined beside them: [`Networks`]).
use anyhow::{Result, bail};
use imface_infer::codes::{FaceCodes, codes_files, resolve};
use imface_infer::fit::refine::refined_model_beside;
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use std::path::{Path, PathBuf};
use std::rc::Rc;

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

/// The networks codes are read with: a codes file that a refined `imface fit` (the default)
/// wrote beside its scan's own network is read with that network (where the shared model would
/// refuse it) when `--model` is left out or names the model it was refined from; everything
/// else with the model `--model` names, or the default. Each network is loaded once.
pub struct Networks<'a> {
    arg: &'a ModelArg,
    kind: BackendKind,
    shared: Option<Rc<TrainedModel>>,
    refined: Vec<(PathBuf, Rc<TrainedModel>)>,
}

/// A face named on the command line: where its codes are, the codes, their network.
pub type NamedFace = (PathBuf, FaceCodes, Rc<TrainedModel>);

impl<'a> Networks<'a> {
    /// The networks of `arg`, loaded onto a device of `kind` (f32) when first asked for.
    pub fn new(arg: &'a ModelArg, kind: BackendKind) -> Self {
        Self {
            arg,
            kind,
            shared: None,
            refined: vec![],
        }
    }

    /// The model `--model` names, or the default.
    pub fn shared(&mut self) -> Result<Rc<TrainedModel>> {
        if self.shared.is_none() {
            self.shared = Some(Rc::new(self.arg.load(self.kind)?));
        }
        Ok(self.shared.clone().expect("just loaded"))
    }

    /// The network the codes file `codes` is read with.
    fn of_file(&mut self, codes: &Path) -> Result<Rc<TrainedModel>> {
        let Some(dir) = refined_model_beside(codes) else {
            return self.shared();
        };
        let m = match self.refined.iter().find(|(d, _)| *d == dir) {
            Some((_, m)) => m.clone(),
            None => {
                let m = Rc::new(TrainedModel::load(
                    &dir,
                    &device(self.kind, Precision::F32)?,
                )?);
                self.refined.push((dir.clone(), m.clone()));
                m
            }
        };
        // A model named with --model reads the codes refined from it with their own network;
        // codes refined from another (or a whole network of their own) are its to refuse.
        if self.arg.model.is_some() && m.base_fingerprint != self.shared()?.fingerprint {
            return self.shared();
        }
        tracing::info!(model = %dir.display(), codes = %codes.display(), "reading the codes with the network refined beside them");
        Ok(m)
    }

    /// The faces `spec` names (a codes file, a directory of them, or a training scan's name:
    /// `imface_infer::codes::resolve`), each with its network.
    pub fn faces(&mut self, spec: &Path) -> Result<Vec<NamedFace>> {
        let files = if spec.is_dir() {
            codes_files(spec)?
        } else if spec.is_file() {
            vec![spec.to_path_buf()]
        } else {
            vec![]
        };
        if files.is_empty() {
            // A training scan's name, or nothing: `resolve` says which.
            let shared = self.shared()?;
            return Ok(resolve(spec, &shared)?
                .into_iter()
                .map(|(p, c)| (p, c, shared.clone()))
                .collect());
        }
        files
            .into_iter()
            .map(|f| {
                let net = self.of_file(&f)?;
                let codes = FaceCodes::read(&f, &net)?;
                Ok((f, codes, net))
            })
            .collect()
    }

    /// The one face `spec` names.
    pub fn one(&mut self, spec: &Path) -> Result<NamedFace> {
        let mut v = self.faces(spec)?;
        if v.len() != 1 {
            bail!(
                "{}: holds {} faces; name one codes file",
                spec.display(),
                v.len()
            );
        }
        Ok(v.remove(0))
    }
}
