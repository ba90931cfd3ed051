//! Throughput of the model: SDF evaluation, forward with Jacobian, and one full training step
//! (hypernets, forward with Jacobian, the seven losses, backward, Adam) for B scans x N points.
//!
//! cargo bench -p imface-model --bench model [-- FILTER...]
//!
//! FILTER words select rows by substring (e.g. `paper`, `train`, `16384`). Rows: sdf (one
//! call), mesh (`parallel::sdf_many`, one face, chunks on all cores), jac, train. Environment:
//! IMFACE_BENCH_REPS (timed repetitions, default 3), IMFACE_BENCH_BACKEND (flex | ndarray | wgpu).
//!
//! GFLOP/s counts 2 x multiply-adds of the linear layers per point (`PointCost`, F): F for the SDF,
//! 4F with the Jacobian (value + 3 derivative rows through every layer) and 12F for a training step
//! (backward ~ 2x forward). "cores" is process CPU time / wall time.

use burn::module::Module;
use burn::optim::AdamConfig;
use burn::tensor::{Device, Tensor};
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::complexity::PointCost;
use imface_model::config::{LANDMARKS, ModelConfig};
use imface_model::init::{normal, uniform};
use imface_model::losses::{Batch, LossWeights, loss_terms};
use imface_model::parallel::parts_for;
use imface_model::{Embeddings, ImFace};
use std::time::Instant;

#[derive(Module, Debug)]
struct Trainable {
    net: ImFace,
    codes: Embeddings,
}

/// Process CPU time (user + system) in seconds, from /proc/self/stat.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|f| f.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    // Fields after the command name: utime is the 12th, stime the 13th (0-based 11, 12).
    (ticks(11) + ticks(12)) / 100.0
}

struct Timing {
    ms: f64,
    cores: f64,
    /// Process CPU time per step.
    cpu_ms: f64,
}

/// Best of `reps` runs after one warm-up, and the mean cores busy over the timed runs.
fn time(reps: usize, device: &Device, mut f: impl FnMut()) -> Timing {
    f();
    device.sync().ok();
    let mut best = f64::INFINITY;
    let (cpu0, wall0) = (cpu_seconds(), Instant::now());
    for _ in 0..reps {
        let t = Instant::now();
        f();
        device.sync().ok();
        best = best.min(t.elapsed().as_secs_f64());
    }
    let cpu = cpu_seconds() - cpu0;
    let cores = cpu / wall0.elapsed().as_secs_f64();
    Timing {
        ms: best * 1e3,
        cores,
        cpu_ms: cpu * 1e3 / reps as f64,
    }
}

fn batch(b: usize, n: usize, device: &Device) -> Batch {
    Batch {
        points: uniform([b, n, 3], 0.7, device),
        sdf: uniform([b, n], 0.1, device),
        normals: normal([b, n, 3], 0.6, device),
        landmarks: uniform([b, LANDMARKS, 3], 0.5, device),
        neutral_landmarks: uniform([b, LANDMARKS, 3], 0.5, device),
        // One neutral scan per batch, as in training data (1 of 15 expressions).
        neutral: (0..b).map(|i| i == 0).collect(),
    }
}

fn main() {
    let filters: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let reps = std::env::var("IMFACE_BENCH_REPS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(3);
    let kind: BackendKind = std::env::var("IMFACE_BENCH_BACKEND")
        .unwrap_or_else(|_| "flex".into())
        .parse()
        .expect("IMFACE_BENCH_BACKEND: flex, ndarray or wgpu");
    let plain = device(kind, Precision::F32).expect("backend");
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("backend {kind}, f32, {cpus} CPUs, best of {reps} after a warm-up");
    println!(
        "{:<6} {:<6} {:>2} {:>6} {:>10} {:>12} {:>9} {:>6} {:>10}",
        "config", "work", "B", "N", "ms/step", "points/s", "GFLOP/s", "cores", "cpu ms"
    );
    let configs = [
        ("paper", ModelConfig::paper()),
        ("code", ModelConfig::code()),
    ];
    for (name, config) in configs {
        let flops = PointCost::of(&config).flops as f64;
        plain.seed(1);
        let model = ImFace::new(&config, &plain);
        // Only the codes of one batch matter for speed: a small table.
        let codes = Embeddings::with_counts(&config, 8, 8, &plain);
        let mut trainable = Trainable {
            net: model.clone(),
            codes,
        }
        .train();
        let mut optim = AdamConfig::new().init();
        let weights = LossWeights::default();
        for (b, n) in [(8usize, 4096usize), (8, 16384)] {
            let points = (b * n) as f64;
            let d = config.embeddings.dim;
            let row = |work: &str, t: Timing, flops_per_point: f64| {
                let per_s = points / (t.ms / 1e3);
                println!(
                    "{name:<6} {work:<6} {b:>2} {n:>6} {:>10.1} {:>12.0} {:>9.2} {:>6.2} {:>10.0}",
                    t.ms,
                    per_s,
                    per_s * flops_per_point / 1e9,
                    t.cores,
                    t.cpu_ms
                );
            };
            let wanted = |work: &str| {
                let label = format!("{name} {work} {b} {n}");
                filters.is_empty() || filters.iter().all(|f| label.contains(f.as_str()))
            };
            let data = batch(b, n, &plain);
            let (z_exp, z_id) = (normal([b, d], 0.01, &plain), normal([b, d], 0.01, &plain));
            if wanted("sdf") {
                let t = time(reps, &plain, || {
                    let s = model.sdf(
                        data.points.clone(),
                        z_exp.clone(),
                        z_id.clone(),
                        &data.neutral,
                    );
                    let _ = s.into_data();
                });
                row("sdf", t, flops);
            }
            if wanted("mesh") {
                // Meshing: one face, B N points in chunks of 16,384 spread over the threads.
                let cond = model.condition(
                    z_exp.clone().narrow(0, 1, 1),
                    z_id.clone().narrow(0, 1, 1),
                    &[false],
                );
                let pts: Vec<f32> = data.points.clone().try_into_vec_as::<f32>().expect("f32");
                let pts: Vec<[f32; 3]> = pts.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
                let t = time(reps, &plain, || {
                    let _ = imface_model::parallel::sdf_many(&model, &cond, &pts, 16384, &plain);
                });
                row("mesh", t, flops);
            }
            if wanted("jac") {
                let t = time(reps, &plain, || {
                    let out = model.forward(
                        data.points.clone(),
                        z_exp.clone(),
                        z_id.clone(),
                        &data.neutral,
                    );
                    let _: Tensor<3> = out.grad_sdf;
                    let _ = out.sdf.into_data();
                });
                row("jac", t, 4.0 * flops);
            }
            if wanted("train") {
                let t = time(reps, &plain, || {
                    // Parts of <= 16,384 points, one per core at a time, forward and backward on
                    // its own thread; each part's mean loss weighted by its share of the scans.
                    let parts = data.split(parts_for(b, n, 16384));
                    let (grads, _) =
                        imface_model::parallel::gradients(&trainable, parts, |m, (start, part)| {
                            let ids: Vec<usize> = (start..start + part.neutral.len()).collect();
                            let (z_exp, z_id) = m.codes.lookup(&ids, &ids);
                            let share = part.neutral.len() as f64 / b as f64;
                            loss_terms(&m.net, z_exp, z_id, &part)
                                .total(&weights)
                                .mul_scalar(share)
                        });
                    trainable = optim.step(1e-4, trainable.clone(), grads);
                });
                row("train", t, 12.0 * flops);
            }
        }
    }
}
