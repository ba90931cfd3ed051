//! `imface render`: shaded pictures of meshes side by side, or with
//! `--error-to GT` their per-vertex error heatmaps with a colour bar in mm
//! (`--within-scan`: grey where the ground truth has no data).
use anyhow::{Context, Result};
use imface_data::io::read_mesh;
use imface_geometry::picture::heatmap::{HeatmapOptions, NO_DATA, error_heatmap};
use imface_geometry::picture::render::{RenderOptions, render_panels};
use imface_geometry::registration::icp::IcpOptions;
use imface_infer::fit::observed::{SUPPORT_FILE, read_observed};
use std::path::PathBuf;
use std::process::ExitCode;

/// The colour of a fitted face's observed part with `--observed` (the completed part is
/// [`NO_DATA`] grey).
const SKIN: [u8; 3] = [224, 186, 160];

#[derive(clap::Args)]
pub struct RenderArgs {
    /// Meshes (OBJ or PLY), one panel each.
    #[arg(required = true)]
    pub meshes: Vec<PathBuf>,
    /// The PNG to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Colour each mesh by its distance to this ground-truth mesh (after
    /// rigid ICP, as `imface eval` measures).
    #[arg(long)]
    pub error_to: Option<PathBuf>,
    /// Top of the colour scale in mm (default: the 99th percentile of the
    /// errors of all meshes).
    #[arg(long, allow_hyphen_values = true)]
    pub max_mm: Option<f64>,
    /// Millimetres per mesh unit (100 for preprocessed data).
    #[arg(long, default_value_t = 100.0, allow_hyphen_values = true)]
    pub mm_per_unit: f64,
    /// Heatmaps without aligning the meshes first.
    #[arg(long)]
    pub no_icp: bool,
    /// With --error-to: paint grey where the ground truth has no data (a vertex whose closest
    /// point on it lies on its outline or on the rim of an opening: past the scan's edge or
    /// over its eyes and mouth, what `imface eval`'s within-the-scan figure leaves out), the
    /// colour scale and the mean from the rest.
    #[arg(long, requires = "error_to")]
    pub within_scan: bool,
    /// Grey out the part of each fitted face that its scan did not see (the model's
    /// completion), read from the `support.npy` that `imface fit --mesh` writes beside its
    /// `mesh.obj`; the observed part is skin-coloured (or keeps its --error-to colours).
    #[arg(long)]
    pub observed: bool,
    /// Pixels per panel (16 to 8192).
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u32).range(16..=8192))]
    pub size: u32,
}

pub fn run(a: &RenderArgs) -> Result<ExitCode> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !positive(a.mm_per_unit) {
        anyhow::bail!(
            "--mm-per-unit must be a positive length, not {}",
            a.mm_per_unit
        );
    }
    if let Some(m) = a.max_mm.filter(|&m| !positive(m)) {
        anyhow::bail!("--max-mm must be a positive length, not {m}");
    }
    let mut meshes = Vec::new();
    for p in &a.meshes {
        meshes.push(read_mesh(p)?);
    }
    let opts = RenderOptions {
        width: a.size,
        height: a.size,
        ..Default::default()
    };
    let bar = match &a.error_to {
        None => None,
        Some(gt_path) => {
            let gt = read_mesh(gt_path)?;
            // Checked here so the message names the ground truth, not the mesh compared to it.
            if gt.triangles.is_empty() {
                anyhow::bail!(
                    "{}: the ground truth of --error-to has no triangles (a point cloud?); \
                     it needs a mesh",
                    gt_path.display()
                );
            }
            let mut h = HeatmapOptions {
                mm_per_unit: a.mm_per_unit,
                max_mm: a.max_mm,
                icp: (!a.no_icp).then(IcpOptions::default),
                grey_where_no_data: a.within_scan,
                ..Default::default()
            };
            // One scale for all panels: the largest of their own tops.
            if h.max_mm.is_none() {
                let mut top = 0.0f64;
                for (m, p) in meshes.iter().zip(&a.meshes) {
                    let (_, _, max) =
                        error_heatmap(m, &gt, &h).with_context(|| p.display().to_string())?;
                    top = top.max(max);
                }
                h.max_mm = Some(top);
            }
            for (m, p) in meshes.iter_mut().zip(&a.meshes) {
                let (coloured, errors, _) =
                    error_heatmap(m, &gt, &h).with_context(|| p.display().to_string())?;
                let measured: Vec<f64> = errors.into_iter().filter(|e| e.is_finite()).collect();
                let mean = measured.iter().sum::<f64>() / measured.len().max(1) as f64;
                tracing::info!(
                    "{}: mean vertex error {mean:.3} mm over {} vertices",
                    p.display(),
                    measured.len()
                );
                *m = coloured;
            }
            h.max_mm
        }
    };
    if a.observed {
        for (m, p) in meshes.iter_mut().zip(&a.meshes) {
            let observed = read_observed(p, m.vertices.len())?.with_context(|| {
                format!(
                    "{}: no {SUPPORT_FILE} beside it (imface fit --mesh writes one) for --observed",
                    p.display()
                )
            })?;
            let base = m.colors.take();
            m.colors = Some(
                observed
                    .iter()
                    .enumerate()
                    .map(|(i, o)| match (o, &base) {
                        (false, _) => NO_DATA,
                        (true, Some(c)) => c[i],
                        (true, None) => SKIN,
                    })
                    .collect(),
            );
        }
    }
    let img = render_panels(&meshes, &opts, bar)?;
    imface_data::io::atomic::write_bytes(&a.out, &img.png_bytes()?)?;
    println!("wrote {} ({}x{})", a.out.display(), img.width, img.height);
    Ok(ExitCode::SUCCESS)
}
