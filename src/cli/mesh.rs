//! `imface mesh`: marching cubes of a trained model's SDF for given codes
//! (a codes file, a directory of them, or a training scan's name), evaluated
//! only near the surface (coarse to fine), vertex normals from the analytic
//! gradient.
use super::model_arg::{ModelArg, Networks};
use anyhow::{Context, Result, bail};
use imface_data::io::write_mesh;
use imface_data::mesh_file;
use imface_geometry::meshing::MeshOptions;
use imface_infer::face_mesh::mesh_face;
use imface_model::backend::BackendKind;
use indicatif::ProgressBar;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct MeshArgs {
    #[command(flatten)]
    pub model: ModelArg,
    /// A codes file, a directory of `<name>/codes.json` (an `imface fit` output),
    /// or a training scan `<identity>/<expression>` as in the run's codes.json.
    #[arg(long, alias = "scan")]
    pub codes: PathBuf,
    /// Output mesh (.obj or .ply); for a directory of codes, the directory
    /// that receives `<name>/mesh.obj`.
    #[arg(long)]
    pub out: PathBuf,
    /// Cells per axis over [-1, 1].
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(imface_geometry::meshing::MESH_RESOLUTIONS))]
    pub resolution: u32,
    #[arg(long, default_value = "flex")]
    pub backend: String,
}

pub fn run(a: &MeshArgs) -> Result<ExitCode> {
    let kind: BackendKind = a.backend.parse()?;
    let faces = Networks::new(&a.model, kind).faces(&a.codes)?;
    let opts = MeshOptions {
        resolution: a.resolution,
        ..MeshOptions::default()
    };
    let batch = a.codes.is_dir();
    if batch && a.out.extension().is_some() {
        bail!(
            "--codes {} is a directory: --out must be a directory too, not {}",
            a.codes.display(),
            a.out.display()
        );
    }
    let bar = if batch {
        ProgressBar::new(faces.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    for (_, codes, model) in &faces {
        let out = if batch {
            a.out.join(&codes.name).join(mesh_file::MESH)
        } else {
            a.out.clone()
        };
        let (mesh, stats) =
            mesh_face(model, codes, &opts).with_context(|| format!("meshing {}", codes.name))?;
        if mesh.triangles.is_empty() {
            bail!(
                "{}: the SDF has no zero crossing in the unit sphere",
                codes.name
            );
        }
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        write_mesh(&out, &mesh)?;
        bar.inc(1);
        bar.suspend(|| report(&codes.name, &mesh, stats.sdf_evaluations, &out));
    }
    bar.finish_and_clear();
    Ok(ExitCode::SUCCESS)
}

fn report(name: &str, mesh: &imface_geometry::TriMesh, evaluations: usize, out: &Path) {
    println!(
        "{name}: {} vertices, {} triangles from {evaluations} SDF evaluations -> {}",
        mesh.vertices.len(),
        mesh.triangles.len(),
        out.display()
    );
}
