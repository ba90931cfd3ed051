//! The demo's pictures: the ground truth and every method's fit of one scan per expression
//! of the first held-out identity side by side, with their error heatmaps.
use super::DemoOptions;
use anyhow::Result;
use imface_data::io::read_mesh;
use imface_data::mesh_file;
use imface_data::scan_id::ScanId;
use imface_eval::report::EvalReport;
use imface_geometry::picture::heatmap::{HeatmapOptions, error_heatmap};
use imface_geometry::picture::render::{RenderOptions, render_panels};
use std::path::Path;

/// Ground truth, ImFace, the shipped model's fits (`shipped`: label and evaluation; by its
/// codes, refined) and PCA side by side, and their error heatmaps,
/// for one scan per expression of the first held-out identity.
pub(super) fn renders(
    a: &DemoOptions,
    imface: &EvalReport,
    shipped: &[(&str, &EvalReport)],
    pca_fit: &Path,
    gt: &Path,
) -> Result<Vec<(String, String)>> {
    let dir = a.out.join("renders");
    let first = imface
        .scans
        .first()
        .map(|s| ScanId::identity_of(&s.id).to_string());
    let mut pictures = vec![];
    std::fs::create_dir_all(&dir)?;
    let opts = RenderOptions {
        width: 320,
        height: 320,
        ..RenderOptions::default()
    };
    for s in imface
        .scans
        .iter()
        .filter(|s| first.as_deref() == Some(ScanId::identity_of(&s.id)))
    {
        let gt_mesh = read_mesh(&gt.join(&s.id).join(mesh_file::MESH))?;
        let mut labels = vec!["ImFace".to_string()];
        let mut meshes = vec![read_mesh(&s.pred)?];
        for (name, r) in shipped {
            if let Some(x) = r.scans.iter().find(|x| x.id == s.id) {
                labels.push(name.to_string());
                meshes.push(read_mesh(&x.pred)?);
            }
        }
        labels.push("PCA".into());
        meshes.push(read_mesh(&pca_fit.join(&s.id).join(mesh_file::MESH))?);
        let max_mm = 3.0;
        let heat = HeatmapOptions {
            max_mm: Some(max_mm),
            ..HeatmapOptions::default()
        };
        let mut panels = vec![gt_mesh.clone()];
        panels.extend(meshes.iter().cloned());
        for m in &meshes {
            panels.push(error_heatmap(m, &gt_mesh, &heat)?.0);
        }
        let img = render_panels(&panels, &opts, Some(max_mm))?;
        let name = format!("{}.png", s.id.replace('/', "_"));
        imface_data::io::atomic::write_bytes(&dir.join(&name), &img.png_bytes()?)?;
        pictures.push((
            format!(
                "{}: ground truth, {}; their errors (0-{max_mm} mm)",
                s.id,
                labels.join(", ")
            ),
            format!("renders/{name}"),
        ));
    }
    Ok(pictures)
}
