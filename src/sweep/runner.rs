//! Executing one shard of a sweep into an output folder.
//!
//! For each run of the shard (in plan order, `jobs` at a time): skip it if
//! `OUT/<id>/complete.json` exists; otherwise clear what an interrupted
//! attempt left (unless resuming), write `config.toml`, call the executor,
//! and on success write the marker atomically last (temp file + rename). A
//! failure (error or panic) is written to `error.txt` and does not stop the
//! other runs. A stop on request (`crate::stop`) starts no further run: the
//! running ones save their checkpoints and the shard ends with
//! `Error::Stopped`. Shards coordinate through nothing but these files.

use super::executor::{RunContext, RunExecutor};
use super::plan::{Plan, RunSpec};
use super::shard::Shard;
use super::{fnv1a64, Marker, ERROR_FILE, MARKER, PLAN_COPY, RUNS_FILE};
use crate::fsio::{write_atomic, write_json};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// How to run a shard.
#[derive(Debug, Clone)]
pub struct SweepOptions {
    /// Output folder (one sub-folder per run).
    pub out: PathBuf,
    /// Which runs this process takes.
    pub shard: Shard,
    /// Runs executed concurrently in this process (≥ 1).
    pub jobs: usize,
    /// Total worker threads, split between the jobs (0 = all cores).
    pub threads: usize,
    /// Hand an incomplete run folder to the executor with `resume = true`
    /// instead of clearing it and starting over.
    pub resume_incomplete: bool,
    /// Draw a progress bar (on a terminal).
    pub progress: bool,
}

/// What happened to one run.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Already complete before this process started.
    Skipped,
    /// Finished now.
    Done { wall_s: f64 },
    /// Failed; the message is also in `error.txt`.
    Failed(String),
    /// Stopped on request (`crate::stop`), its checkpoint saved; no
    /// `error.txt`.
    Stopped(String),
}

/// The outcome of a whole shard, in plan order.
#[derive(Debug, Clone, Default)]
pub struct SweepOutcome {
    pub runs: Vec<(String, Outcome)>,
}

impl SweepOutcome {
    fn count(&self, f: impl Fn(&Outcome) -> bool) -> usize {
        self.runs.iter().filter(|(_, o)| f(o)).count()
    }
    pub fn done(&self) -> usize {
        self.count(|o| matches!(o, Outcome::Done { .. }))
    }
    pub fn skipped(&self) -> usize {
        self.count(|o| matches!(o, Outcome::Skipped))
    }
    pub fn failed(&self) -> usize {
        self.count(|o| matches!(o, Outcome::Failed(_)))
    }
}

/// Whether a run folder holds a completion marker that names it and an
/// `eval.json` that reads: a damaged one (a truncated or emptied file) makes
/// the run incomplete, to be run again, not a report's parse error.
pub fn is_complete(dir: &Path) -> bool {
    let named = |m: &Marker| dir.file_name().is_some_and(|n| *n == *m.id);
    crate::fsio::read_json::<Marker>(&dir.join(MARKER)).is_ok_and(|m| named(&m))
        && crate::pipeline::evaluate::read_eval(dir).is_ok()
}

/// Whether a complete run's marker records another effective config than `spec`'s.
fn is_stale(spec: &RunSpec, dir: &Path) -> bool {
    let recorded = crate::fsio::read_json::<Marker>(&dir.join(MARKER)).ok();
    let now = format!("{:016x}", fnv1a64(spec.config.to_toml().as_bytes()));
    recorded.is_some_and(|m| m.config_fnv1a64 != now)
}

/// Record the plan and its expansion in `out` (same bytes from every shard).
fn write_plan_files(plan: &Plan, runs: &[RunSpec], out: &Path) -> Result<()> {
    let listing = serde_json::to_string_pretty(&runs)? + "\n";
    let runs_path = out.join(RUNS_FILE);
    if let Ok(old) = std::fs::read_to_string(&runs_path) {
        if old != listing {
            eprintln!(
                "warning: {} lists a different plan expansion; replacing it (completed runs are kept: ids are content-derived)",
                runs_path.display()
            );
        }
    }
    write_atomic(&runs_path, listing.as_bytes())
        .with_context(|| format!("writing {}", runs_path.display()))?;
    let copy = format!(
        "# Copy of {} (written by `batchsim sweep`).\n{}",
        plan.origin, plan.text
    );
    let plan_path = out.join(PLAN_COPY);
    write_atomic(&plan_path, copy.as_bytes())
        .with_context(|| format!("writing {}", plan_path.display()))
}

/// Run this shard's runs of `runs` (the full expansion of `plan`) with `exec`.
pub fn run_sweep(
    plan: &Plan,
    runs: &[RunSpec],
    opts: &SweepOptions,
    exec: &dyn RunExecutor,
) -> Result<SweepOutcome> {
    crate::fsio::create_dir_all(&opts.out)?;
    write_plan_files(plan, runs, &opts.out)?;
    let mine: Vec<&RunSpec> = runs
        .iter()
        .filter(|r| opts.shard.contains(r.index))
        .collect();
    let jobs = opts.jobs.clamp(1, mine.len().max(1));
    let total_threads = if opts.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        opts.threads
    };
    let threads = (total_threads / jobs).max(1);
    check_memory(&mine, jobs, exec)?;

    let pb = if opts.progress {
        ProgressBar::new(mine.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    pb.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} runs {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    pb.set_message(format!(
        "(shard {}, {jobs} jobs × {threads} threads)",
        opts.shard
    ));
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Outcome>>> = Mutex::new(vec![None; mine.len()]);
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| loop {
                if crate::stop::requested().is_some() {
                    break;
                }
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(spec) = mine.get(k) else { break };
                let outcome = run_one(spec, &opts.out, threads, opts.resume_incomplete, exec);
                let line = summary_line(spec, &opts.out, &outcome, k + 1, mine.len());
                pb.suspend(|| println!("{line}"));
                pb.inc(1);
                results.lock().expect("no panics while locked")[k] = Some(outcome);
            });
        }
    });
    pb.finish_and_clear();
    let results = results.into_inner().expect("no panics while locked");
    let unfinished = |o: &&Option<Outcome>| matches!(o, None | Some(Outcome::Stopped(_)));
    let left = results.iter().filter(unfinished).count();
    if let Some(signal) = crate::stop::requested() {
        if left > 0 {
            let what = format!(
                "{left} of this shard's {} runs not finished (a stopped run keeps its last \
                 checkpoint); the same command with --resume-incomplete continues them",
                mine.len()
            );
            return Err(crate::Error::Stopped { signal, what }.into());
        }
    }
    Ok(SweepOutcome {
        runs: mine
            .iter()
            .zip(results)
            .map(|(r, o)| (r.id.clone(), o.expect("every run visited")))
            .collect(),
    })
}

/// Refuse a sweep whose `jobs` largest runs of `mine`, which may run at
/// once, do not fit in the memory available (before any run starts).
fn check_memory(mine: &[&RunSpec], jobs: usize, exec: &dyn RunExecutor) -> Result<()> {
    let mut need: Vec<(u64, &RunSpec, String)> = mine
        .iter()
        .map(|r| {
            let (bytes, what) = exec.memory(r);
            (bytes, *r, what)
        })
        .collect();
    need.sort_by_key(|n| std::cmp::Reverse(n.0));
    let items: Vec<crate::mem::Item> = need
        .iter()
        .take(jobs)
        .map(|(bytes, r, what)| crate::mem::Item::new(format!("run {} ({what})", r.id), *bytes))
        .collect();
    crate::mem::ensure_fits(&items).with_context(|| {
        format!(
            "{} of this shard's runs at once (--jobs {jobs})",
            items.len()
        )
    })
}

/// One run, start to marker; never returns an error (failures become `Failed`).
fn run_one(
    spec: &RunSpec,
    out: &Path,
    threads: usize,
    resume_incomplete: bool,
    exec: &dyn RunExecutor,
) -> Outcome {
    let dir = out.join(&spec.id);
    if is_complete(&dir) {
        return Outcome::Skipped;
    }
    // Another process writing this run keeps it: no clearing, no error file.
    let lock = crate::fsio::create_dir_all(&dir).and_then(|()| crate::lock::RunLock::take(&dir));
    let _lock = match lock {
        Ok(l) => l,
        Err(e) => return Outcome::Failed(e.to_string()),
    };
    // The writer that held the lock may have finished the run meanwhile.
    if is_complete(&dir) {
        return Outcome::Skipped;
    }
    let start = Instant::now();
    let attempt = || -> Result<()> {
        // Only a folder with a checkpoint can continue; one stopped before
        // its first checkpoint starts again. The folder itself stays (its
        // lock is on it): only what it holds is cleared.
        let resume = resume_incomplete && dir.join(crate::sac::trainer::CHECKPOINT).is_file();
        if !resume {
            clear(&dir).with_context(|| format!("clearing incomplete {}", dir.display()))?;
        }
        let _ = std::fs::remove_file(dir.join(ERROR_FILE));
        let cfg_text = spec.config.to_toml();
        // A resumed run keeps the config.toml it was started with, so that the
        // trainer refuses a config the plan no longer gives (an edited base
        // file keeps the run id, which hashes the overrides).
        let cfg_path = dir.join("config.toml");
        if !(resume && cfg_path.is_file()) {
            write_atomic(&cfg_path, cfg_text.as_bytes())?;
        }
        let ctx = RunContext {
            dir: &dir,
            threads,
            resume,
        };
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| exec.run(spec, &ctx))) {
            Ok(r) => r?,
            Err(p) => {
                let msg = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "unknown payload".into());
                anyhow::bail!("panicked: {msg}");
            }
        }
        anyhow::ensure!(
            dir.join("eval.json").is_file(),
            "the executor wrote no eval.json"
        );
        let marker = Marker {
            id: spec.id.clone(),
            index: spec.index,
            approach: spec.approach.name().into(),
            seed: spec.seed,
            axes: spec.axes.clone(),
            config_fnv1a64: format!("{:016x}", fnv1a64(cfg_text.as_bytes())),
        };
        Ok(write_json(&dir.join(MARKER), &marker)?)
    };
    match attempt() {
        Ok(()) => Outcome::Done {
            wall_s: start.elapsed().as_secs_f64(),
        },
        // A stop on request (its checkpoint saved) is no failure; a real
        // failure during one still gets its error file.
        Err(e) if matches!(e.downcast_ref(), Some(crate::Error::Stopped { .. })) => {
            Outcome::Stopped(format!("{e:#}"))
        }
        Err(e) => {
            let msg = format!("{e:#}");
            let _ = std::fs::create_dir_all(&dir);
            let _ = write_atomic(&dir.join(ERROR_FILE), format!("{msg}\n").as_bytes());
            Outcome::Failed(msg)
        }
    }
}

/// Remove everything `dir` holds, leaving the folder.
fn clear(dir: &Path) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            std::fs::remove_dir_all(&path)?;
        } else {
            std::fs::remove_file(&path)?;
        }
    }
    Ok(())
}

/// `[k/n] id: ok in 12.3 s — success 0.930, cost 0.0110 USD` (one line per run).
fn summary_line(spec: &RunSpec, out: &Path, outcome: &Outcome, k: usize, n: usize) -> String {
    let head = format!("[{k}/{n}] {}", spec.id);
    match outcome {
        Outcome::Skipped if is_stale(spec, &out.join(&spec.id)) => format!(
            "{head}: already complete, skipped — warning: it was made with another effective \
             config (base file or defaults changed); delete its folder to redo it"
        ),
        Outcome::Skipped => format!("{head}: already complete, skipped"),
        Outcome::Failed(msg) => format!("{head}: FAILED: {}", msg.lines().next().unwrap_or("")),
        Outcome::Stopped(msg) => format!("{head}: {}", msg.lines().next().unwrap_or("")),
        Outcome::Done { wall_s } => {
            let mut line = format!("{head}: ok in {wall_s:.1} s");
            if let Ok(e) = crate::pipeline::evaluate::read_eval(&out.join(&spec.id)) {
                let (s, c) = (e.table.success_rate, e.table.cost_combined_usd);
                line.push_str(&format!(" — success {s:.3}, cost {c:.4} USD"));
            }
            line
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fsio::fault::{inject, STAGES};
    use crate::sweep::FakeExecutor;

    /// A fresh sweep folder for test `name`, the one run of a one-seed plan
    /// and that run's folder (not made).
    fn one_run(name: &str) -> (PathBuf, RunSpec, PathBuf) {
        let out =
            std::env::temp_dir().join(format!("batchsim-runner-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let plan = Plan::from_str("seeds = [0]\n", "t.toml", Path::new(".")).unwrap();
        let spec = plan.expand().unwrap().remove(0);
        let dir = out.join(&spec.id);
        (out, spec, dir)
    }

    /// A failed write of `eval.json` or of the marker, at any stage, fails
    /// the run naming the file and the reason, leaves no temporary file and
    /// no marker, and the next attempt completes the run.
    #[test]
    fn a_failed_eval_or_marker_write_leaves_no_temp_and_is_redone() {
        let (out, spec, dir) = one_run("fault");
        let spec = &spec;
        let exec = FakeExecutor::default();
        for file in ["eval.json", MARKER] {
            for stage in STAGES {
                inject(file, stage);
                let Outcome::Failed(msg) = run_one(spec, &out, 1, false, &exec) else {
                    panic!("{file} {stage:?}: the run should fail");
                };
                assert!(
                    msg.contains(file) && msg.contains("no space left"),
                    "{file} {stage:?}: {msg}"
                );
                assert!(!is_complete(&dir), "{file} {stage:?}");
                for e in std::fs::read_dir(&dir).unwrap() {
                    let name = e.unwrap().file_name().to_string_lossy().into_owned();
                    assert!(
                        !crate::fsio::is_temp_name(&name),
                        "{file} {stage:?}: {name}"
                    );
                }
                assert!(dir.join(ERROR_FILE).is_file());
            }
        }
        assert!(matches!(
            run_one(spec, &out, 1, false, &exec),
            Outcome::Done { .. }
        ));
        assert!(is_complete(&dir) && !dir.join(ERROR_FILE).exists());
        std::fs::remove_dir_all(&out).unwrap();
    }

    /// Records whether it was asked to resume, then runs the fake.
    struct Resumes(Mutex<Vec<bool>>, FakeExecutor);

    impl RunExecutor for Resumes {
        fn memory(&self, spec: &RunSpec) -> (u64, String) {
            self.1.memory(spec)
        }
        fn run(&self, spec: &RunSpec, ctx: &RunContext<'_>) -> Result<()> {
            self.0.lock().unwrap().push(ctx.resume);
            self.1.run(spec, ctx)
        }
    }

    /// A damaged marker or eval.json makes a run incomplete (it is run
    /// again, not skipped), and `--resume-incomplete` resumes only a folder
    /// with a checkpoint: one stopped before its first starts afresh.
    #[test]
    fn damaged_runs_are_redone_and_only_checkpointed_ones_resume() {
        let (out, spec, dir) = one_run("redo");
        let spec = &spec;
        let exec = Resumes(Mutex::new(Vec::new()), FakeExecutor::default());
        assert!(matches!(
            run_one(spec, &out, 1, true, &exec),
            Outcome::Done { .. }
        ));
        assert!(is_complete(&dir));
        for (file, text) in [
            (MARKER, ""),
            (MARKER, "{\"id\": \"other\""),
            ("eval.json", "{\"epi"),
        ] {
            let keep = std::fs::read(dir.join(file)).unwrap();
            std::fs::write(dir.join(file), text).unwrap();
            assert!(!is_complete(&dir), "{file} {text:?}");
            assert!(matches!(
                run_one(spec, &out, 1, true, &exec),
                Outcome::Done { .. }
            ));
            assert_eq!(
                std::fs::read(dir.join(file)).unwrap(),
                keep,
                "{file} rewritten"
            );
        }
        // A stopped run: no marker; without a checkpoint it starts afresh,
        // with one it resumes.
        std::fs::remove_file(dir.join(MARKER)).unwrap();
        assert!(matches!(
            run_one(spec, &out, 1, true, &exec),
            Outcome::Done { .. }
        ));
        std::fs::remove_file(dir.join(MARKER)).unwrap();
        std::fs::write(dir.join(crate::sac::trainer::CHECKPOINT), "x").unwrap();
        assert!(matches!(
            run_one(spec, &out, 1, true, &exec),
            Outcome::Done { .. }
        ));
        let resumed = exec.0.lock().unwrap().clone();
        assert_eq!(resumed, vec![false, false, false, false, false, true]);
        std::fs::remove_dir_all(&out).unwrap();
    }

    /// A run another process is writing (its folder locked) is left as it
    /// is: not cleared, no error file, reported as failed here.
    #[test]
    fn a_run_locked_by_another_writer_is_left_alone() {
        let (out, spec, dir) = one_run("lock");
        let spec = &spec;
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("training.csv"), "theirs").unwrap();
        let held = crate::lock::RunLock::take(&dir).unwrap();
        let Outcome::Failed(msg) = run_one(spec, &out, 1, false, &FakeExecutor::default()) else {
            panic!("a locked run should not run");
        };
        assert!(msg.contains("another batchsim process"), "{msg}");
        assert_eq!(
            std::fs::read_to_string(dir.join("training.csv")).unwrap(),
            "theirs"
        );
        assert!(!dir.join(ERROR_FILE).exists());
        drop(held);
        assert!(matches!(
            run_one(spec, &out, 1, false, &FakeExecutor::default()),
            Outcome::Done { .. }
        ));
        assert!(
            !dir.join("training.csv").exists(),
            "an incomplete run is cleared"
        );
        std::fs::remove_dir_all(&out).unwrap();
    }
}
