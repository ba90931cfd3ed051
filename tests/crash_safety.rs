//! Crash safety: `preprocess`, `train` and `fit` killed (SIGKILL) at random moments, several
//! times each, then run again to the end, leave every output complete, nothing half-written,
//! and the same results as a run never interrupted. The kill moments are drawn from a seed
//! printed by the test (`IMFACE_CRASH_SEED=N` repeats a run); every command is interrupted
//! mid-work at least once.
mod common;

use common::{TINY_MODEL, small_config, synth, text, training_sdf};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// Kills of each command before it is let finish.
const KILLS: usize = 3;

/// A small deterministic generator for the kill moments (xorshift64*).
struct Moments(u64);

impl Moments {
    fn next_fraction(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn command(args: &[String]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_imface"));
    c.args(args)
        .env_remove("IMFACE_ICT")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    c
}

/// Runs to the end, asserting success; returns how long it took.
fn complete(args: &[String]) -> Duration {
    let start = Instant::now();
    let o = command(args)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    assert!(o.status.success(), "{args:?}: {}", text(&o));
    start.elapsed()
}

/// Starts `args()` and SIGKILLs it after a random share of `typical`, `KILLS` times (each
/// start continues what the last one left), then runs it to the end. Returns how many of
/// the kills hit a running process (not one that had finished already), at least one: while
/// none has, a start that finished before its kill came is undone (its output `out` removed)
/// and tried again with the kill drawn from half the time, so every command is interrupted
/// mid-work at least once.
fn kill_then_finish(
    args: impl Fn() -> Vec<String>,
    out: &Path,
    typical: Duration,
    moments: &mut Moments,
) -> usize {
    let mut hits = 0;
    // Within the first 70% of a full run: a rerun has less left to do.
    let mut share = 0.7;
    let mut kills = 0;
    while kills < KILLS {
        let mut child = command(&args()).spawn().unwrap();
        let at = typical.mul_f64(share * moments.next_fraction());
        let deadline = Instant::now() + at;
        while Instant::now() < deadline {
            if child.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let hit = child.try_wait().unwrap().is_none();
        child.kill().ok(); // SIGKILL on unix; an error only if it had finished
        child.wait().unwrap();
        if hit {
            hits += 1;
        } else if hits == 0 {
            // Finished before the kill came: nothing was interrupted. Start over, earlier.
            assert!(share > 0.01, "{:?} always finished before its kill", args());
            if out.exists() {
                std::fs::remove_dir_all(out).unwrap();
            }
            share /= 2.0;
            continue;
        }
        kills += 1;
    }
    complete(&args());
    assert!(hits >= 1, "{:?}: no kill hit a running process", args());
    hits
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = vec![];
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(files(&path));
        } else {
            out.push(path);
        }
    }
    out.sort();
    out
}

/// No temporary or partial file anywhere under `dir`.
fn nothing_half_written(dir: &Path) {
    for f in files(dir) {
        let name = f.to_string_lossy();
        assert!(
            !(name.contains("/.imface-") || name.contains(".partial")),
            "left behind: {name}"
        );
    }
}

/// A JSON file without the keys that measure time or name the directory.
fn json_without_times(path: &Path) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                for k in [
                    "seconds",
                    "stage_seconds",
                    "skipped",
                    "scans_skipped",
                    "points_per_second",
                    "model",
                    "source",
                ] {
                    m.remove(k);
                }
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    strip(&mut v);
    v
}

#[test]
fn killed_runs_finish_complete_and_equal_to_uninterrupted_ones() {
    let seed = std::env::var("IMFACE_CRASH_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .subsec_nanos() as u64
                | 1
        });
    println!("IMFACE_CRASH_SEED={seed}");
    let mut moments = Moments(seed);
    let dir = tempfile::tempdir().unwrap();
    let p = |s: &str| dir.path().join(s).to_string_lossy().into_owned();
    synth(&dir.path().join("scans"), "2", "neutral,smile");
    let config = small_config(dir.path()).to_string_lossy().into_owned();
    let strings = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();

    // Preprocessing, one scan at a time so kills land between and inside scans.
    let preprocess = |out: &str| {
        strings(&[
            "preprocess",
            "--input",
            &p("scans"),
            "--out",
            out,
            "--config",
            &config,
            "--jobs",
            "1",
        ])
    };
    let typical = complete(&preprocess(&p("samples_ref")));
    let mut hits = kill_then_finish(
        || preprocess(&p("samples")),
        &dir.path().join("samples"),
        typical,
        &mut moments,
    );
    nothing_half_written(&dir.path().join("samples"));
    for f in files(&dir.path().join("samples_ref")) {
        let rel = f.strip_prefix(dir.path().join("samples_ref")).unwrap();
        let other = dir.path().join("samples").join(rel);
        if rel.extension().is_some_and(|e| e == "json") {
            assert_eq!(
                json_without_times(&f),
                json_without_times(&other),
                "{}",
                rel.display()
            );
        } else {
            assert!(
                std::fs::read(&f).unwrap() == std::fs::read(&other).unwrap(),
                "{} differs",
                rel.display()
            );
        }
    }

    // Training: a fresh start until a checkpoint exists, --resume after.
    let demo = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/demo.toml");
    let train = |run: &str| {
        let resume = Path::new(run).join("checkpoints/latest.json").is_file();
        let mut a = if resume {
            strings(&["train", "--resume", run])
        } else {
            strings(&[
                "train",
                "--config",
                demo,
                "--data",
                &p("samples_ref"),
                "--out",
                run,
                "--epochs",
                "6",
            ])
        };
        let settings = ["data.points_per_scan=128", "optim.checkpoint_every=1"];
        for s in TINY_MODEL.iter().chain(&settings) {
            a.extend(strings(&["--set", *s]));
        }
        a
    };
    let typical = complete(&train(&p("run_ref")));
    hits += kill_then_finish(
        || train(&p("run")),
        &dir.path().join("run"),
        typical,
        &mut moments,
    );
    let run = dir.path().join("run");
    nothing_half_written(&run);
    // The weights compared by what they compute.
    let scans = ["001/neutral", "001/smile", "002/neutral", "002/smile"];
    assert_eq!(
        training_sdf(&dir.path().join("run_ref"), &scans),
        training_sdf(&run, &scans)
    );
    for f in ["codes.json", "template_landmarks.json", "config.toml"] {
        let (a, b) = (dir.path().join("run_ref").join(f), run.join(f));
        if f == "config.toml" {
            // The output directory is the one setting that differs.
            let strip = |p: &Path| {
                std::fs::read_to_string(p)
                    .unwrap()
                    .lines()
                    .filter(|l| !l.contains("run"))
                    .collect::<Vec<_>>()
                    .join("\n")
            };
            assert_eq!(strip(&a), strip(&b));
        } else {
            assert!(
                std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
                "{f} differs"
            );
        }
    }
    let losses = |run: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(run.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                let m = v.as_object_mut().unwrap();
                m.remove("seconds");
                m.remove("points_per_second");
                v
            })
            .collect()
    };
    assert_eq!(losses(&dir.path().join("run_ref")), losses(&run));

    // Fitting, one scan per group so kills land between scans too: as `imface fit` does by
    // default (the generated weights refined with the codes) and by the codes alone.
    let fit = |out: &str, extra: &[&str]| {
        let mut args = strings(&[
            "fit",
            "--model",
            &p("run_ref"),
            "--input",
            &p("samples_ref"),
            "--out",
            out,
            "--steps",
            "20",
            "--set",
            "points_per_scan=128",
            "--set",
            "scans_per_group=1",
        ]);
        args.extend(strings(extra));
        args
    };
    for (tag, extra) in [("fit", &[][..]), ("codes", &["--codes-only"][..])] {
        let (reference, killed) = (format!("{tag}_ref"), tag.to_string());
        let typical = complete(&fit(&p(&reference), extra));
        hits += kill_then_finish(
            || fit(&p(&killed), extra),
            &dir.path().join(&killed),
            typical,
            &mut moments,
        );
        nothing_half_written(&dir.path().join(&killed));
        // Each scan's codes as the uninterrupted run's, and in the default fit the generated
        // weights of its own network (`model/`, whose code names are a codes.json of their own).
        let codes: Vec<PathBuf> = files(&dir.path().join(&reference))
            .into_iter()
            .filter(|f| f.ends_with("codes.json") && !f.parent().unwrap().ends_with("model"))
            .collect();
        assert_eq!(codes.len(), 4, "{tag}");
        for f in codes {
            let rel = f.strip_prefix(dir.path().join(&reference)).unwrap();
            assert_eq!(
                json_without_times(&f),
                json_without_times(&dir.path().join(&killed).join(rel)),
                "{}",
                rel.display()
            );
            let generated = rel.parent().unwrap().join("model/generated.bpk");
            let bytes = |root: &str| std::fs::read(dir.path().join(root).join(&generated)).ok();
            assert!(
                bytes(&reference) == bytes(&killed),
                "{}",
                generated.display()
            );
            assert_eq!(bytes(&killed).is_some(), extra.is_empty(), "{tag}: {rel:?}");
        }
    }
    // Each command was interrupted mid-work at least once (`kill_then_finish`).
    println!("{hits} of {} kills hit a running process", 4 * KILLS);
}
