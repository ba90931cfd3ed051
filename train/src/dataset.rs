//! The training set: the preprocessed scans (`imface preprocess` output)
//! held in memory with their identity, expression and landmarks, and the
//! index tables of the auto-decoder codes.
use imface_data::io::npy::Array2;
use imface_data::job::Status;
use imface_data::preprocess::config::PreprocessConfig;
use imface_data::preprocess::layout;
use imface_data::preprocess::layout::SUMMARY;
use imface_run::config::DataConfig;
use imface_run::error::{Context, Result, bail};
use std::path::{Path, PathBuf};

use imface_data::scan_id::NEUTRAL;
use imface_run::code_names::CodeNames;

/// One training scan in memory.
pub struct TrainScan {
    /// The scan's name, `<identity>/<expression>`.
    pub name: String,
    /// Index into the identities of [`TrainingSet::names`] (its z_id row).
    pub identity: usize,
    /// Index into the expression names (`CodeNames::expressions` of [`TrainingSet::names`]).
    pub expression: usize,
    /// Whether it is its person's neutral scan.
    pub neutral: bool,
    /// `n x 6`: x y z nx ny nz.
    pub surface: Array2,
    /// `m x 7`: x y z sdf gx gy gz.
    pub free: Array2,
    /// The five landmarks, normalised.
    pub landmarks: [[f32; 3]; 5],
}

/// The selected scans of a preprocessed-data directory, with the code tables' row names.
pub struct TrainingSet {
    /// The preprocessed-data directory.
    pub dir: PathBuf,
    /// Every scan, sorted by identity then expression (row i is z_exp row i).
    pub scans: Vec<TrainScan>,
    /// The names of the code tables' rows.
    pub names: CodeNames,
    /// For each identity, the landmarks of its neutral scan (or, when it has
    /// none, the mean of its scans' landmarks).
    pub neutral_landmarks: Vec<[[f32; 3]; 5]>,
    /// The settings the data was preprocessed with (saved in the run, for fitting raw scans
    /// the way the training scans were made).
    pub preprocess: PreprocessConfig,
}

impl TrainingSet {
    /// Reads the finished scans `cfg` selects into memory.
    pub fn load(cfg: &DataConfig) -> Result<Self> {
        let dir = &cfg.dir;
        if !dir.is_dir() {
            bail!(
                "data directory {} does not exist (run `imface preprocess` first)",
                dir.display()
            );
        }
        let summary = layout::read_summary(dir)?;
        let summary_path = dir.join(SUMMARY);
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
            let (surface, free, landmarks) = read_training_scan(&e.dir(dir), cfg)?;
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
                landmarks,
            });
            names.scans.push(e.id.clone());
        }
        let neutral_landmarks = neutral_landmarks(&scans, &names);
        Ok(Self {
            dir: dir.clone(),
            scans,
            names,
            neutral_landmarks,
            preprocess: summary.config,
        })
    }

    /// The template's base sphere (cx, cy, cz, r): the least-squares sphere through the surface
    /// samples of the neutral scans (of all scans when there are none), at most 50,000 points.
    pub fn template_sphere(&self) -> Option<[f64; 4]> {
        let neutral: Vec<&TrainScan> = self.scans.iter().filter(|s| s.neutral).collect();
        let scans = if neutral.is_empty() {
            self.scans.iter().collect()
        } else {
            neutral
        };
        let total: usize = scans.iter().map(|s| s.surface.rows).sum();
        let stride = total.div_ceil(50_000).max(1);
        let points = scans.iter().flat_map(|s| {
            (0..s.surface.rows).step_by(stride).map(|r| {
                let p = s.surface.row(r);
                [p[0] as f64, p[1] as f64, p[2] as f64]
            })
        });
        fit_sphere(points)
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

/// The algebraic least-squares sphere through `points`: |p|^2 = 2 c.p + k with
/// k = r^2 - |c|^2, linear in (c, k). None for fewer than 4 points or a
/// degenerate (e.g. planar) set.
pub fn fit_sphere(points: impl Iterator<Item = [f64; 3]>) -> Option<[f64; 4]> {
    // Normal equations A^T A x = A^T b with rows (2x, 2y, 2z, 1) and b = |p|^2.
    let mut ata = [[0f64; 4]; 4];
    let mut atb = [0f64; 4];
    let mut n = 0usize;
    for p in points {
        let row = [2.0 * p[0], 2.0 * p[1], 2.0 * p[2], 1.0];
        let b = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
        for i in 0..4 {
            for j in 0..4 {
                ata[i][j] += row[i] * row[j];
            }
            atb[i] += row[i] * b;
        }
        n += 1;
    }
    if n < 4 {
        return None;
    }
    let x = solve4(ata, atb)?;
    let r2 = x[3] + x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    (r2 > 0.0).then(|| [x[0], x[1], x[2], r2.sqrt()])
}

/// Gaussian elimination with partial pivoting; None when (nearly) singular.
fn solve4(mut a: [[f64; 4]; 4], mut b: [f64; 4]) -> Option<[f64; 4]> {
    let scale = a
        .iter()
        .flatten()
        .fold(0f64, |m, x| m.max(x.abs()))
        .max(1e-300);
    for col in 0..4 {
        let pivot = (col..4).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 * scale {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..4 {
            let f = a[row][col] / a[col][col];
            let pivot_row = a[col];
            for (x, p) in a[row].iter_mut().zip(pivot_row).skip(col) {
                *x -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0f64; 4];
    for row in (0..4).rev() {
        let s: f64 = (row + 1..4).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

/// Each identity's neutral landmarks: its neutral scan's, else (no neutral scan) the mean of its
/// scans' landmarks, with a warning.
fn neutral_landmarks(scans: &[TrainScan], names: &CodeNames) -> Vec<[[f32; 3]; 5]> {
    (0..names.identities.len())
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
    .collect()
}

/// A training scan's samples (the surface ones capped at `max_surface_per_scan`) and landmarks,
/// every one of them required.
fn read_training_scan(sdir: &Path, cfg: &DataConfig) -> Result<(Array2, Array2, [[f32; 3]; 5])> {
    let samples = layout::read_scan(sdir)?;
    let (mut surface, free) = (samples.surface, samples.free);
    if free.rows == 0 {
        bail!("{}: no free-space samples", sdir.display());
    }
    let landmarks = samples
        .landmarks
        .with_context(|| format!("{}: no {}", sdir.display(), layout::LANDMARKS))?;
    if cfg.max_surface_per_scan > 0 && surface.rows > cfg.max_surface_per_scan {
        surface.rows = cfg.max_surface_per_scan;
        surface
            .data
            .truncate(surface.rows * layout::SURFACE_COLUMNS);
    }
    Ok((surface, free, landmarks))
}

#[cfg(test)]
mod tests {
    use super::fit_sphere;

    #[test]
    fn fits_a_sphere_cap_and_refuses_a_plane() {
        // A cap (a third of the sphere) of centre (0.1, -0.2, -0.3) and radius 0.7.
        let (c, r) = ([0.1, -0.2, -0.3], 0.7);
        let pts: Vec<[f64; 3]> = (0..400)
            .map(|i| {
                let t = 0.9 * (i as f64 / 400.0).sqrt();
                let phi = i as f64 * 2.399_963;
                let (st, ct) = t.sin_cos();
                [
                    c[0] + r * st * phi.cos(),
                    c[1] + r * st * phi.sin(),
                    c[2] + r * ct,
                ]
            })
            .collect();
        let s = fit_sphere(pts.iter().copied()).unwrap();
        for k in 0..3 {
            assert!((s[k] - c[k]).abs() < 1e-9, "{s:?}");
        }
        assert!((s[3] - r).abs() < 1e-9);
        let plane = (0..100).map(|i| [i as f64 * 0.01, (i * 7 % 13) as f64 * 0.05, 0.2]);
        assert!(fit_sphere(plane).is_none());
        assert!(fit_sphere(pts[..3].iter().copied()).is_none());
    }
}
