//! `imface sample`: new faces from Gaussians fitted to the learnt codes, and
//! the principal components of the identity and expression codes at
//! -30, -3, 0, +3, +30 sigma (the supplement's figure), rendered as a grid.
use super::model_arg::ModelArg;
use anyhow::{Result, bail};
use imface_geometry::meshing::MeshOptions;
use imface_geometry::picture::render::{RenderOptions, render_panels, stack_rows};
use imface_infer::face_mesh::write_face;
use imface_infer::sample::CodeSpace;
use imface_model::backend::BackendKind;
use indicatif::ProgressBar;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct SampleArgs {
    #[command(flatten)]
    pub model: ModelArg,
    /// Writes random/<k>/, components/<row>/<col>/ (codes.json, mesh.obj), random.png, components.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Random faces.
    #[arg(long, default_value_t = 6)]
    pub count: usize,
    /// Principal components shown per code (identity, expression).
    #[arg(long, default_value_t = 3)]
    pub components: usize,
    /// Multiples of sigma on each side of the mean.
    #[arg(long, value_delimiter = ',', default_value = "3,30")]
    pub sigmas: Vec<f64>,
    #[arg(long, default_value_t = 96, value_parser = clap::value_parser!(u32).range(imface_geometry::meshing::MESH_RESOLUTIONS))]
    pub resolution: u32,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Pixels per panel.
    #[arg(long, default_value_t = 192)]
    pub size: u32,
}

pub fn run(a: &SampleArgs) -> Result<ExitCode> {
    let model = a.model.load(BackendKind::Flex)?;
    let space = CodeSpace::of(&model)?;
    let opts = MeshOptions {
        resolution: a.resolution,
        normals: false,
        ..MeshOptions::default()
    };
    let render = RenderOptions {
        width: a.size,
        height: a.size,
        ..RenderOptions::default()
    };
    let mut columns: Vec<f64> = a.sigmas.iter().rev().map(|s| -s).collect();
    columns.push(0.0);
    columns.extend(a.sigmas.iter().copied());
    let rows: Vec<(&str, usize)> = [
        ("id", space.identity.components.len()),
        ("exp", space.expression.components.len()),
    ]
    .into_iter()
    .flat_map(|(which, n)| (0..a.components.min(n)).map(move |k| (which, k)))
    .collect();
    if rows.is_empty() && a.count == 0 {
        bail!("nothing to sample");
    }
    let bar = ProgressBar::new((a.count + rows.len() * columns.len()) as u64);
    let mut random = vec![];
    for f in space.random_faces(&model, a.count, a.seed) {
        random.push(write_face(
            &model,
            &f,
            &a.out.join("random").join(&f.name),
            &opts,
        )?);
        bar.inc(1);
    }
    if !random.is_empty() {
        imface_data::io::atomic::write_bytes(
            &a.out.join("random.png"),
            &render_panels(&random, &render, None)?.png_bytes()?,
        )?;
    }
    let mut images = vec![];
    let mut labels = vec![];
    for (which, k) in &rows {
        let mut meshes = vec![];
        for c in &columns {
            let mut coefficients = vec![0.0; k + 1];
            coefficients[*k] = *c;
            let name = format!("{which}{}_{c:+}s", k + 1);
            let (id, exp): (&[f64], &[f64]) = if *which == "id" {
                (&coefficients, &[])
            } else {
                (&[], &coefficients)
            };
            let face = space.face(&model, &name, id, exp);
            let dir = a
                .out
                .join("components")
                .join(format!("{which}{}", k + 1))
                .join(format!("{c:+}s"));
            meshes.push(write_face(&model, &face, &dir, &opts)?);
            bar.inc(1);
        }
        images.push(render_panels(&meshes, &render, None)?);
        labels.push(format!("{which} {}", k + 1));
    }
    bar.finish_and_clear();
    if !images.is_empty() {
        let header: Vec<String> = columns.iter().map(|c| format!("{c:+}s")).collect();
        imface_data::io::atomic::write_bytes(
            &a.out.join("components.png"),
            &stack_rows(&images, &labels, &header, a.size).png_bytes()?,
        )?;
    }
    println!(
        "{} random faces and {} component rows ({} identity, {} expression components learnt) -> {}",
        random.len(),
        rows.len(),
        space.identity.components.len(),
        space.expression.components.len(),
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
