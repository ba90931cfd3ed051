//! Building the PCA model from registered scans of one topology (the ICT
//! synth scans, FaceScape TU models).
use super::linalg::symmetric_eigen;
use super::model::PcaModel;
use crate::error::{Result, bail, ensure};
use glam::DVec3;
use imface_data::preprocess::config::PreprocessConfig;
use imface_data::preprocess::scan::normalising_transform;
use imface_data::sources::ScanRecord;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// How many components [`build_model`] keeps and in which frame it builds.
#[derive(Debug, Clone)]
pub struct BuildOptions {
    /// At most this many identity components (ImFace's z_id has 128).
    pub identity_components: usize,
    /// At most this many expression components (z_exp has 128).
    pub expression_components: usize,
    /// The expression name of the neutral scans.
    pub neutral: String,
    /// Its alignment reference and crop define the normalised frame.
    pub preprocess: PreprocessConfig,
}

impl Default for BuildOptions {
    fn default() -> Self {
        Self {
            identity_components: 128,
            expression_components: 128,
            neutral: "neutral".into(),
            preprocess: PreprocessConfig::default(),
        }
    }
}

/// One scan in the normalised frame.
struct Normalised {
    identity: String,
    expression: String,
    /// 3V coordinates.
    coords: Vec<f64>,
    five: [DVec3; 5],
}

/// The model of `records` (all of one topology).
pub fn build_model(records: &[ScanRecord], opts: &BuildOptions) -> Result<PcaModel> {
    ensure!(!records.is_empty(), "no scans to build the model from");
    let loaded = load_normalised(records, opts)?;
    let (first, triangles) = &loaded[0];
    let v = first.coords.len() / 3;
    // The landmark vertices: nearest to the first scan's five landmarks.
    let landmark_vertices = first.five.map(|l| {
        (0..v)
            .min_by(|&a, &b| {
                let d = |i: usize| {
                    DVec3::from_slice(&first.coords[3 * i..3 * i + 3]).distance_squared(l)
                };
                d(a).total_cmp(&d(b))
            })
            .unwrap_or(0) as u32
    });
    let (neutrals, offsets) = neutrals_and_offsets(&loaded, &opts.neutral);
    let n = neutrals.len();
    let mean: Vec<f64> = (0..3 * v)
        .map(|k| neutrals.iter().map(|c| c[k]).sum::<f64>() / n as f64)
        .collect();
    let centred: Vec<Vec<f64>> = neutrals
        .iter()
        .map(|c| c.iter().zip(&mean).map(|(a, m)| a - m).collect())
        .collect();
    let (identity, identity_sigma) =
        principal_components(&centred, opts.identity_components, n.saturating_sub(1));
    let (expression, expression_sigma) =
        principal_components(&offsets, opts.expression_components, offsets.len());
    tracing::info!(
        "PCA model: {v} vertices, {} identity components from {n} identities, {} expression components from {} expression scans",
        identity.len(),
        expression.len(),
        offsets.len()
    );
    Ok(PcaModel {
        triangles: triangles.clone(),
        mean,
        identity,
        identity_sigma,
        expression,
        expression_sigma,
        landmark_vertices,
        training_scans: records.len(),
        training_identities: n,
    })
}

/// Every scan in the normalised frame with its triangles, checked to share one topology.
fn load_normalised(
    records: &[ScanRecord],
    opts: &BuildOptions,
) -> Result<Vec<(Normalised, Vec<[u32; 3]>)>> {
    let loaded: Vec<(Normalised, Vec<[u32; 3]>)> = records
        .par_iter()
        .map(|r| -> Result<_> {
            let (mesh, landmarks) = r.load()?;
            let five = landmarks.five(&r.mesh)?;
            let t = normalising_transform(&five, &opts.preprocess);
            let coords = mesh
                .vertices
                .iter()
                .flat_map(|v| t.apply(*v).to_array())
                .collect();
            Ok((
                Normalised {
                    identity: r.identity.clone(),
                    expression: r.expression.clone(),
                    coords,
                    five: five.map(|p| t.apply(p)),
                },
                mesh.triangles,
            ))
        })
        .collect::<Result<_>>()?;
    let (first, triangles) = &loaded[0];
    for ((s, tris), r) in loaded.iter().zip(records).skip(1) {
        if s.coords.len() != first.coords.len() || tris != triangles {
            bail!(
                "{}: its topology ({} vertices, {} triangles) differs from {} ({} vertices, {} triangles); \
                 the PCA baseline needs registered scans of one topology",
                r.mesh.display(),
                s.coords.len() / 3,
                tris.len(),
                records[0].mesh.display(),
                first.coords.len() / 3,
                triangles.len()
            );
        }
    }
    Ok(loaded)
}

/// Each identity's neutral face (its `neutral` scan, else its first) and every other scan's
/// offset from its identity's neutral face.
fn neutrals_and_offsets<'a>(
    loaded: &'a [(Normalised, Vec<[u32; 3]>)],
    neutral_name: &str,
) -> (Vec<&'a Vec<f64>>, Vec<Vec<f64>>) {
    let mut by_identity: BTreeMap<&str, Vec<&Normalised>> = BTreeMap::new();
    for (s, _) in loaded {
        by_identity.entry(&s.identity).or_default().push(s);
    }
    let mut neutrals: Vec<&Vec<f64>> = Vec::new();
    let mut offsets: Vec<Vec<f64>> = Vec::new();
    for (id, scans) in &by_identity {
        let neutral: &Normalised = match scans.iter().find(|s| s.expression == neutral_name) {
            Some(s) => s,
            None => {
                tracing::warn!(
                    "identity {id} has no {:?} scan; its first scan stands in",
                    neutral_name
                );
                scans[0]
            }
        };
        neutrals.push(&neutral.coords);
        for s in scans.iter().filter(|s| !std::ptr::eq(**s, neutral)) {
            offsets.push(
                s.coords
                    .iter()
                    .zip(&neutral.coords)
                    .map(|(a, b)| a - b)
                    .collect(),
            );
        }
    }
    (neutrals, offsets)
}

/// The top `k` unit principal directions of the rows (not re-centred) and
/// the standard deviation along each (`dof` degrees of freedom), through the
/// small Gram matrix rows x rows.
pub fn principal_components(rows: &[Vec<f64>], k: usize, dof: usize) -> (Vec<Vec<f64>>, Vec<f64>) {
    let n = rows.len();
    if n == 0 || k == 0 || dof == 0 {
        return (Vec::new(), Vec::new());
    }
    let gram: Vec<f64> = (0..n * n)
        .into_par_iter()
        .map(|ij| {
            let (i, j) = (ij / n, ij % n);
            rows[i].iter().zip(&rows[j]).map(|(a, b)| a * b).sum()
        })
        .collect();
    let (values, vectors) = symmetric_eigen(gram, n);
    let top = values.first().copied().unwrap_or(0.0);
    let mut comps = Vec::new();
    let mut sigma = Vec::new();
    for (l, u) in values.iter().zip(&vectors).take(k.min(dof)) {
        if *l <= 1e-12 * top || *l <= 0.0 {
            break;
        }
        let s = 1.0 / l.sqrt();
        let dim = rows[0].len();
        let comp: Vec<f64> = (0..dim)
            .into_par_iter()
            .map(|d| rows.iter().zip(u).map(|(r, w)| r[d] * w).sum::<f64>() * s)
            .collect();
        comps.push(comp);
        sigma.push((l / dof as f64).sqrt());
    }
    (comps, sigma)
}

/// Restricts records to some identities or leaves some out (the test
/// identities), with an error naming an identity that matches nothing.
pub fn select_identities(
    records: Vec<ScanRecord>,
    only: &[String],
    exclude: &[String],
) -> Result<Vec<ScanRecord>> {
    for id in only.iter().chain(exclude) {
        if !records.iter().any(|r| &r.identity == id) {
            bail!("no scans of identity {id:?}");
        }
    }
    let kept: Vec<ScanRecord> = records
        .into_iter()
        .filter(|r| {
            (only.is_empty() || only.contains(&r.identity)) && !exclude.contains(&r.identity)
        })
        .collect();
    ensure!(!kept.is_empty(), "no scans left after selecting identities");
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_of_points_on_a_line_and_a_plane() {
        // Rows along (1, 1, 0) with spread 2 and (0, 0, 1) with spread 1.
        let rows: Vec<Vec<f64>> = [(2.0, 1.0), (-2.0, -1.0), (2.0, -1.0), (-2.0, 1.0)]
            .iter()
            .map(|&(a, b)| vec![a / 2f64.sqrt(), a / 2f64.sqrt(), b])
            .collect();
        let (c, s) = principal_components(&rows, 5, 4);
        assert_eq!(c.len(), 2, "rank 2");
        assert!((c[0][0].abs() - 0.5f64.sqrt()).abs() < 1e-12 && c[0][2].abs() < 1e-12);
        assert!((c[1][2].abs() - 1.0).abs() < 1e-12);
        assert!((s[0] - 2.0).abs() < 1e-12 && (s[1] - 1.0).abs() < 1e-12);
        let (c, _) = principal_components(&rows, 1, 4);
        assert_eq!(c.len(), 1);
    }
}
