//! A model refined from another on one scan (`imface fit`'s default refinement, the generated weights):
//! its directory holds the base model's small files (config, code names, template landmarks,
//! preprocessing settings), `refined.json` naming the base (its path and fingerprint), and
//! `generated.bpk`, the generated-weight biases that differ from the base's
//! (`ImFace::generated_biases_mut`, ~45k numbers): ~0.2 MB in all against the 9.9 MB of a
//! full copy at f16, which a thousand refined scans would pay a thousand times. Loading reads
//! the base's weights and puts the refined biases in. The base is looked for at its recorded
//! absolute path, then at its path relative to the refined directory (the two moved together:
//! a project directory copied to another disk), then where the caller says (a shipped model of
//! the same name); whichever is found must still have the recorded fingerprint, and a base
//! that is nowhere or changed is named, not guessed at. `imface export` of a refined directory
//! writes a full model that stands alone.
use crate::config::TrainConfig;
use crate::error::{Context, Result, bail};
use crate::export::{WeightPrecision, replace_with, stage_with};
use crate::files::{GENERATED, MODEL, REFINED};
use crate::trainable::Trainable;
use burn::module::{Module, Param};
use burn::store::ModuleRecord;
use burn::tensor::{DType, Tensor};
use imface_model::imface::ImFace;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `refined.json`: the model a refined directory's other weights are.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefinedFrom {
    /// The base model's directory (absolute).
    pub base: PathBuf,
    /// The fingerprint of the base's weights when the scan was refined.
    pub base_fingerprint: String,
    /// The base's directory relative to the refined directory, for when both have moved
    /// together; absent where no relative path joins them (another drive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_relative: Option<PathBuf>,
}

/// The generated-weight biases as a module of their own, for their record.
#[derive(Module, Debug)]
struct GeneratedBiases {
    biases: Vec<Param<Tensor<3>>>,
}

impl GeneratedBiases {
    /// `net`'s ([`ImFace::generated_biases_mut`]).
    fn of(net: &mut ImFace) -> Self {
        let biases = net
            .generated_biases_mut()
            .into_iter()
            .map(|b| b.clone())
            .collect();
        Self { biases }
    }
}

/// Whether `dir` is a refined model directory (it has `refined.json`).
pub fn is_refined(dir: &Path) -> bool {
    dir.join(REFINED).is_file()
}

/// The base of the refined directory `dir`, as its `refined.json` says.
pub fn refined_from(dir: &Path) -> Result<RefinedFrom> {
    let path = dir.join(REFINED);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{}: not a refined model's record", path.display()))
}

/// Writes `net` (the network of the model directory `like`, with its generated-weight biases
/// refined; nothing else may differ) into `out` as a refined model directory, the biases at
/// `precision`. Its base is the model at `base` with fingerprint `base_fingerprint`: `like`
/// itself, or `like`'s own base where it was found when `like` is refined too (the biases are
/// stored whole, not as a difference, so a refined model never depends on another refined
/// one). An existing `out` is replaced only once the new directory is complete beside it.
pub fn write_refined_like(
    like: &Path,
    base: &Path,
    base_fingerprint: &str,
    mut net: ImFace,
    precision: WeightPrecision,
    out: &Path,
) -> Result<()> {
    let base =
        std::path::absolute(base).with_context(|| format!("cannot resolve {}", base.display()))?;
    let from = RefinedFrom {
        base_relative: path_between(&base, out)?,
        base,
        base_fingerprint: base_fingerprint.to_string(),
    };
    let mut biases = GeneratedBiases::of(&mut net);
    if precision == WeightPrecision::F16 {
        biases = biases.map(&mut crate::export::CastTo(DType::F16));
    }
    let generated = biases
        .into_record()
        .into_bytes()
        .with_context(|| format!("cannot encode the refined weights for {}", out.display()))?
        .to_vec();
    let record = serde_json::to_vec_pretty(&from).expect("a plain record");
    let staged = stage_with(like, &[(GENERATED, &generated), (REFINED, &record)], out)?;
    replace_with(staged, out)
}

/// Where else a refined model's base may be, asked of its record only when the base is at
/// neither its recorded path nor beside the refined directory (`imface-infer` looks for a
/// shipped model of the same name where shipped models are: a clone that moved).
pub type FindBase<'a> = &'a dyn Fn(&RefinedFrom) -> Option<PathBuf>;

/// The refined directory `dir`'s config and module on `dev`, the bytes its fingerprint is
/// taken of (the base's fingerprint, then `generated.bpk`), and its base as found. The base is
/// looked for at its recorded path, then beside `dir`, then where `elsewhere` says, and the
/// first with the recorded fingerprint is taken.
pub(crate) fn load_refined(
    dir: &Path,
    dev: &burn::tensor::Device,
    elsewhere: FindBase,
) -> Result<(TrainConfig, Trainable, Vec<u8>, RefinedFrom)> {
    let mut from = refined_from(dir)?;
    let beside = from.base_relative.as_ref().map(|r| dir.join(r));
    // The first place whose weights are the base's: a copy beside the refined directory
    // still loads when the recorded one has since been retrained.
    let mut looked = vec![];
    let candidates = std::iter::once(from.base.clone())
        .chain(beside)
        .chain(std::iter::once_with(|| elsewhere(&from)).flatten());
    let mut found = None;
    for base in candidates {
        let weights = base.join(MODEL);
        if !weights.is_file() {
            looked.push(format!("{}: no {MODEL}", base.display()));
            continue;
        }
        let bytes = std::fs::read(&weights)
            .with_context(|| format!("cannot read {}", weights.display()))?;
        let fingerprint = imface_data::fingerprint::hex(&bytes);
        if fingerprint == from.base_fingerprint {
            found = Some((base, bytes));
            break;
        }
        looked.push(format!(
            "{}: weights changed since (fingerprint {fingerprint})",
            base.display()
        ));
    }
    let Some((found, bytes)) = found else {
        bail!(
            "{}: refined from the model at {} (fingerprint {}), which is not there as it was \
             ({}); put that model back there, or fit the scan again",
            dir.display(),
            from.base.display(),
            from.base_fingerprint,
            looked.join("; ")
        );
    };
    // Found elsewhere than recorded (through `..`): as the file system has it, for what a
    // model refined from this one records.
    from.base = if found == from.base {
        found
    } else {
        std::fs::canonicalize(&found).unwrap_or(found)
    };
    let (config, mut trained) = crate::load::load_trained_from(&from.base, bytes, dev)?;
    let path = dir.join(GENERATED);
    let generated =
        std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let shapes = GeneratedBiases::of(&mut trained.net);
    let record = ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(generated.clone()))
        .with_context(|| format!("{}: not a weights record (truncated?)", path.display()))?
        .cast_to_module_dtype();
    let loaded = shapes.try_load_record(record).with_context(|| {
        format!(
            "{}: does not fit the network of {}",
            path.display(),
            from.base.display()
        )
    })?;
    for (bias, value) in trained
        .net
        .generated_biases_mut()
        .into_iter()
        .zip(loaded.biases)
    {
        *bias = Param::initialized(bias.id, value.val());
    }
    let mut material = from.base_fingerprint.clone().into_bytes();
    material.extend_from_slice(&generated);
    Ok((config, trained, material, from))
}

/// The path from the directory `out` (created if missing) to the directory `base`, both
/// resolved as the file system has them (symbolic links followed, `..` taken out: a `..` read
/// from `out` is the file system's), or `None` where none leads (another drive or root).
fn path_between(base: &Path, out: &Path) -> Result<Option<PathBuf>> {
    let canonical = |p: &Path| {
        std::fs::canonicalize(p).with_context(|| format!("cannot resolve {}", p.display()))
    };
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    let name = out
        .file_name()
        .with_context(|| format!("{}: not a directory's name", out.display()))?;
    Ok(relative_path(
        &canonical(base)?,
        &canonical(parent)?.join(name),
    ))
}

/// The path that leads from the directory `from` to `to` (both absolute, neither with `..` in
/// it), or `None` where none does (another drive or root). Written here rather than taken from
/// a crate: the ten lines below are all of it.
fn relative_path(to: &Path, from: &Path) -> Option<PathBuf> {
    let (to, from): (Vec<_>, Vec<_>) = (to.components().collect(), from.components().collect());
    if to.first() != from.first() {
        return None;
    }
    let common = to.iter().zip(&from).take_while(|(a, b)| a == b).count();
    let mut rel: PathBuf = from[common..].iter().map(|_| "..").collect();
    rel.extend(&to[common..]);
    Some(rel)
}

#[cfg(test)]
mod tests {
    use super::{path_between, relative_path};
    use std::path::{Path, PathBuf};

    /// Written from an output path with `..` in it, or reached through a symbolic link, the
    /// relative path still leads to the base, as the file system follows it.
    #[test]
    fn the_path_between_two_directories_is_the_file_systems() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path();
        let base = root.join("models/base");
        std::fs::create_dir_all(&base).unwrap();
        std::fs::create_dir_all(root.join("work")).unwrap();
        let mut outs = vec![root.join("work/../fits/002/neutral/model")];
        #[cfg(unix)]
        {
            std::fs::create_dir_all(root.join("deep/real")).unwrap();
            std::os::unix::fs::symlink(root.join("deep/real"), root.join("link")).unwrap();
            outs.push(root.join("link/fits/model"));
        }
        for out in outs {
            let rel = path_between(&base, &out).unwrap().expect("one root");
            std::fs::create_dir_all(&out).unwrap();
            assert_eq!(
                out.join(&rel).canonicalize().unwrap(),
                base.canonicalize().unwrap(),
                "{} + {}",
                out.display(),
                rel.display()
            );
        }
    }

    #[test]
    fn a_relative_path_leads_from_one_directory_to_the_other() {
        let rel = |to: &str, from: &str| relative_path(Path::new(to), Path::new(from));
        assert_eq!(
            rel("/p/models/base", "/p/fits/a/neutral/model"),
            Some(PathBuf::from("../../../../models/base"))
        );
        assert_eq!(rel("/p/base", "/p/base/x"), Some(PathBuf::from("..")));
        assert_eq!(rel("/p/a/b", "/p"), Some(PathBuf::from("a/b")));
        // Followed from `from`, it arrives at `to`'s directory.
        let from = Path::new("/srv/runs/fits/002/neutral/model");
        let joined = from.join(rel("/srv/models/ict", from.to_str().unwrap()).unwrap());
        let mut resolved = PathBuf::new();
        for c in joined.components() {
            match c {
                std::path::Component::ParentDir => {
                    resolved.pop();
                }
                c => resolved.push(c),
            }
        }
        assert_eq!(resolved, Path::new("/srv/models/ict"));
    }
}
