//! Smoke tests of the real `batchsim train` binary (issue 4): a short run
//! writes its folder (with `resume.bin`), its checkpoint evaluates, resume
//! continues it from the saved state and config without a warning (and
//! refuses to change a setting), and a
//! checkpoint of another approach is refused with both shapes named; the
//! same run with `sac.batch_norm` on evaluates and is refused without it.

#[allow(dead_code)] // its scratch folders are not used here
mod common;

use common::SMALL_TRAIN;
use std::path::Path;
use std::process::Command;

fn batchsim(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_batchsim"))
        .args(args)
        .output()
        .expect("run batchsim")
}

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("batchsim-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn train(dir: &Path, steps: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["train", "--steps", steps, "--out", dir.to_str().unwrap()];
    args.extend_from_slice(SMALL_TRAIN);
    args.extend_from_slice(extra);
    batchsim(&args)
}

#[test]
fn short_training_run_then_eval_and_resume() {
    let dir = tmpdir("smoke");
    let out = train(&dir, "2000", &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "config.toml",
        "training.csv",
        "checkpoint.safetensors",
        "resume.bin",
        "best.safetensors",
        "validation.csv",
    ] {
        assert!(dir.join(f).exists(), "missing {f}");
    }
    // One validation (the end of the run; the 25 000-step grid is not reached).
    let val = std::fs::read_to_string(dir.join("validation.csv")).unwrap();
    let rows: Vec<&str> = val.lines().collect();
    assert_eq!(rows.len(), 2, "{val}");
    assert!(
        rows[1].starts_with("2000,200,") && rows[1].ends_with(",1"),
        "{val}"
    );
    let csv = std::fs::read_to_string(dir.join("training.csv")).unwrap();
    assert!(
        csv.starts_with("env_step,episodes,episodic_reward"),
        "{csv}"
    );
    // The checkpoint evaluates as a deterministic policy.
    let ev = batchsim(&[
        "eval",
        "--checkpoint",
        dir.to_str().unwrap(),
        "--episodes",
        "50",
        "--envs",
        "16",
        "--json",
        "--quiet",
    ]);
    assert!(
        ev.status.success(),
        "{}",
        String::from_utf8_lossy(&ev.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&ev.stdout).unwrap();
    assert_eq!(j["episodes"].as_u64(), Some(50));
    // A run folder is evaluated with its validated best.
    let policy = j["run"]["policy"].as_str().unwrap();
    assert!(policy.ends_with("best.safetensors"), "{policy}");
    // A resume that would change a setting is refused, naming it, and
    // leaves the run folder's config as it was.
    let saved = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let changed = train(&dir, "3000", &["--resume", "--set", "phev.mass=2000"]);
    assert_eq!(changed.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&changed.stderr);
    assert!(msg.contains("phev.mass") && msg.contains("2000"), "{msg}");
    assert_eq!(
        std::fs::read_to_string(dir.join("config.toml")).unwrap(),
        saved
    );
    // A resume below the steps trained, or from a folder whose config.toml
    // is gone or emptied (it would read as the defaults), is refused.
    let d = dir.to_str().unwrap();
    let resume = |steps: &str| batchsim(&["train", "--steps", steps, "--out", d, "--resume"]);
    let refused = |o: std::process::Output, want: &str| {
        let msg = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.code() == Some(2) && msg.contains(want), "{msg}");
    };
    refused(resume("1000"), "it has trained 2000 env steps already");
    let cfg = dir.join("config.toml");
    std::fs::write(&cfg, "").unwrap();
    refused(resume("3000"), "has no [geometry] section");
    std::fs::remove_file(&cfg).unwrap();
    refused(resume("3000"), "but no config.toml");
    std::fs::write(&cfg, &saved).unwrap();
    // Resume continues past the previous step count under the run's own
    // config, without repeating its options.
    let out = batchsim(&[
        "train", "--steps", "3000", "--out", d, "--resume", "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let resumed = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert_eq!(resumed, saved.replace("steps = 2000", "steps = 3000"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("not bit-identical"), "{err}");
    let csv2 = std::fs::read_to_string(dir.join("training.csv")).unwrap();
    let last: u64 = csv2
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(last >= 2900, "{csv2}");
    // A co-opt checkpoint is refused for seq-accel, naming both shapes.
    let bad = batchsim(&[
        "eval",
        "--checkpoint",
        dir.to_str().unwrap(),
        "--approach",
        "seq-accel",
        "--episodes",
        "5",
        "--quiet",
        "--config",
        "configs/paper.toml",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&bad.stderr);
    assert!(msg.contains("co-opt") && msg.contains("seq-accel"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_without_checkpoint_says_so() {
    let dir = tmpdir("noresume");
    let out = train(&dir, "1000", &["--resume"]);
    assert_eq!(out.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(
        msg.contains("resume") && msg.contains("checkpoint"),
        "{msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn same_seed_same_checkpoint_for_one_and_two_threads() {
    let a = tmpdir("t1");
    let b = tmpdir("t2");
    let oa = train(&a, "1500", &["--threads", "1"]);
    let ob = train(&b, "1500", &["--threads", "2"]);
    assert!(oa.status.success() && ob.status.success());
    let ca = std::fs::read(a.join("checkpoint.safetensors")).unwrap();
    let cb = std::fs::read(b.join("checkpoint.safetensors")).unwrap();
    assert!(ca == cb, "checkpoints differ between 1 and 2 threads");
    for f in ["best.safetensors", "validation.csv"] {
        let (fa, fb) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(fa == fb, "{f} differs between 1 and 2 threads");
    }
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn short_training_run_with_batch_norm_then_eval() {
    let dir = tmpdir("bn");
    let out = train(&dir, "2000", &["--set", "sac.batch_norm=true"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cfg = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(cfg.contains("batch_norm = true"), "{cfg}");
    let eval = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--checkpoint",
            dir.to_str().unwrap(),
            "--episodes",
            "20",
            "--envs",
            "16",
            "--json",
            "--quiet",
        ];
        args.extend_from_slice(extra);
        batchsim(&args)
    };
    // The run folder's config.toml has batch norm on: the checkpoint evaluates.
    let ev = eval(&[]);
    assert!(
        ev.status.success(),
        "{}",
        String::from_utf8_lossy(&ev.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&ev.stdout).unwrap();
    assert_eq!(j["episodes"].as_u64(), Some(20));
    // With batch norm switched off it is refused, naming the difference.
    let bad = eval(&["--set", "sac.batch_norm=false"]);
    assert_eq!(bad.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&bad.stderr);
    assert!(msg.contains("sac.batch_norm = true"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `bench sac --json` reports the issue's keys for both paths, with and
/// without batch norm, on the asked thread count, and the figures are
/// consistent with each other.
#[test]
fn bench_sac_json_has_the_issue_keys() {
    for (bn, threads) in [(false, "1"), (true, "2")] {
        let mut args = vec![
            "bench",
            "sac",
            "--iters",
            "4",
            "--json",
            "--threads",
            threads,
        ];
        if bn {
            args.push("--batch-norm");
        }
        let out = batchsim(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let j: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
        let num = |k: &str| j[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {j}"));
        let (fused, candle) = (num("fused_us_per_update"), num("candle_us_per_update"));
        assert!(fused > 0.0 && candle > 0.0);
        assert!((num("speedup") - candle / fused).abs() < 1e-9 * num("speedup"));
        // The fastest block is no slower than the median one.
        let (ff, cf) = (
            num("fused_us_per_update_fastest_block"),
            num("candle_us_per_update_fastest_block"),
        );
        assert!(ff > 0.0 && ff <= fused && cf > 0.0 && cf <= candle, "{j}");
        assert!(num("inference_256_us") > 0.0 && num("inference_4096_us") > 0.0);
        assert_eq!(j["batch_norm"].as_bool(), Some(bn));
        assert_eq!(j["threads"].to_string(), threads, "{j}");
    }
}

/// `batchsim bench env --json`: the step count rounded up to whole batches,
/// and the buffers' share of the step, which is zero without buffers; the
/// JSON is exactly the library's typed report (unknown or missing keys fail
/// to parse); `--envs 0` is a usage error, not a hang.
#[test]
fn bench_env_json_has_the_rate_and_the_buffer_split() {
    use batchsim::pipeline::bench::BenchEnvReport;
    let run = |extra: &[&str]| -> BenchEnvReport {
        let mut args = vec![
            "bench",
            "env",
            "--envs",
            "64",
            "--steps",
            "6000",
            "--threads",
            "2",
            "--json",
        ];
        args.extend_from_slice(extra);
        let out = batchsim(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).expect("the typed bench env report")
    };
    let j = run(&[]);
    // 6000 steps round up to 94 batches of 64.
    assert_eq!(j.env_steps, 94 * 64, "{j:?}");
    assert!(j.env_steps_per_s > 0.0 && j.episodes > 0);
    let f = j.buffer_fraction_of_step;
    assert!(j.buffer_core_s > 0.0 && f > 0.0 && f < 1.0, "{j:?}");
    // 94 batches in windows of ten: nine full ones and a last of four, each
    // rate positive, ordered min ≤ median ≤ max.
    let w = &j.windows;
    assert_eq!(w.count, 10, "{j:?}");
    let (lo, med, hi) = (
        w.min_env_steps_per_s,
        w.median_env_steps_per_s,
        w.max_env_steps_per_s,
    );
    assert!(0.0 < lo && lo <= med && med <= hi, "{j:?}");
    assert!(j.phases.is_none(), "phases only with --phases: {j:?}");
    #[cfg(target_arch = "x86_64")]
    for g in [j.probe_ghz.before, j.probe_ghz.after] {
        let g = g.expect("a probe reading on x86-64");
        assert!((0.3..7.0).contains(&g), "probe_ghz = {g}: {j:?}");
    }
    let j0 = run(&["--set", "traffic.buffer_s=0"]);
    assert_eq!(j0.buffer_core_s, 0.0, "{j0:?}");
    // --phases: a second pass of the same length, every phase charged; the
    // shares of the step and what they leave add up to one, and without
    // buffers the buffer phase gets nothing.
    for (j, buffers) in [
        (run(&["--phases"]), true),
        (run(&["--phases", "--set", "traffic.buffer_s=0"]), false),
    ] {
        let ph = j.phases.as_ref().expect("phases with --phases");
        assert_eq!(ph.env_steps, 94 * 64, "{j:?}");
        assert!(ph.env_steps_per_s > 0.0 && ph.ticks_per_s > 1e6, "{j:?}");
        let mut sum = ph.unaccounted_fraction;
        for name in ["powertrain", "traffic", "observe", "buffer", "reset"] {
            let (ns, share) = (ph.core_ns_per_env_step[name], ph.fraction_of_step[name]);
            let expect_time = name != "buffer" || buffers;
            assert_eq!(ns > 0.0 && share > 0.0, expect_time, "{name}: {j:?}");
            assert!(share < 1.0, "{name}: {j:?}");
            sum += share;
        }
        assert!((sum - 1.0).abs() < 1e-9, "{sum}: {j:?}");
    }
    // The default schedule for constant:A is block-major; lockstep takes
    // the same steps, so it ends the same episodes the same way.
    let lock = run(&["--schedule", "lockstep"]);
    assert_eq!(j.schedule, "blocks", "{j:?}");
    assert_eq!(lock.schedule, "lockstep", "{lock:?}");
    assert!(lock.policy_s > 0.0 && j.policy_s == 0.0);
    let outcome =
        |r: &BenchEnvReport| (r.env_steps, r.episodes, r.collisions, r.stops, r.successes);
    assert_eq!(outcome(&lock), outcome(&j));
    assert_eq!(lock.windows.count, 10, "{lock:?}");
    let out = batchsim(&["bench", "env", "--envs", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--envs"));
    // `random` draws from one stream over the batch: lockstep only.
    let out = batchsim(&["bench", "env", "--policy", "random", "--schedule", "blocks"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--schedule lockstep") && err.contains("idm"),
        "{err}"
    );
}

/// One writer per run folder: a second `train` on a folder another one is
/// writing is refused (exit 2, naming the folder) and leaves it alone.
#[test]
fn a_second_train_on_a_folder_in_use_is_refused() {
    let dir = tmpdir("locked");
    let d = dir.to_str().unwrap();
    let mut first = Command::new(env!("CARGO_BIN_EXE_batchsim"))
        .args(["train", "--steps", "10000000", "--out", d])
        .args(SMALL_TRAIN)
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start the first train");
    // config.toml is written while the lock is held.
    let t = std::time::Instant::now();
    while !dir.join("config.toml").is_file() {
        assert!(
            t.elapsed().as_secs() < 60,
            "the first train wrote no config.toml"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let second = train(&dir, "2000", &[]);
    first.kill().unwrap();
    first.wait().unwrap();
    let msg = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{msg}");
    assert!(
        msg.contains("being written by another batchsim process") && msg.contains(d),
        "{msg}"
    );
}
