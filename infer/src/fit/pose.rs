//! The pose of a located scan refined from its own fit. The mean face's landmarks, carried
//! onto the scan by the search (`located.rs`), are those of an average face at rest; the
//! scan's face is another person's, often with an expression. The codes fitted to the scan
//! know better: the scan's points they warp onto the template's landmarks are this face's
//! (`landmarks::fit_landmarks`), in the frame the scan was normalised to. Carried back into
//! the scan's frame, they replace the searched ones, and the scan is aligned, cropped and sampled anew by them:
//! the alignment the training scans had, from landmarks where hand-placed ones would be.
//! Each round ([`crate::locate::LocateConfig::pose_passes`]) is a codes-only fit of
//! `pose_steps` steps (the model's frame moves little after the first); the fit proper
//! follows on the final alignment.
use super::landmarks::{fit_landmarks, in_scan_frame};
use super::located::{LocatedRecord, Locating};
use super::targets::{FitTarget, Targets};
use super::{FitConfig, fit};
use imface_run::error::Result;
use indicatif::ProgressBar;
use std::collections::BTreeSet;
use std::time::Instant;

/// The codes-only fit of a pose round.
fn round_config(cfg: &FitConfig) -> FitConfig {
    let mut c = cfg.clone();
    c.steps = cfg.locate.pose_steps;
    c.refine.joint = false;
    c.refine.steps = 0;
    c
}

/// Refines the poses of the targets named in `to_refine`, round by round until each has had
/// its `pose_passes`: fits them, moves their landmarks to those the fit generates, and
/// replaces each target by what `reread` makes of the scans so moved (the names given, their
/// new targets, and the scans that could no longer be read). Returns the scans that failed.
pub fn refine_poses(
    l: &Locating,
    to_refine: &BTreeSet<String>,
    targets: &mut Vec<FitTarget>,
    mut reread: impl FnMut(&BTreeSet<String>) -> Result<Targets>,
) -> Result<Vec<(String, String)>> {
    let cfg = round_config(l.cfg);
    let mut failed = vec![];
    for round in 1..=l.cfg.locate.pose_passes {
        let start = Instant::now();
        // Each target still short of this round, with its record.
        let (todo, records): (Vec<FitTarget>, Vec<LocatedRecord>) = targets
            .iter()
            .filter(|t| to_refine.contains(&t.name))
            .filter_map(|t| {
                let record = LocatedRecord::read(&l.dir(&t.name)).ok().flatten()?;
                (record.passes < round).then(|| (t.clone(), record))
            })
            .unzip();
        if todo.is_empty() {
            continue;
        }
        let outcomes = fit(l.model, &todo, &cfg, &ProgressBar::hidden())?;
        let mut moved = BTreeSet::new();
        for ((t, mut record), o) in todo.iter().zip(records).zip(outcomes) {
            let o = match o {
                Ok(o) => o,
                Err(e) => {
                    tracing::warn!(scan = %t.name, "pose round {round}: {e}; the landmarks stay");
                    continue;
                }
            };
            let found = fit_landmarks(l.model, &o.codes, t);
            record.landmarks = in_scan_frame(t.frame.as_ref(), found);
            record.passes = round;
            record.write(&l.dir(&t.name))?;
            moved.insert(t.name.clone());
        }
        let (fresh, unreadable) = reread(&moved)?;
        failed.extend(unreadable);
        targets.retain(|t| !moved.contains(&t.name));
        targets.extend(fresh.into_iter().map(|mut t| {
            t.landmarks = None;
            t.located = true;
            t
        }));
        targets.sort_by(|a, b| a.name.cmp(&b.name));
        tracing::info!(
            round,
            scans = moved.len(),
            seconds = %format!("{:.1}", start.elapsed().as_secs_f64()),
            "located scans aligned anew by the landmarks of their fitted codes"
        );
    }
    Ok(failed)
}
