//! Raw scans and point clouds that come without landmarks, made ready to fit: each is searched
//! for the model's mean face (`crate::locate`, any pose and unit), and the landmarks found
//! stand in for hand-placed ones. A raw scan then goes through the preprocessing as any
//! other, from its own units (`ScanRecord::mm_per_unit`); a cloud is aligned by them as by a
//! sidecar. The landmarks are then refined from the fitted codes (`pose.rs`).
//!
//! What was found is kept per scan in `<out>/<name>/located.json` (the search's scores, the
//! unit, the landmarks as they now stand, in the scan's units) and
//! `<out>/<name>/located.landmarks.txt` (the landmarks alone, the preprocessing's sidecar):
//! a later run with the same model reads them instead of searching again (`--force` searches
//! anew). A scan whose face cannot be found fails alone, with the reason and the best score.
use super::FitConfig;
use crate::locate::{LocatedFace, locate_face, template::FaceTemplate};
use crate::trained::TrainedModel;
use glam::DVec3;
use imface_data::io::{atomic, read_mesh};
use imface_data::sources::{LandmarkSource, ScanRecord};
use imface_data::{landmarks::Landmarks, scan_id::ScanId};
use imface_run::error::{Context, Result};
use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

/// What the search found for a scan, beside its fit.
pub const LOCATED_FILE: &str = "located.json";
/// The landmarks found, as a sidecar (`x y z` lines, the scan's units).
pub const LOCATED_LANDMARKS: &str = "located.landmarks.txt";

/// A located scan's record (`located.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocatedRecord {
    /// The fingerprint of the model whose mean face was searched for.
    pub model: String,
    /// What the search found.
    pub search: LocatedFace,
    /// Rounds of refitting the pose from the fitted codes' landmarks since (`pose.rs`).
    pub passes: usize,
    /// The landmarks as they now stand, in the scan's frame and units.
    pub landmarks: [DVec3; 5],
    /// Millimetres per unit of the scan.
    pub mm_per_unit: f64,
    /// Seconds the search took.
    pub seconds: f64,
}

impl LocatedRecord {
    /// Reads `<dir>/located.json`, when there.
    pub fn read(dir: &Path) -> Result<Option<Self>> {
        super::read_json_if_there(&dir.join(LOCATED_FILE), "a located record")
    }

    /// Writes `<dir>/located.json` and `<dir>/located.landmarks.txt` (each atomically).
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        Landmarks(self.landmarks.to_vec()).write(&dir.join(LOCATED_LANDMARKS))?;
        atomic::write_json(&dir.join(LOCATED_FILE), self)?;
        Ok(())
    }
}

/// What [`Locating::locate_records`] made of a run's raw scans.
#[derive(Debug, Default)]
pub struct LocatedRecords {
    /// Every scan that can go on to preprocessing, the located ones pointing at their found
    /// landmarks and units.
    pub records: Vec<ScanRecord>,
    /// The names of the located scans.
    pub located: BTreeSet<String>,
    /// Of those, the ones whose pose the fit is still to refine (found by this run, or by one
    /// that stopped before its pose passes).
    pub to_refine: BTreeSet<String>,
    /// The scans whose face was not found: name and reason.
    pub failed: Vec<(String, String)>,
}

/// Locating the scans of one fitting run: the model, its mean face (made once, when first
/// needed), the settings and where the records go.
pub struct Locating<'a> {
    /// The model searched with.
    pub model: &'a TrainedModel,
    /// The fit's settings (`locate` among them; the pose passes fit with the rest).
    pub cfg: &'a FitConfig,
    /// The fitting run's output directory.
    pub out: &'a Path,
    /// Search anew even where an earlier run's record is there.
    pub force: bool,
    /// Millimetres per normalised unit (the model's crop radius).
    pub radius_mm: f64,
    template: OnceLock<std::result::Result<FaceTemplate, String>>,
}

impl<'a> Locating<'a> {
    /// Locating into `out` with `model` and `cfg`.
    pub fn new(
        model: &'a TrainedModel,
        cfg: &'a FitConfig,
        out: &'a Path,
        force: bool,
        radius_mm: f64,
    ) -> Self {
        Self {
            model,
            cfg,
            out,
            force,
            radius_mm,
            template: OnceLock::new(),
        }
    }

    /// The model's mean face.
    pub fn template(&self) -> std::result::Result<&FaceTemplate, String> {
        self.template
            .get_or_init(|| {
                let t = Instant::now();
                let made = FaceTemplate::of_model(self.model).map_err(|e| format!("{e:#}"));
                tracing::info!(
                    seconds = %format!("{:.2}", t.elapsed().as_secs_f64()),
                    "meshed the model's mean face to find faces with"
                );
                made
            })
            .as_ref()
            .map_err(Clone::clone)
    }

    /// The fit output directory of scan `name`.
    pub fn dir(&self, name: &str) -> PathBuf {
        ScanId::dir_of_name(self.out, name)
    }

    /// An earlier run's record of `name` made with this model, unless forced.
    pub fn earlier(&self, name: &str) -> Option<LocatedRecord> {
        if self.force {
            return None;
        }
        match LocatedRecord::read(&self.dir(name)) {
            Ok(Some(r)) if r.model == self.model.fingerprint => Some(r),
            Ok(_) => None,
            Err(e) => {
                tracing::warn!(scan = name, "{e:#}; searching anew");
                None
            }
        }
    }

    /// Runs `found` (a search of the scan for the face, given the model's template) for scan
    /// `name` and writes its record; the reason when no face is found.
    pub fn search(
        &self,
        name: &str,
        found: impl FnOnce(&FaceTemplate) -> std::result::Result<LocatedFace, String>,
    ) -> Result<std::result::Result<LocatedRecord, String>> {
        let template = match self.template() {
            Ok(t) => t,
            Err(e) => return Ok(Err(format!("cannot search for faces: {e}"))),
        };
        let t = Instant::now();
        let search = match found(template) {
            Ok(s) => s,
            Err(e) => return Ok(Err(e)),
        };
        let record = LocatedRecord {
            model: self.model.fingerprint.clone(),
            landmarks: search.landmarks,
            mm_per_unit: search.unit.mm_per_unit,
            search,
            passes: 0,
            seconds: t.elapsed().as_secs_f64(),
        };
        record.write(&self.dir(name))?;
        tracing::info!(
            scan = name,
            unit = %record.search.unit.name,
            score = %format!("{:.3}", record.search.score),
            face = %format!("{:.2}", record.search.face_share),
            seconds = %format!("{:.2}", record.seconds),
            "face found"
        );
        Ok(Ok(record))
    }

    /// The raw scans that need their face found (no landmarks, or `locate.ignore_landmarks`)
    /// located: each such record comes back pointing at its found landmarks and units.
    pub fn locate_records(&self, records: Vec<ScanRecord>) -> Result<LocatedRecords> {
        let needs = |r: &ScanRecord| {
            self.cfg.locate.ignore_landmarks || matches!(r.landmarks, LandmarkSource::Missing(_))
        };
        let count = records.iter().filter(|r| needs(r)).count();
        let bar = if count > 0 {
            ProgressBar::new(count as u64)
        } else {
            ProgressBar::hidden()
        };
        let mut ready = vec![];
        let mut located = BTreeSet::new();
        let mut to_refine = BTreeSet::new();
        let mut failed = vec![];
        for mut r in records {
            if !needs(&r) {
                ready.push(r);
                continue;
            }
            let name = r.id();
            let record = match self.earlier(&name) {
                Some(done) => {
                    if done.passes < self.cfg.locate.pose_passes {
                        to_refine.insert(name.clone());
                    }
                    done
                }
                None => {
                    let mesh = match read_mesh(&r.mesh) {
                        Ok(m) => m,
                        Err(e) => {
                            failed.push((name, e.to_string()));
                            bar.inc(1);
                            continue;
                        }
                    };
                    let cfg = &self.cfg.locate;
                    let searched = self.search(&name, |template| {
                        locate_face(&mesh, template, cfg, self.radius_mm).map_err(|e| e.0)
                    })?;
                    match searched {
                        Ok(record) => {
                            to_refine.insert(name.clone());
                            record
                        }
                        Err(e) => {
                            let why = match &r.landmarks {
                                LandmarkSource::Missing(_) => "no landmarks given",
                                _ => "its landmarks left unread (locate.ignore_landmarks)",
                            };
                            // Reported with the other scans that cannot be fitted.
                            failed.push((name, format!("{}: {why}, and {e}", r.mesh.display())));
                            bar.inc(1);
                            continue;
                        }
                    }
                }
            };
            r.landmarks = LandmarkSource::Coordinates(self.dir(&name).join(LOCATED_LANDMARKS));
            r.mm_per_unit = record.mm_per_unit;
            located.insert(name);
            ready.push(r);
            bar.inc(1);
        }
        bar.finish_and_clear();
        Ok(LocatedRecords {
            records: ready,
            located,
            to_refine,
            failed,
        })
    }
}
