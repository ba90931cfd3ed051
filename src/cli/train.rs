//! `imface train`: train an ImFace model from a run config.
use anyhow::{Result, bail};
use imface_train::config::Override;
use imface_train::distributed::NodeSpec;
use imface_train::{TrainConfig, TrainOptions, train};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct TrainArgs {
    /// The run config (configs/*.toml). Not needed with --resume.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Preprocessed data directory (overrides data.dir).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Run directory (overrides output.dir).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Epochs (overrides optim.epochs; with --resume, extends the run).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// flex, wgpu or cuda (overrides backend.kind).
    #[arg(long)]
    pub backend: Option<String>,
    /// Data parallelism over devices, e.g. `wgpu:0,wgpu:1` (overrides backend.devices): each
    /// batch is split over them and the gradients summed on the first.
    #[arg(long, value_delimiter = ',')]
    pub devices: Vec<String>,
    /// Continue the run in this directory from its last checkpoint, with the run's own
    /// config (RUN/config.toml; change settings with --set, extend it with --epochs).
    #[arg(long, conflicts_with_all = ["config", "out"])]
    pub resume: Option<PathBuf>,
    /// Warm start: begin with the network of this finished run or shipped model (e.g.
    /// `ict-v5`) and its codes of the identities and scans this run shares by name, instead of
    /// the seed's draw (overrides optim.init_from). The network must be the same.
    #[arg(long, conflicts_with = "resume")]
    pub init_from: Option<String>,
    /// Any key: --set section.key=value (repeatable).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Train with this many processes (on one machine or several), each computing its share
    /// of every batch; start one per --node-rank with the same other arguments.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub nodes: u32,
    /// This process's rank, 0 to --nodes - 1; rank 0 coordinates and writes the run.
    #[arg(long, default_value_t = 0)]
    pub node_rank: u32,
    /// Rank 0's HOST:PORT (rank 0 listens there; the others connect to it).
    #[arg(long)]
    pub coordinator: Option<String>,
    /// Seconds to wait for the other processes (joining, and each step) before failing.
    #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u64).range(1..))]
    pub node_timeout: u64,
}

pub fn run(a: &TrainArgs) -> Result<ExitCode> {
    let mut overrides: Vec<Override> = a.set.iter().map(|s| s.as_str().into()).collect();
    let path = match (&a.resume, &a.config) {
        (Some(run), _) => {
            overrides.push(Override::flag(
                format!("--resume {}", run.display()),
                format!("output.dir={:?}", run.display().to_string()),
            ));
            run.join(imface_train::trainer::CONFIG)
        }
        (None, Some(c)) => c.clone(),
        (None, None) => bail!("give --config FILE (or --resume RUN_DIR)"),
    };
    if let Some(d) = &a.data {
        overrides.push(Override::flag(
            format!("--data {}", d.display()),
            format!("data.dir={:?}", d.display().to_string()),
        ));
    }
    if let (Some(o), None) = (&a.out, &a.resume) {
        overrides.push(Override::flag(
            format!("--out {}", o.display()),
            format!("output.dir={:?}", o.display().to_string()),
        ));
    }
    if let Some(e) = a.epochs {
        overrides.push(Override::flag(
            format!("--epochs {e}"),
            format!("optim.epochs={e}"),
        ));
    }
    if let Some(b) = &a.backend {
        overrides.push(Override::flag(
            format!("--backend {b}"),
            format!("backend.kind={b:?}"),
        ));
    }
    if !a.devices.is_empty() {
        let list: Vec<String> = a.devices.iter().map(|d| format!("{d:?}")).collect();
        overrides.push(Override::flag(
            format!("--devices {}", a.devices.join(",")),
            format!("backend.devices=[{}]", list.join(",")),
        ));
    }
    if let Some(name) = &a.init_from {
        let dir = imface_infer::shipped::resolve(Some(name))?;
        overrides.push(Override::flag(
            format!("--init-from {name}"),
            format!("optim.init_from={:?}", dir.display().to_string()),
        ));
    }
    let cfg = TrainConfig::load(&path, &overrides)?;
    let node = (a.nodes > 1).then(|| NodeSpec {
        nodes: a.nodes as usize,
        rank: a.node_rank as usize,
        coordinator: a.coordinator.clone().unwrap_or_default(),
        timeout: std::time::Duration::from_secs(a.node_timeout),
    });
    if node.is_none() && a.node_rank != 0 {
        bail!("--node-rank {} needs --nodes N above it", a.node_rank);
    }
    let summary = train(
        &cfg,
        &TrainOptions {
            resume: a.resume.is_some(),
            progress: true,
            node,
        },
    )?;
    if a.node_rank != 0 {
        println!(
            "rank {}: trained {} epochs; rank 0 wrote the run",
            a.node_rank, summary.epochs
        );
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "trained {} epochs ({} steps) in {:.1} s, {:.0} points/s; final loss {:.4e}; run in {}",
        summary.epochs,
        summary.steps,
        summary.seconds,
        summary.points_per_second,
        summary.final_total,
        cfg.output.dir.display()
    );
    Ok(ExitCode::SUCCESS)
}
