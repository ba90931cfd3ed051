//! `imface edit`: give face A the expression of face B (A's z_id with B's
//! z_exp), or interpolate from A to B; codes, meshes and a strip of renders.
use super::model_arg::ModelArg;
use anyhow::{Result, bail};
use imface_geometry::MeshOptions;
use imface_geometry::picture::render::{RenderOptions, render_panels};
use imface_infer::codes::{FaceCodes, resolve};
use imface_infer::edit::{interpolate, transfer_expression};
use imface_infer::face_mesh::write_face;
use imface_infer::trained::TrainedModel;
use imface_model::backend::BackendKind;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct EditArgs {
    #[command(flatten)]
    pub model: ModelArg,
    /// Face A: a codes file or a training scan name.
    #[arg(long)]
    pub codes: PathBuf,
    /// Give A the expression of this face.
    #[arg(long, conflicts_with = "interpolate_to")]
    pub expression_of: Option<PathBuf>,
    /// Interpolate A's codes towards this face's.
    #[arg(long)]
    pub interpolate_to: Option<PathBuf>,
    /// Interpolation frames, A and B included.
    #[arg(long, default_value_t = 5)]
    pub frames: usize,
    /// Writes <name>/codes.json, <name>/mesh.obj and edit.png.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 128, value_parser = clap::value_parser!(u32).range(imface_geometry::meshing::MESH_RESOLUTIONS))]
    pub resolution: u32,
}

fn one(spec: &Path, model: &TrainedModel) -> Result<FaceCodes> {
    let mut v = resolve(spec, model)?;
    if v.len() != 1 {
        bail!(
            "{}: holds {} faces; name one codes file",
            spec.display(),
            v.len()
        );
    }
    Ok(v.remove(0).1)
}

pub fn run(a: &EditArgs) -> Result<ExitCode> {
    let model = a.model.load(BackendKind::Flex)?;
    let face_a = one(&a.codes, &model)?;
    let faces: Vec<FaceCodes> = match (&a.expression_of, &a.interpolate_to) {
        (Some(b), None) => {
            let face_b = one(b, &model)?;
            vec![
                face_a.clone(),
                face_b.clone(),
                transfer_expression(&face_a, &face_b)?,
            ]
        }
        (None, Some(b)) => {
            let face_b = one(b, &model)?;
            if a.frames < 2 {
                bail!("--frames must be at least 2");
            }
            (0..a.frames)
                .map(|k| interpolate(&face_a, &face_b, k as f32 / (a.frames - 1) as f32))
                .collect::<Result<_, _>>()?
        }
        _ => bail!("give --expression-of B or --interpolate-to B"),
    };
    let opts = MeshOptions {
        resolution: a.resolution,
        ..MeshOptions::default()
    };
    let mut meshes = vec![];
    for f in &faces {
        let dir = a.out.join(f.name.replace('/', "_"));
        meshes.push(write_face(&model, f, &dir, &opts)?);
        println!("{} -> {}", f.name, dir.display());
    }
    let img = render_panels(&meshes, &RenderOptions::default(), None)?;
    imface_data::io::atomic::write_bytes(&a.out.join("edit.png"), &img.png_bytes()?)?;
    println!("renders -> {}", a.out.join("edit.png").display());
    Ok(ExitCode::SUCCESS)
}
