//! Training across processes on MPI. Built with `--features mpi` (CI: `cargo test --features
//! mpi --test distributed_cli`, with MPICH installed), two ranks launched by `mpiexec -n 2`
//! over loopback train as one process does (the same losses and weights), a rank that runs
//! another config or cannot read its data ends the job by name instead of hanging, a killed
//! rank ends the job with the rank's process id listed against it, and `--resume` continues
//! both ranks exactly. Built without it, a process that finds itself one of several of an MPI
//! launch refuses to train alone.
mod common;

use common::{TINY_MODEL, text};
use std::path::Path;
use std::process::Command;

const SETTINGS: [&str; 3] = [
    "data.points_per_scan=128",
    "optim.batch_scans=3",
    "optim.checkpoint_every=1",
];

fn args(data: &Path, out: &Path, epochs: &str) -> Vec<String> {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/demo.toml");
    let mut a: Vec<String> = ["train", "--config", config, "--data"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    a.extend([
        data.display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "--epochs".into(),
        epochs.into(),
    ]);
    for s in TINY_MODEL.iter().chain(&SETTINGS) {
        a.extend(["--set".to_string(), s.to_string()]);
    }
    a
}

#[cfg(not(feature = "mpi"))]
#[test]
fn a_build_without_mpi_refuses_to_train_as_one_of_several() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // What MPICH's launcher (and SLURM's PMI) tells the second of two processes.
    let o = Command::new(env!("CARGO_BIN_EXE_imface"))
        .args(args(&d.join("samples"), &d.join("run"), "1"))
        .env("PMI_SIZE", "2")
        .env("PMI_RANK", "1")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("one of 2 started by an MPI launcher") && t.contains("--features mpi"),
        "{t}"
    );
    assert!(!d.join("run").exists(), "nothing written");
}

#[cfg(feature = "mpi")]
mod mpi {
    use super::*;
    use common::{imface, small_config, synth, training_sdf};
    use std::io::Read;
    use std::process::{Child, Stdio};
    use std::sync::{Arc, Mutex};
    use std::time::{Duration, Instant};

    /// Preprocessed samples of two synthetic people in two expressions, in `d/samples`.
    fn samples(d: &Path) -> std::path::PathBuf {
        synth(&d.join("scans"), "2", "neutral,smile");
        let config = small_config(d);
        let o = imface(&[
            "preprocess",
            "--input",
            d.join("scans").to_str().unwrap(),
            "--out",
            d.join("samples").to_str().unwrap(),
            "--config",
            config.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        d.join("samples")
    }

    /// `mpiexec` with one `imface` argument list per rank (MPI's `a : b` form for several).
    fn launch(ranks: &[Vec<String>]) -> Launched {
        let mut cmd = Command::new("mpiexec");
        for (i, a) in ranks.iter().enumerate() {
            if i > 0 {
                cmd.arg(":");
            }
            cmd.args(["-n", "1", env!("CARGO_BIN_EXE_imface")]).args(a);
        }
        let mut child = cmd
            .env_remove("IMFACE_ICT")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("mpiexec runs (install MPICH: apt-get install mpich libmpich-dev)");
        let output = Arc::new(Mutex::new(String::new()));
        let readers = [
            Box::new(child.stdout.take().unwrap()) as Box<dyn Read + Send>,
            Box::new(child.stderr.take().unwrap()),
        ]
        .into_iter()
        .map(|mut pipe| {
            let output = output.clone();
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                while let Ok(n) = pipe.read(&mut buf) {
                    if n == 0 {
                        break;
                    }
                    output
                        .lock()
                        .unwrap()
                        .push_str(&String::from_utf8_lossy(&buf[..n]));
                }
            })
        })
        .collect();
        Launched {
            child,
            output,
            readers,
        }
    }

    struct Launched {
        child: Child,
        output: Arc<Mutex<String>>,
        readers: Vec<std::thread::JoinHandle<()>>,
    }

    impl Launched {
        fn so_far(&self) -> String {
            self.output.lock().unwrap().clone()
        }

        /// Waits for the job's end (failing the test past `limit`): its status and output.
        fn finish(mut self, limit: Duration) -> (std::process::ExitStatus, String) {
            let start = Instant::now();
            let status = loop {
                if let Some(s) = self.child.try_wait().unwrap() {
                    break s;
                }
                if start.elapsed() > limit {
                    self.child.kill().ok();
                    panic!("the job hung for more than {limit:?}: {}", self.so_far());
                }
                std::thread::sleep(Duration::from_millis(50));
            };
            for r in self.readers.drain(..) {
                r.join().unwrap();
            }
            (status, self.so_far())
        }
    }

    /// (total, terms) per epoch of a run.
    fn losses(run: &Path) -> Vec<Vec<f64>> {
        std::fs::read_to_string(run.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                let m = v.as_object().unwrap();
                // Every number but the timings: the total and each term.
                m.iter()
                    .filter(|(k, _)| {
                        !["epoch", "lr", "seconds", "points_per_second"].contains(&k.as_str())
                    })
                    .map(|(_, v)| v.as_f64().unwrap())
                    .collect()
            })
            .collect()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-5 * a.abs().max(b.abs()).max(1e-3)
    }

    /// Rank `rank`'s process id from rank 0's roll call, once it is printed.
    fn pid_of(job: &Launched, rank: usize) -> Option<String> {
        let out = job.so_far();
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("rank {rank} of 2: pid ")))?;
        Some(line.split_whitespace().nth(5)?.to_string())
    }

    #[test]
    fn two_ranks_train_as_one_and_fail_and_resume_together() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let data = samples(d);

        // One process (MPI started alone, a world of one).
        let one = args(&data, &d.join("one"), "3");
        let one: Vec<&str> = one.iter().map(String::as_str).collect();
        let o = imface(&one);
        assert!(o.status.success(), "{}", text(&o));
        assert!(!text(&o).contains("MPI ranks"), "{}", text(&o));

        // Two ranks, rank 1 given its own --out (only rank 0 writes).
        let job = launch(&[
            args(&data, &d.join("two"), "3"),
            args(&data, &d.join("rank1"), "3"),
        ]);
        let (status, out) = job.finish(Duration::from_secs(300));
        assert!(status.success(), "{out}");
        assert!(out.contains("training on 2 MPI ranks"), "{out}");
        assert!(out.contains("rank 1: trained 3 epochs"), "{out}");
        assert!(!d.join("rank1").exists(), "only rank 0 writes the run");
        let (a, b) = (losses(&d.join("one")), losses(&d.join("two")));
        assert_eq!((a.len(), b.len()), (3, 3));
        for (ra, rb) in a.iter().zip(&b) {
            for (x, y) in ra.iter().zip(rb) {
                assert!(close(*x, *y), "losses {ra:?} vs {rb:?}");
            }
        }
        // The weights agree to 1e-5 through what they compute: SDF values (in units of the
        // crop radius, 100 mm) at points through the unit ball.
        let scans = ["001/neutral", "001/smile", "002/neutral", "002/smile"];
        let two = training_sdf(&d.join("two"), &scans);
        for (x, y) in training_sdf(&d.join("one"), &scans).iter().zip(two) {
            assert!((x - y).abs() < 1e-5, "sdf {x} vs {y}");
        }

        // Rank 1 killed after the first epoch: the job ends (no rank waits on it), and rank
        // 0's roll call lists the process id the launcher reports.
        let job = launch(&[
            args(&data, &d.join("killed"), "400"),
            args(&data, &d.join("rank1"), "400"),
        ]);
        let start = Instant::now();
        let pid = loop {
            if let Some(pid) = pid_of(&job, 1).filter(|_| d.join("killed/metrics.jsonl").is_file())
            {
                break pid;
            }
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "no epoch finished: {}",
                job.so_far()
            );
            std::thread::sleep(Duration::from_millis(50));
        };
        let killed = Command::new("kill").args(["-9", &pid]).status().unwrap();
        assert!(killed.success());
        let (status, out) = job.finish(Duration::from_secs(60));
        assert!(!status.success(), "{out}");
        assert!(
            out.contains(&format!("rank 1 of 2: pid {pid} on ")),
            "the roll call names the rank: {out}"
        );
        assert!(
            out.contains(&format!("train --resume {}", d.join("killed").display())),
            "{out}"
        );
        assert!(
            out.matches(pid.as_str()).count() >= 2,
            "the launcher reports the killed pid: {out}"
        );

        // Both resume from rank 0's checkpoint and finish; rank 1 reads the config rank 0
        // sends (its working directory holds no run).
        let done = losses(&d.join("killed")).len();
        assert!(done < 3, "the kill came after epoch {done}");
        // The epochs finished before the kill, as written then (with their wall times): a
        // resume keeps them, a restart would write them anew.
        let before: Vec<String> = std::fs::read_to_string(d.join("killed/metrics.jsonl"))
            .unwrap()
            .lines()
            .map(str::to_string)
            .collect();
        let resume = |run: &Path| -> Vec<String> {
            vec![
                "train".into(),
                "--resume".into(),
                run.display().to_string(),
                "--epochs".into(),
                "3".into(),
            ]
        };
        let job = launch(&[resume(&d.join("killed")), resume(&d.join("elsewhere"))]);
        let (status, out) = job.finish(Duration::from_secs(120));
        assert!(status.success(), "{out}");
        assert_eq!(losses(&d.join("killed")).len(), 3);
        assert!(!d.join("elsewhere").exists());
        // Resumed on two ranks, the run is the one-process run never interrupted: the same
        // losses epoch by epoch and the same weights, to what two ranks' sums round to (the
        // learning-rate schedule does not depend on the epochs asked for before its decay
        // starts). The records before the kill keep their wall times.
        let after = std::fs::read_to_string(d.join("killed/metrics.jsonl")).unwrap();
        let seconds = |line: &str| -> f64 {
            serde_json::from_str::<serde_json::Value>(line).unwrap()["seconds"]
                .as_f64()
                .unwrap()
        };
        for (b, a) in before.iter().zip(after.lines()) {
            assert_eq!(
                seconds(b),
                seconds(a),
                "the resume ran an epoch before the kill again"
            );
        }
        let resumed = losses(&d.join("killed"));
        for (ra, rb) in a.iter().zip(&resumed) {
            for (x, y) in ra.iter().zip(rb) {
                assert!(close(*x, *y), "one process {ra:?} vs resumed on two {rb:?}");
            }
        }
        let resumed = training_sdf(&d.join("killed"), &scans);
        for (x, y) in training_sdf(&d.join("one"), &scans).iter().zip(resumed) {
            assert!(
                (x - y).abs() < 1e-5,
                "sdf {x} one process vs {y} resumed on two"
            );
        }
    }

    #[test]
    fn a_rank_with_other_settings_or_no_data_ends_the_job_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let data = samples(d);

        // Another seed on rank 1: the ranks name rank 1, and nothing is written.
        let mut other = args(&data, &d.join("rank1"), "2");
        other.extend(["--set".into(), "optim.seed=7".into()]);
        let job = launch(&[args(&data, &d.join("run"), "2"), other]);
        let (status, out) = job.finish(Duration::from_secs(120));
        assert!(!status.success(), "{out}");
        assert!(
            out.contains("rank 1 runs another config or other data than rank 0"),
            "{out}"
        );
        // Every rank knows the mismatch: rank 0 alone reports it, and nothing aborts.
        assert_eq!(
            out.matches("another config or other data").count(),
            1,
            "{out}"
        );
        assert!(!out.contains("MPI ends the job on every rank"), "{out}");
        assert!(
            !d.join("run/config.toml").exists(),
            "the run is not started"
        );

        // Rank 1 cannot read its data: rank 0 learns why, reports it, and the job ends.
        let missing = d.join("no-such-samples");
        let job = launch(&[
            args(&data, &d.join("run2"), "2"),
            args(&missing, &d.join("rank1"), "2"),
        ]);
        let (status, out) = job.finish(Duration::from_secs(120));
        assert!(!status.success(), "{out}");
        assert!(out.contains("error on rank 1 of 2"), "{out}");
        assert!(out.contains("no-such-samples"), "{out}");
        assert!(!out.contains("MPI ends the job on every rank"), "{out}");
        assert!(
            !d.join("run2/config.toml").exists(),
            "the run is not started"
        );
    }
}
