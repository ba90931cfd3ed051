//! Shipped models: trained ImFace models that come with the project (`models/<name>/` in the
//! repository: weights, resolved config, code names, template landmarks, preprocessing
//! settings), so that a scan can be fitted, meshed or edited without training first.
//!
//! Every `--model` argument goes through [`resolve`]: a path to a run directory (anything
//! that exists, or that looks like a path), or the name of a shipped model, looked up in
//! `$IMFACE_MODELS`, then in this source tree's `models/`, then in
//! `<user data dir>/imface/models/`. No argument means [`DEFAULT_MODEL`].
use imface_run::error::{Result, bail};
use std::path::{Path, PathBuf};

/// The model used where `--model` is not given.
pub const DEFAULT_MODEL: &str = "ict-v5";
/// A directory of named models searched first.
pub const MODELS_ENV: &str = "IMFACE_MODELS";
/// The file whose presence makes a directory a model (`imface train`'s final weights).
const WEIGHTS: &str = "model.bpk";

/// Where named models are looked for, in order, with how each place was chosen.
pub fn search_dirs() -> Vec<(PathBuf, &'static str)> {
    let mut dirs = vec![];
    if let Some(d) = std::env::var_os(MODELS_ENV) {
        dirs.push((PathBuf::from(d), "$IMFACE_MODELS"));
    }
    dirs.push((
        imface_data::ict::workspace_root().join("models"),
        "the source tree",
    ));
    if let Some(d) = dirs::data_dir() {
        dirs.push((d.join("imface").join("models"), "the user data directory"));
    }
    dirs
}

/// True when `arg` is meant as a path rather than a model name.
fn looks_like_path(arg: &str) -> bool {
    arg.contains('/') || arg.contains('\\') || arg.starts_with('.') || Path::new(arg).exists()
}

/// The run directory that `arg` (a `--model` value; `None`: [`DEFAULT_MODEL`]) means.
pub fn resolve(arg: Option<&str>) -> Result<PathBuf> {
    resolve_in(arg, &search_dirs())
}

/// [`resolve`] against given search directories.
pub fn resolve_in(arg: Option<&str>, dirs: &[(PathBuf, &'static str)]) -> Result<PathBuf> {
    let name = arg.unwrap_or(DEFAULT_MODEL);
    if arg.is_some() && looks_like_path(name) {
        return Ok(PathBuf::from(name));
    }
    for (dir, _) in dirs {
        let candidate = dir.join(name);
        if candidate.join(WEIGHTS).is_file() {
            tracing::info!("model {name}: {}", candidate.display());
            return Ok(candidate);
        }
    }
    let looked: Vec<String> = dirs
        .iter()
        .map(|(d, why)| format!("{} ({why})", d.display()))
        .collect();
    let known = available_in(dirs);
    let hint = if arg.is_none() {
        format!(
            "no --model was given, and the default model {DEFAULT_MODEL} is not installed. It \
             ships in the repository's models/{DEFAULT_MODEL}/: run from a clone, set \
             {MODELS_ENV} to the clone's models/ directory, or copy that directory into {}; or \
             pass --model RUN for a model of your own (`imface train`)",
            dirs.last()
                .map_or("models/".into(), |(d, _)| d.display().to_string())
        )
    } else {
        format!(
            "'{name}' is neither a directory nor a shipped model (known: {})",
            if known.is_empty() {
                "none found".to_string()
            } else {
                known.join(", ")
            }
        )
    };
    bail!("model {name}: {hint}; looked in {}", looked.join(", "))
}

/// Names of the shipped models found in `dirs`, sorted, without repeats.
pub fn available_in(dirs: &[(PathBuf, &'static str)]) -> Vec<String> {
    let mut names: Vec<String> = dirs
        .iter()
        .filter_map(|(d, _)| std::fs::read_dir(d).ok())
        .flatten()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().join(WEIGHTS).is_file())
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .collect();
    names.sort();
    names.dedup();
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model_dir(root: &Path, name: &str) -> PathBuf {
        let d = root.join(name);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join(WEIGHTS), b"weights").unwrap();
        d
    }

    #[test]
    fn names_are_looked_up_in_order_and_paths_pass_through() {
        let tmp = tempfile::tempdir().unwrap();
        let (first, second) = (tmp.path().join("a"), tmp.path().join("b"));
        let in_second = model_dir(&second, "ict-v5");
        let other = model_dir(&second, "other");
        let in_first = model_dir(&first, "other");
        let dirs = vec![(first.clone(), "first"), (second.clone(), "second")];
        assert_eq!(resolve_in(None, &dirs).unwrap(), in_second);
        assert_eq!(resolve_in(Some("other"), &dirs).unwrap(), in_first);
        assert_ne!(in_first, other);
        // A path is taken as it is, even one that does not exist (loading then names it).
        assert_eq!(
            resolve_in(Some("./runs/x"), &dirs).unwrap(),
            PathBuf::from("./runs/x")
        );
        let given = in_second.display().to_string();
        assert_eq!(
            resolve_in(Some(&given), &dirs).unwrap(),
            PathBuf::from(&given)
        );
        assert_eq!(available_in(&dirs), vec!["ict-v5", "other"]);
    }

    #[test]
    fn a_missing_model_names_every_place_and_the_known_models() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("models");
        model_dir(&dir, "ict-v0");
        let dirs = vec![(dir.clone(), "here")];
        let err = resolve_in(Some("ict-v9"), &dirs).unwrap_err().to_string();
        assert!(
            err.contains("ict-v9") && err.contains("known: ict-v0"),
            "{err}"
        );
        assert!(err.contains(&dir.display().to_string()), "{err}");
        let err = resolve_in(None, &[(tmp.path().join("none"), "nowhere")])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no --model was given") && err.contains(MODELS_ENV),
            "{err}"
        );
    }
}
