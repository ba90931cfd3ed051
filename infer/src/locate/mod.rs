//! Finding a face in a scan that comes without landmarks, in any pose and unit: the model's
//! mean face ([`template`]) is laid onto the scan by the global similarity search of
//! `imface_geometry::registration::global` (rotations from all of SO(3), scale, translation,
//! scored by how much of the face and of the scan agree), the unit is told from the found
//! scale ([`units`]), and the mean face's landmarks, carried onto the scan, stand in for
//! hand-placed ones: the scan then goes through the preprocessing its landmarks would have
//! sent it through. The fit refines them: `imface fit` refits the scan's pose from the
//! landmarks its fitted codes generate (`fit::pose`).
//!
//! A scan fails alone, with its reason and the best score found, when no alignment explains
//! enough of the face (not a face, or too little of one), when a rival alignment in another
//! pose scores nearly as well (ambiguous), or when it holds two faces: two of its large
//! connected pieces each hold one, or, with the found face taken out, a second face is found
//! in what is left.
//!
//! A mesh of several large pieces has each searched lightly first (a third of the starts, the
//! mean face alone) and in full only where that finds a face, so that a skull cap or a neck
//! apart from the face costs a light search.
pub mod template;
pub mod units;

use glam::DVec3;
use imface_geometry::TriMesh;
use imface_geometry::components::{Piece, pieces};
use imface_geometry::registration::align::Similarity;
use imface_geometry::registration::global::{
    Alignment, GlobalOptions, Oriented, align_template, distinct_poses, inlier_share,
    refine_alignment, rotation_degrees,
};
use imface_geometry::sampling::sample_with_normals;
use serde::{Deserialize, Serialize};
use template::FaceTemplate;
use units::Unit;

/// How faces are found in scans without landmarks (`[locate]` of `configs/fit.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocateConfig {
    /// Find the face of every raw scan, even of those with landmarks (`--ignore-landmarks`).
    #[serde(default)]
    pub ignore_landmarks: bool,
    /// Rotations sampled from SO(3).
    #[serde(default = "default_rotations")]
    pub rotations: usize,
    /// Points sampled on the scan.
    #[serde(default = "default_scan_points")]
    pub scan_points: usize,
    /// Least share of the mean face's core that must lie on the scan (within 4 mm, normals
    /// agreeing) for it to count as a face.
    #[serde(default = "default_min_face_share")]
    pub min_face_share: f64,
    /// Least share of the nose region (within 30 mm of the nose tip) on the scan: a ball or a
    /// plane can carry much of a face's smooth part, never its nose.
    #[serde(default = "default_min_nose_share")]
    pub min_nose_share: f64,
    /// A rival alignment in another pose putting at least this share of the best's face share
    /// on the scan makes the pose ambiguous.
    #[serde(default = "default_ambiguity")]
    pub ambiguity: f64,
    /// Rounds of refitting the pose from the landmarks the fitted codes generate
    /// (`fit::pose`).
    #[serde(default = "default_pose_passes")]
    pub pose_passes: usize,
    /// Codes-only fitting steps of each such round.
    #[serde(default = "default_pose_steps")]
    pub pose_steps: usize,
    /// A point cloud without a landmark sidecar is taken as given in the model's normalised
    /// frame, not searched.
    #[serde(default)]
    pub points_in_model_frame: bool,
}

fn default_rotations() -> usize {
    GlobalOptions::default().rotations
}
fn default_scan_points() -> usize {
    6000
}
fn default_min_face_share() -> f64 {
    0.5
}
fn default_min_nose_share() -> f64 {
    0.4
}
fn default_ambiguity() -> f64 {
    0.9
}
fn default_pose_passes() -> usize {
    1
}
fn default_pose_steps() -> usize {
    150
}

impl LocateConfig {
    /// Whether every setting is its default (for serde's `skip_serializing_if`).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Every setting against its range; each message starts with its key.
    pub fn validate(&self) -> imface_run::error::Result<()> {
        for (key, n) in [
            ("locate.rotations", self.rotations),
            ("locate.scan_points", self.scan_points),
            ("locate.pose_steps", self.pose_steps),
        ] {
            if n == 0 {
                imface_run::bail!("{key} must be at least 1");
            }
        }
        for (key, v) in [
            ("locate.min_face_share", self.min_face_share),
            ("locate.min_nose_share", self.min_nose_share),
            ("locate.ambiguity", self.ambiguity),
        ] {
            if !(0.0..=1.0).contains(&v) {
                imface_run::bail!("{key} must be in [0, 1], not {v}");
            }
        }
        Ok(())
    }
}

impl Default for LocateConfig {
    fn default() -> Self {
        Self {
            ignore_landmarks: false,
            rotations: default_rotations(),
            scan_points: default_scan_points(),
            min_face_share: default_min_face_share(),
            min_nose_share: default_min_nose_share(),
            ambiguity: default_ambiguity(),
            pose_passes: default_pose_passes(),
            pose_steps: default_pose_steps(),
            points_in_model_frame: false,
        }
    }
}

/// A face found in a scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocatedFace {
    /// The five landmarks, in the scan's frame and units.
    pub landmarks: [DVec3; 5],
    /// The unit the scan is in.
    pub unit: Unit,
    /// The mean face's core on the scan: the harmonic mean of the two shares below.
    pub score: f64,
    /// Share of the mean face's core within 4 mm of the scan.
    pub face_share: f64,
    /// Share of the scan within 4 mm of the mean face.
    pub scan_share: f64,
    /// Share of the face's nose region within 4 mm of the scan.
    pub nose_share: f64,
    /// The rival alignment's face share (another pose), when there was one.
    pub rival_face_share: Option<f64>,
    /// Normalised frame (the template's) to the scan's frame.
    pub transform: Similarity,
}

/// Why a scan's face could not be found; the message says it and the best score.
#[derive(Debug, Clone, PartialEq)]
pub struct LocateError(pub String);

impl std::fmt::Display for LocateError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// The search's best poses scored again against the training people.
const RESCORED: usize = 4;
/// Refinement rounds of that scoring (from a pose the search refined already).
const RESCORE_ITERATIONS: usize = 15;
/// The mean face's best pose is clear, and not scored again, with this share of it on the
/// scan ...
const CLEAR_SHARE: f64 = 0.8;
/// ... and every rival pose below this share of its share.
const CLEAR_RIVAL: f64 = 0.8;
/// Below this share of the mean face on the scan at its best pose, there is no face to score
/// again: every face measured matched the mean face well above it from its true pose, even
/// one far from the mean, while a skull cap, which the rescoring can lift past
/// `min_face_share`, matches it below (BENCHMARKS.md, "Finding a face without landmarks").
const RESCORE_FLOOR: f64 = 0.4;

/// Whether two alignments are distinct poses (another rotation, or the normalised frame's
/// origin, behind the nose, placed elsewhere).
fn distinct(a: &Alignment, b: &Alignment, opts: &GlobalOptions) -> bool {
    distinct_poses(&a.transform, &b.transform, DVec3::ZERO, opts)
}

/// Scan samples farther than this from the found face (template units) are what is left
/// for the second-face search.
const ELSEWHERE: f64 = 0.15;
/// A second search runs when at least this share of the scan is left.
const SECOND_FACE_SHARE: f64 = 0.2;

fn options(cfg: &LocateConfig) -> GlobalOptions {
    GlobalOptions {
        rotations: cfg.rotations,
        ..GlobalOptions::default()
    }
}

fn describe(a: &Alignment) -> String {
    format!(
        "{:.0} % of the mean face within 4 mm, {:.0} % of the scan",
        100.0 * a.template_share,
        100.0 * a.scan_share
    )
}

/// Finds the face in `mesh` (scan units, any pose), `radius_mm` the model's crop radius
/// (millimetres per normalised unit).
pub fn locate_face(
    mesh: &TriMesh,
    template: &FaceTemplate,
    cfg: &LocateConfig,
    radius_mm: f64,
) -> Result<LocatedFace, LocateError> {
    let search = |m: &TriMesh, pass: Pass| {
        let samples = sample_with_normals(m, cfg.scan_points, 0)
            .map_err(|e| LocateError(format!("no surface to find a face on: {e}")))?;
        search_points(
            &samples.points,
            Some(&samples.normals),
            template,
            cfg,
            radius_mm,
            pass,
        )
    };
    // Pieces of the mesh large enough to hold a face are searched one by one: two faces in
    // one file are two faces, a face among debris is that face. When no piece alone holds
    // one (a face split by a gap), the mesh is searched whole.
    let pieces = pieces(mesh);
    let total: f64 = pieces.iter().map(|p| p.area).sum();
    let large: Vec<&Piece> = pieces
        .iter()
        .filter(|p| p.area >= LARGE_PIECE * total)
        .collect();
    if large.len() < 2 {
        return search(mesh, Pass::Full);
    }
    // A light search of each piece first ([`Pass::Light`]): a skull cap or a neck, which
    // hold no face, cost that alone. The pieces where it finds a face are searched in full;
    // where it finds none anywhere, every piece is (a face the light search missed).
    let timed = |i: usize, p: &Piece, pass: Pass| {
        let start = std::time::Instant::now();
        let result = search(&p.mesh, pass);
        tracing::debug!(
            piece = i,
            of = large.len(),
            ?pass,
            share = %format!("{:.2}", p.area / total),
            found = result.is_ok(),
            seconds = %format!("{:.2}", start.elapsed().as_secs_f64()),
            "a large piece of the mesh searched for a face"
        );
        result
    };
    let promising: Vec<usize> = (0..large.len())
        .filter(|&i| timed(i, large[i], Pass::Light).is_ok())
        .collect();
    let full: Vec<usize> = if promising.is_empty() {
        (0..large.len()).collect()
    } else {
        promising
    };
    let found: Vec<LocatedFace> = full
        .into_iter()
        .filter_map(|i| timed(i, large[i], Pass::Full).ok())
        .collect();
    match found.as_slice() {
        [] => search(mesh, Pass::Full),
        [one] => Ok(one.clone()),
        [a, b, ..] => Err(LocateError(format!(
            "two faces: {} of the mesh's {} pieces hold one (scores {:.3} and {:.3}, {:.0} \
             units apart)",
            found.len(),
            pieces.len(),
            a.score,
            b.score,
            a.transform
                .apply(DVec3::ZERO)
                .distance(b.transform.apply(DVec3::ZERO))
        ))),
    }
}

/// A light search ([`Pass::Light`]) takes this fraction of the rotations.
const LIGHT_SEARCH: usize = 3;

/// A piece of a mesh with at least this share of its area is searched on its own.
const LARGE_PIECE: f64 = 0.15;

/// Finds the face among `points` (scan units, any pose; with their normals when known, of
/// either sign): a point cloud, or samples of a mesh. At most [`LocateConfig::scan_points`]
/// of them are used, evenly strided.
pub fn locate_points(
    points: &[DVec3],
    normals: Option<&[DVec3]>,
    template: &FaceTemplate,
    cfg: &LocateConfig,
    radius_mm: f64,
) -> Result<LocatedFace, LocateError> {
    search_points(points, normals, template, cfg, radius_mm, Pass::Full)
}

/// How thoroughly [`search_points`] searches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// The whole search: the poses the mean face leaves in doubt scored again against the
    /// training people, and the rest of the scan searched for a second face.
    Full,
    /// Whether there may be a face at all: a third of the starts, the mean face alone, no
    /// second-face search. A face far from the mean one can fail it; a skull or a neck does.
    Light,
}

/// [`locate_points`], as thoroughly as `pass` says.
fn search_points(
    points: &[DVec3],
    normals: Option<&[DVec3]>,
    template: &FaceTemplate,
    cfg: &LocateConfig,
    radius_mm: f64,
    pass: Pass,
) -> Result<LocatedFace, LocateError> {
    let light;
    let cfg = match pass {
        Pass::Full => cfg,
        Pass::Light => {
            light = LocateConfig {
                rotations: (cfg.rotations / LIGHT_SEARCH).max(1),
                ..cfg.clone()
            };
            &light
        }
    };
    let stride = points.len().div_ceil(cfg.scan_points.max(1)).max(1);
    let points: Vec<DVec3> = points.iter().step_by(stride).copied().collect();
    let normals: Option<Vec<DVec3>> = normals.map(|n| n.iter().step_by(stride).copied().collect());
    let template_view = Oriented {
        points: &template.points,
        normals: Some(&template.normals),
    };
    let opts = options(cfg);
    let scan = Oriented {
        points: &points,
        normals: normals.as_deref(),
    };
    let found = align_template(template_view, scan, &opts).ok_or_else(|| {
        LocateError(format!(
            "{} points are too few to find a face on",
            points.len()
        ))
    })?;
    // The best few poses, each scored again against the training people: a face far from the
    // mean one scores low against it wherever it is; against the person nearest it, it scores
    // high where it truly is.
    // Only where the mean face leaves it in doubt: too little of it on the scan, or a rival
    // pose close behind.
    let first = found.candidates[0];
    let clear = first.template_share >= CLEAR_SHARE
        && found.candidates[1..]
            .iter()
            .filter(|r| distinct(&first, r, &opts))
            .all(|r| r.template_share < CLEAR_RIVAL * first.template_share);
    let again = GlobalOptions {
        refine_iterations: RESCORE_ITERATIONS,
        ..opts.clone()
    };
    let hopeless = first.template_share < RESCORE_FLOOR;
    let people: &[FaceTemplate] = if clear || hopeless || pass == Pass::Light {
        &[]
    } else {
        &template.people
    };
    let mut rescored: Vec<(Alignment, &FaceTemplate)> = found
        .candidates
        .iter()
        .take(RESCORED)
        .map(|c| {
            let mut best = (*c, template);
            for person in people {
                let view = Oriented {
                    points: &person.points,
                    normals: Some(&person.normals),
                };
                if let Some(a) = refine_alignment(view, scan, c.transform, &again)
                    && a.template_share > best.0.template_share
                {
                    best = (a, person);
                }
            }
            best
        })
        .collect();
    // By the share of the face on the scan: how much of the scan is face does not tell an
    // upright face from one turned over, which covers as much of a head.
    rescored.sort_by(|a, b| b.0.template_share.total_cmp(&a.0.template_share));
    let (best, face) = rescored[0];
    tracing::debug!(
        mean_face = %format!("{:.3}", first.template_share),
        rescored = %format!("{:.3}", best.template_share),
        clear,
        "the search's best pose"
    );
    let rival = rescored[1..]
        .iter()
        .map(|r| r.0)
        .find(|r| distinct(&best, r, &opts));
    let nose_points: Vec<DVec3> = face.nose.iter().map(|&i| face.points[i]).collect();
    let nose_normals: Vec<DVec3> = face.nose.iter().map(|&i| face.normals[i]).collect();
    let nose_share = inlier_share(
        Oriented {
            points: &nose_points,
            normals: Some(&nose_normals),
        },
        scan,
        &best.transform,
        &opts,
    )
    .unwrap_or(0.0);
    if best.template_share < cfg.min_face_share || nose_share < cfg.min_nose_share {
        return Err(LocateError(format!(
            "no face found: the best alignment of the model's faces puts {} and {:.0} % of the \
             nose (a face needs {:.0} % of a face and {:.0} % of its nose)",
            describe(&best),
            100.0 * nose_share,
            100.0 * cfg.min_face_share,
            100.0 * cfg.min_nose_share
        )));
    }
    if let Some(rival) = rival
        && rival.template_share >= cfg.min_face_share
        && rival.template_share >= cfg.ambiguity * best.template_share
    {
        return Err(LocateError(format!(
            "ambiguous pose: two alignments {:.0} degrees apart put {:.0} % and {:.0} % of a \
             face on the scan ({}; {})",
            rotation_degrees(best.transform.rotation, rival.transform.rotation),
            100.0 * best.template_share,
            100.0 * rival.template_share,
            describe(&best),
            describe(&rival)
        )));
    }
    if pass == Pass::Full {
        second_face(&points, normals.as_deref(), &best, template, &opts, cfg)?;
    }
    let t = best.transform;
    Ok(LocatedFace {
        landmarks: face.landmarks.map(|p| t.apply(p)),
        unit: units::snap(radius_mm / t.scale),
        score: best.score,
        face_share: best.template_share,
        scan_share: best.scan_share,
        nose_share,
        rival_face_share: rival.map(|r| r.template_share),
        transform: t,
    })
}

/// Fails when the scan's samples away from the found face hold another face.
fn second_face(
    points: &[DVec3],
    normals: Option<&[DVec3]>,
    best: &Alignment,
    template: &FaceTemplate,
    opts: &GlobalOptions,
    cfg: &LocateConfig,
) -> Result<(), LocateError> {
    let tree = imface_geometry::partitioning::nearest::KdTree::new(&template.points);
    let back = best.transform.inverse();
    let away: Vec<usize> = (0..points.len())
        .filter(|&i| {
            imface_geometry::partitioning::nearest::distance(&tree.nearest(back.apply(points[i])))
                > ELSEWHERE
        })
        .collect();
    let rest: Vec<DVec3> = away.iter().map(|&i| points[i]).collect();
    let rest_normals: Option<Vec<DVec3>> = normals.map(|n| away.iter().map(|&i| n[i]).collect());
    if (rest.len() as f64) < SECOND_FACE_SHARE * points.len() as f64 {
        return Ok(());
    }
    // A lighter search: a second face, if there is one, is as clear as the first.
    let lighter = GlobalOptions {
        rotations: opts.rotations / 3,
        survivors: opts.survivors / 3,
        refine_candidates: 3,
        ..opts.clone()
    };
    let Some(other) = align_template(
        Oriented {
            points: &template.points,
            normals: Some(&template.normals),
        },
        Oriented {
            points: &rest,
            normals: rest_normals.as_deref(),
        },
        &lighter,
    ) else {
        return Ok(());
    };
    let o = other.best;
    // Another face of about the same size (a head's back or shoulders may score some share
    // of a face, never at its scale and as well).
    let same_size = (o.transform.scale / best.transform.scale).ln().abs() < 0.3;
    if o.template_share >= cfg.min_face_share
        && o.template_share >= cfg.ambiguity * best.template_share
        && same_size
    {
        return Err(LocateError(format!(
            "two faces: besides the face found ({}), another one {:.0} units away ({})",
            describe(best),
            best.transform
                .apply(DVec3::ZERO)
                .distance(o.transform.apply(DVec3::ZERO)),
            describe(&o)
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_out_of_range_and_unknown_keys_are_refused_by_name() {
        assert!(LocateConfig::default().validate().is_ok());
        let bad = |c: LocateConfig, key: &str| {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        };
        bad(
            LocateConfig {
                rotations: 0,
                ..Default::default()
            },
            "locate.rotations",
        );
        bad(
            LocateConfig {
                min_nose_share: 1.5,
                ..Default::default()
            },
            "locate.min_nose_share",
        );
        bad(
            LocateConfig {
                ambiguity: -0.1,
                ..Default::default()
            },
            "locate.ambiguity",
        );
        let typo = toml::from_str::<LocateConfig>("rotationz = 100").unwrap_err();
        assert!(typo.to_string().contains("rotationz"), "{typo}");
        // A table without keys is the defaults, which the settings' record leaves out.
        let empty: LocateConfig = toml::from_str("").unwrap();
        assert!(empty.is_default());
    }
}
