//! `imface mesh`: marching cubes of a trained model's SDF for the codes of
//! one of its training scans, evaluated only near the surface (coarse to
//! fine), with the network spread over the cores.
use anyhow::{Context, Result};
use imface_data::io::write_mesh;
use imface_infer::{MeshOptions, mesh_sdf};
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::parallel::sdf_many;
use imface_train::dataset::{CodeNames, NEUTRAL};
use imface_train::trainer::{CODES, load_trained};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct MeshArgs {
    /// A training run directory (`imface train --out`).
    #[arg(long)]
    pub model: PathBuf,
    /// The training scan whose codes to mesh, `<identity>/<expression>` as in codes.json.
    #[arg(long)]
    pub scan: String,
    /// Output mesh (.obj or .ply).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 256)]
    pub resolution: u32,
}

pub fn run(a: &MeshArgs) -> Result<ExitCode> {
    let dev = device(BackendKind::Flex, Precision::F32)?;
    let (_, model) = load_trained(&a.model, &dev)?;
    let codes_path = a.model.join(CODES);
    let names: CodeNames = serde_json::from_str(
        &std::fs::read_to_string(&codes_path)
            .with_context(|| format!("cannot read {}", codes_path.display()))?,
    )
    .with_context(|| format!("{}: not a code table", codes_path.display()))?;
    let scan = names
        .scans
        .iter()
        .position(|s| *s == a.scan)
        .with_context(|| {
            format!(
                "{}: no training scan '{}' (e.g. {})",
                codes_path.display(),
                a.scan,
                names.scans[0]
            )
        })?;
    let (identity, expression) = a
        .scan
        .split_once('/')
        .context("scan names are <identity>/<expression>")?;
    let id = names
        .identities
        .iter()
        .position(|i| i == identity)
        .context("identity not in codes.json")?;
    let category = names
        .expressions
        .iter()
        .position(|e| e == expression)
        .context("expression not in codes.json")?;
    let row = model.codes.expression_index(scan, category);
    let (z_exp, z_id) = model.codes.lookup(&[row], &[id]);
    let cond = model.net.condition(z_exp, z_id, &[expression == NEUTRAL]);
    let opts = MeshOptions {
        resolution: a.resolution,
        ..MeshOptions::default()
    };
    let mut sdf = |points: &[[f32; 3]]| sdf_many(&model.net, &cond, points, 16_384, &dev);
    let (mesh, stats) = mesh_sdf(&opts, &mut sdf, None)?;
    write_mesh(&a.out, &mesh)?;
    println!(
        "{} vertices, {} triangles from {} SDF evaluations -> {}",
        mesh.vertices.len(),
        mesh.triangles.len(),
        stats.sdf_evaluations,
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
