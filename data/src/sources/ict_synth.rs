//! Synthetic scans from the ICT-FaceKit: the embedded default data set.
//!
//! Each identity draws coefficients a ~ N(0, 1) over the kit's 100 identity
//! shapes; each scan mixes the ARKit blendshapes by the expression table,
//! jittered per person (see `configs/expressions.toml`). Every random stream
//! is seeded from (seed, identity, expression), so a scan does not change when
//! other identities or expressions are added to the run. Output is the
//! FaceScape layout in millimetres, plus `synth.json` holding every
//! coefficient and weight, from which [`regenerate`] rebuilds any scan exactly.
use crate::expressions::ExpressionTable;
use crate::ict::IctKit;
use crate::io::{atomic, obj::write_obj};
use crate::{error::DataError, error::Result};
use imface_geometry::TriMesh;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The kit is in centimetres, scans are in millimetres.
pub const MM_PER_KIT_UNIT: f64 = 10.0;
/// The manifest written beside the scans, from which every scan can be rebuilt.
pub const MANIFEST: &str = "synth.json";

/// What [`synthesize`] makes: how many people, which expressions, from which seed.
pub struct SynthOptions {
    /// Number of identities to synthesise.
    pub identities: usize,
    /// Number of the first identity (identities are named `001`, `002`, ...).
    pub first_identity: usize,
    /// Base seed of every random stream.
    pub seed: u64,
    /// `all`, `train` or a comma-separated list.
    pub expressions: String,
    /// The expressions as blendshape mixes, with jitter and spill.
    pub table: ExpressionTable,
}

/// One synthetic person, as recorded in the manifest.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SynthIdentity {
    /// Identity name (`001`, ...).
    pub name: String,
    /// Coefficients of the kit's identity shapes, one per shape.
    pub coefficients: Vec<f64>,
}

/// One synthetic scan, as recorded in the manifest.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SynthScan {
    /// Name of the scan's identity.
    pub identity: String,
    /// Name of the scan's expression.
    pub expression: String,
    /// Mesh path relative to the output directory.
    pub file: String,
    /// Blendshape weights by kit name (only non-zero ones).
    pub weights: BTreeMap<String, f64>,
}

/// `synth.json`: everything needed to rebuild each scan of a synthesis run exactly.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SynthManifest {
    /// Base seed of the run.
    pub seed: u64,
    /// The kit directory the scans were made from.
    pub kit: PathBuf,
    /// Units of the written meshes (`mm`).
    pub units: String,
    /// The expression table's multiplicative weight jitter.
    pub jitter: f64,
    /// The expression table's spill activation of other blendshapes.
    pub spill: f64,
    /// Every identity of the run.
    pub identities: Vec<SynthIdentity>,
    /// Every scan of the run.
    pub scans: Vec<SynthScan>,
}

impl SynthManifest {
    /// Reads a `synth.json`.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::parse(&text, path)
    }

    /// Parses the text of a `synth.json`; `path` only names the source in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        serde_json::from_str(text).map_err(|e| DataError::invalid(path, e.to_string()))
    }
}

/// A seed for one random stream of the run.
fn stream_seed(seed: u64, identity: usize, expression: usize) -> u64 {
    crate::seed::mix(seed, identity as u64, expression as u64)
}

fn identity_coefficients(seed: u64, identity: usize, n: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, identity, 0));
    (0..n).map(|_| rng.sample(StandardNormal)).collect()
}

/// The jittered blendshape weights of one scan.
fn scan_weights(
    kit: &IctKit,
    table: &ExpressionTable,
    expression: &str,
    seed: u64,
    identity: usize,
    number: usize,
) -> BTreeMap<String, f64> {
    let base = &table
        .get(expression)
        .expect("selected expressions exist")
        .weights;
    let mut out = BTreeMap::new();
    if base.is_empty() {
        return out; // neutral stays exactly neutral
    }
    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, identity, number));
    for name in &kit.expression_names {
        let n: f64 = rng.sample(StandardNormal);
        let w = match base.get(name) {
            Some(w) => w * (table.jitter * n).exp(),
            None if name.starts_with("eyeLook") => 0.0,
            None => (table.spill * n).max(0.0),
        };
        let w = w.clamp(0.0, 1.0);
        if w > 0.0 {
            out.insert(name.clone(), w);
        }
    }
    out
}

/// Builds the mesh (mm) of identity coefficients and named weights.
pub fn build_scan(
    kit: &IctKit,
    coefficients: &[f64],
    weights: &BTreeMap<String, f64>,
) -> Result<TriMesh> {
    let w = weights
        .iter()
        .map(|(k, v)| {
            kit.blendshape_index(k)
                .map(|j| (j, *v))
                .ok_or_else(|| DataError::invalid(&kit.dir, format!("unknown blendshape '{k}'")))
        })
        .collect::<Result<Vec<_>>>()?;
    let vertices = kit
        .shape(coefficients, &w)
        .into_iter()
        .map(|v| v * MM_PER_KIT_UNIT)
        .collect();
    Ok(TriMesh::new(vertices, kit.neutral.triangles.clone()))
}

/// Rebuilds one scan of a manifest.
pub fn regenerate(kit: &IctKit, manifest: &SynthManifest, scan: &SynthScan) -> Result<TriMesh> {
    let id = manifest
        .identities
        .iter()
        .find(|i| i.name == scan.identity)
        .ok_or_else(|| DataError::invalid(&scan.file, "identity not in the manifest"))?;
    build_scan(kit, &id.coefficients, &scan.weights)
}

/// Writes the synthetic data set to `out`; returns the manifest.
pub fn synthesize(kit: &IctKit, opts: &SynthOptions, out: &Path) -> Result<SynthManifest> {
    opts.table
        .check_blendshapes(&kit.expression_names, Path::new("expression table"))?;
    let expressions = opts
        .table
        .select(&opts.expressions)
        .map_err(|e| DataError::invalid(out, e))?;
    let identities: Vec<SynthIdentity> = (0..opts.identities)
        .map(|i| {
            let number = opts.first_identity + i;
            SynthIdentity {
                name: format!("{number:03}"),
                coefficients: identity_coefficients(opts.seed, number, kit.identity_deltas.len()),
            }
        })
        .collect();
    let mut jobs = Vec::new();
    for (i, id) in identities.iter().enumerate() {
        for (k, name) in &expressions {
            jobs.push((opts.first_identity + i, id, *k, name));
        }
    }
    let bar = ProgressBar::new(jobs.len() as u64).with_style(
        ProgressStyle::with_template("synth {bar:30} {pos}/{len} scans {elapsed}/{duration}")
            .expect("valid template"),
    );
    let landmark_file = out.join(super::facescape::LANDMARK_INDEX_FILE);
    let index_text: String = kit.landmarks68.iter().map(|i| format!("{i}\n")).collect();
    atomic::write_bytes(&landmark_file, index_text.as_bytes())?;
    let scans = jobs
        .par_iter()
        .map(|(number, id, k, name)| {
            let weights = scan_weights(kit, &opts.table, name, opts.seed, *number, *k);
            let mesh = build_scan(kit, &id.coefficients, &weights)?;
            let rel = format!("{}/models_reg/{k}_{name}", id.name);
            write_obj(&out.join(format!("{rel}.obj")), &mesh)?;
            kit.landmarks_of(&mesh)?
                .write(&out.join(format!("{rel}.landmarks.txt")))?;
            bar.inc(1);
            Ok(SynthScan {
                identity: id.name.clone(),
                expression: name.to_string(),
                file: format!("{rel}.obj"),
                weights,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    let manifest = SynthManifest {
        seed: opts.seed,
        kit: kit.dir.clone(),
        units: "mm".into(),
        jitter: opts.table.jitter,
        spill: opts.table.spill,
        identities,
        scans,
    };
    atomic::write_json(&out.join(MANIFEST), &manifest)?;
    tracing::info!(scans = manifest.scans.len(), out = %out.display(), "synthesised");
    Ok(manifest)
}
