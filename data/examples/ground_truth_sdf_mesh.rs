//! The protocol's floor: the preprocessed scans' own SDF, meshed as a network's would be.
//!
//! `cargo run --profile dev -p imface-data --example ground_truth_sdf_mesh -- GT OUT RES`
//! reads the `mesh.obj` of every scan `GT/summary.json` lists as done (the output of
//! `imface preprocess`), evaluates the exact signed distance the training samples are drawn
//! from ([`signed_distance`]: the distance to the mesh, signed by the offset's z) on marching
//! cubes' grid of `RES` cells per axis, and writes the zero set to
//! `OUT/<identity>/<expression>/mesh.obj`, the layout `imface eval --pred` reads. What that
//! measures against the scans is what a network that had learnt its samples perfectly would
//! measure: the point-sampling floor of the Chamfer distance, and, on scans that end inside
//! the crop sphere, the surface the samples' sign rule puts past the outline
//! (QUALITY.md, "The floor and the outline").
use anyhow::{Context, Result, bail};
use glam::DVec3;
use imface_data::job::Status;
use imface_data::mesh_file::MESH;
use imface_data::preprocess::layout::read_summary;
use imface_data::preprocess::sampling::signed_distance;
use imface_geometry::partitioning::bvh::Bvh;
use imface_geometry::{meshing::MeshOptions, meshing::mesh_sdf};
use rayon::prelude::*;
use std::path::Path;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [gt, out, resolution] = args.as_slice() else {
        bail!("usage: ground_truth_sdf_mesh GT OUT RESOLUTION");
    };
    let (gt, out) = (Path::new(gt), Path::new(out));
    let opts = MeshOptions {
        resolution: resolution
            .parse()
            .with_context(|| format!("RESOLUTION '{resolution}' is not a whole number"))?,
        ..Default::default()
    };
    let summary = read_summary(gt)?;
    for done in summary.scans.iter().filter(|s| s.status == Status::Ok) {
        let mesh_file = done.dir(gt).join(MESH);
        let scan = imface_data::io::read_mesh(&mesh_file)?;
        if scan.triangles.is_empty() {
            bail!("{}: the scan has no triangles", mesh_file.display());
        }
        let bvh = Bvh::new(&scan);
        let mut sdf = |points: &[[f32; 3]]| -> Vec<f32> {
            points
                .par_iter()
                .map(|p| {
                    let p = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                    signed_distance(&bvh, &scan, p).0 as f32
                })
                .collect()
        };
        let (mesh, _) =
            mesh_sdf(&opts, &mut sdf, None).with_context(|| format!("{}", mesh_file.display()))?;
        let dest = done.dir(out);
        imface_data::io::write_mesh(&dest.join(MESH), &mesh)?;
        println!("{}: {} vertices", dest.display(), mesh.vertices.len());
    }
    Ok(())
}
