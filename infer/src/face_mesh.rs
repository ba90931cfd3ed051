//! Meshing one face of a trained model: its codes condition the network once,
//! the sparse marching cubes of [`imface_geometry::meshing`] evaluate the SDF near the
//! surface only (spread over the cores), and the vertex normals are the
//! network's analytic gradient.
use crate::codes::FaceCodes;
use crate::trained::TrainedModel;
use imface_geometry::TriMesh;
use imface_geometry::meshing::{MeshOptions, MeshStats, mesh_sdf};
use imface_model::parallel::{sdf_gradient_many, sdf_many};
use imface_run::error::Result;

/// Points per network evaluation (one chunk per thread at a time).
const CHUNK: usize = 16_384;
/// Points per analytic-gradient evaluation (the Jacobian forward holds more per point).
const GRADIENT_CHUNK: usize = 4_096;

/// The zero level set of `codes`' SDF; `model` on a plain (non-autodiff) device.
pub fn mesh_face(
    model: &TrainedModel,
    codes: &FaceCodes,
    opts: &MeshOptions,
) -> Result<(TriMesh, MeshStats)> {
    let cond = model.condition(&[codes]);
    let dev = &model.device;
    let mut sdf = |p: &[[f32; 3]]| sdf_many(&model.net, &cond, p, CHUNK, dev);
    let mut gradient =
        |p: &[[f32; 3]]| sdf_gradient_many(&model.net, &cond, p, GRADIENT_CHUNK, dev);
    Ok(mesh_sdf(opts, &mut sdf, Some(&mut gradient))?)
}

/// The SDF of `codes` at `points` (the model's normalised frame), and with `gradients` its
/// gradient, by the same chunked evaluations the mesher makes; `model` on a plain device.
pub fn sdf_at(
    model: &TrainedModel,
    codes: &FaceCodes,
    points: &[[f32; 3]],
    gradients: bool,
) -> (Vec<f32>, Option<Vec<[f32; 3]>>) {
    let cond = model.condition(&[codes]);
    let dev = &model.device;
    let d = sdf_many(&model.net, &cond, points, CHUNK, dev);
    let g = gradients.then(|| sdf_gradient_many(&model.net, &cond, points, GRADIENT_CHUNK, dev));
    (d, g)
}

/// Meshes `codes` and writes `<dir>/codes.json` and `<dir>/mesh.obj` (each
/// atomically); returns the mesh.
pub fn write_face(
    model: &TrainedModel,
    codes: &FaceCodes,
    dir: &std::path::Path,
    opts: &MeshOptions,
) -> Result<TriMesh> {
    use imface_run::error::Context;
    let (mesh, _) =
        mesh_face(model, codes, opts).with_context(|| format!("meshing {}", codes.name))?;
    if mesh.triangles.is_empty() {
        imface_run::bail!(
            "{}: the SDF has no zero crossing in the unit sphere",
            codes.name
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    codes.write(&dir.join(crate::codes::CODES_FILE))?;
    imface_data::io::write_mesh(&imface_data::mesh_file::in_dir(dir), &mesh)?;
    Ok(mesh)
}

/// Meshes each codes file of `codes_files` that has no `mesh.obj` beside it yet (a refit
/// removes the old one), writing it there, with the network it belongs to: the one refined
/// beside it (a refined `imface fit`, the default; read from the codes' directory, not the path recorded when
/// it was written, so moved outputs still mesh), else `model`. A progress bar counts them.
/// Returns how many were meshed.
pub fn mesh_missing(
    model: &TrainedModel,
    codes_files: &[std::path::PathBuf],
    opts: &MeshOptions,
) -> Result<usize> {
    use imface_run::error::Context;
    let todo: Vec<&std::path::PathBuf> = codes_files
        .iter()
        .filter(|f| !f.with_file_name(imface_data::mesh_file::MESH).is_file())
        .collect();
    let bar = indicatif::ProgressBar::new(todo.len() as u64);
    for f in &todo {
        let refined = match crate::fit::refine::refined_model_beside(f) {
            Some(dir) => Some(TrainedModel::load(&dir, &model.device)?),
            None => None,
        };
        let net = refined.as_ref().unwrap_or(model);
        let codes = FaceCodes::read(f, net)?;
        let (mesh, _) =
            mesh_face(net, &codes, opts).with_context(|| format!("meshing {}", codes.name))?;
        // A mesher killed while writing left its temporary beside the codes.
        if let Some(dir) = f.parent() {
            imface_data::io::atomic::remove_stale_temporaries(dir)?;
        }
        imface_data::io::write_mesh(&f.with_file_name(imface_data::mesh_file::MESH), &mesh)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(todo.len())
}
