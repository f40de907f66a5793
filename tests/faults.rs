//! Faults of a real `batchsim` process (issue 34): a training killed with
//! SIGKILL after its first interval checkpoint and resumed, and one that
//! filled its disk (a 3 MB tmpfs, when the test runs as root) and was
//! resumed elsewhere, equal an uninterrupted run byte for byte; a flipped
//! byte in `resume.bin` or in a checkpoint is refused (exit 2, naming the
//! file); impossible sizes exit 2 at once; the Kubernetes manifest's shard
//! variables cover every run of its plan exactly once.

mod common;

use batchsim::sac::checkpoint::read_meta;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn batchsim() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_batchsim"));
    for k in [
        "SLURM_ARRAY_TASK_ID",
        "JOB_COMPLETION_INDEX",
        "BATCHSIM_SHARDS",
        "BATCHSIM_SWEEP_FAKE",
        "BATCHSIM_NO_MEM_CHECK",
    ] {
        c.env_remove(k);
    }
    c
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A run of a few seconds with interval checkpoints and validations every
/// 12 000 steps (three saves in all) and a wrapped-around replay buffer.
const STEPS: &str = "36000";
const RUN: &[&str] = &[
    "--envs",
    "64",
    "--checkpoint-every",
    "12000",
    "--set",
    "sac.learning_starts=1000",
    "--set",
    "sac.batch_size=64",
    "--set",
    "sac.buffer_size=30000",
    "--set",
    "sac.updates_per_step=0.25",
    "--set",
    "run.validate_every=12000",
    "--set",
    "run.validate_episodes=200",
    "--set",
    "traffic.warmup_s=5",
    "--threads",
    "2",
    "--quiet",
];

fn train(dir: &Path, resume: bool) -> Command {
    let mut c = batchsim();
    c.args(["train", "--steps", STEPS, "--out", dir.to_str().unwrap()]);
    c.args(RUN);
    if resume {
        c.arg("--resume");
    }
    c.stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

fn done(c: Child) -> Output {
    c.wait_with_output().unwrap()
}

/// `training.csv` without its last (timing) column.
fn learning_columns(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("training.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

fn temps(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| batchsim::fsio::is_temp_name(n))
        .collect()
}

/// Checkpoints, resume state, validation log and learning columns of `b`
/// equal `a`'s, byte for byte; no temporary file is left.
fn assert_same_run(a: &Path, b: &Path, what: &str) {
    for f in [
        "checkpoint.safetensors",
        "best.safetensors",
        "resume.bin",
        "validation.csv",
    ] {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(x == y, "{what}: {f} differs from the uninterrupted run's");
    }
    assert_eq!(
        learning_columns(a),
        learning_columns(b),
        "{what}: training.csv"
    );
    assert!(temps(b).is_empty(), "{what}: {:?}", temps(b));
    assert!(!b.join("resume.next.bin").exists(), "{what}");
}

fn ckpt_step(dir: &Path) -> Option<u64> {
    let (_, meta) = read_meta(&dir.join("checkpoint.safetensors")).ok()?;
    meta.get("train.env_step")?.parse().ok()
}

/// A tmpfs of `size` at `dir` (the test runs as root), unmounted on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Option<Self> {
        std::fs::create_dir_all(dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmpfs(dir.to_path_buf()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

#[test]
fn killed_and_disk_full_runs_resume_byte_for_byte() {
    let d = common::tmp("faults", "kill");
    let (straight, killed, full) = (d.join("straight"), d.join("killed"), d.join("full"));
    let t0 = Instant::now();
    let s = train(&straight, false).spawn().unwrap();
    let mut k = train(&killed, false).spawn().unwrap();
    // The disk-full run: 3 MB hold the first pair (≈ 2.3 MB with the
    // replay's 12 000 rows), not the second one's resume state.
    let disk = Tmpfs::mount(&full, "3m");
    let f = disk.as_ref().map(|_| train(&full, false).spawn().unwrap());
    if disk.is_none() {
        eprintln!("note: cannot mount a tmpfs (not root?): the disk-full part is skipped");
    }
    // SIGKILL as soon as the first interval checkpoint is in place.
    let at = loop {
        if let Some(step) = ckpt_step(&killed) {
            break step;
        }
        assert!(
            k.try_wait().unwrap().is_none(),
            "the run ended before its first checkpoint"
        );
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no checkpoint after 2 min"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    k.kill().unwrap();
    let ko = done(k);
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&ko.status),
        Some(9),
        "killed at step {at}: {}",
        text(&ko)
    );
    let so = done(s);
    assert!(so.status.success(), "{}", text(&so));
    let at_kill = ckpt_step(&killed).unwrap();
    assert!(at_kill < 36000, "killed only after the end ({at_kill})");
    let ro = train(&killed, true).output().unwrap();
    assert!(ro.status.success(), "{}", text(&ro));
    assert!(!text(&ro).contains("not bit-identical"), "{}", text(&ro));
    assert_same_run(&straight, &killed, &format!("killed after step {at_kill}"));
    if let Some(f) = f {
        let fo = done(f);
        let msg = text(&fo);
        assert_eq!(fo.status.code(), Some(2), "{msg}");
        assert!(
            msg.contains("No space left on device") && msg.contains("resume.next.bin"),
            "{msg}"
        );
        // No temporary file, and the first pair in place.
        assert!(temps(&full).is_empty(), "{:?}", temps(&full));
        assert!(!full.join("resume.next.bin").exists());
        // The first checkpoint, at the first batch past 12 000 steps.
        assert!(ckpt_step(&full).is_some_and(|s| (12000..24000).contains(&s)));
        let moved = d.join("moved");
        copy_dir(&full, &moved);
        drop(disk);
        let ro = train(&moved, true).output().unwrap();
        assert!(ro.status.success(), "{}", text(&ro));
        assert!(!text(&ro).contains("not bit-identical"), "{}", text(&ro));
        assert_same_run(&straight, &moved, "resumed after a full disk");
    }
    eprintln!(
        "kill and disk-full test: {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}

/// One flipped bit in `resume.bin`, in the checkpoint, or in the validated
/// best is refused with exit 2, naming the file and saying it is corrupt.
#[test]
fn corrupt_resume_state_and_checkpoints_are_refused() {
    let d = common::tmp("faults", "corrupt");
    let dir = d.join("run");
    let mut c = batchsim();
    c.args(["train", "--steps", "2000", "--out", dir.to_str().unwrap()])
        .args(["--envs", "16", "--set", "sac.learning_starts=512"])
        .args(["--set", "sac.batch_size=64", "--set", "traffic.warmup_s=5"])
        .args(["--set", "run.validate_episodes=200", "--quiet"]);
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let flip = |f: &str| {
        let p = dir.join(f);
        let orig = std::fs::read(&p).unwrap();
        let mut b = orig.clone();
        let k = b.len() / 2;
        b[k] ^= 0x20;
        std::fs::write(&p, &b).unwrap();
        move || std::fs::write(&p, &orig).unwrap()
    };
    let resume = || {
        batchsim()
            .args(["train", "--steps", "3000", "--out", dir.to_str().unwrap()])
            .args(["--envs", "16", "--set", "sac.learning_starts=512"])
            .args(["--set", "sac.batch_size=64", "--set", "traffic.warmup_s=5"])
            .args(["--set", "run.validate_episodes=200", "--quiet", "--resume"])
            .output()
            .unwrap()
    };
    let eval = |target: &Path| {
        batchsim()
            .args(["eval", "--checkpoint", target.to_str().unwrap()])
            .args(["--episodes", "5", "--envs", "8", "--quiet"])
            .output()
            .unwrap()
    };
    let refused = |o: &Output, file: &str| {
        let msg = text(o);
        assert_eq!(o.status.code(), Some(2), "{file}: {msg}");
        assert!(
            msg.contains(file) && msg.contains("corrupt"),
            "{file}: {msg}"
        );
    };
    let undo = flip("resume.bin");
    refused(&resume(), "resume.bin");
    undo();
    let undo = flip("checkpoint.safetensors");
    refused(&resume(), "checkpoint.safetensors");
    refused(
        &eval(&dir.join("checkpoint.safetensors")),
        "checkpoint.safetensors",
    );
    undo();
    let undo = flip("best.safetensors");
    refused(&eval(&dir), "best.safetensors");
    undo();
    // Put back, all three are used again.
    let o = eval(&dir);
    assert!(o.status.success(), "{}", text(&o));
    let o = resume();
    assert!(o.status.success(), "{}", text(&o));
}

/// Sizes no machine has exit 2 at once, naming the option and both
/// figures, before anything is allocated (an allocation of this size would
/// abort or take the machine's memory instead).
#[test]
fn impossible_sizes_exit_2_at_once() {
    let d = common::tmp("faults", "sizes");
    let plan = d.join("plan.toml");
    std::fs::write(
        &plan,
        "seeds = [0]\n[set]\n\"run.envs\" = 10000000\n\"sac.buffer_size\" = 1000000000\n",
    )
    .unwrap();
    let p = plan.to_str().unwrap();
    let out = d.join("out");
    let o_s = out.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["bench", "env", "--envs", "1000000000000"], "--envs"),
        (
            vec!["eval", "--policy", "idm", "--envs", "1000000000000"],
            "--envs",
        ),
        (
            vec![
                "train",
                "--envs",
                "10000000",
                "--set",
                "sac.buffer_size=1000000000",
                "--out",
                o_s,
            ],
            "sac.buffer_size",
        ),
        (vec!["sweep", p, "--out", o_s], "sac.buffer_size"),
    ];
    // ≈ 266 GB for the last two: skip them on a machine that has that much.
    let avail = batchsim::mem::available().map_or(0, |a| a.bytes);
    for (args, option) in cases {
        if args[0] != "bench" && args[0] != "eval" && avail > 300_000_000_000 {
            eprintln!(
                "note: {} GB available: `{}` skipped",
                avail / 1_000_000_000,
                args[0]
            );
            continue;
        }
        let t = Instant::now();
        let o = batchsim().args(&args).output().unwrap();
        let wall = t.elapsed().as_secs_f64();
        let msg = text(&o);
        eprintln!(
            "{}: exit {:?} in {wall:.3} s",
            args[..2].join(" "),
            o.status.code()
        );
        assert_eq!(o.status.code(), Some(2), "{args:?}: {msg}");
        assert!(
            msg.contains("not enough memory") && msg.contains(option) && msg.contains("available"),
            "{args:?}: {msg}"
        );
        assert!(wall < 5.0, "{args:?} took {wall:.1} s");
    }
    // The sweep started no run.
    if let Ok(entries) = std::fs::read_dir(&out) {
        assert!(
            entries.flatten().all(|e| !e.path().is_dir()),
            "a run folder was made"
        );
    }
}

/// The `value:` of the `env:` entry `name` in a manifest, and a scalar
/// `key: value` of it (a line-based read of the few fields this test needs).
fn yaml_scalar(text: &str, key: &str) -> Option<String> {
    text.lines()
        .map(|l| l.split('#').next().unwrap().trim())
        .find_map(|l| l.strip_prefix(&format!("{key}:")))
        .map(|v| v.trim().trim_matches('"').to_string())
}

fn yaml_env(text: &str, name: &str) -> Option<String> {
    let lines: Vec<&str> = text
        .lines()
        .map(|l| l.split('#').next().unwrap().trim())
        .collect();
    let at = lines.iter().position(|l| *l == format!("- name: {name}"))?;
    lines[at + 1]
        .strip_prefix("value:")
        .map(|v| v.trim().trim_matches('"').to_string())
}

/// configs/cluster/k8s-sweep-job.yaml as the program reads it: pod K of the
/// Indexed Job gets JOB_COMPLETION_INDEX = K and the manifest's
/// BATCHSIM_SHARDS, which must equal `completions`; running the manifest's
/// own command line (with the fake executor, into a scratch folder) once
/// per index runs every run of its plan exactly once.
#[test]
fn the_kubernetes_manifest_shards_its_plan_exactly_once() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let yaml = std::fs::read_to_string(root.join("configs/cluster/k8s-sweep-job.yaml")).unwrap();
    assert_eq!(
        yaml_scalar(&yaml, "completionMode").as_deref(),
        Some("Indexed")
    );
    let completions: usize = yaml_scalar(&yaml, "completions").unwrap().parse().unwrap();
    let shards: usize = yaml_env(&yaml, "BATCHSIM_SHARDS").unwrap().parse().unwrap();
    assert_eq!(
        shards, completions,
        "BATCHSIM_SHARDS must equal completions"
    );
    // The container's command: `- batchsim`, `- sweep`, ... up to `env:`.
    let lines: Vec<&str> = yaml.lines().map(str::trim).collect();
    let start = lines.iter().position(|l| *l == "command:").unwrap() + 1;
    let cmd: Vec<String> = lines[start..]
        .iter()
        .map_while(|l| l.strip_prefix("- "))
        .map(|a| a.trim_matches('"').to_string())
        .collect();
    assert_eq!(&cmd[..2], ["batchsim", "sweep"], "{cmd:?}");
    let plan = root.join(&cmd[2]);
    let d = common::tmp("faults", "k8s");
    let log = d.join("executed.log");
    let n_runs = {
        let o = batchsim()
            .args(["sweep", plan.to_str().unwrap(), "--list", "--json"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
        serde_json::from_slice::<Vec<serde_json::Value>>(&o.stdout)
            .unwrap()
            .len()
    };
    for k in 0..completions {
        let mut args = cmd[1..].to_vec();
        args[1] = plan.display().to_string();
        let at = args.iter().position(|a| a == "--out").unwrap();
        args[at + 1] = d.join("results").display().to_string();
        let o = batchsim()
            .args(&args)
            .env("JOB_COMPLETION_INDEX", k.to_string())
            .env("BATCHSIM_SHARDS", shards.to_string())
            .env("BATCHSIM_SWEEP_FAKE", "1")
            .env("BATCHSIM_SWEEP_FAKE_LOG", &log)
            .output()
            .unwrap();
        assert!(o.status.success(), "index {k}: {}", text(&o));
        assert!(
            text(&o).contains(&format!("shard {k}/{shards}")),
            "{}",
            text(&o)
        );
    }
    let mut ran: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    assert_eq!(ran.len(), n_runs, "every run once: {ran:?}");
    ran.sort();
    ran.dedup();
    assert_eq!(ran.len(), n_runs, "a run ran twice");
    // The library's own reading of the same variables: a partition.
    for i in 0..n_runs {
        let owners = (0..completions)
            .filter(|k| {
                let env = |v: &str| match v {
                    "JOB_COMPLETION_INDEX" => Some(k.to_string()),
                    "BATCHSIM_SHARDS" => Some(shards.to_string()),
                    _ => None,
                };
                batchsim::sweep::Shard::resolve(None, None, &env)
                    .unwrap()
                    .contains(i)
            })
            .count();
        assert_eq!(owners, 1, "run {i}");
    }
}

/// A run folder written by batchsim before checksums and format 2
/// (`tests/data/legacy-run`: a6c33b3's `train --steps 2048 --envs 16
/// --checkpoint-every 1024 --set sac.learning_starts=512 --set
/// sac.batch_size=64 --set run.validate_every=0 --set sac.buffer_size=4096
/// --set traffic.warmup_s=5`) still resumes: each unverifiable file is
/// named in a warning, the replay buffer and environments are restored
/// (no "start afresh" warning), and training continues from its step. Its
/// `config.toml` has the junction span in place of the removed
/// `geometry.junction_length` (edited on 2026-12-25: a resume now runs under
/// the saved config, and a config with the removed key is refused).
#[test]
fn run_folders_without_checksums_still_resume() {
    let d = common::tmp("faults", "legacy");
    let run = d.join("run");
    copy_dir(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/legacy-run"),
        &run,
    );
    assert_eq!(ckpt_step(&run), Some(2048));
    let o = batchsim()
        .args([
            "train",
            "--steps",
            "3072",
            "--envs",
            "16",
            "--checkpoint-every",
            "1024",
        ])
        .args([
            "--set",
            "sac.learning_starts=512",
            "--set",
            "sac.batch_size=64",
        ])
        .args([
            "--set",
            "run.validate_every=0",
            "--set",
            "sac.buffer_size=4096",
        ])
        .args([
            "--set",
            "traffic.warmup_s=5",
            "--quiet",
            "--resume",
            "--out",
        ])
        .arg(&run)
        .output()
        .unwrap();
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("resume.bin") && t.contains("no checksum"), "{t}");
    assert!(
        !t.contains("start afresh"),
        "the state was not restored: {t}"
    );
    assert_eq!(ckpt_step(&run), Some(3072));
    let csv = std::fs::read_to_string(run.join("training.csv")).unwrap();
    assert!(csv.lines().any(|l| l.starts_with("3072,")), "{csv}");
}
