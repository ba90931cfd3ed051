//! The training set: the preprocessed scans (`imface preprocess` output)
//! held in memory with their identity, expression and landmarks, and the
//! index tables of the auto-decoder codes.
use crate::config::DataConfig;
use anyhow::{Context, Result, bail};
use imface_data::Landmarks;
use imface_data::io::npy::{Array2, read_npy};
use imface_data::preprocess::run::{RunSummary, SUMMARY, Status};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const NEUTRAL: &str = "neutral";

pub struct TrainScan {
    pub name: String,
    pub identity: usize,
    /// Index into [`TrainingSet::expressions`].
    pub expression: usize,
    pub neutral: bool,
    /// `n x 6`: x y z nx ny nz.
    pub surface: Array2,
    /// `m x 7`: x y z sdf gx gy gz.
    pub free: Array2,
    pub landmarks: [[f32; 3]; 5],
}

/// Names of what the codes belong to, saved with the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CodeNames {
    /// Row i of the identity table belongs to identities[i].
    pub identities: Vec<String>,
    /// Row i of the per-scan expression table belongs to scans[i]
    /// (`<identity>/<expression>`).
    pub scans: Vec<String>,
    /// Expression categories (the table rows without extended expressions).
    pub expressions: Vec<String>,
}

pub struct TrainingSet {
    pub dir: PathBuf,
    pub scans: Vec<TrainScan>,
    pub names: CodeNames,
    /// For each identity, the landmarks of its neutral scan (or, when it has
    /// none, the mean of its scans' landmarks).
    pub neutral_landmarks: Vec<[[f32; 3]; 5]>,
}

fn read_landmarks(path: &Path) -> Result<[[f32; 3]; 5]> {
    let lm = Landmarks::read_coordinates(path)?;
    let five = lm.five(path)?;
    Ok(five.map(|p| [p.x as f32, p.y as f32, p.z as f32]))
}

impl TrainingSet {
    pub fn load(cfg: &DataConfig) -> Result<Self> {
        let dir = &cfg.dir;
        if !dir.is_dir() {
            bail!(
                "data directory {} does not exist (run `imface preprocess` first)",
                dir.display()
            );
        }
        let summary_path = dir.join(SUMMARY);
        let text = std::fs::read_to_string(&summary_path).with_context(|| {
            format!(
                "{} has no {SUMMARY}: is it an `imface preprocess` output?",
                dir.display()
            )
        })?;
        let summary: RunSummary = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a preprocessing summary", summary_path.display()))?;
        let wanted = |list: &[String], x: &str| list.is_empty() || list.iter().any(|w| w == x);
        let mut entries: Vec<_> = summary
            .scans
            .iter()
            .filter(|s| s.status == Status::Ok)
            .filter(|s| {
                wanted(&cfg.identities, &s.identity) && wanted(&cfg.expressions, &s.expression)
            })
            .collect();
        entries.sort_by(|a, b| (&a.identity, &a.expression).cmp(&(&b.identity, &b.expression)));
        if entries.is_empty() {
            bail!(
                "{}: no finished scans match the data selection",
                summary_path.display()
            );
        }
        let mut names = CodeNames {
            identities: vec![],
            scans: vec![],
            expressions: vec![],
        };
        for e in &entries {
            if !names.identities.contains(&e.identity) {
                names.identities.push(e.identity.clone());
            }
            if !names.expressions.contains(&e.expression) {
                names.expressions.push(e.expression.clone());
            }
        }
        let mut scans = Vec::with_capacity(entries.len());
        for e in &entries {
            let sdir = dir.join(&e.identity).join(&e.expression);
            let mut surface = read_npy(&sdir.join("surface.npy"))?;
            let free = read_npy(&sdir.join("free.npy"))?;
            if surface.cols != 6 || free.cols != 7 || surface.rows == 0 || free.rows == 0 {
                bail!("{}: sample arrays have unexpected shapes", sdir.display());
            }
            if cfg.max_surface_per_scan > 0 && surface.rows > cfg.max_surface_per_scan {
                surface.rows = cfg.max_surface_per_scan;
                surface.data.truncate(surface.rows * 6);
            }
            scans.push(TrainScan {
                name: e.id.clone(),
                identity: names
                    .identities
                    .iter()
                    .position(|i| *i == e.identity)
                    .unwrap(),
                expression: names
                    .expressions
                    .iter()
                    .position(|x| *x == e.expression)
                    .unwrap(),
                neutral: e.expression == NEUTRAL,
                surface,
                free,
                landmarks: read_landmarks(&sdir.join("landmarks.txt"))?,
            });
            names.scans.push(e.id.clone());
        }
        let neutral_landmarks = (0..names.identities.len())
            .map(|i| {
                let own: Vec<&TrainScan> = scans.iter().filter(|s| s.identity == i).collect();
                if let Some(n) = own.iter().find(|s| s.neutral) {
                    return n.landmarks;
                }
                tracing::warn!(identity = %names.identities[i], "no neutral scan; using the mean landmarks");
                let mut m = [[0f32; 3]; 5];
                for s in &own {
                    for (k, p) in s.landmarks.iter().enumerate() {
                        for c in 0..3 {
                            m[k][c] += p[c] / own.len() as f32;
                        }
                    }
                }
                m
            })
            .collect();
        Ok(Self {
            dir: dir.clone(),
            scans,
            names,
            neutral_landmarks,
        })
    }

    /// l'': the mean of the neutral landmarks over the training identities.
    pub fn template_landmarks(&self) -> [[f64; 3]; 5] {
        let mut m = [[0f64; 3]; 5];
        let n = self.neutral_landmarks.len() as f64;
        for lm in &self.neutral_landmarks {
            for (k, p) in lm.iter().enumerate() {
                for c in 0..3 {
                    m[k][c] += p[c] as f64 / n;
                }
            }
        }
        m
    }
}
