//! Correspondence against the true vertices: how far `imface correspond`'s transfer through the
//! template space lands from the point that truly corresponds.
//!
//! ICT synth scans share one topology, so vertex i of one scan is the same point of the face as
//! vertex i of another, whatever the identity or expression. `imface correspond` meshes both
//! faces and matches each vertex of one to its nearest template neighbour among the other's
//! (`imface_infer::correspond`); it takes no points of its own choosing, so this runs the same
//! two steps, [`to_template`] and [`match_vertices`], on A's scan vertices: each is carried to
//! the template by A's network and lands on the vertex of B's fitted mesh whose template point is
//! nearest. Its error is the distance from there to B's scan vertex of the same index, in mm.
//! Both scans' vertices are put in their own normalised frames as preprocessing puts them
//! (`<fit>/preprocessed/<id>/<expr>/transform.json`, raw mm -> normalised, 1 unit = 100 mm), and
//! only vertices inside both crops (the unit sphere of both frames) and on both scans' visible
//! surface (a vertex of the preprocessed `mesh.obj`: the fits never saw what preprocessing
//! hid) are measured.
//!
//! Two baselines show what a broken warp would give: the identity map (A's vertex taken as its
//! own correspondence in B's frame) and the warps ignored (the vertex of B's fitted mesh nearest
//! to A's vertex in space, which is what the transfer becomes if both warps return their input).
//! The template gap is how far apart the two networks put the pair's true vertices in the
//! template space: the part of the error that is the template's, not the matching's. A region is
//! given to each vertex by where it lies in A's frame relative to A's five landmarks
//! ([`region`]).
//!
//! ```sh
//! cargo run -p imface-infer --example correspondence_truth -- --scans SYNTH --fit FIT [--resolution 128] [--json OUT]
//! cargo run -p imface-infer --example correspondence_truth -- --compare FIT_A/ID/EXPR FIT_B/ID/EXPR PREPROCESSED/ID/EXPR
//! ```
//!
//! `SYNTH` is an `imface synth` output, `FIT` an `imface fit --input SYNTH` output (the raw
//! scans preprocessed into `FIT/preprocessed`); every fitted scan is paired with every other one
//! (ordered pairs) and the figures printed as markdown tables (`scripts/correspondence-study`).
//! `--compare` sets two fits of one scan side by side (their codes, and their SDFs at the scan's
//! surface samples): how far a scan's fit moves with its group. `tests/correspondence_truth.rs`
//! includes this file as a module, so the tests measure exactly what the study does.
use glam::DVec3;
use imface_data::io::read_mesh;
use imface_data::mesh_file::MESH;
use imface_data::preprocess::layout::{LANDMARKS, TRANSFORM, read_five_landmarks};
use imface_geometry::meshing::MeshOptions;
use imface_geometry::partitioning::nearest::KdTree;
use imface_geometry::registration::align::Similarity;
use imface_infer::codes::FaceCodes;
use imface_infer::correspond::{match_vertices, to_template};
use imface_infer::face_mesh::mesh_face;
use imface_infer::fit::refine::refined_model_beside;
use imface_infer::trained::TrainedModel;
use imface_model::backend::{BackendKind, Precision, device};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Surface samples two fits of one scan are compared at (`--compare`).
pub const COMPARE_POINTS: usize = 8192;

/// Normalised units to mm.
pub const MM: f64 = 100.0;

/// The radius of the landmark regions, normalised (20 mm).
const REGION_RADIUS: f64 = 0.2;

/// A scan vertex is on the visible surface when the preprocessed mesh has a vertex this close
/// (normalised; `mesh.obj` stores f32, whose rounding is far below this, and this is far below
/// the scan's vertex spacing).
const ON_MESH: f64 = 1e-5;

/// Where a vertex lies on the face.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Region {
    /// Within 20 mm of an outer eye corner or an eye's centre.
    Eyes,
    /// Within 20 mm of the nose tip.
    Nose,
    /// Within 20 mm of a mouth corner or their midpoint.
    Mouth,
    /// Above the outer eye corners' line (brows, forehead, temples).
    Forehead,
    /// Between the eye line and the chin, more than 30 mm to the side of the nose tip.
    Cheeks,
    /// More than 10 mm below the mouth corners' line (chin and jaw).
    Chin,
    /// The rest: between the features on the face's middle (the nose's sides and bridge, the
    /// upper lip, the mouth corners' sides).
    Rest,
}

impl Region {
    /// Every region, in table order.
    pub const ALL: [Region; 7] = [
        Region::Eyes,
        Region::Nose,
        Region::Mouth,
        Region::Forehead,
        Region::Cheeks,
        Region::Chin,
        Region::Rest,
    ];

    /// The region's name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Region::Eyes => "eyes",
            Region::Nose => "nose",
            Region::Mouth => "mouth",
            Region::Forehead => "forehead",
            Region::Cheeks => "cheeks",
            Region::Chin => "chin",
            Region::Rest => "rest",
        }
    }
}

/// The region of `p` on a face with the five landmarks `lm` (ImFace order: outer eye corners
/// right and left, nose tip, mouth corners right and left), both in one normalised frame. An
/// eye's centre is taken 17 % of the way from its outer corner to the other one (~15 mm in, half
/// an eye's width, on faces whose outer corners are ~90 mm apart). The first that fits counts:
/// eyes, nose, mouth, then forehead, chin, cheeks, rest by position.
pub fn region(p: DVec3, lm: &[DVec3; 5]) -> Region {
    let [re, le, nose, rm, lmc] = *lm;
    let near = |q: DVec3| p.distance(q) < REGION_RADIUS;
    let (ce_r, ce_l) = (re + 0.17 * (le - re), le + 0.17 * (re - le));
    let mouth = 0.5 * (rm + lmc);
    if [re, le, ce_r, ce_l].into_iter().any(near) {
        Region::Eyes
    } else if near(nose) {
        Region::Nose
    } else if [rm, lmc, mouth].into_iter().any(near) {
        Region::Mouth
    } else if p.y > 0.5 * (re.y + le.y) {
        Region::Forehead
    } else if p.y < mouth.y - 0.1 {
        Region::Chin
    } else if (p.x - nose.x).abs() > 0.3 {
        Region::Cheeks
    } else {
        Region::Rest
    }
}

/// One fitted scan: its true vertices in its frame and their template points, and its fitted
/// mesh with the template points of its vertices.
pub struct Scan {
    /// `<identity>/<expression>`.
    pub name: String,
    /// The identity.
    pub identity: String,
    /// The expression.
    pub expression: String,
    /// Every vertex of the raw scan, normalised into the scan's own frame.
    pub truth: Vec<DVec3>,
    /// Whether each is inside the crop and on the visible surface.
    pub measured: Vec<bool>,
    /// The five landmarks, normalised.
    pub landmarks: [DVec3; 5],
    /// The template point of each of `truth` under the scan's network.
    pub truth_template: Vec<DVec3>,
    /// The fitted face's mesh (marching cubes of its SDF).
    pub fitted: Vec<DVec3>,
    /// The template point of each of `fitted`'s vertices.
    pub fitted_template: Vec<DVec3>,
}

/// The raw scan of `identity`/`expression` in an `imface synth` output:
/// `<synth>/<identity>/models_reg/<k>_<expression>.obj`.
fn raw_scan(synth: &Path, identity: &str, expression: &str) -> Result<PathBuf, String> {
    let dir = synth.join(identity).join("models_reg");
    let entries = std::fs::read_dir(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(stem) = name.strip_suffix(".obj")
            && stem.split_once('_').is_some_and(|(_, x)| x == expression)
        {
            return Ok(e.path());
        }
    }
    Err(format!("{}: no <k>_{expression}.obj", dir.display()))
}

/// The fitted scans of `fit` (`<fit>/<identity>/<expression>/codes.json`), sorted.
pub fn fitted_scans(fit: &Path) -> Result<Vec<(String, String)>, String> {
    let mut out = vec![];
    let list = |d: &Path| -> Result<Vec<PathBuf>, String> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| format!("{}: {e}", d.display()))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.is_dir())
            .collect();
        v.sort();
        Ok(v)
    };
    for id in list(fit)? {
        for expr in list(&id)? {
            if expr.join("codes.json").is_file() {
                let name = |p: &Path| p.file_name().unwrap().to_string_lossy().into_owned();
                out.push((name(&id), name(&expr)));
            }
        }
    }
    Ok(out)
}

/// The network and codes of the fitted scan in `scan_dir` (`<fit>/<identity>/<expression>`):
/// its own network where the fit refined one beside its codes (None: `shared`'s).
pub fn network(
    scan_dir: &Path,
    shared: &TrainedModel,
) -> Result<(Option<TrainedModel>, FaceCodes), String> {
    let codes_file = scan_dir.join("codes.json");
    let refined = match refined_model_beside(&codes_file) {
        Some(dir) => Some(TrainedModel::load(&dir, &shared.device).map_err(|e| e.to_string())?),
        None => None,
    };
    let codes = FaceCodes::read(&codes_file, refined.as_ref().unwrap_or(shared))
        .map_err(|e| e.to_string())?;
    Ok((refined, codes))
}

/// The shipped default model on the CPU (f32): the network of codes fitted without refinement
/// and the base of refined ones.
pub fn shared_model() -> Result<TrainedModel, String> {
    let dev = device(BackendKind::Flex, Precision::F32).map_err(|e| e.to_string())?;
    let dir = imface_infer::shipped::resolve(None).map_err(|e| e.to_string())?;
    TrainedModel::load(&dir, &dev).map_err(|e| e.to_string())
}

/// Two fits of one scan compared: how far apart their codes are and their surfaces.
#[derive(Debug, Clone, Copy)]
pub struct FitDifference {
    /// |codes_a - codes_b| / |codes_a|, the codes z_id then z_exp.
    pub codes: f64,
    /// The largest entry of |codes_a - codes_b|.
    pub codes_max_entry: f64,
    /// The mean |sdf_a - sdf_b| at the points, mm.
    pub sdf_mean_mm: f64,
    /// The largest |sdf_a - sdf_b| at the points, mm.
    pub sdf_max_mm: f64,
    /// The mean |sdf_a| at the points, mm: A's own distance from the scan where the points are
    /// its surface samples.
    pub sdf_a_mean_mm: f64,
}

/// The first `n` surface samples (x y z) of the preprocessed scan in `dir`: each is drawn on
/// its own (area-weighted), so the first `n` are a uniform sample of the surface.
pub fn surface_points(dir: &Path, n: usize) -> Result<Vec<[f32; 3]>, String> {
    let a = imface_data::io::npy::read_samples(&dir.join(imface_data::preprocess::layout::SURFACE))
        .map_err(|e| e.to_string())?;
    Ok(a.data
        .chunks(a.cols)
        .take(n)
        .map(|r| [r[0], r[1], r[2]])
        .collect())
}

/// The fitted scans in `a` and `b` (each `<fit>/<identity>/<expression>`, each with its own
/// network where refined) compared at `points`.
pub fn compare_fits(
    a: &Path,
    b: &Path,
    points: &[[f32; 3]],
    shared: &TrainedModel,
) -> Result<FitDifference, String> {
    let sdf = |dir: &Path| -> Result<(Vec<f64>, Vec<f64>), String> {
        let (refined, codes) = network(dir, shared)?;
        let model = refined.as_ref().unwrap_or(shared);
        let cond = model.condition(&[&codes]);
        let s = imface_model::parallel::sdf_many(&model.net, &cond, points, 16_384, &model.device);
        let z = codes
            .z_id
            .iter()
            .chain(&codes.z_exp)
            .map(|&x| x as f64)
            .collect();
        Ok((z, s.into_iter().map(|x| x as f64 * MM).collect()))
    };
    let ((za, sa), (zb, sb)) = (sdf(a)?, sdf(b)?);
    let dz: Vec<f64> = za.iter().zip(&zb).map(|(x, y)| x - y).collect();
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let ds: Vec<f64> = sa.iter().zip(&sb).map(|(x, y)| (x - y).abs()).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    Ok(FitDifference {
        codes: norm(&dz) / norm(&za),
        codes_max_entry: dz.iter().fold(0.0, |m, x| x.abs().max(m)),
        sdf_mean_mm: mean(&ds),
        sdf_max_mm: ds.iter().fold(0.0, |m: f64, x| x.max(m)),
        sdf_a_mean_mm: mean(&sa.iter().map(|x| x.abs()).collect::<Vec<_>>()),
    })
}

/// Loads `identity`/`expression`: its raw scan from `synth`, its frame, landmarks and visible
/// surface from `<fit>/preprocessed`, its codes and network from `<fit>`; meshes its fitted face
/// at `resolution` (as `imface correspond` does, 128 by default) and carries both its true
/// vertices and its mesh's to the template. `shared` is the network of codes fitted without
/// refinement (`--codes-only`).
pub fn load_scan(
    synth: &Path,
    fit: &Path,
    identity: &str,
    expression: &str,
    resolution: u32,
    shared: &TrainedModel,
) -> Result<Scan, String> {
    let name = format!("{identity}/{expression}");
    let pre = fit.join("preprocessed").join(identity).join(expression);
    let text = std::fs::read_to_string(pre.join(TRANSFORM))
        .map_err(|e| format!("{}: {e}", pre.join(TRANSFORM).display()))?;
    let transform: Similarity = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    let raw = read_mesh(&raw_scan(synth, identity, expression)?).map_err(|e| e.to_string())?;
    let truth: Vec<DVec3> = raw.vertices.iter().map(|&v| transform.apply(v)).collect();
    let visible = read_mesh(&pre.join(MESH)).map_err(|e| e.to_string())?;
    let tree = KdTree::new(&visible.vertices);
    let measured = truth
        .iter()
        .map(|&p| {
            p.length() < 1.0
                && tree
                    .nearest(p)
                    .is_some_and(|n| n.distance_squared < ON_MESH * ON_MESH)
        })
        .collect();
    let landmarks = read_five_landmarks(&pre.join(LANDMARKS))
        .map_err(|e| e.to_string())?
        .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));

    let refined = network(&fit.join(identity).join(expression), shared)?;
    let (model, codes) = (refined.0.as_ref().unwrap_or(shared), refined.1);
    let opts = MeshOptions {
        resolution,
        // Vertex positions do not depend on the normals, which nothing here reads.
        normals: false,
        ..MeshOptions::default()
    };
    let (mesh, _) = mesh_face(model, &codes, &opts).map_err(|e| e.to_string())?;
    if mesh.vertices.is_empty() {
        return Err(format!("{name}: the fitted SDF has no surface"));
    }
    let as_mesh = |points: &[DVec3]| imface_geometry::TriMesh::new(points.to_vec(), vec![]);
    let truth_template = to_template(model, &codes, &as_mesh(&truth));
    let fitted_template = to_template(model, &codes, &mesh);
    Ok(Scan {
        name,
        identity: identity.into(),
        expression: expression.into(),
        truth,
        measured,
        landmarks,
        truth_template,
        fitted: mesh.vertices,
        fitted_template,
    })
}

/// What a pair differs in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Kind {
    /// A scan and itself: the floor, what the fitted surface and the mesh's vertex spacing
    /// leave even where the warps agree exactly.
    Itself,
    /// Another identity, the same expression.
    Identity,
    /// The same identity, another expression.
    Expression,
    /// Another identity and another expression.
    Both,
}

impl Kind {
    /// The kinds of two different scans, in table order.
    pub const PAIRS: [Kind; 3] = [Kind::Identity, Kind::Expression, Kind::Both];

    /// The pair kind of `a` and `b`.
    pub fn of(a: &Scan, b: &Scan) -> Kind {
        match (a.identity == b.identity, a.expression == b.expression) {
            (false, true) => Kind::Identity,
            (true, false) => Kind::Expression,
            (false, false) => Kind::Both,
            (true, true) => Kind::Itself,
        }
    }

    /// The kind's name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Itself => "a scan and itself (the floor)",
            Kind::Identity => "other identity, same expression",
            Kind::Expression => "same identity, other expression",
            Kind::Both => "other identity and expression",
        }
    }
}

/// The errors of one pair A -> B at each measured vertex, mm.
pub struct PairErrors {
    /// What the pair differs in.
    pub kind: Kind,
    /// The region of each measured vertex (in A's frame).
    pub region: Vec<Region>,
    /// The transfer through the template space.
    pub transfer: Vec<f64>,
    /// The warps ignored: the vertex of B's fitted mesh nearest to A's vertex in space.
    pub warps_ignored: Vec<f64>,
    /// The identity map: A's vertex itself.
    pub identity_map: Vec<f64>,
    /// How far apart the two networks put the pair's true vertices in the template space: 0
    /// for a template that corresponds the faces exactly (template units, in mm).
    pub template_gap: Vec<f64>,
}

/// A's true vertices transferred to B through the template space, against B's true vertices
/// of the same index.
pub fn pair(a: &Scan, b: &Scan) -> PairErrors {
    let kind = Kind::of(a, b);
    let idx: Vec<usize> = (0..a.truth.len().min(b.truth.len()))
        .filter(|&i| a.measured[i] && b.measured[i])
        .collect();
    let queries: Vec<DVec3> = idx.iter().map(|&i| a.truth_template[i]).collect();
    // `imface correspond`'s match: each query takes its nearest template neighbour among B's
    // fitted vertices.
    let (matched, _) = match_vertices(&b.fitted_template, &queries);
    let space = KdTree::new(&b.fitted);
    let mut e = PairErrors {
        kind,
        region: vec![],
        transfer: vec![],
        warps_ignored: vec![],
        identity_map: vec![],
        template_gap: vec![],
    };
    for (&i, &j) in idx.iter().zip(&matched) {
        let truth = b.truth[i];
        e.region.push(region(a.truth[i], &a.landmarks));
        e.transfer.push(b.fitted[j as usize].distance(truth) * MM);
        let near = space.nearest(a.truth[i]).expect("B has vertices").point;
        e.warps_ignored.push(near.distance(truth) * MM);
        e.identity_map.push(a.truth[i].distance(truth) * MM);
        e.template_gap
            .push(a.truth_template[i].distance(b.truth_template[i]) * MM);
    }
    e
}

/// Mean, median and 95th percentile of `v` (mm); NaN for none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// How many.
    pub n: usize,
    /// The mean.
    pub mean: f64,
    /// The median.
    pub median: f64,
    /// The 95th percentile.
    pub p95: f64,
}

impl Stats {
    /// The statistics of `v`.
    pub fn of(v: &[f64]) -> Stats {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let at = |q: f64| {
            if s.is_empty() {
                f64::NAN
            } else {
                s[((s.len() - 1) as f64 * q).round() as usize]
            }
        };
        Stats {
            n: s.len(),
            mean: s.iter().sum::<f64>() / s.len() as f64,
            median: at(0.5),
            p95: at(0.95),
        }
    }
}

/// Every vertex error of `pairs` pooled by pair kind (None: the pairs of two different scans)
/// and region (None: all regions), for the transfer, the warps ignored, the identity map and
/// the template gap.
pub fn pooled(pairs: &[PairErrors], kind: Option<Kind>, region: Option<Region>) -> [Vec<f64>; 4] {
    let mut out = [vec![], vec![], vec![], vec![]];
    let of_kind = |p: &&PairErrors| kind.map_or(p.kind != Kind::Itself, |k| p.kind == k);
    for p in pairs.iter().filter(of_kind) {
        for (i, r) in p.region.iter().enumerate() {
            if region.is_none_or(|x| x == *r) {
                out[0].push(p.transfer[i]);
                out[1].push(p.warps_ignored[i]);
                out[2].push(p.identity_map[i]);
                out[3].push(p.template_gap[i]);
            }
        }
    }
    out
}

/// Every ordered pair of `scans`, each scan with itself too, in order.
pub fn all_pairs(scans: &[Scan]) -> Vec<PairErrors> {
    let mut out = vec![];
    for a in scans {
        for b in scans {
            out.push(pair(a, b));
        }
    }
    out
}

/// The kinds of the tables' rows and columns: the floor, each kind of pair, then all pairs of
/// two different scans (None).
fn table_kinds() -> Vec<Option<Kind>> {
    [Some(Kind::Itself)]
        .into_iter()
        .chain(Kind::PAIRS.into_iter().map(Some))
        .chain([None])
        .collect()
}

/// The markdown tables of `pairs`: per pair kind the transfer, both baselines and the template
/// gap's mean; per region and pair kind the transfer and the warps ignored's mean.
pub fn tables(pairs: &[PairErrors]) -> String {
    let f = |s: Stats| format!("{:.2} | {:.2} | {:.2}", s.mean, s.median, s.p95);
    let name = |k: Option<Kind>| k.map_or("all pairs of two scans", Kind::name);
    let count = |k: Option<Kind>| {
        pairs
            .iter()
            .filter(|p| k.map_or(p.kind != Kind::Itself, |x| p.kind == x))
            .count()
    };
    let mut t = String::from(
        "| pairs (ordered) | vertex pairs | transfer: mean | median | p95 | warps ignored: mean | median | p95 | identity map: mean | median | p95 | template gap: mean |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for k in table_kinds() {
        let [tr, wi, id, gap] = pooled(pairs, k, None);
        t += &format!(
            "| {} ({}) | {} | {} | {} | {} | {:.2} |\n",
            name(k),
            count(k),
            tr.len(),
            f(Stats::of(&tr)),
            f(Stats::of(&wi)),
            f(Stats::of(&id)),
            Stats::of(&gap).mean,
        );
    }
    let kinds: Vec<Option<Kind>> = table_kinds().into_iter().skip(1).collect();
    t += "\n| region (vertices of the first scan) |";
    for &k in &kinds {
        t += &format!(" {}: mean | median | p95 | warps ignored: mean |", name(k));
    }
    t += "\n|---|";
    t += &"---|".repeat(4 * kinds.len());
    t += "\n";
    let first = pairs.first();
    for r in Region::ALL {
        let size = first.map_or(0, |p| {
            (0..p.region.len()).filter(|&i| p.region[i] == r).count()
        });
        t += &format!("| {} ({size}) |", r.name());
        for &k in &kinds {
            let [tr, wi, _, _] = pooled(pairs, k, Some(r));
            t += &format!(" {} | {:.2} |", f(Stats::of(&tr)), Stats::of(&wi).mean);
        }
        t += "\n";
    }
    t
}

/// The figures of `pairs` as JSON: per pair kind (and all), per region, each measure's stats.
pub fn report(pairs: &[PairErrors]) -> serde_json::Value {
    let stats = |v: &[f64]| {
        let s = Stats::of(v);
        serde_json::json!({"n": s.n, "mean_mm": s.mean, "median_mm": s.median, "p95_mm": s.p95})
    };
    let mut out = BTreeMap::new();
    for k in table_kinds() {
        let mut regions = BTreeMap::new();
        for r in Region::ALL.into_iter().map(Some).chain([None]) {
            let [tr, wi, id, gap] = pooled(pairs, k, r);
            regions.insert(
                r.map_or("all", Region::name),
                serde_json::json!({
                    "transfer": stats(&tr),
                    "warps_ignored": stats(&wi),
                    "identity_map": stats(&id),
                    "template_gap": stats(&gap),
                }),
            );
        }
        out.insert(k.map_or("all pairs of two scans", Kind::name), regions);
    }
    serde_json::json!(out)
}

/// Loads every fitted scan of `fit` (the shipped default model for codes fitted without
/// refinement).
pub fn load_all(synth: &Path, fit: &Path, resolution: u32) -> Result<Vec<Scan>, String> {
    let shared = shared_model()?;
    fitted_scans(fit)?
        .iter()
        .map(|(id, expr)| {
            let s = load_scan(synth, fit, id, expr, resolution, &shared)?;
            eprintln!(
                "{}: {} of {} vertices in the crop and visible, {} fitted vertices",
                s.name,
                s.measured.iter().filter(|&&m| m).count(),
                s.truth.len(),
                s.fitted.len()
            );
            Ok(s)
        })
        .collect()
}

#[allow(dead_code)] // the test includes this file for its functions alone
fn main() -> Result<(), String> {
    let all: Vec<String> = std::env::args().skip(1).collect();
    if all.first().is_some_and(|a| a == "--compare") {
        // --compare FIT_A/<id>/<expr> FIT_B/<id>/<expr> PREPROCESSED/<id>/<expr>
        let [_, a, b, pre] = all.as_slice() else {
            return Err(
                "usage: correspondence_truth --compare SCAN_FIT_A SCAN_FIT_B PREPROCESSED_SCAN"
                    .into(),
            );
        };
        let points = surface_points(Path::new(pre), COMPARE_POINTS)?;
        let d = compare_fits(Path::new(a), Path::new(b), &points, &shared_model()?)?;
        println!(
            "{a} against {b}: codes {:.3e} of |A|'s norm apart (largest entry {:.3e}); SDF at {} surface \
             samples of {pre}: mean |A - B| {:.4} mm, largest {:.4} mm (A's mean |sdf| there {:.3} mm)",
            d.codes,
            d.codes_max_entry,
            points.len(),
            d.sdf_mean_mm,
            d.sdf_max_mm,
            d.sdf_a_mean_mm
        );
        return Ok(());
    }
    let mut args = all.into_iter();
    let (mut synth, mut fit, mut json, mut resolution) = (None, None, None, 128u32);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--scans" => synth = Some(PathBuf::from(value()?)),
            "--fit" => fit = Some(PathBuf::from(value()?)),
            "--json" => json = Some(PathBuf::from(value()?)),
            "--resolution" => resolution = value()?.parse().map_err(|e| format!("{e}"))?,
            _ => return Err(format!("unknown argument {a}")),
        }
    }
    let usage = "usage: correspondence_truth --scans SYNTH --fit FIT [--resolution R] [--json OUT]";
    let (synth, fit) = (synth.ok_or(usage)?, fit.ok_or(usage)?);
    let scans = load_all(&synth, &fit, resolution)?;
    let pairs = all_pairs(&scans);
    print!("{}", tables(&pairs));
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&report(&pairs)).map_err(|e| e.to_string())?;
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}
