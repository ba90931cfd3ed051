//! What `imface fit` fits: the scans of an input, read into [`FitTarget`]s.
//!
//! - preprocessed scans (`imface preprocess` output, one scan directory of it, or
//!   `<identity>/<expression>/` scan directories copied out of it without its summary):
//!   their surface and free SDF samples and landmarks;
//! - raw scans with landmarks (any layout `imface preprocess` reads): they go
//!   through the same pipeline first, with the settings the model's training
//!   data was made with;
//! - point clouds (`.ply`, `.obj`, `.xyz`; a file or a directory of them):
//!   s = 0 at every point (with the normal term when the file has normals)
//!   plus the eikonal terms at points uniform in the unit ball. A sidecar
//!   `<stem>.landmarks.txt` (5 or 68 `x y z` lines, the cloud's units) aligns
//!   the cloud like a scan and adds the landmark term; without one the cloud
//!   must already be in the model's normalised frame.
use super::located::{LocatedRecord, LocatedRecords, Locating};
use super::pose;
use super::support::ScanSupport;
use crate::locate::locate_points;
use glam::DVec3;
use imface_data::io::npy::Array2;
use imface_data::io::read_mesh;
use imface_data::job::Status;
use imface_data::landmarks::Landmarks;
use imface_data::preprocess::config::PreprocessConfig;
use imface_data::preprocess::layout;
use imface_data::preprocess::layout::SUMMARY;
use imface_data::preprocess::run::{RunOptions, run as preprocess};
use imface_data::preprocess::scan::normalising_transform;
use imface_data::sources::{ScanRecord, discover};
use imface_eval::pairing::sorted_dirs;
use imface_geometry::registration::align::Similarity;
use imface_run::error::{Context, Result, bail};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// A scan to fit, in the model's normalised frame.
#[derive(Debug, Clone)]
pub struct FitTarget {
    /// `<identity>/<expression>` (preprocessed and raw scans) or the file stem (point clouds).
    pub name: String,
    /// Neutral scans bypass ExpNet, as in training.
    pub neutral: bool,
    /// `n x 6` (x y z nx ny nz) or `n x 3` (no normals).
    pub surface: Array2,
    /// `m x 7` (x y z sdf gx gy gz), when known.
    pub free: Option<Array2>,
    /// The five landmarks, normalised, when known (they add the landmark term).
    pub landmarks: Option<[[f32; 3]; 5]>,
    /// Where it was read from.
    pub source: PathBuf,
    /// What the scan supports: which free samples count, where a refined fit is anchored.
    pub support: ScanSupport,
    /// The scan's own frame and units to the normalised frame (`transform.json` of a
    /// preprocessed scan, a cloud's alignment); `None`: the scan was given in the normalised
    /// frame. Landmarks the fit writes go back through it.
    pub frame: Option<Similarity>,
    /// Its landmarks were found by the fit (`crate::locate`), not given: `landmarks` is then
    /// `None` (no landmark term: they are the model's own guess).
    pub located: bool,
}

/// What an input path of `imface fit` holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InputKind {
    /// Decide from what the path holds.
    #[default]
    Auto,
    /// Raw scans with landmarks, preprocessed first.
    Raw,
    /// `imface preprocess` output, or one scan directory of it.
    Preprocessed,
    /// Point clouds (`.ply`, `.obj`, `.xyz`).
    Points,
}

impl std::str::FromStr for InputKind {
    type Err = imface_run::error::Error;
    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "auto" => Self::Auto,
            "raw" => Self::Raw,
            "preprocessed" => Self::Preprocessed,
            "points" => Self::Points,
            _ => bail!("unknown input kind '{s}' (auto, raw, preprocessed, points)"),
        })
    }
}

/// The targets read, and the scans that could not be read: (name, reason).
pub type Targets = (Vec<FitTarget>, Vec<(String, String)>);

/// Targets read from `input`, and the scans that could not be read
/// (name, reason). Raw scans are preprocessed into `work` first. With `locating`, raw scans
/// and point clouds without landmarks have their face found (`located.rs`) and their pose
/// refined (`pose.rs`); without, they fail for want of landmarks.
pub fn load_targets(
    input: &Path,
    kind: InputKind,
    work: &Path,
    preprocess_cfg: &PreprocessConfig,
    locating: Option<&Locating>,
) -> Result<Targets> {
    if !input.exists() {
        bail!("input {}: no such file or directory", input.display());
    }
    let kind = match kind {
        InputKind::Auto => detect(input)?,
        k => k,
    };
    match kind {
        InputKind::Preprocessed => read_preprocessed(input),
        InputKind::Raw => read_raw(input, work, preprocess_cfg, locating),
        InputKind::Points => {
            let files = if input.is_file() {
                vec![input.to_path_buf()]
            } else {
                point_files(input)?
            };
            if files.is_empty() {
                bail!("{}: no point clouds (.ply, .obj, .xyz)", input.display());
            }
            read_clouds(&files, preprocess_cfg, locating)
        }
        InputKind::Auto => unreachable!("detected above"),
    }
}

/// Raw scans, their faces found where they have no landmarks, preprocessed into `work`.
fn read_raw(
    input: &Path,
    work: &Path,
    cfg: &PreprocessConfig,
    locating: Option<&Locating>,
) -> Result<Targets> {
    let records = discover(input)?;
    if records.is_empty() {
        bail!("{}: no scans found", input.display());
    }
    let LocatedRecords {
        records,
        located,
        to_refine,
        mut failed,
    } = match locating {
        Some(l) => l.locate_records(records)?,
        None => LocatedRecords {
            records,
            ..Default::default()
        },
    };
    if records.is_empty() {
        return Ok((vec![], failed));
    }
    // The scans whose landmarks this run found (or moved) are preprocessed anew; the rest
    // keep what an earlier run made of them.
    let preprocess_all = |anew: &BTreeSet<String>| -> Result<()> {
        let fresh: Vec<ScanRecord> = records
            .iter()
            .filter(|r| anew.contains(&r.id()))
            .cloned()
            .collect();
        if !fresh.is_empty() {
            let force = RunOptions {
                force: true,
                ..RunOptions::default()
            };
            preprocess(&fresh, work, cfg, &force)?;
        }
        let summary = preprocess(&records, work, cfg, &RunOptions::default())?;
        tracing::info!(
            ok = summary.scans_ok,
            failed = summary.scans_failed,
            "preprocessed the input scans into {}",
            work.display()
        );
        Ok(())
    };
    preprocess_all(&to_refine)?;
    let mark = |(targets, unread): Targets| -> Targets {
        let targets = targets
            .into_iter()
            .map(|mut t| {
                if located.contains(&t.name) {
                    t.landmarks = None;
                    t.located = true;
                }
                t
            })
            .collect();
        (targets, unread)
    };
    let (mut targets, unread) = mark(read_preprocessed(work)?);
    failed.extend(unread);
    if let Some(l) = locating
        && !to_refine.is_empty()
    {
        failed.extend(pose::refine_poses(l, &to_refine, &mut targets, |moved| {
            preprocess_all(moved)?;
            let (targets, unread) = mark(read_preprocessed(work)?);
            Ok((
                targets
                    .into_iter()
                    .filter(|t| moved.contains(&t.name))
                    .collect(),
                unread
                    .into_iter()
                    .filter(|(n, _)| moved.contains(n))
                    .collect(),
            ))
        })?);
    }
    Ok((targets, failed))
}

/// Point clouds, their faces found where they have no landmark sidecar.
fn read_clouds(
    files: &[PathBuf],
    cfg: &PreprocessConfig,
    locating: Option<&Locating>,
) -> Result<Targets> {
    let mut targets = vec![];
    let mut failed = vec![];
    let mut to_refine = BTreeSet::new();
    let by_name: std::collections::BTreeMap<String, &PathBuf> =
        files.iter().map(|f| (stem(f), f)).collect();
    for f in files {
        let name = stem(f);
        let searched = match locating {
            Some(l) if needs_locating(f, l) => match locate_cloud(f, l)? {
                Ok((record, fresh)) => {
                    if fresh || record.passes < l.cfg.locate.pose_passes {
                        to_refine.insert(name.clone());
                    }
                    Some(record)
                }
                Err(e) => {
                    failed.push((
                        name,
                        format!(
                            "{}: {e} (its landmarks in {} would align it)",
                            f.display(),
                            f.with_extension("landmarks.txt").display()
                        ),
                    ));
                    continue;
                }
            },
            _ => None,
        };
        match read_points(f, cfg, searched.as_ref()) {
            Ok(t) => targets.push(t),
            Err(e) => failed.push((name, format!("{e:#}"))),
        }
    }
    if let Some(l) = locating
        && !to_refine.is_empty()
    {
        failed.extend(pose::refine_poses(l, &to_refine, &mut targets, |moved| {
            let mut fresh = vec![];
            let mut unread = vec![];
            for name in moved {
                let read = LocatedRecord::read(&l.dir(name))
                    .and_then(|r| read_points(by_name[name], cfg, r.as_ref()));
                match read {
                    Ok(t) => fresh.push(t),
                    Err(e) => unread.push((name.clone(), format!("{e:#}"))),
                }
            }
            Ok((fresh, unread))
        })?);
    }
    Ok((targets, failed))
}

/// Whether a cloud is to be searched: it has no sidecar, and clouds are not taken as given
/// in the model's frame.
fn needs_locating(cloud: &Path, l: &Locating) -> bool {
    !l.cfg.locate.points_in_model_frame
        && (l.cfg.locate.ignore_landmarks || !cloud.with_extension("landmarks.txt").is_file())
}

/// The face of a cloud: an earlier run's record, or a search now (then `true`); the reason
/// when none is found.
fn locate_cloud(
    cloud: &Path,
    l: &Locating,
) -> Result<std::result::Result<(LocatedRecord, bool), String>> {
    let name = stem(cloud);
    if let Some(done) = l.earlier(&name) {
        return Ok(Ok((done, false)));
    }
    let (points, normals) = read_cloud_points(cloud)?;
    let cfg = &l.cfg.locate;
    Ok(l.search(&name, |template| {
        locate_points(&points, normals.as_deref(), template, cfg, l.radius_mm).map_err(|e| e.0)
    })?
    .map(|r| (r, true)))
}

fn detect(input: &Path) -> Result<InputKind> {
    if input.is_file() {
        return Ok(InputKind::Points);
    }
    if input.join(SUMMARY).is_file()
        || layout::is_scan_dir(input)
        || !scan_dirs_below(input)?.is_empty()
    {
        return Ok(InputKind::Preprocessed);
    }
    if !point_files(input)?.is_empty() {
        return Ok(InputKind::Points);
    }
    Ok(InputKind::Raw)
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned()
}

fn point_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot list", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && matches!(
                    p.extension()
                        .and_then(|e| e.to_str())
                        .map(str::to_ascii_lowercase)
                        .as_deref(),
                    Some("ply" | "xyz")
                )
        })
        .collect();
    v.sort();
    Ok(v)
}

/// A preprocessed scan's `transform.json` (its raw frame to the normalised one), when there.
fn read_frame(dir: &Path) -> Result<Option<Similarity>> {
    super::read_json_if_there(&dir.join(layout::TRANSFORM), "a transform")
}

/// One preprocessed scan directory ([`layout::read_scan`]); its mesh, when there, gives the
/// support of its free samples.
pub fn read_scan_dir(dir: &Path, name: &str, neutral: bool) -> Result<FitTarget> {
    let scan = layout::read_scan(dir)?;
    let mesh_file = imface_data::mesh_file::in_dir(dir);
    let support = if mesh_file.is_file() {
        let mesh = read_mesh(&mesh_file)?;
        let free: Vec<DVec3> = (0..scan.free.rows)
            .map(|r| {
                let row = scan.free.row(r);
                DVec3::new(row[0] as f64, row[1] as f64, row[2] as f64)
            })
            .collect();
        ScanSupport::of_mesh(&mesh, &free)
    } else {
        ScanSupport::default()
    };
    Ok(FitTarget {
        name: name.to_string(),
        neutral,
        surface: scan.surface,
        free: Some(scan.free),
        landmarks: scan.landmarks,
        source: dir.to_path_buf(),
        support,
        frame: read_frame(dir)?,
        located: false,
    })
}

fn read_preprocessed(dir: &Path) -> Result<Targets> {
    if layout::is_scan_dir(dir) {
        let id = layout::scan_id_of_dir(dir);
        return Ok((
            vec![read_scan_dir(dir, &id.to_string(), id.is_neutral())?],
            vec![],
        ));
    }
    if !dir.join(SUMMARY).is_file() {
        let below = scan_dirs_below(dir)?;
        if !below.is_empty() {
            return read_scan_dirs(&below);
        }
    }
    let summary = layout::read_summary(dir)?;
    let mut targets = vec![];
    let mut failed = vec![];
    for s in &summary.scans {
        if s.status != Status::Ok {
            failed.push((
                s.id.clone(),
                s.error
                    .clone()
                    .unwrap_or_else(|| "preprocessing failed".into()),
            ));
            continue;
        }
        let neutral = s.expression == imface_data::scan_id::NEUTRAL;
        match read_scan_dir(&s.dir(dir), &s.id, neutral) {
            Ok(t) => targets.push(t),
            Err(e) => failed.push((s.id.clone(), format!("{e:#}"))),
        }
    }
    Ok((targets, failed))
}

/// The scan directories `<dir>/<identity>/<expression>/`, sorted, of a preprocessed layout
/// without its `summary.json`: some of a run's scans copied (or symlinked) elsewhere.
fn scan_dirs_below(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut scans = vec![];
    for identity in sorted_dirs(dir)? {
        scans.extend(
            sorted_dirs(&identity)?
                .into_iter()
                .filter(|d| layout::is_scan_dir(d)),
        );
    }
    Ok(scans)
}

/// The targets of scan directories named by their last two components; unreadable ones
/// reported as failed.
fn read_scan_dirs(dirs: &[PathBuf]) -> Result<Targets> {
    let mut targets = vec![];
    let mut failed = vec![];
    for d in dirs {
        let id = layout::scan_id_of_dir(d);
        match read_scan_dir(d, &id.to_string(), id.is_neutral()) {
            Ok(t) => targets.push(t),
            Err(e) => failed.push((id.to_string(), format!("{e:#}"))),
        }
    }
    Ok((targets, failed))
}

/// Points of a `.xyz` text file (`x y z` or `x y z nx ny nz` per line).
fn read_xyz(path: &Path) -> Result<(Vec<DVec3>, Option<Vec<DVec3>>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut points = vec![];
    let mut normals = vec![];
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let v: Vec<f64> = line
            .split_whitespace()
            .map(str::parse)
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| {
                imface_data::error::DataError::parse(path, i + 1, format!("not numbers: {e}"))
            })?;
        match v.len() {
            3 => points.push(DVec3::new(v[0], v[1], v[2])),
            6 => {
                points.push(DVec3::new(v[0], v[1], v[2]));
                normals.push(DVec3::new(v[3], v[4], v[5]));
            }
            n => bail!(
                "{}:{}: expected 3 or 6 numbers, found {n}",
                path.display(),
                i + 1
            ),
        }
    }
    let normals = (normals.len() == points.len() && !normals.is_empty()).then_some(normals);
    Ok((points, normals))
}

/// The points of a cloud file (and its normals, when it has them); non-finite points refused.
fn read_cloud_points(path: &Path) -> Result<(Vec<DVec3>, Option<Vec<DVec3>>)> {
    let is_xyz = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("xyz"));
    let (points, normals) = if is_xyz {
        read_xyz(path)?
    } else {
        let m = read_mesh(path)?;
        (m.vertices, m.normals)
    };
    if let Some(i) = points.iter().position(|p| !p.is_finite()) {
        bail!("{}: point {i} is not finite", path.display());
    }
    Ok((points, normals))
}

/// A point cloud, aligned by the landmarks found in it (`located`, in its units), else by its
/// landmark sidecar when there is one, else taken as in the normalised frame.
pub fn read_points(
    path: &Path,
    cfg: &PreprocessConfig,
    located: Option<&LocatedRecord>,
) -> Result<FitTarget> {
    let (points, normals) = read_cloud_points(path)?;
    let sidecar = path.with_extension("landmarks.txt");
    let (transform, landmarks) = if let Some(r) = located {
        let to_mm = Similarity {
            scale: r.mm_per_unit,
            ..Similarity::IDENTITY
        };
        let t = to_mm.then(&normalising_transform(
            &r.landmarks.map(|p| to_mm.apply(p)),
            cfg,
        ));
        (Some(t), None)
    } else if sidecar.is_file() {
        let lm = Landmarks::read_coordinates(&sidecar)?;
        let five = lm.five(&sidecar)?;
        let t = normalising_transform(&five, cfg);
        let lm = five.map(|p| {
            let q = t.apply(p);
            [q.x as f32, q.y as f32, q.z as f32]
        });
        (Some(t), Some(lm))
    } else {
        (None, None)
    };
    let mut data = vec![];
    let cols = if normals.is_some() { 6 } else { 3 };
    for (i, p) in points.iter().enumerate() {
        let q = transform.as_ref().map_or(*p, |t| t.apply(*p));
        if q.length() > 1.0 {
            continue;
        }
        data.extend([q.x as f32, q.y as f32, q.z as f32]);
        if let Some(n) = &normals {
            let n = transform
                .as_ref()
                .map_or(n[i], |t| t.rotation * n[i])
                .normalize_or_zero();
            data.extend([n.x as f32, n.y as f32, n.z as f32]);
        }
    }
    let rows = data.len() / cols;
    let kept: Vec<DVec3> = data
        .chunks(cols)
        .map(|r| DVec3::new(r[0] as f64, r[1] as f64, r[2] as f64))
        .collect();
    if rows == 0 {
        bail!(
            "{}: none of its {} points lies in the unit sphere of the model's frame{}",
            path.display(),
            points.len(),
            if transform.is_none() {
                format!("; give its landmarks in {} to align it", sidecar.display())
            } else {
                String::new()
            }
        );
    }
    Ok(FitTarget {
        name: stem(path),
        neutral: false,
        surface: Array2::new(rows, cols, data),
        free: None,
        landmarks,
        source: path.to_path_buf(),
        support: ScanSupport::of_cloud(&kept),
        frame: transform,
        located: located.is_some(),
    })
}
