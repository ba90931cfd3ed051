//! Throughput of the model: SDF evaluation, forward with Jacobian, and one full training step
//! (hypernets, forward with Jacobian, the loss terms, backward, Adam) for B scans x N points.
//!
//! cargo bench -p imface-model --bench model [-- FILTER...]
//!
//! FILTER words select rows by substring of their label `config mode kernels work B N`, e.g.
//! `code rev fused train 16384` (all words must match). config: paper | code; mode: rev (the
//! reverse sweep, default) | fwd (forward jets); kernels: fused (the fused sine op, default) |
//! plain (Burn's sin and cos). Rows: sdf (one call, no gradients), mesh (`parallel::sdf_many`,
//! one face, chunks on all cores), jac (forward with input gradients), train (hypernets,
//! forward with input gradients, the loss terms, backward, Adam), fit (one scan, network
//! frozen, backward to the codes only, Adam). Environment: IMFACE_BENCH_REPS (timed
//! repetitions, default 3), IMFACE_BENCH_BACKEND (flex | wgpu | cuda).
//!
//! GFLOP/s counts the reference's work per point, so that rates compare across modes and with
//! the reference: F = 2 x multiply-adds of the linear layers (`PointCost`) for an SDF, 6F for a
//! training or fitting step (forward, input gradient, and the backward of both: the
//! reference's 2.6 MFLOP per point for `code`), 2F for the forward with input gradients.
//! "cores" is process CPU time / wall time; "peak MB" the process's peak resident memory
//! during the row (reset before each row through /proc/self/clear_refs).

use burn::module::Module;
use burn::optim::AdamConfig;
use burn::tensor::{Device, Tensor};
use imface_model::backend::{BackendKind, Precision, device};
use imface_model::complexity::PointCost;
use imface_model::config::{InputGradients, LANDMARKS, ModelConfig};
use imface_model::init::{normal, uniform};
use imface_model::losses::{Batch, LossWeights, loss_terms};
use imface_model::parallel::parts_for;
use imface_model::{embeddings::Embeddings, imface::ImFace};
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
    /// Peak resident memory during the row, MB.
    peak_mb: f64,
}

/// Resets the process's peak resident set size (Linux; no effect elsewhere).
fn reset_peak_memory() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Peak resident set size since the last reset, MB (VmHWM).
fn peak_memory_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Best of `reps` runs after one warm-up, and the mean cores busy over the timed runs.
fn time(reps: usize, device: &Device, mut f: impl FnMut()) -> Timing {
    reset_peak_memory();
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
        peak_mb: peak_memory_mb(),
    }
}

fn batch(b: usize, n: usize, device: &Device) -> Batch {
    Batch {
        points: uniform([b, n, 3], 0.7, device),
        sdf: uniform([b, n], 0.1, device),
        normals: normal([b, n, 3], 0.6, device),
        landmarks: uniform([b, LANDMARKS, 3], 0.5, device),
        neutral_landmarks: Some(uniform([b, LANDMARKS, 3], 0.5, device)),
        // One neutral scan per batch, as in training data (1 of 15 expressions); a lone scan
        // (the fitting row) is expressive.
        neutral: (0..b).map(|i| i == 0 && b > 1).collect(),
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
        .expect("IMFACE_BENCH_BACKEND: flex, wgpu or cuda");
    let plain = device(kind, Precision::F32).expect("backend");
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("backend {kind}, f32, {cpus} CPUs, best of {reps} after a warm-up");
    println!(
        "{:<6} {:<4} {:<6} {:<6} {:>2} {:>6} {:>10} {:>12} {:>9} {:>6} {:>10} {:>8}",
        "config",
        "mode",
        "kernel",
        "work",
        "B",
        "N",
        "ms/step",
        "points/s",
        "GFLOP/s",
        "cores",
        "cpu ms",
        "peak MB"
    );
    let configs = [
        ("paper", ModelConfig::paper()),
        ("code", ModelConfig::code()),
    ];
    let modes = [
        ("rev", InputGradients::Reverse),
        ("fwd", InputGradients::Forward),
    ];
    let kernels = [("fused", true), ("plain", false)];
    for (name, base) in &configs {
        for (mode_name, mode) in modes {
            for (kernel_name, fused) in kernels {
                let config = ModelConfig {
                    input_gradients: mode,
                    fused_kernels: fused,
                    ..base.clone()
                };
                let label = format!("{name} {mode_name} {kernel_name}");
                bench_config(&label, &config, &filters, reps, &plain);
            }
        }
    }
}

fn bench_config(
    label: &str,
    config: &ModelConfig,
    filters: &[String],
    reps: usize,
    plain: &Device,
) {
    let wanted = |work: &str, b: usize, n: usize| {
        let full = format!("{label} {work} {b} {n}");
        filters.is_empty() || filters.iter().all(|f| full.contains(f.as_str()))
    };
    let shapes = [(8usize, 4096usize), (8, 16384), (1, 16384)];
    let works = ["sdf", "mesh", "jac", "train", "fit"];
    let any = shapes
        .iter()
        .any(|&(b, n)| works.iter().any(|w| wanted(w, b, n)));
    if !any {
        return;
    }
    let flops = PointCost::of(config).flops as f64;
    plain.seed(1);
    let model = ImFace::new(config, plain);
    // Only the codes of one batch matter for speed: a small table.
    let codes = Embeddings::with_counts(config, 8, 8, plain);
    let mut trainable = Trainable {
        net: model.clone(),
        codes,
    }
    .train();
    let mut optim = AdamConfig::new().init();
    let weights = LossWeights::default();
    let d = config.embeddings.dim;
    for (b, n) in shapes {
        let points = (b * n) as f64;
        let row = |work: &str, t: Timing, flops_per_point: f64| {
            let per_s = points / (t.ms / 1e3);
            let parts: Vec<&str> = label.split(' ').collect();
            println!(
                "{:<6} {:<4} {:<6} {work:<6} {b:>2} {n:>6} {:>10.1} {:>12.0} {:>9.2} {:>6.2} {:>10.0} {:>8.0}",
                parts[0],
                parts[1],
                parts[2],
                t.ms,
                per_s,
                per_s * flops_per_point / 1e9,
                t.cores,
                t.cpu_ms,
                t.peak_mb
            );
        };
        let data = batch(b, n, plain);
        let (z_exp, z_id) = (normal([b, d], 0.01, plain), normal([b, d], 0.01, plain));
        if wanted("sdf", b, n) {
            let t = time(reps, plain, || {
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
        if wanted("mesh", b, n) {
            // Meshing: one face, B N points in chunks of 16,384 spread over the threads.
            let cond = model.condition(
                z_exp.clone().narrow(0, b - 1, 1),
                z_id.clone().narrow(0, b - 1, 1),
                &[false],
            );
            let pts: Vec<f32> = data.points.clone().try_into_vec_as::<f32>().expect("f32");
            let pts: Vec<[f32; 3]> = pts.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
            let t = time(reps, plain, || {
                let _ = imface_model::parallel::sdf_many(&model, &cond, &pts, 16384, plain);
            });
            row("mesh", t, flops);
        }
        if wanted("jac", b, n) {
            let t = time(reps, plain, || {
                let out = model.forward(
                    data.points.clone(),
                    z_exp.clone(),
                    z_id.clone(),
                    &data.neutral,
                );
                let _: Tensor<3> = out.grad_sdf;
                let _ = out.sdf.into_data();
            });
            row("jac", t, 2.0 * flops);
        }
        if wanted("train", b, n) && b > 1 {
            let t = time(reps, plain, || {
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
            row("train", t, 6.0 * flops);
        }
        if wanted("fit", b, n) && b == 1 {
            fit_row(&model, &data, d, reps, plain, &weights, |t| {
                row("fit", t, 6.0 * flops)
            });
        }
    }
}

/// The codes of the fitting row: the only trained parameters.
#[derive(Module, Debug)]
struct FitCodes {
    z_exp: burn::module::Param<Tensor<2>>,
    z_id: burn::module::Param<Tensor<2>>,
}

/// One fitting step of one scan: the network frozen (no parameter gradients, only through it),
/// the scan's points split over the cores, backward to the codes, Adam.
fn fit_row(
    model: &ImFace,
    data: &Batch,
    d: usize,
    reps: usize,
    plain: &Device,
    weights: &LossWeights,
    report: impl Fn(Timing),
) {
    let net = model.clone().no_grad();
    let ad = plain.clone().autodiff();
    let mut codes = FitCodes {
        z_exp: burn::module::Param::from_tensor(normal([1, d], 0.01, &ad)),
        z_id: burn::module::Param::from_tensor(normal([1, d], 0.01, &ad)),
    }
    .train();
    let mut optim = AdamConfig::new().init();
    let n = data.points.dims()[1];
    let cores = imface_model::parallel::threads();
    let parts: Vec<(usize, usize)> = (0..cores)
        .map(|i| (i * n / cores, (i + 1) * n / cores - i * n / cores))
        .collect();
    let t = time(reps, plain, || {
        let (grads, _) =
            imface_model::parallel::gradients(&codes, parts.clone(), |m, (start, len)| {
                let part = Batch {
                    points: data.points.clone().narrow(1, start, len),
                    sdf: data.sdf.clone().narrow(1, start, len),
                    normals: data.normals.clone().narrow(1, start, len),
                    landmarks: data.landmarks.clone(),
                    neutral_landmarks: data.neutral_landmarks.clone(),
                    neutral: vec![false],
                };
                let local = net.clone().train();
                loss_terms(&local, m.z_exp.val(), m.z_id.val(), &part)
                    .total(weights)
                    .mul_scalar(len as f64 / n as f64)
            });
        codes = optim.step(1e-3, codes.clone(), grads);
    });
    report(t);
}
