//! `imface correspond`: dense correspondence of two faces through the
//! template space; a pattern painted on A, transferred to B, in PLY files and
//! a side-by-side render.
use super::model_arg::{ModelArg, Networks};
use anyhow::Result;
use imface_data::io::atomic;
use imface_data::io::npy::{Array2, write_npy};
use imface_data::io::write_mesh;
use imface_geometry::meshing::MeshOptions;
use imface_geometry::picture::render::{RenderOptions, render_panels};
use imface_infer::correspond::correspond;
use imface_infer::edit::Face;
use imface_model::backend::BackendKind;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct CorrespondArgs {
    #[command(flatten)]
    pub model: ModelArg,
    /// Two faces: codes files or training scan names (`<identity>/<expression>`).
    #[arg(long, num_args = 2, required = true)]
    pub codes: Vec<PathBuf>,
    /// Writes a.ply, b.ply, correspondence.npy, correspondence.png, summary.json.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 128, value_parser = clap::value_parser!(u32).range(imface_geometry::meshing::MESH_RESOLUTIONS))]
    pub resolution: u32,
    /// Side of the painted squares, mm.
    #[arg(long, default_value_t = 10.0)]
    pub square_mm: f64,
}

pub fn run(a: &CorrespondArgs) -> Result<ExitCode> {
    let mut networks = Networks::new(&a.model, BackendKind::Flex);
    let (_, codes_a, model_a) = networks.one(&a.codes[0])?;
    let (_, codes_b, model_b) = networks.one(&a.codes[1])?;
    let opts = MeshOptions {
        resolution: a.resolution,
        ..MeshOptions::default()
    };
    let face = |codes, model| Face { codes, model };
    let c = correspond(
        face(&codes_a, &model_a),
        face(&codes_b, &model_b),
        &opts,
        a.square_mm / 100.0,
    )?;
    std::fs::create_dir_all(&a.out)?;
    write_mesh(&a.out.join("a.ply"), &c.a)?;
    write_mesh(&a.out.join("b.ply"), &c.b)?;
    let rows: Vec<f32> = c
        .b_to_a
        .iter()
        .zip(&c.template_distance)
        .flat_map(|(i, d)| [*i as f32, (*d * 100.0) as f32])
        .collect();
    write_npy(
        &a.out.join("correspondence.npy"),
        &Array2::new(c.b_to_a.len(), 2, rows),
    )?;
    let img = render_panels(&[c.a.clone(), c.b.clone()], &RenderOptions::default(), None)?;
    imface_data::io::atomic::write_bytes(&a.out.join("correspondence.png"), &img.png_bytes()?)?;
    let mut d: Vec<f64> = c.template_distance.iter().map(|x| x * 100.0).collect();
    d.sort_by(f64::total_cmp);
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    let p95 = d[((d.len() - 1) as f64 * 0.95) as usize];
    atomic::write_json(
        &a.out.join("summary.json"),
        &serde_json::json!({
            "a": codes_a.name, "b": codes_b.name,
            "a_vertices": c.a.vertices.len(), "b_vertices": c.b.vertices.len(),
            "template_distance_mm": {"mean": mean, "p95": p95},
        }),
    )?;
    println!(
        "{} -> {}: {} vertices of B matched in the template space (mean distance {mean:.2} mm, 95% under {p95:.2} mm) -> {}",
        codes_a.name,
        codes_b.name,
        c.b.vertices.len(),
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
