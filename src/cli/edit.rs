//! `imface edit`: give face A the expression of face B (A's z_id with B's
//! z_exp), or interpolate from A to B; codes, meshes and a strip of renders. Refined faces
//! (`imface fit`'s default) bring their own networks (`imface_infer::edit`).
use super::model_arg::{ModelArg, Networks};
use anyhow::{Result, bail};
use imface_geometry::meshing::MeshOptions;
use imface_geometry::picture::render::{RenderOptions, render_panels};
use imface_infer::edit::{Edited, Face, interpolate, transfer_expression, write_edited};
use imface_model::backend::BackendKind;
use std::path::PathBuf;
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

pub fn run(a: &EditArgs) -> Result<ExitCode> {
    let mut networks = Networks::new(&a.model, BackendKind::Flex);
    let (_, codes_a, model_a) = networks.one(&a.codes)?;
    let b = match (&a.expression_of, &a.interpolate_to) {
        (Some(b), None) | (None, Some(b)) => networks.one(b)?,
        _ => bail!("give --expression-of B or --interpolate-to B"),
    };
    let (_, codes_b, model_b) = &b;
    let face_a = Face {
        codes: &codes_a,
        model: &model_a,
    };
    let face_b = Face {
        codes: codes_b,
        model: model_b,
    };
    let faces: Vec<Edited> = if a.expression_of.is_some() {
        vec![
            Edited::input(face_a),
            Edited::input(face_b),
            transfer_expression(face_a, face_b)?,
        ]
    } else {
        if a.frames < 2 {
            bail!("--frames must be at least 2");
        }
        (0..a.frames)
            .map(|k| interpolate(face_a, face_b, k as f32 / (a.frames - 1) as f32))
            .collect::<Result<_, _>>()?
    };
    let opts = MeshOptions {
        resolution: a.resolution,
        ..MeshOptions::default()
    };
    let mut meshes = vec![];
    for f in faces {
        let name = f.codes.name.clone();
        let dir = a.out.join(name.replace('/', "_"));
        meshes.push(write_edited(f, &dir, &opts)?);
        println!("{name} -> {}", dir.display());
    }
    let img = render_panels(&meshes, &RenderOptions::default(), None)?;
    imface_data::io::atomic::write_bytes(&a.out.join("edit.png"), &img.png_bytes()?)?;
    println!("renders -> {}", a.out.join("edit.png").display());
    Ok(ExitCode::SUCCESS)
}
