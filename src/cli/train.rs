//! `imface train`: train an ImFace model from a run config, in one process or, built with the
//! `mpi` feature, in every process of an MPI launch (`mpiexec -n N imface train ...`).
use anyhow::{Result, bail};
use imface_data::config_file::Override;
use imface_run::config::TrainConfig;
use imface_run::error::err;
use imface_train::distributed::{Group, Launch};
use imface_train::{trainer::TrainOptions, trainer::train};
use std::path::PathBuf;
use std::process::ExitCode;

/// What `imface train --help` says about several processes.
const SEVERAL_PROCESSES: &str = "\
On several processes or machines (a build with `--features mpi`; MPI gives each its rank):
  mpiexec -n 4 imface train --config configs/paper.toml --data DIR --out RUN
  mpiexec -f hostfile -n 8 imface train ...      (across machines; MPICH)
  srun -n 8 imface train ...                     (under SLURM)
Every rank needs the data at its --data path; rank 0 alone writes RUN. If a rank stops, MPI
ends the job: continue it with the same launch and `imface train --resume RUN`.";

#[derive(clap::Args)]
#[command(after_help = SEVERAL_PROCESSES)]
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
    /// Data parallelism over the devices of this process, e.g. `cuda:0,cuda:1` (overrides
    /// backend.devices): each batch is split over them and the gradients summed on the first
    /// (by NCCL on CUDA GPUs, else through host memory).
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
}

pub fn run(a: &TrainArgs) -> Result<ExitCode> {
    let mut overrides: Vec<Override> = a.set.iter().map(|s| s.as_str().into()).collect();
    let path = match (&a.resume, &a.config) {
        (Some(run), _) => {
            overrides.push(Override::flag(
                format!("--resume {}", run.display()),
                format!("output.dir={:?}", run.display().to_string()),
            ));
            run.join(imface_run::files::CONFIG)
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
    let launch = Launch::join()?;
    let group = launch.group();
    let result = train_in(&group, &path, &overrides, a.resume.is_some());
    match result {
        Err(e) => {
            let known = e
                .downcast_ref::<imface_run::error::Error>()
                .is_some_and(|e| e.is_known_to_every_rank());
            if known && !group.is_coordinator() {
                // Rank 0 reports the error every rank knows; the job ends without an abort.
                return Ok(ExitCode::FAILURE);
            }
            if !known {
                // An error on this rank alone ends the whole job, naming this rank.
                group.abort_job(&format!("{e:#}"));
            }
            Err(e)
        }
        Ok((cfg, summary)) => {
            if !group.is_coordinator() {
                println!(
                    "rank {}: trained {} epochs; rank 0 wrote the run",
                    group.rank(),
                    summary.epochs
                );
                return Ok(ExitCode::SUCCESS);
            }
            report(&cfg, &summary);
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// The config (on several ranks, the text rank 0 reads, so that a resume needs the run
/// directory on rank 0's machine only) and the training.
fn train_in(
    group: &Group,
    path: &std::path::Path,
    overrides: &[Override],
    resume: bool,
) -> Result<(TrainConfig, imface_train::trainer::TrainSummary)> {
    let origin = path.display().to_string();
    let text = if group.is_coordinator() {
        std::fs::read_to_string(path).map_err(|e| err!("cannot read config {origin}: {e}"))
    } else {
        Ok(String::new())
    };
    let text = group.agree(text)?;
    let text = if group.size() == 1 {
        text
    } else {
        String::from_utf8(group.broadcast(text.into_bytes())?)?
    };
    let cfg = group.agree(TrainConfig::parse(&text, &origin, overrides))?;
    if group.size() > 1 {
        let roll = group.roll_call()?;
        if group.is_coordinator() {
            eprintln!(
                "training on {} MPI ranks:\n{roll}\nIf a rank stops, MPI ends the job (the \
                 launcher names its process id, listed above); continue it with the same launch \
                 and `imface train --resume {}`",
                group.size(),
                cfg.output.dir.display()
            );
        }
    }
    let summary = train(
        &cfg,
        &TrainOptions {
            resume,
            // One bar, rank 0's, for the job.
            progress: group.is_coordinator(),
            group: *group,
        },
    )?;
    Ok((cfg, summary))
}

/// What a finished run prints.
fn report(cfg: &TrainConfig, summary: &imface_train::trainer::TrainSummary) {
    println!(
        "trained {} epochs ({} steps) in {:.1} s, {:.0} points/s; final loss {:.4e}; run in {}",
        summary.epochs,
        summary.steps,
        summary.seconds,
        summary.points_per_second,
        summary.final_total,
        cfg.output.dir.display()
    );
}
