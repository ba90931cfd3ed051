//! Checkpoints that survive a kill. Each is a directory
//! `<run>/checkpoints/epoch-NNNNNN/` holding `model.bpk` (network + codes,
//! burnpack), `optim.bpk` (Adam's state) and `state.json` (epoch, step,
//! seconds, the metrics so far). It is written under a temporary name and
//! renamed when complete; only then does `latest.json` (itself replaced
//! atomically) point at it. A kill at any moment leaves the previous
//! checkpoint in force, and a half-written one is never taken for a good
//! one. When to write one and how many to keep is a [`CheckpointPolicy`], apart from the
//! storage, as burn-train keeps its checkpointing strategy apart from its checkpointer.
use crate::metrics::EpochMetrics;
use burn::tensor::Bytes;
use imface_data::io::atomic;
use imface_run::error::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The checkpoints' directory under the run.
pub const DIR: &str = "checkpoints";
/// The pointer to the newest complete checkpoint, in [`DIR`].
pub const LATEST: &str = "latest.json";

/// When checkpoints are written and how many are kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CheckpointPolicy {
    /// A checkpoint after every `every`-th epoch, and after the last.
    pub every: usize,
    /// The newest `keep` checkpoints are kept (two: a kill while writing one, or a corrupt
    /// newest one, still leaves one to resume from).
    pub keep: usize,
}

impl CheckpointPolicy {
    /// Every `every` epochs (at least 1), two kept.
    pub fn every(every: usize) -> Self {
        Self {
            every: every.max(1),
            keep: 2,
        }
    }

    /// Whether to write a checkpoint once `epochs_done` of `epochs` are done.
    pub fn due(&self, epochs_done: usize, epochs: usize) -> bool {
        epochs_done.is_multiple_of(self.every) || epochs_done == epochs
    }
}

/// Where training stands (`state.json`): what a resumed run continues from.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    /// Epochs completed.
    pub epochs_done: usize,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Training time so far, summed over the epochs.
    pub seconds: f64,
    /// The metrics of every completed epoch.
    pub history: Vec<EpochMetrics>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Latest {
    dir: String,
    epochs_done: usize,
}

/// A checkpoint read back.
pub struct Checkpoint {
    /// `model.bpk`: network and codes (burnpack).
    pub model: Bytes,
    /// `optim.bpk`: Adam's state (burnpack).
    pub optim: Bytes,
    /// `state.json`.
    pub state: TrainState,
    /// The checkpoint's directory.
    pub dir: PathBuf,
}

fn name(epochs: usize) -> String {
    format!("epoch-{epochs:06}")
}

/// Writes a checkpoint of `epochs_done` epochs, keeping the newest `policy.keep`.
pub fn save(
    run: &Path,
    model: &[u8],
    optim: &[u8],
    state: &TrainState,
    policy: &CheckpointPolicy,
) -> Result<PathBuf> {
    let root = run.join(DIR);
    std::fs::create_dir_all(&root).with_context(|| format!("cannot create {}", root.display()))?;
    let final_dir = root.join(name(state.epochs_done));
    let tmp = root.join(format!(".{}.partial", name(state.epochs_done)));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).ok();
    }
    std::fs::create_dir_all(&tmp)?;
    atomic::write_bytes(&tmp.join("model.bpk"), model)?;
    atomic::write_bytes(&tmp.join("optim.bpk"), optim)?;
    atomic::write_json(&tmp.join("state.json"), state)?;
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir)
            .with_context(|| format!("cannot replace {}", final_dir.display()))?;
    }
    std::fs::rename(&tmp, &final_dir)
        .with_context(|| format!("cannot finish checkpoint {}", final_dir.display()))?;
    let latest = Latest {
        dir: name(state.epochs_done),
        epochs_done: state.epochs_done,
    };
    atomic::write_json(&root.join(LATEST), &latest)?;
    prune(&root, state.epochs_done, policy.keep.max(1));
    Ok(final_dir)
}

/// Removes what a run killed while writing a checkpoint leaves in `<run>/checkpoints`:
/// half-written checkpoint directories (`.epoch-NNNNNN.partial`) and temporaries. Only
/// the process that owns the run may call it.
pub fn remove_interrupted(run: &Path) -> Result<()> {
    let root = run.join(DIR);
    atomic::remove_stale_temporaries(&root)?;
    let entries = match std::fs::read_dir(&root) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("cannot list {}", root.display())),
    };
    for entry in entries {
        let path = entry
            .with_context(|| format!("cannot list {}", root.display()))?
            .path();
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        if name.starts_with(".epoch-") && name.ends_with(".partial") && path.is_dir() {
            std::fs::remove_dir_all(&path)
                .with_context(|| format!("cannot remove {}", path.display()))?;
            tracing::info!(dir = %path.display(), "removed a checkpoint an interrupted run left half-written");
        }
    }
    Ok(())
}

fn prune(root: &Path, newest: usize, keep: usize) {
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    let mut done: Vec<(usize, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let n = e
                .file_name()
                .to_string_lossy()
                .strip_prefix("epoch-")?
                .parse()
                .ok()?;
            Some((n, e.path()))
        })
        .filter(|(n, _)| *n <= newest)
        .collect();
    done.sort();
    let excess = done.len().saturating_sub(keep);
    for (_, p) in done.into_iter().take(excess) {
        std::fs::remove_dir_all(p).ok();
    }
}

/// The checkpoint `latest.json` points at.
pub fn load_latest(run: &Path) -> Result<Checkpoint> {
    let root = run.join(DIR);
    let latest_path = root.join(LATEST);
    let text = std::fs::read_to_string(&latest_path).with_context(|| {
        format!(
            "{} has no checkpoint ({} missing)",
            run.display(),
            latest_path.display()
        )
    })?;
    let latest: Latest = serde_json::from_str(&text)
        .with_context(|| format!("{}: corrupt checkpoint pointer", latest_path.display()))?;
    load_dir(&root.join(&latest.dir), Some(latest.epochs_done))
}

/// The checkpoint in `dir`; `epochs`, when known, is checked against its state.
fn load_dir(dir: &Path, epochs: Option<usize>) -> Result<Checkpoint> {
    let read = |f: &str| -> Result<Vec<u8>> {
        let p = dir.join(f);
        std::fs::read(&p).with_context(|| format!("cannot read checkpoint file {}", p.display()))
    };
    let state: TrainState = serde_json::from_slice(&read("state.json")?)
        .with_context(|| format!("{}: corrupt state.json", dir.display()))?;
    if let Some(epochs) = epochs.filter(|&e| e != state.epochs_done) {
        bail!(
            "{}: state.json says {} epochs, latest.json {epochs}",
            dir.display(),
            state.epochs_done,
        );
    }
    Ok(Checkpoint {
        model: Bytes::from_bytes_vec(read("model.bpk")?),
        optim: Bytes::from_bytes_vec(read("optim.bpk")?),
        state,
        dir: dir.to_path_buf(),
    })
}

/// Resumes from the newest checkpoint that `restore` accepts: the one `latest.json` points
/// at, else (a truncated or corrupt file, a broken pointer) the older ones kept beside it,
/// newest first, each refusal logged. Only when none is usable is it an error, naming why
/// each was refused.
pub fn restore_newest<T>(
    run: &Path,
    mut restore: impl FnMut(Checkpoint) -> Result<T>,
) -> Result<T> {
    let root = run.join(DIR);
    let mut older: Vec<(usize, PathBuf)> = std::fs::read_dir(&root)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok())
                .filter_map(|e| {
                    let n = e
                        .file_name()
                        .to_str()?
                        .strip_prefix("epoch-")?
                        .parse()
                        .ok()?;
                    Some((n, e.path()))
                })
                .collect()
        })
        .unwrap_or_default();
    older.sort();
    let mut refused: Vec<String> = vec![];
    let latest = load_latest(run);
    let latest_dir = latest.as_ref().ok().map(|c| c.dir.clone());
    let candidates = std::iter::once(latest).chain(
        older
            .into_iter()
            .rev()
            .filter(|(_, dir)| Some(dir) != latest_dir.as_ref())
            .map(|(_, dir)| load_dir(&dir, None)),
    );
    for (k, ck) in candidates.enumerate() {
        let dir = ck.as_ref().map(|c| c.dir.clone()).ok();
        match ck.and_then(&mut restore) {
            Ok(t) => {
                if k > 0 {
                    tracing::warn!(
                        "resuming from the older checkpoint {}",
                        dir.unwrap_or_default().display()
                    );
                }
                return Ok(t);
            }
            Err(e) => {
                tracing::warn!("checkpoint not usable: {e:#}");
                refused.push(format!("{e:#}"));
            }
        }
    }
    bail!(
        "{}: no usable checkpoint to resume from:\n  {}",
        run.display(),
        refused.join("\n  ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_policy_checkpoints_every_nth_and_the_last_epoch_and_keeps_the_newest() {
        let policy = CheckpointPolicy { every: 3, keep: 2 };
        let due: Vec<usize> = (1..=8).filter(|&e| policy.due(e, 8)).collect();
        assert_eq!(due, vec![3, 6, 8]);
        assert_eq!(CheckpointPolicy::every(0).every, 1);
        let run = std::env::temp_dir().join(format!("imface-policy-{}", std::process::id()));
        std::fs::remove_dir_all(&run).ok();
        let state = |e: usize| TrainState {
            epochs_done: e,
            steps: e,
            seconds: 0.0,
            history: vec![],
        };
        for e in due {
            save(&run, b"m", b"o", &state(e), &policy).unwrap();
        }
        let mut kept: Vec<String> = std::fs::read_dir(run.join(DIR))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("epoch-"))
            .collect();
        kept.sort();
        assert_eq!(kept, vec!["epoch-000006", "epoch-000008"]);
        assert_eq!(load_latest(&run).unwrap().state.epochs_done, 8);
        std::fs::remove_dir_all(&run).ok();
    }
}
