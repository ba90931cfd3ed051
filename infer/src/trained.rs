//! A finished training run, loaded for inference: the network, the training
//! codes with the names of their scans, and a fingerprint of the weights that
//! every codes file carries (codes only mean something for the weights they
//! were trained or fitted with).
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use imface_model::{embeddings::Embeddings, imface::ImFace};
use imface_run::code_names::CodeNames;
use imface_run::config::TrainConfig;
use imface_run::error::{Result, bail};
use imface_run::files::CODES;
use std::path::{Path, PathBuf};

/// A finished run loaded onto a device, ready for inference.
pub struct TrainedModel {
    /// The run directory.
    pub run: PathBuf,
    /// The run's training config.
    pub config: TrainConfig,
    /// The trained network.
    pub net: ImFace,
    /// The training scans' codes.
    pub codes: Embeddings,
    /// The names of the code tables' rows.
    pub names: CodeNames,
    /// FNV-1a of `model.bpk` (of a refined model's base fingerprint and `generated.bpk`).
    pub fingerprint: String,
    /// The fingerprint of the model this one was refined from, or its own
    /// (`imface_run::load::LoadedModel::base_fingerprint`): models with the same base share the
    /// template space.
    pub base_fingerprint: String,
    /// Where that model is (`imface_run::load::LoadedModel::base_dir`).
    pub base_dir: PathBuf,
    /// The device the network is on.
    pub device: Device,
}

impl TrainedModel {
    /// Loads the run directory `run` (`imface train --out`) onto `device`.
    pub fn load(run: &Path, device: &Device) -> Result<Self> {
        imface_run::load::require_finished(run)?;
        let imface_run::load::LoadedModel {
            config,
            trained,
            fingerprint,
            base_fingerprint,
            base_dir,
        } = imface_run::load::load_model_with_base(run, device, &moved_shipped_base)?;
        let names = CodeNames::read(run)?;
        let names_path = run.join(CODES);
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
            base_fingerprint,
            base_dir,
            device: device.clone(),
        })
    }

    /// Length of z_exp and z_id.
    pub fn code_dim(&self) -> usize {
        self.config.model.embeddings.dim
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
            base_fingerprint: self.base_fingerprint.clone(),
            base_dir: self.base_dir.clone(),
            device: device.clone(),
        }
    }
}

pub(crate) fn to_vec(t: Tensor<2>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().expect("float data")
}

/// Where the base of a refined model is now when it is neither at the path recorded nor beside
/// the refined directory, if it was a shipped model (a clone that moved, or one installed
/// elsewhere): the shipped model of the same name wherever `shipped::resolve` finds it. Its
/// fingerprint is checked on load like the recorded one's.
pub fn moved_shipped_base(from: &imface_run::refined::RefinedFrom) -> Option<std::path::PathBuf> {
    let name = from.base.file_name()?.to_str()?;
    crate::shipped::resolve(Some(name))
        .ok()
        .filter(|p| p.join(imface_run::files::MODEL).is_file())
}
