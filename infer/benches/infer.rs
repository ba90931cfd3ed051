//! Timing of meshing and evaluation (plain loops; `cargo bench -p
//! imface-infer`). Meshing uses cheap analytic SDFs so that what is timed is
//! the grid, marching cubes and normals, not a network; the counts of SDF
//! evaluations are what a network would be asked for.
use imface_eval::pairing::Pair;
use imface_eval::protocol::{EvalOptions, evaluate_pair};
use imface_geometry::meshing::{MeshOptions, Strategy, mesh_sdf};
use rayon::prelude::*;
use std::time::Instant;

fn sphere(p: &[[f32; 3]]) -> Vec<f32> {
    p.par_iter()
        .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 0.8)
        .collect()
}

/// A face-sized open surface: a bumpy height field z = h(x, y), as signed
/// vertical offset (roughly a distance where the slope is small).
fn height_field(p: &[[f32; 3]]) -> Vec<f32> {
    p.par_iter()
        .map(|p| {
            let h = 0.35 * (-(p[0] * p[0] + p[1] * p[1]) * 2.0).exp() + 0.03 * (8.0 * p[0]).sin();
            (p[2] - h) / (1.0 + 0.5f32).sqrt()
        })
        .collect()
}

fn best_of<T>(n: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..n {
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64());
        last = Some(r);
    }
    (best, last.unwrap())
}

fn main() {
    println!("threads: {}", rayon::current_num_threads());
    for (name, sdf) in [
        ("sphere r=0.8", sphere as fn(&[[f32; 3]]) -> Vec<f32>),
        ("height field", height_field),
    ] {
        for strategy in [Strategy::Sparse, Strategy::Dense] {
            let opts = MeshOptions {
                resolution: 256,
                strategy,
                ..Default::default()
            };
            let runs = if strategy == Strategy::Dense { 1 } else { 3 };
            let (secs, (mesh, stats)) =
                best_of(runs, || mesh_sdf(&opts, &mut |p| sdf(p), None).unwrap());
            println!(
                "mesh 256^3 {name:14} {strategy:?}: {secs:.2} s, {} SDF evaluations ({:.1}% of the {} corners in the ball, {} calls), {} cells, {} vertices, {} triangles, {} normal points",
                stats.sdf_evaluations,
                100.0 * stats.sdf_evaluations as f64 / stats.corners_in_ball as f64,
                stats.corners_in_ball,
                stats.sdf_calls,
                stats.cells_meshed,
                mesh.vertices.len(),
                mesh.triangles.len(),
                stats.gradient_points,
            );
        }
    }

    // Eval of one pair: the height-field mesh as ground truth and a copy
    // slightly moved (rotation ~1 degree, 1-2 mm) and bumped as the
    // reconstruction; both from disk, 150k points each, ICP, metrics.
    let opts = MeshOptions {
        resolution: 256,
        ..Default::default()
    };
    let (gt, _) = mesh_sdf(&opts, &mut |p| height_field(p), None).unwrap();
    let mut pred = gt.clone();
    let rot = glam::DQuat::from_euler(glam::EulerRot::XYZ, 0.01, -0.015, 0.005);
    pred.map_vertices(|v| {
        rot * v + glam::DVec3::new(0.01, -0.005, 0.02) + glam::DVec3::Z * 0.005 * (10.0 * v.x).sin()
    });
    let dir = tempfile::tempdir().unwrap();
    let pair = Pair {
        id: "bench/pair".into(),
        pred: dir.path().join("pred.obj"),
        gt: dir.path().join("gt.obj"),
    };
    imface_data::io::write_mesh(&pair.pred, &pred).unwrap();
    imface_data::io::write_mesh(&pair.gt, &gt).unwrap();
    let (secs, r) = best_of(3, || evaluate_pair(&pair, &EvalOptions::default()).unwrap());
    println!(
        "eval one pair ({} triangles each, 150k points, both alignments): {secs:.2} s; Chamfer {:.3} mm, F-score {:.2} %, {} ICP iterations; robust {:.3} mm, {} iterations",
        gt.triangles.len(),
        r.metrics.chamfer_mm,
        r.metrics.fscore,
        r.icp_iterations,
        r.robust.metrics.chamfer_mm,
        r.robust.icp_iterations
    );

    // What a fit adds per preprocessed scan to tell its free samples over no data
    // (`fit::support`): the scan's boundary loops and BVH, and 15,000 closest-point queries.
    let free: Vec<glam::DVec3> = (0..15_000)
        .map(|i| {
            let t = i as f64 / 15_000.0;
            glam::DVec3::new((t * 977.0).sin(), (t * 613.0).cos(), (t * 311.0).sin()) * 0.57
        })
        .collect();
    let (secs, support) = best_of(3, || {
        imface_infer::fit::support::ScanSupport::of_mesh(&gt, &free)
    });
    println!(
        "support of a scan ({} triangles, 15,000 free samples): {:.3} s, {:.1} % unsupported",
        gt.triangles.len(),
        secs,
        100.0 * support.unsupported_share()
    );
}
