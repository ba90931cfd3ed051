//! Data parallelism across processes, on one machine or many, on MPI: `mpiexec -n N imface
//! train ...` (or `srun` under SLURM, `mpiexec -f hostfile` across machines). The rank and
//! the number of processes come from the MPI launcher. Every process (rank) loads the same
//! data and draws the same batches, cut into the same parts as a one-process run would cut
//! them (on rank 0's core count); rank R computes the gradients of every N-th part, the
//! gradients and loss sums travel as one flat buffer per step, and every rank takes the same
//! Adam step: the weights stay identical on all ranks, and the run equals a one-process run on
//! rank 0's machine up to the order in which the parts' sums are added. (Cutting a batch
//! differently changes the floating-point sums, which Adam amplifies for gradients near zero;
//! hence the shared partition.)
//!
//! Rank 0 checks that every rank runs the same config on the same data (a broadcast of its
//! fingerprint, compared on every rank), sends its starting weights (fresh or resumed), and
//! alone writes the run directory.
//!
//! Why MPI: Burn 0.22's `burn::tensor::distributed` reduces only across the devices of one
//! process, and burn-collective (the crate that reduced across processes) is gone from Burn.
//! MPI is what clusters, their schedulers and their launchers already run; its reductions are
//! trees and rings, not a star through one process, and nothing of imface listens on a port.
//!
//! MPI is behind the cargo feature `mpi`, so that the default build needs no MPI library. A
//! build without it that finds itself one of several processes of an MPI launch refuses to
//! train (each process would otherwise train alone and write the same run).
//!
//! A rank that stops: where ranks set up on their own (reading the config and the data,
//! checking the run directory) every rank reports how it did before the next collective step
//! ([`Group::agree`]): a failure there is known to every rank, rank 0 reports it naming the
//! ranks, and the job ends cleanly. A rank that fails later says so, naming itself, and
//! aborts the job (MPI ends every rank); a rank that is killed is reported by the launcher by
//! its process id, which rank 0 lists against the ranks when the job starts. `--resume`
//! continues every rank from the last checkpoint.
use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use imface_run::error::{Error, Result};

#[cfg(feature = "mpi")]
mod mpi_world;

/// The processes of a run: this one's rank and how many there are. `Group::default()` is a
/// run of one process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Group {
    rank: usize,
    size: usize,
}

impl Default for Group {
    fn default() -> Self {
        Self::alone()
    }
}

/// MPI, set up for the life of this value (finalised when it is dropped); a process that was
/// not launched by MPI, or a build without the `mpi` feature, holds nothing.
pub struct Launch {
    group: Group,
    #[cfg(feature = "mpi")]
    _universe: Option<mpi::environment::Universe>,
}

impl Launch {
    /// Joins the MPI job this process was started in: its rank and size from the launcher (a
    /// process started alone is rank 0 of 1). Without the `mpi` feature, a process that the
    /// environment shows to be one of several of an MPI launch is refused.
    pub fn join() -> Result<Self> {
        #[cfg(feature = "mpi")]
        {
            let (universe, group) = mpi_world::initialize()?;
            Ok(Self {
                group,
                _universe: Some(universe),
            })
        }
        #[cfg(not(feature = "mpi"))]
        {
            if let Some(size) = launched_processes().filter(|&n| n > 1) {
                imface_run::error::bail!(
                    "this process is one of {size} started by an MPI launcher, but this imface \
                     was built without MPI: build it with `cargo build --release --features mpi` \
                     (needs an MPI library, e.g. Debian's mpich libmpich-dev, and libclang-dev)"
                );
            }
            Ok(Self {
                group: Group::alone(),
            })
        }
    }

    /// The processes of the job.
    pub fn group(&self) -> Group {
        self.group
    }
}

/// How many processes an MPI launcher started, from the variables it sets (MPICH's Hydra and
/// SLURM's PMI: `PMI_SIZE`; Open MPI: `OMPI_COMM_WORLD_SIZE`); `None` when none is set.
pub fn launched_processes() -> Option<usize> {
    ["PMI_SIZE", "OMPI_COMM_WORLD_SIZE"]
        .iter()
        .find_map(|v| std::env::var(v).ok()?.trim().parse().ok())
}

impl Group {
    /// A run of one process.
    pub fn alone() -> Self {
        Self { rank: 0, size: 1 }
    }

    /// This process's rank (0 writes the run).
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Processes in the run.
    pub fn size(&self) -> usize {
        self.size
    }

    /// Whether this process writes the run directory.
    pub fn is_coordinator(&self) -> bool {
        self.rank == 0
    }

    /// Fails on every rank, naming the ranks whose `fingerprint` (the resolved config and the
    /// data) differs from rank 0's.
    pub fn check_same(&self, fingerprint: &str) -> Result<()> {
        if self.size == 1 {
            return Ok(());
        }
        let theirs = self.broadcast(fingerprint.as_bytes().to_vec())?;
        let differs = self.differing_ranks(theirs != fingerprint.as_bytes())?;
        if differs.is_empty() {
            return Ok(());
        }
        let names: Vec<String> = differs.iter().map(usize::to_string).collect();
        let ours = if differs.contains(&self.rank) {
            format!(", rank {}'s {fingerprint}", self.rank)
        } else {
            String::new()
        };
        Err(Error::KnownToEveryRank(format!(
            "rank{} {} run{} another config or other data than rank 0 (rank 0's fingerprint \
             {}{ours}): start every rank with the same arguments on the same data",
            if differs.len() > 1 { "s" } else { "" },
            names.join(", "),
            if differs.len() > 1 { "" } else { "s" },
            String::from_utf8_lossy(&theirs)
        )))
    }

    /// `result` where it is `Ok` on every rank; otherwise, on every rank, an error that
    /// names the ranks that failed and their messages ([`Error::KnownToEveryRank`]), so that
    /// the job ends cleanly and its output says why, instead of one rank aborting the others
    /// while they wait for it. Every rank must call it at the same point.
    pub fn agree<T>(&self, result: Result<T>) -> Result<T> {
        if self.size == 1 {
            return result;
        }
        let failed = self.differing_ranks(result.is_err())?;
        if failed.is_empty() {
            return result;
        }
        let mine = match &result {
            Err(e) => format!("{e}"),
            Ok(_) => String::new(),
        };
        // Each failing rank's message from that rank; the same message on several ranks
        // is said once, naming them all.
        let mut said: Vec<(Vec<usize>, String)> = vec![];
        for &r in &failed {
            let text = self.broadcast_from(r, mine.clone().into_bytes())?;
            let text = String::from_utf8_lossy(&text).into_owned();
            match said.iter_mut().find(|(_, t)| *t == text) {
                Some((ranks, _)) => ranks.push(r),
                None => said.push((vec![r], text)),
            }
        }
        let lines: Vec<String> = said
            .iter()
            .map(|(ranks, text)| {
                let who = if ranks.len() == self.size {
                    "every rank".to_string()
                } else {
                    let names: Vec<String> = ranks.iter().map(usize::to_string).collect();
                    format!(
                        "rank{} {}",
                        if ranks.len() > 1 { "s" } else { "" },
                        names.join(", ")
                    )
                };
                format!("error on {who} of {}: {text}", self.size)
            })
            .collect();
        Err(Error::KnownToEveryRank(lines.join("\n")))
    }

    /// The ranks whose `differs` is true, known to every rank.
    fn differing_ranks(&self, differs: bool) -> Result<Vec<usize>> {
        let mut flags = vec![0.0; self.size];
        flags[self.rank] = if differs { 1.0 } else { 0.0 };
        self.all_reduce_sum(&mut flags)?;
        Ok((0..self.size).filter(|&r| flags[r] > 0.0).collect())
    }

    /// Sums `values` over all ranks. Every rank ends with rank 0's sums, bit for bit, so that
    /// every rank takes the identical optimiser step whatever order the MPI library adds in.
    pub fn all_reduce_sum(&self, values: &mut [f64]) -> Result<()> {
        if self.size == 1 {
            return Ok(());
        }
        #[cfg(feature = "mpi")]
        mpi_world::sum_to_all(self.rank, values);
        #[cfg(not(feature = "mpi"))]
        let _ = values;
        Ok(())
    }

    /// Rank 0's `bytes` on every rank (the others pass anything, e.g. an empty vector).
    pub fn broadcast(&self, bytes: Vec<u8>) -> Result<Vec<u8>> {
        if self.size == 1 {
            return Ok(bytes);
        }
        self.broadcast_from(0, bytes)
    }

    /// The ranks, their process ids and hosts, one line each, gathered on every rank: what
    /// maps the launcher's report of a killed process id to its rank.
    pub fn roll_call(&self) -> Result<String> {
        let me = format!(
            "rank {} of {}: pid {} on {}",
            self.rank,
            self.size,
            std::process::id(),
            host_name()
        );
        if self.size == 1 {
            return Ok(me);
        }
        let mut lines = vec![];
        for r in 0..self.size {
            // Each rank's line from that rank: a broadcast per rank (a handful at start).
            let line = self.broadcast_from(r, me.clone().into_bytes())?;
            lines.push(String::from_utf8_lossy(&line).into_owned());
        }
        Ok(lines.join("\n"))
    }

    /// `root`'s `bytes` on every rank.
    fn broadcast_from(&self, root: usize, bytes: Vec<u8>) -> Result<Vec<u8>> {
        #[cfg(feature = "mpi")]
        return Ok(mpi_world::broadcast_from(root, self.rank, bytes));
        #[cfg(not(feature = "mpi"))]
        {
            let _ = root;
            Ok(bytes)
        }
    }

    /// Ends the whole job after an error on this rank: the message, naming the rank, on
    /// standard error, then MPI's abort (which stops every rank). A run of one process only
    /// returns.
    pub fn abort_job(&self, message: &str) {
        if self.size == 1 {
            return;
        }
        eprintln!(
            "error on rank {} of {}: {message}\n(MPI ends the job on every rank)",
            self.rank, self.size
        );
        // The launcher forwards this rank's output through a pipe; an abort at once can end
        // the job before the message is through.
        std::thread::sleep(std::time::Duration::from_millis(500));
        #[cfg(feature = "mpi")]
        mpi_world::abort(1);
    }
}

/// This machine's name, for the roll call.
fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "this host".into())
}

/// The gradients of `module`'s float parameters as one vector, in the module's visiting
/// order: per parameter a flag (1 when it has a gradient) and its values (zeros without one),
/// so that ranks whose share gave some parameter no gradient still line up.
pub fn flatten<M: Module>(module: &M, grads: &GradientsParams) -> Vec<f64> {
    struct Flatten<'a> {
        grads: &'a GradientsParams,
        out: Vec<f64>,
    }
    impl ModuleVisitor for Flatten<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let n = param.val().shape().num_elements();
            match self.grads.get::<D>(param.id) {
                Some(g) => {
                    self.out.push(1.0);
                    let data = g.into_data().convert::<f32>();
                    let values = data.as_slice::<f32>().expect("f32 gradient");
                    self.out.extend(values.iter().map(|&v| f64::from(v)));
                }
                None => {
                    self.out.push(0.0);
                    self.out.extend(std::iter::repeat_n(0.0, n));
                }
            }
        }
    }
    let mut v = Flatten { grads, out: vec![] };
    module.visit(&mut v);
    v.out
}

/// The gradients [`flatten`] wrote (summed over ranks), on `device`; a parameter without a
/// gradient on every rank gets none.
pub fn unflatten<M: Module>(module: &M, values: &[f64], device: &Device) -> GradientsParams {
    struct Unflatten<'a> {
        values: &'a [f64],
        pos: usize,
        grads: GradientsParams,
        device: &'a Device,
    }
    impl ModuleVisitor for Unflatten<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let shape = param.val().shape();
            let n = shape.num_elements();
            let flag = self.values[self.pos];
            let data: Vec<f32> = self.values[self.pos + 1..self.pos + 1 + n]
                .iter()
                .map(|&v| v as f32)
                .collect();
            self.pos += 1 + n;
            if flag > 0.0 {
                let t = Tensor::<D>::from_data(TensorData::new(data, shape), self.device);
                self.grads.register::<D>(param.id, t);
            }
        }
    }
    let mut v = Unflatten {
        values,
        pos: 0,
        grads: GradientsParams::new(),
        device,
    };
    module.visit(&mut v);
    assert_eq!(v.pos, values.len(), "the gradient vector fits the module");
    v.grads
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_process_sums_and_broadcasts_its_own() {
        let g = Group::default();
        assert_eq!((g.rank(), g.size(), g.is_coordinator()), (0, 1, true));
        let mut v = [1.5, -2.0];
        g.all_reduce_sum(&mut v).unwrap();
        assert_eq!(v, [1.5, -2.0]);
        assert_eq!(g.broadcast(b"mine".to_vec()).unwrap(), b"mine");
        g.check_same("any").unwrap();
        let roll = g.roll_call().unwrap();
        assert!(
            roll.starts_with(&format!("rank 0 of 1: pid {}", std::process::id())),
            "{roll}"
        );
    }
}
