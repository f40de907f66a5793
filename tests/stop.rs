//! A stop on request (`batchsim::stop`), as a scheduler asks for it: SIGTERM
//! to a running `train` saves its checkpoint and `resume.bin` and exits with
//! 143 (as the signal would have), and `train --resume` then ends with the
//! very files of a run that was never stopped; a sweep stopped so starts no
//! further run, exits 143, and `--resume-incomplete` finishes it with the
//! results of a sweep that was never stopped.

#![cfg(unix)]

mod common;

use common::SMALL_TRAIN;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn tmpdir(name: &str) -> common::Tmp {
    common::tmp("stop", name)
}

fn train(dir: &Path, steps: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_batchsim"));
    c.args(["train", "--steps", steps, "--out", dir.to_str().unwrap()])
        .args(SMALL_TRAIN)
        .args(extra);
    c
}

fn ok(out: Output) -> Output {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Wait until one of the run folders `dirs()` has a training.csv row.
fn wait_for_a_row(dirs: impl Fn() -> Vec<PathBuf>) {
    let t = Instant::now();
    let logged = |d: &PathBuf| {
        std::fs::read_to_string(d.join("training.csv")).is_ok_and(|t| t.lines().count() >= 2)
    };
    while !dirs().iter().any(logged) {
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "no training.csv row"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// SIGTERM to `child`, which must then exit with 143; its output.
fn sigterm(child: Child) -> String {
    // SAFETY: a plain kill(2) of our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let out = child.wait_with_output().unwrap();
    let msg = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(out.status.code(), Some(143), "{msg}");
    msg
}

/// training.csv without its wall-clock column (steps per second).
fn training_rows(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("training.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&k| !header[k].contains("per_s"))
        .collect();
    assert!(
        keep.len() < header.len(),
        "no wall-clock column in {header:?}"
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&k| f[k]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

#[test]
fn sigterm_saves_the_run_and_a_resume_ends_as_an_unstopped_run() {
    const STEPS: &str = "60000";
    let straight = tmpdir("straight");
    ok(train(&straight, STEPS, &[]).output().unwrap());

    // The same run with a far larger budget, stopped once it has trained
    // its first 10 000 steps (training.csv's first row), well past the
    // start of the updates.
    let stopped = tmpdir("stopped");
    let child = train(&stopped, "10000000", &[])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_a_row(|| vec![stopped.to_path_buf()]);
    let msg = sigterm(child);
    assert!(
        msg.contains("stopped by SIGTERM") && msg.contains("--resume"),
        "{msg}"
    );
    assert!(!msg.contains("error"), "{msg}");
    for f in ["checkpoint.safetensors", "resume.bin", "training.csv"] {
        assert!(stopped.join(f).is_file(), "missing {f}: {msg}");
    }
    let at: u64 = msg
        .split("env step ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no env step in {msg}"));
    assert!(
        (10_000..60_000).contains(&at),
        "stopped at env step {at}: {msg}"
    );

    // Continued to the straight run's budget: the same files.
    ok(train(&stopped, STEPS, &["--resume"]).output().unwrap());
    for f in [
        "checkpoint.safetensors",
        "best.safetensors",
        "validation.csv",
    ] {
        let (a, b) = (
            std::fs::read(straight.join(f)).unwrap(),
            std::fs::read(stopped.join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs after the stop at env step {at}");
    }
    let rows = training_rows(&straight);
    assert!(!rows.is_empty());
    assert_eq!(rows, training_rows(&stopped));
}

/// The run folders of a sweep's output (its sub-folders), sorted.
fn run_dirs(out: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    v
}

#[test]
fn a_stopped_sweep_starts_no_further_run_and_resumes_to_the_same_results() {
    let d = tmpdir("sweep");
    let plan = d.join("plan.toml");
    let base = d.join("base.toml");
    std::fs::write(&base, "[reward]\nw_j = 0.1\n").unwrap();
    std::fs::write(
        &plan,
        "base = \"base.toml\"\napproaches = [\"co-opt\"]\nseeds = [0, 1]\n[set]\n\"run.steps\" = 40000\n\
         \"run.envs\" = 16\n\"sac.learning_starts\" = 512\n\"sac.batch_size\" = 64\n\
         \"traffic.warmup_s\" = 5\n\"run.validate_episodes\" = 200\n\
         [eval]\nsteps = 2000\nepisodes = 10\nenvs = 8\n",
    )
    .unwrap();
    let sweep = |out: &Path, extra: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_batchsim"));
        c.args([
            "sweep",
            plan.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--jobs", "1", "--quiet"])
        .args(extra)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("JOB_COMPLETION_INDEX")
        .env_remove("BATCHSIM_SWEEP_FAKE");
        c
    };
    let (straight, stopped) = (d.join("straight"), d.join("stopped"));
    ok(sweep(&straight, &[]).output().unwrap());

    let child = sweep(&stopped, &[])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The first run's first training.csv row.
    wait_for_a_row(|| match stopped.is_dir() {
        true => run_dirs(&stopped),
        false => Vec::new(),
    });
    let msg = sigterm(child);
    assert!(msg.contains("--resume-incomplete"), "{msg}");
    // One run started and stopped with its checkpoint, no error file and no
    // marker; the second never started.
    let runs = run_dirs(&stopped);
    assert_eq!(runs.len(), 1, "{runs:?}: {msg}");
    assert!(runs[0].join("resume.bin").is_file(), "{msg}");
    for f in ["error.txt", "complete.json"] {
        assert!(!runs[0].join(f).exists(), "{f}: {msg}");
    }

    // A base config edited meanwhile (the run ids stay: they hash the
    // overrides) is refused for the stopped run, which is left to resume.
    std::fs::write(&base, "[reward]\nw_j = 0.2\n").unwrap();
    // (Shard 0/2 is the stopped run alone: the other would start afresh.)
    let changed = sweep(&stopped, &["--resume-incomplete", "--shard", "0/2"])
        .output()
        .unwrap();
    let msg = String::from_utf8_lossy(&changed.stdout);
    assert_eq!(changed.status.code(), Some(1), "{msg}");
    assert!(msg.contains("reward.w_j"), "{msg}");
    assert!(runs[0].join("resume.bin").is_file(), "{msg}");
    std::fs::write(&base, "[reward]\nw_j = 0.1\n").unwrap();
    ok(sweep(&stopped, &["--resume-incomplete"]).output().unwrap());
    let (a, b) = (run_dirs(&straight), run_dirs(&stopped));
    assert_eq!(a.len(), 2);
    assert_eq!(
        a.iter().map(|p| p.file_name()).collect::<Vec<_>>(),
        b.iter().map(|p| p.file_name()).collect::<Vec<_>>()
    );
    for (ra, rb) in a.iter().zip(&b) {
        for f in [
            "eval.json",
            "best.safetensors",
            "checkpoint.safetensors",
            "validation.csv",
        ] {
            let same = std::fs::read(ra.join(f)).unwrap() == std::fs::read(rb.join(f)).unwrap();
            assert!(same, "{} differs in {}", f, rb.display());
        }
    }
}
