//! A finished training run, loaded for inference: the network, the training
//! codes with the names of their scans, and a fingerprint of the weights that
//! every codes file carries (codes only mean something for the weights they
//! were trained or fitted with).
use crate::codes::{FaceCodes, Origin};
use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use imface_data::preprocess::run::NEUTRAL;
use imface_model::{Conditioned, Embeddings, ImFace};
use imface_run::CodeNames;
use imface_run::TrainConfig;
use imface_run::files::{CODES, CONFIG, MODEL};
use imface_run::load_trained_from;
use std::path::{Path, PathBuf};

pub struct TrainedModel {
    pub run: PathBuf,
    pub config: TrainConfig,
    pub net: ImFace,
    pub codes: Embeddings,
    pub names: CodeNames,
    /// FNV-1a of `model.bpk`.
    pub fingerprint: String,
    pub device: Device,
}

impl TrainedModel {
    /// Loads the run directory `run` (`imface train --out`) onto `device`.
    pub fn load(run: &Path, device: &Device) -> Result<Self> {
        if !run.is_dir() {
            bail!(
                "model {}: no such directory (a run of `imface train`)",
                run.display()
            );
        }
        for file in [CONFIG, CODES, MODEL] {
            if !run.join(file).is_file() {
                bail!(
                    "model {}: no {file}; not a finished training run (train it, or --resume it to the end)",
                    run.display()
                );
            }
        }
        let bytes = std::fs::read(run.join(MODEL))
            .with_context(|| format!("cannot read {}", run.join(MODEL).display()))?;
        let fingerprint = imface_data::fingerprint::hex(&bytes);
        let (config, trained) = load_trained_from(run, bytes, device)?;
        let names_path = run.join(CODES);
        let names: CodeNames = serde_json::from_str(
            &std::fs::read_to_string(&names_path)
                .with_context(|| format!("cannot read {}", names_path.display()))?,
        )
        .with_context(|| format!("{}: not a code table", names_path.display()))?;
        // The names index the embedding tables: one name per row, or lookups would run off
        // the tables.
        let e = &config.model.embeddings;
        for (what, names_len, rows) in [
            ("identities", names.identities.len(), e.identities),
            ("scans", names.scans.len(), e.scans),
            ("expressions", names.expressions.len(), e.expressions),
        ] {
            if names_len != rows {
                bail!(
                    "{}: {names_len} {what}, but the model's table has {rows} rows (the codes file of another run?)",
                    names_path.display()
                );
            }
        }
        Ok(Self {
            run: run.to_path_buf(),
            config,
            net: trained.net,
            codes: trained.codes,
            names,
            fingerprint,
            device: device.clone(),
        })
    }

    /// Length of z_exp and z_id.
    pub fn code_dim(&self) -> usize {
        self.config.model.embeddings.dim
    }

    /// The codes the training learnt for one of its scans (`<identity>/<expression>`).
    pub fn training_codes(&self, scan: &str) -> Result<FaceCodes> {
        let codes_path = self.run.join(CODES);
        let index = self
            .names
            .scans
            .iter()
            .position(|s| s == scan)
            .with_context(|| {
                format!(
                    "{}: no training scan '{scan}' (e.g. {})",
                    codes_path.display(),
                    self.names.scans.first().map_or("none", String::as_str)
                )
            })?;
        let (identity, expression) = scan
            .split_once('/')
            .context("scan names are <identity>/<expression>")?;
        let id = self
            .names
            .identities
            .iter()
            .position(|i| i == identity)
            .with_context(|| format!("{}: identity {identity} missing", codes_path.display()))?;
        let category = self
            .names
            .expressions
            .iter()
            .position(|e| e == expression)
            .with_context(|| {
                format!("{}: expression {expression} missing", codes_path.display())
            })?;
        let row = self.codes.expression_index(index, category);
        let (z_exp, z_id) = self.codes.lookup(&[row], &[id]);
        Ok(FaceCodes::new(
            self,
            scan,
            expression == NEUTRAL,
            to_vec(z_exp),
            to_vec(z_id),
            Origin::Training,
        ))
    }

    /// The training codes of every training scan, in `codes.json` order.
    pub fn all_training_codes(&self) -> Result<Vec<FaceCodes>> {
        self.names
            .scans
            .iter()
            .map(|s| self.training_codes(s))
            .collect()
    }

    /// The code-dependent part of the network (landmarks, generated weights) for a batch of faces.
    pub fn condition(&self, faces: &[&FaceCodes]) -> Conditioned {
        let rows = |f: &dyn Fn(&FaceCodes) -> &Vec<f32>| {
            let d = self.code_dim();
            let data: Vec<f32> = faces.iter().flat_map(|c| f(c).iter().copied()).collect();
            Tensor::<2>::from_data(TensorData::new(data, [faces.len(), d]), &self.device)
        };
        let neutral: Vec<bool> = faces.iter().map(|c| c.neutral).collect();
        self.net
            .condition(rows(&|c| &c.z_exp), rows(&|c| &c.z_id), &neutral)
    }

    /// This model on another device (e.g. the plain device for meshing after a fit on autodiff).
    pub fn to_device(&self, device: &Device) -> Self {
        Self {
            run: self.run.clone(),
            config: self.config.clone(),
            net: self.net.clone().to_device(device),
            codes: self.codes.clone().to_device(device),
            names: self.names.clone(),
            fingerprint: self.fingerprint.clone(),
            device: device.clone(),
        }
    }
}

pub(crate) fn to_vec(t: Tensor<2>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().expect("float data")
}
