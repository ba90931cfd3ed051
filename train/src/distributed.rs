//! Data parallelism across processes, on one machine or several: `imface train --nodes N
//! --node-rank R --coordinator HOST:PORT`. Every process (node) loads the same data and draws
//! the same batches, cut into the same parts as a one-process run would (on rank 0's core
//! count); node R computes the gradients of every N-th part, the gradients and loss sums are
//! all-reduced (summed in rank order, so every node gets the same numbers), and every node
//! takes the same Adam step: the weights stay identical on all nodes, and the run equals a
//! one-process run on rank 0's machine up to the order in which the parts' sums are added.
//! (Cutting a batch differently changes the floating-point sums, which Adam amplifies for
//! gradients near zero: 0.4 % on the demo's loss after one epoch; hence the shared partition.)
//! Rank 0 is the coordinator: the others connect to it, it checks that they run the same
//! config on the same data, sends them its starting weights (fresh or resumed), and it alone
//! writes the run directory.
//!
//! Written here on TCP rather than on burn-collective: burn-collective (the crate with
//! all-reduce across processes and a global coordinator) was removed from Burn in May 2026
//! and its last release (0.21) does not build against Burn 0.22; Burn 0.22's
//! `burn::tensor::distributed` reduces only across the devices of one process. A star
//! all-reduce through rank 0 is simple and exact; for the gradients of this model (3.7M
//! parameters in the paper's config, 15 MB) it costs tens of milliseconds per step on a local
//! network, against seconds per step of compute.
//!
//! A node that stops (killed, crashed, network down) makes the others fail within
//! `timeout` with a message naming it, instead of hanging.
use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use imface_run::error::{Context, Result, bail, err};
use std::io::{ErrorKind, Read, Write};
use std::net::{TcpListener, TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

/// Where this process stands in a multi-process run.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSpec {
    /// Processes in the run.
    pub nodes: usize,
    /// This process's number, 0 (the coordinator) to nodes - 1.
    pub rank: usize,
    /// Rank 0's address, `HOST:PORT`: rank 0 listens there, the others connect to it.
    pub coordinator: String,
    /// How long to wait for the others: joining at the start, and each exchange.
    pub timeout: Duration,
}

impl NodeSpec {
    /// Checks the numbers; `nodes = 1` is a run of one process.
    pub fn validate(&self) -> Result<()> {
        if self.nodes == 0 {
            bail!("--nodes must be at least 1");
        }
        if self.rank >= self.nodes {
            bail!(
                "--node-rank {} is not below --nodes {} (ranks are 0..{})",
                self.rank,
                self.nodes,
                self.nodes - 1
            );
        }
        if self.nodes > 1 && self.coordinator.trim().is_empty() {
            bail!(
                "--coordinator HOST:PORT is needed with --nodes {}",
                self.nodes
            );
        }
        Ok(())
    }
}

/// The connections of a multi-process run.
pub struct Group {
    rank: usize,
    /// Rank 0: one link per other rank (index r - 1); the others: one link, to rank 0.
    links: Vec<TcpStream>,
    coordinator: String,
}

/// Frames are a little-endian u64 length and the bytes; nothing larger is accepted.
const MAX_FRAME: u64 = 1 << 34;

fn write_frame(s: &mut TcpStream, bytes: &[u8]) -> std::io::Result<()> {
    s.write_all(&(bytes.len() as u64).to_le_bytes())?;
    s.write_all(bytes)?;
    s.flush()
}

fn read_frame(s: &mut TcpStream) -> std::io::Result<Vec<u8>> {
    let mut len = [0u8; 8];
    s.read_exact(&mut len)?;
    let len = u64::from_le_bytes(len);
    if len > MAX_FRAME {
        return Err(std::io::Error::new(
            ErrorKind::InvalidData,
            format!("a frame of {len} bytes (not an imface node?)"),
        ));
    }
    let mut bytes = vec![0u8; len as usize];
    s.read_exact(&mut bytes)?;
    Ok(bytes)
}

impl Group {
    /// Joins the run: rank 0 waits for every other rank, the others connect to rank 0, all
    /// within `spec.timeout`. `fingerprint` (the resolved config and the data) must be the
    /// same on every node.
    pub fn connect(spec: &NodeSpec, fingerprint: &str) -> Result<Self> {
        spec.validate()?;
        let mut group = Self {
            rank: spec.rank,
            links: vec![],
            coordinator: spec.coordinator.clone(),
        };
        if spec.nodes == 1 {
            return Ok(group);
        }
        group.links = if spec.rank == 0 {
            accept_nodes(spec, fingerprint)?
        } else {
            vec![join_coordinator(spec, fingerprint)?]
        };
        Ok(group)
    }

    /// This node's rank (0: the coordinator).
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Whether this node writes the run directory.
    pub fn is_coordinator(&self) -> bool {
        self.rank == 0
    }

    /// What an I/O error on the link to `peer` means to the user.
    fn lost(&self, peer: usize, e: std::io::Error) -> imface_run::Error {
        let what = match e.kind() {
            ErrorKind::WouldBlock | ErrorKind::TimedOut => "sent nothing in time".to_string(),
            ErrorKind::UnexpectedEof | ErrorKind::ConnectionReset | ErrorKind::BrokenPipe => {
                "closed the connection".to_string()
            }
            _ => e.to_string(),
        };
        err!(
            "rank {peer} {what}: it stopped or the network failed; \
             restart every node with --resume (coordinator {})",
            self.coordinator
        )
    }

    /// Sums `values` over all nodes, in rank order; every node ends with the same sums.
    pub fn all_reduce_sum(&mut self, values: &mut [f64]) -> Result<()> {
        if self.links.is_empty() {
            return Ok(());
        }
        let encode = |v: &[f64]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        if self.rank == 0 {
            for r in 0..self.links.len() {
                let bytes = read_frame(&mut self.links[r]).map_err(|e| self.lost(r + 1, e))?;
                if bytes.len() != values.len() * 8 {
                    bail!(
                        "rank {} sent {} values, rank 0 has {} (different models?)",
                        r + 1,
                        bytes.len() / 8,
                        values.len()
                    );
                }
                for (v, c) in values.iter_mut().zip(bytes.chunks_exact(8)) {
                    *v += f64::from_le_bytes(c.try_into().expect("8 bytes"));
                }
            }
            let sum = encode(values);
            for r in 0..self.links.len() {
                write_frame(&mut self.links[r], &sum).map_err(|e| self.lost(r + 1, e))?;
            }
        } else {
            write_frame(&mut self.links[0], &encode(values)).map_err(|e| self.lost(0, e))?;
            let bytes = read_frame(&mut self.links[0]).map_err(|e| self.lost(0, e))?;
            if bytes.len() != values.len() * 8 {
                bail!(
                    "rank 0 sent {} sums for {} values",
                    bytes.len() / 8,
                    values.len()
                );
            }
            for (v, c) in values.iter_mut().zip(bytes.chunks_exact(8)) {
                *v = f64::from_le_bytes(c.try_into().expect("8 bytes"));
            }
        }
        Ok(())
    }

    /// Rank 0's `bytes` on every node (the others pass anything, e.g. an empty vector).
    pub fn broadcast(&mut self, bytes: Vec<u8>) -> Result<Vec<u8>> {
        if self.links.is_empty() {
            return Ok(bytes);
        }
        if self.rank == 0 {
            for r in 0..self.links.len() {
                write_frame(&mut self.links[r], &bytes).map_err(|e| self.lost(r + 1, e))?;
            }
            Ok(bytes)
        } else {
            read_frame(&mut self.links[0]).map_err(|e| self.lost(0, e))
        }
    }
}

/// Deadline-bound socket settings of every link.
fn configure(s: &TcpStream, spec: &NodeSpec) -> std::io::Result<()> {
    s.set_nodelay(true)?;
    s.set_read_timeout(Some(spec.timeout))?;
    s.set_write_timeout(Some(spec.timeout))
}

/// Rank 0: listens on the coordinator address until every other rank has joined with the same
/// fingerprint (one link per rank, in rank order), and answers them "ok".
fn accept_nodes(spec: &NodeSpec, fingerprint: &str) -> Result<Vec<TcpStream>> {
    let deadline = Instant::now() + spec.timeout;
    let listener = TcpListener::bind(&spec.coordinator)
        .with_context(|| format!("rank 0 cannot listen on {}", spec.coordinator))?;
    listener.set_nonblocking(true)?;
    let mut joined: Vec<Option<TcpStream>> = (1..spec.nodes).map(|_| None).collect();
    while joined.iter().any(Option::is_none) {
        match listener.accept() {
            Ok((mut s, from)) => {
                s.set_nonblocking(false)?;
                configure(&s, spec)?;
                let hello = read_frame(&mut s)
                    .with_context(|| format!("a node from {from} did not introduce itself"))?;
                let hello = String::from_utf8_lossy(&hello).into_owned();
                let (rank, theirs) = hello
                    .split_once(' ')
                    .and_then(|(r, f)| Some((r.parse::<usize>().ok()?, f)))
                    .ok_or_else(|| err!("{from} is not an imface node ({hello:?})"))?;
                let problem = if rank == 0 || rank >= spec.nodes {
                    Some(format!("rank {rank} is not in 1..{}", spec.nodes))
                } else if joined[rank - 1].is_some() {
                    Some(format!("rank {rank} joined twice"))
                } else if theirs != fingerprint {
                    Some(format!(
                        "rank {rank} runs another config or other data than rank 0 \
                             (fingerprint {theirs}, rank 0 has {fingerprint})"
                    ))
                } else {
                    None
                };
                if let Some(problem) = problem {
                    write_frame(&mut s, format!("error: {problem}").as_bytes()).ok();
                    bail!("{problem} (from {from})");
                }
                tracing::info!(rank, %from, "node joined");
                joined[rank - 1] = Some(s);
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                if Instant::now() > deadline {
                    let missing: Vec<String> = joined
                        .iter()
                        .enumerate()
                        .filter(|(_, s)| s.is_none())
                        .map(|(i, _)| (i + 1).to_string())
                        .collect();
                    bail!(
                        "ranks {} did not join {} within {} s",
                        missing.join(", "),
                        spec.coordinator,
                        spec.timeout.as_secs()
                    );
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => return Err(e).context("accepting a node"),
        }
    }
    let mut links: Vec<TcpStream> = joined.into_iter().map(|s| s.expect("all joined")).collect();
    for s in &mut links {
        write_frame(s, b"ok").context("answering a node")?;
    }
    Ok(links)
}

/// A rank above 0: connects to rank 0 (retrying until the deadline), introduces itself with
/// its rank and fingerprint, and waits for rank 0's "ok".
fn join_coordinator(spec: &NodeSpec, fingerprint: &str) -> Result<TcpStream> {
    let deadline = Instant::now() + spec.timeout;
    let addr = spec
        .coordinator
        .to_socket_addrs()
        .with_context(|| format!("--coordinator {}: not an address", spec.coordinator))?
        .next()
        .ok_or_else(|| err!("--coordinator {}: no address", spec.coordinator))?;
    let mut s = loop {
        match TcpStream::connect_timeout(&addr, Duration::from_secs(1)) {
            Ok(s) => break s,
            Err(e) if Instant::now() > deadline => {
                return Err(e).with_context(|| {
                    format!(
                        "rank {} cannot reach rank 0 at {} within {} s",
                        spec.rank,
                        spec.coordinator,
                        spec.timeout.as_secs()
                    )
                });
            }
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    };
    configure(&s, spec)?;
    write_frame(&mut s, format!("{} {fingerprint}", spec.rank).as_bytes())?;
    let answer = read_frame(&mut s).context("rank 0 did not answer")?;
    if answer != b"ok" {
        bail!(
            "rank 0 refused this node: {}",
            String::from_utf8_lossy(&answer)
        );
    }
    Ok(s)
}

/// The gradients of `module`'s float parameters as one vector, in the module's visiting
/// order: per parameter a flag (1 when it has a gradient) and its values (zeros without one),
/// so that nodes whose share gave some parameter no gradient still line up.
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

/// The gradients [`flatten`] wrote (summed over nodes), on `device`; a parameter without a
/// gradient on every node gets none.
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

    fn free_port() -> u16 {
        TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    }

    #[test]
    fn three_nodes_sum_in_rank_order_and_refuse_strangers() {
        let port = free_port();
        let spec = |rank| NodeSpec {
            nodes: 3,
            rank,
            coordinator: format!("127.0.0.1:{port}"),
            timeout: Duration::from_secs(10),
        };
        let handles: Vec<_> = (0..3)
            .map(|rank| {
                let spec = spec(rank);
                std::thread::spawn(move || {
                    let mut g = Group::connect(&spec, "same").unwrap();
                    let mut v = vec![rank as f64, 10.0 * rank as f64 + 0.5];
                    g.all_reduce_sum(&mut v).unwrap();
                    let b = g.broadcast(format!("from {rank}").into_bytes()).unwrap();
                    (v, String::from_utf8(b).unwrap())
                })
            })
            .collect();
        for h in handles {
            let (v, b) = h.join().unwrap();
            assert_eq!(v, vec![3.0, 31.5]);
            assert_eq!(b, "from 0");
        }
        // A node with another fingerprint is refused by rank 0, and both say why.
        let port = free_port();
        let two = |rank| NodeSpec {
            nodes: 2,
            rank,
            coordinator: format!("127.0.0.1:{port}"),
            timeout: Duration::from_secs(10),
        };
        let (a, b) = (two(0), two(1));
        let coordinator = std::thread::spawn(move || Group::connect(&a, "mine").err().unwrap());
        let other = Group::connect(&b, "theirs").err().unwrap();
        assert!(other.to_string().contains("another config"), "{other}");
        assert!(
            coordinator
                .join()
                .unwrap()
                .to_string()
                .contains("another config")
        );
    }

    #[test]
    fn a_node_that_stops_is_named_not_waited_for() {
        let port = free_port();
        let spec = |rank| NodeSpec {
            nodes: 2,
            rank,
            coordinator: format!("127.0.0.1:{port}"),
            timeout: Duration::from_secs(2),
        };
        let s1 = spec(1);
        let quitter = std::thread::spawn(move || {
            let g = Group::connect(&s1, "f").unwrap();
            drop(g); // stops before the first exchange
        });
        let mut g = Group::connect(&spec(0), "f").unwrap();
        quitter.join().unwrap();
        let start = Instant::now();
        let err = g.all_reduce_sum(&mut [1.0]).unwrap_err().to_string();
        assert!(err.contains("rank 1 closed the connection"), "{err}");
        assert!(start.elapsed() < Duration::from_secs(3));
        // Nobody joins: rank 0 gives up after the timeout, naming the missing ranks.
        let port = free_port();
        let alone = NodeSpec {
            nodes: 3,
            rank: 0,
            coordinator: format!("127.0.0.1:{port}"),
            timeout: Duration::from_secs(1),
        };
        let err = Group::connect(&alone, "f").err().unwrap().to_string();
        assert!(err.contains("ranks 1, 2 did not join"), "{err}");
    }
}
