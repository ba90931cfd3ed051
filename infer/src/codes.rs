//! Codes files: the latent codes (z_exp, z_id) of one face, as JSON, tied to
//! the weights they belong to by the model's fingerprint. `imface fit`,
//! `edit` and `sample` write them; `mesh`, `correspond` and `edit` read them.
//! A codes file of another model is refused with both fingerprints named:
//! its numbers would silently mesh some other face.
use crate::trained::{TrainedModel, to_vec};
use burn::tensor::{Tensor, TensorData};
use imface_data::io::atomic;
use imface_data::scan_id::ScanId;
use imface_model::imface::Conditioned;
use imface_run::error::{Context, Result, bail};
use imface_run::files::CODES;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The `format` of codes files this version reads and writes.
pub const FORMAT: &str = "imface-codes/1";
/// A fitted face's codes file in an output directory `<identity>/<expression>/`.
pub const CODES_FILE: &str = "codes.json";

/// Where a face's codes came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// A training scan's learnt codes.
    Training,
    /// Fitted to a scan (`imface fit`).
    Fit,
    /// An edited face (`imface edit`).
    Edit,
    /// Drawn from the learnt code distributions (`imface sample`).
    Sample,
}

/// One face's codes file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaceCodes {
    /// [`FORMAT`].
    pub format: String,
    /// Fingerprint of the model's weights (`TrainedModel::fingerprint`).
    pub model: String,
    /// The face, `<identity>/<expression>` for scans.
    pub name: String,
    /// Neutral faces bypass ExpNet (E(p) = p).
    pub neutral: bool,
    /// Where the codes came from.
    pub origin: Origin,
    /// The expression code, the model's code size.
    pub z_exp: Vec<f32>,
    /// The identity code, the model's code size.
    pub z_id: Vec<f32>,
}

impl FaceCodes {
    /// The codes of face `name` for `model`, in the current format.
    pub fn new(
        model: &TrainedModel,
        name: &str,
        neutral: bool,
        z_exp: Vec<f32>,
        z_id: Vec<f32>,
        origin: Origin,
    ) -> Self {
        Self {
            format: FORMAT.into(),
            model: model.fingerprint.clone(),
            name: name.into(),
            neutral,
            origin,
            z_exp,
            z_id,
        }
    }

    /// Reads a codes file and checks it belongs to `model`.
    pub fn read(path: &Path, model: &TrainedModel) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read codes file {}", path.display()))?;
        let codes: FaceCodes = serde_json::from_str(&text)
            .with_context(|| format!("{}: not an imface codes file", path.display()))?;
        if codes.format != FORMAT {
            bail!(
                "{}: format '{}', expected '{FORMAT}'",
                path.display(),
                codes.format
            );
        }
        if codes.model != model.fingerprint {
            // A refined fit's codes belong to the network refined beside them.
            let refined = crate::fit::refine::refined_model_beside(path);
            if let Some(m) = refined.filter(|m| m.as_path() != model.run.as_path()) {
                bail!(
                    "{}: codes of the network refined for this scan; read them with --model {} \
                     (`imface mesh`, `correspond` and `edit` do without --model)",
                    path.display(),
                    m.display()
                );
            }
            bail!(
                "{}: codes of another model (weights {}); {} has weights {}. Fit the scan with this model first",
                path.display(),
                codes.model,
                model.run.display(),
                model.fingerprint
            );
        }
        let d = model.code_dim();
        if codes.z_exp.len() != d || codes.z_id.len() != d {
            bail!(
                "{}: codes of length {}/{}, the model's are {d}",
                path.display(),
                codes.z_exp.len(),
                codes.z_id.len()
            );
        }
        if let Some(bad) = codes
            .z_exp
            .iter()
            .chain(&codes.z_id)
            .position(|x| !x.is_finite())
        {
            bail!("{}: code entry {bad} is not finite", path.display());
        }
        Ok(codes)
    }

    /// Writes the codes file as JSON, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        Ok(atomic::write_json(path, self)?)
    }
}

/// Codes named on a command line: a codes file, a directory of
/// `<identity>/<expression>/codes.json` (a fit's output), or the name of one
/// of the model's training scans (`<identity>/<expression>`).
pub fn resolve(spec: &Path, model: &TrainedModel) -> Result<Vec<(PathBuf, FaceCodes)>> {
    if spec.is_file() {
        return Ok(vec![(spec.to_path_buf(), FaceCodes::read(spec, model)?)]);
    }
    if spec.is_dir() {
        let files = codes_files(spec)?;
        if files.is_empty() {
            bail!(
                "{}: no {CODES_FILE} files under it (<identity>/<expression>/{CODES_FILE})",
                spec.display()
            );
        }
        return files
            .into_iter()
            .map(|f| FaceCodes::read(&f, model).map(|c| (f, c)))
            .collect();
    }
    let name = spec.to_string_lossy();
    if model.names.scans.iter().any(|s| *s == name) {
        return Ok(vec![(spec.to_path_buf(), model.training_codes(&name)?)]);
    }
    bail!(
        "{}: neither a codes file, a directory of them, nor a training scan of {}",
        spec.display(),
        model.run.display()
    )
}

/// `<dir>/<a>/<b>/codes.json` and `<dir>/<a>/codes.json`, sorted; not inside model
/// directories (a refined scan's `<scan>/model/`, whose `codes.json` names the training codes)
/// nor unfinished temporaries (`.imface-*`).
pub fn codes_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = vec![];
    let direct = dir.join(CODES_FILE);
    if direct.is_file() {
        out.push(direct);
    }
    let mut stack = vec![(dir.to_path_buf(), 0)];
    while let Some((d, depth)) = stack.pop() {
        if depth == 2 {
            continue;
        }
        for entry in
            std::fs::read_dir(&d).with_context(|| format!("{}: cannot list", d.display()))?
        {
            let p = entry?.path();
            let temporary = p
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(".imface-"));
            if p.is_dir() && !temporary && !p.join(imface_run::files::CONFIG).is_file() {
                if p.join(CODES_FILE).is_file() {
                    out.push(p.join(CODES_FILE));
                }
                stack.push((p, depth + 1));
            }
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

/// The codes a model holds: its training scans', and the conditioning of the network by any
/// faces' codes. (An impl of `TrainedModel` here, so that the model does not depend on the
/// codes format: `trained.rs` loads weights, this file owns codes.)
impl TrainedModel {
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
        let scan_id = ScanId::parse(scan).context("scan names are <identity>/<expression>")?;
        let (identity, expression) = (&scan_id.identity, &scan_id.expression);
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
            scan_id.is_neutral(),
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
}
