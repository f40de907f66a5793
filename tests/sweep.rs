//! Sweeps end to end through the real binary, with the fake executor
//! (`BATCHSIM_SWEEP_FAKE=1`): shards in separate processes equal one process
//! byte for byte; an interrupted sweep resumes without redoing finished runs;
//! failures are isolated; plan typos exit 2 naming the key; ids are stable;
//! the report's means and intervals match hand-computed values.

mod common;
use common::Tmp;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const PLAN: &str = r#"
approaches = ["co-opt", "seq-accel"]
seeds = [0, 1, 2]
[set]
"run.steps" = 1000
[axes]
"reward.w_c" = [0.005, 0.02]
"#;

fn tmp(name: &str) -> Tmp {
    common::tmp("sweep", name)
}

fn write_plan(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("plan.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn batchsim(args: &[&str], env: &[(&str, &str)]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_batchsim"));
    c.args(args);
    for k in [
        "SLURM_ARRAY_TASK_ID",
        "JOB_COMPLETION_INDEX",
        "BATCHSIM_SHARDS",
    ] {
        c.env_remove(k);
    }
    c.env("BATCHSIM_SWEEP_FAKE", "1");
    for (k, v) in env {
        c.env(k, v);
    }
    c
}

fn run(args: &[&str], env: &[(&str, &str)]) -> Output {
    batchsim(args, env).output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Every file under every run folder of `out`: relative path → bytes.
fn run_files(out: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    for run in std::fs::read_dir(out).unwrap() {
        let run = run.unwrap().path();
        if !run.is_dir() {
            continue;
        }
        for f in std::fs::read_dir(&run).unwrap() {
            let f = f.unwrap().path();
            let rel = f.strip_prefix(out).unwrap().display().to_string();
            files.insert(rel, std::fs::read(&f).unwrap());
        }
    }
    files
}

#[test]
fn two_shard_processes_equal_one_process_byte_for_byte() {
    let d = tmp("shards");
    let plan = write_plan(&d, PLAN);
    let (a, b) = (d.join("sharded"), d.join("single"));
    let (p, a_s) = (plan.to_str().unwrap(), a.to_str().unwrap());
    let children: Vec<_> = ["0/2", "1/2"]
        .iter()
        .map(|s| {
            batchsim(&["sweep", p, "--out", a_s, "--shard", s], &[])
                .spawn()
                .unwrap()
        })
        .collect();
    for c in children {
        assert!(c.wait_with_output().unwrap().status.success());
    }
    let o = run(
        &["sweep", p, "--out", b.to_str().unwrap(), "--jobs", "3"],
        &[],
    );
    assert!(o.status.success(), "{}", text(&o));
    let (fa, fb) = (run_files(&a), run_files(&b));
    assert_eq!(fa.len(), 12 * 4, "{:?}", fa.keys());
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(v == &fb[k], "{k} differs");
    }
    // Slurm's variables select the same shard as --shard.
    let c = d.join("slurm");
    let env = [
        ("SLURM_ARRAY_TASK_ID", "1"),
        ("SLURM_ARRAY_TASK_COUNT", "2"),
    ];
    let o = run(&["sweep", p, "--out", c.to_str().unwrap()], &env);
    assert!(o.status.success(), "{}", text(&o));
    let fc = run_files(&c);
    assert_eq!(fc.len(), 6 * 4);
    assert!(fc.iter().all(|(k, v)| &fa[k] == v));
}

/// A one-task array (`sbatch --array=1`, e.g. one task resubmitted) is
/// shard 0/1 and says so; `--shard K/N` gives it the task's shard.
#[test]
fn a_one_task_array_warns_and_shard_selects() {
    let d = tmp("one-task");
    let plan = write_plan(&d, PLAN);
    let (p, o) = (plan.to_str().unwrap(), d.join("out"));
    let env = [
        ("SLURM_ARRAY_TASK_ID", "1"),
        ("SLURM_ARRAY_TASK_MIN", "1"),
        ("SLURM_ARRAY_TASK_MAX", "1"),
        ("SLURM_ARRAY_TASK_COUNT", "1"),
    ];
    let out = run(&["sweep", p, "--out", o.to_str().unwrap()], &env);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("shard 0/1: 12 runs") && text(&out).contains("--shard K/N"),
        "{}",
        text(&out)
    );
    let o2 = d.join("out2");
    let out = run(
        &["sweep", p, "--out", o2.to_str().unwrap(), "--shard", "1/2"],
        &env,
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("shard 1/2: 6 runs") && !text(&out).contains("warning"),
        "{}",
        text(&out)
    );
}

#[test]
fn interrupted_sweep_resumes_without_redoing_finished_runs() {
    let d = tmp("resume");
    let plan = write_plan(&d, PLAN);
    let out = d.join("out");
    let log = d.join("executed.log");
    let (p, o_s, l) = (
        plan.to_str().unwrap(),
        out.to_str().unwrap(),
        log.to_str().unwrap(),
    );
    // Killed in the middle of its 5th run.
    let env = [
        ("BATCHSIM_SWEEP_FAKE_EXIT_AFTER", "4"),
        ("BATCHSIM_SWEEP_FAKE_LOG", l),
    ];
    let o = run(&["sweep", p, "--out", o_s], &env);
    assert_eq!(o.status.code(), Some(137), "{}", text(&o));
    let first: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    assert_eq!(first.len(), 5);
    let marker = |id: &str| out.join(id).join("complete.json");
    let done: Vec<_> = first[..4]
        .iter()
        .map(|id| std::fs::metadata(marker(id)).unwrap().modified().unwrap())
        .collect();
    assert!(
        !marker(&first[4]).exists(),
        "the interrupted run has no marker"
    );
    assert!(
        out.join(&first[4]).join("train.json").exists(),
        "it left partial output"
    );

    let o = run(
        &["sweep", p, "--out", o_s],
        &[("BATCHSIM_SWEEP_FAKE_LOG", l)],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("4 already complete"), "{}", text(&o));
    let all: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    assert_eq!(all.len(), 5 + 8, "only the 8 unfinished runs ran again");
    assert!(all[5..].iter().all(|id| !first[..4].contains(id)));
    for (id, t) in first[..4].iter().zip(&done) {
        assert_eq!(
            &std::fs::metadata(marker(id)).unwrap().modified().unwrap(),
            t,
            "{id} was redone"
        );
    }
    // The resumed folder equals an uninterrupted sweep.
    let fresh = d.join("fresh");
    assert!(run(&["sweep", p, "--out", fresh.to_str().unwrap()], &[])
        .status
        .success());
    assert_eq!(run_files(&out), run_files(&fresh));
    // Deleting one marker redoes exactly that run.
    std::fs::remove_file(marker(&first[2])).unwrap();
    assert!(run(
        &["sweep", p, "--out", o_s],
        &[("BATCHSIM_SWEEP_FAKE_LOG", l)]
    )
    .status
    .success());
    let again: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    assert_eq!(&again[13..], &first[2..3]);
    // A complete run made with another effective config is kept, with a warning.
    let m = marker(&first[0]);
    let edited = std::fs::read_to_string(&m)
        .unwrap()
        .replace("\"config_fnv1a64\": \"", "\"config_fnv1a64\": \"0");
    std::fs::write(&m, edited).unwrap();
    let o = run(&["sweep", p, "--out", o_s], &[]);
    assert!(
        o.status.success() && text(&o).contains("another effective config"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_failed_run_does_not_stop_the_others_and_is_reported() {
    let d = tmp("fail");
    let plan = write_plan(&d, PLAN);
    let out = d.join("out");
    let (p, o_s) = (plan.to_str().unwrap(), out.to_str().unwrap());
    let o = run(
        &["sweep", p, "--out", o_s, "--jobs", "2"],
        &[("BATCHSIM_SWEEP_FAKE_FAIL", "seed1")],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("8 done") && text(&o).contains("4 failed"),
        "{}",
        text(&o)
    );
    let runs = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().is_dir())
        .count();
    assert_eq!(runs, 12);
    let o = run(&["report", o_s, "--json"], &[]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["failed"].as_array().unwrap().len(), 4);
    assert!(v["failed"][0]["message"]
        .as_str()
        .unwrap()
        .contains("on purpose"));
    assert_eq!(v["groups"].as_array().unwrap().len(), 4);
    assert_eq!(v["groups"][0]["metrics"]["success_rate"]["n"], 2);
    // Delete a planned run's folder: it is reported missing (from DIR/runs.json).
    let id = v["failed"][0]["id"].as_str().unwrap().to_string();
    std::fs::remove_dir_all(out.join(&id)).unwrap();
    let v: serde_json::Value =
        serde_json::from_slice(&run(&["report", o_s, "--json"], &[]).stdout).unwrap();
    assert_eq!(v["missing"], serde_json::json!([id]));
    // Re-running finishes the failed ones.
    let o = run(&["sweep", p, "--out", o_s], &[]);
    assert!(
        o.status.success() && text(&o).contains("4 done, 8 already complete"),
        "{}",
        text(&o)
    );
}

#[test]
fn plan_typos_and_bad_shards_exit_2_naming_the_problem() {
    let d = tmp("typos");
    let cases = [
        ("seeds = [0]\nseed = [1]\n", "seed"),
        ("seeds = [0]\n[set]\n\"reward.w_cc\" = 0.1\n", "reward.w_cc"),
        (
            "seeds = [0]\n[axes]\n\"reward.w_cc\" = [0.1]\n",
            "reward.w_cc",
        ),
        ("seeds = [0]\n[axes]\n\"reward.w_c\" = []\n", "empty"),
        ("seeds = []\n", "seeds"),
        (
            "approaches = [\"co-opt\", \"seq-powr\"]\nseeds = [0]\n",
            "seq-powr",
        ),
        // The evaluation budget is checked before anything runs.
        ("seeds = [0]\n[eval]\nenvs = 0\n", "[eval] envs"),
        ("seeds = [0]\n[eval]\nsteps = 0\n", "[eval] steps"),
        ("seeds = [0]\n[eval]\nepisodes = 0\n", "[eval] episodes"),
    ];
    for (i, (plan, needle)) in cases.iter().enumerate() {
        let sub = d.join(i.to_string());
        std::fs::create_dir_all(&sub).unwrap();
        let p = write_plan(&sub, plan);
        let o = run(&["sweep", p.to_str().unwrap(), "--list"], &[]);
        assert_eq!(o.status.code(), Some(2), "{plan:?}: {}", text(&o));
        assert!(text(&o).contains(needle), "{plan:?}: {}", text(&o));
    }
    let p = write_plan(&d, PLAN);
    let out = d.join("out");
    for shard in ["3/2", "0/0", "x", "a/b", "2/2"] {
        let o = run(
            &[
                "sweep",
                p.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--shard",
                shard,
            ],
            &[],
        );
        assert_eq!(o.status.code(), Some(2), "{shard}: {}", text(&o));
        assert!(text(&o).contains("--shard"), "{shard}: {}", text(&o));
    }
    let o = run(
        &["sweep", p.to_str().unwrap(), "--out", out.to_str().unwrap()],
        &[("JOB_COMPLETION_INDEX", "1")],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("BATCHSIM_SHARDS"), "{}", text(&o));
    assert!(!out.exists(), "nothing ran");
}

#[test]
fn run_ids_are_stable_across_processes_and_versions() {
    let d = tmp("ids");
    let p = write_plan(&d, PLAN);
    let list = || run(&["sweep", p.to_str().unwrap(), "--list", "--json"], &[]).stdout;
    let (a, b) = (list(), list());
    assert_eq!(a, b);
    let runs: Vec<serde_json::Value> = serde_json::from_slice(&a).unwrap();
    assert_eq!(runs.len(), 12);
    let ids: std::collections::BTreeSet<&str> =
        runs.iter().map(|r| r["id"].as_str().unwrap()).collect();
    assert_eq!(ids.len(), 12);
    // Pinned (checked with an independent FNV-1a in Python): the hash of the
    // canonical settings must not change between releases, or finished runs
    // would no longer be recognised.
    assert_eq!(runs[0]["id"], "co-opt_w_c=0.005_seed0-730f725b");
    // A plan with the same settings declared differently lists the same id.
    let sub = d.join("other");
    std::fs::create_dir_all(&sub).unwrap();
    let p2 = write_plan(&sub, "approaches = [\"co-opt\"]\nseeds = [0]\n[set]\nrun.steps = 1000\n[axes]\nreward.w_c = [0.005]\n");
    let o = run(&["sweep", p2.to_str().unwrap(), "--list", "--json"], &[]);
    let other: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(other[0]["id"], runs[0]["id"]);
}

/// Table II figures of a hand-made run: zeros but for these.
struct Fig {
    success: f64,
    cost: f64,
    jerk: f64,
}

/// A hand-made finished run folder, written with the library's own file types.
fn fake_run(out: &Path, id: &str, approach: &str, seed: u64, fig: Fig, wall_s: f64) {
    use batchsim::eval::{RunId, Table, Tally};
    use batchsim::pipeline::{EvalRecord, TrainRecord};
    let dir = out.join(id);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("config.toml"), "").unwrap();
    let mut table = Table::new(&Tally::default(), 1000);
    table.episodes = 100;
    table.success_rate = fig.success;
    table.cost_combined_usd = fig.cost;
    table.avg_jerk = fig.jerk;
    let eval = EvalRecord {
        table,
        run: RunId {
            policy: "hand-made".into(),
            approach: approach.into(),
            seed,
            envs: 1,
        },
    };
    batchsim::fsio::write_json(&dir.join("eval.json"), &eval).unwrap();
    let train = TrainRecord {
        checkpoint: None,
        steps: 1000,
        wall_s,
        phase_s: None,
        fake: None,
    };
    batchsim::fsio::write_json(&dir.join("train.json"), &train).unwrap();
    let marker = batchsim::sweep::Marker {
        id: id.into(),
        index: 0,
        approach: approach.into(),
        seed,
        axes: vec![("reward.w_c".into(), "0.005".into())],
        config_fnv1a64: "0".into(),
    };
    batchsim::fsio::write_json(&dir.join("complete.json"), &marker).unwrap();
}

#[test]
fn report_means_and_t_intervals_match_hand_computed_values() {
    let d = tmp("report");
    let out = d.join("out");
    let ev = |success: f64, cost: f64, jerk: f64| Fig {
        success,
        cost,
        jerk,
    };
    fake_run(&out, "a0", "co-opt", 0, ev(0.9, 0.011, 1.0), 100.0);
    fake_run(&out, "a1", "co-opt", 1, ev(0.8, 0.013, 1.0), 110.0);
    fake_run(&out, "a2", "co-opt", 2, ev(1.0, 0.012, 1.0), 120.0);
    fake_run(&out, "b0", "seq-power", 0, ev(1.0, 0.010, 1.0), 50.0);
    fake_run(&out, "b1", "seq-power", 1, ev(1.0, 0.010, 3.0), 50.0);
    std::fs::create_dir_all(out.join("b2")).unwrap();
    std::fs::write(out.join("b2/error.txt"), "training: diverged\n").unwrap();
    let planned: Vec<serde_json::Value> = ["a0", "a1", "a2", "b0", "b1", "b2", "c0"]
        .iter()
        .map(|id| serde_json::json!({"id": id, "approach": "x", "seed": 0, "axes": []}))
        .collect();
    std::fs::write(
        out.join("runs.json"),
        serde_json::to_string(&planned).unwrap(),
    )
    .unwrap();

    let o = run(&["report", out.to_str().unwrap(), "--json"], &[]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let m = |g: usize, k: &str| v["groups"][g]["metrics"][k].clone();
    let close = |x: &serde_json::Value, want: f64| (x.as_f64().unwrap() - want).abs() < 1e-6;
    // co-opt, n = 3: mean 0.9, s = 0.1, t(0.975, 2) = 4.302653, half-width 4.302653·0.1/√3.
    let s = m(0, "success_rate");
    assert_eq!(s["n"], 3);
    assert!(close(&s["mean"], 0.9) && close(&s["sd"], 0.1), "{s}");
    assert!(
        close(&s["ci95"][0], 0.9 - 0.2484138) && close(&s["ci95"][1], 0.9 + 0.2484138),
        "{s}"
    );
    let c = m(0, "cost_combined_usd");
    assert!(
        close(&c["mean"], 0.012) && close(&c["ci95"][1], 0.012 + 0.002484138),
        "{c}"
    );
    let w = m(0, "train_wall_s");
    assert!(
        close(&w["mean"], 110.0) && close(&w["ci95"][0], 110.0 - 24.8413787),
        "{w}"
    );
    let e = m(0, "episodes");
    assert!(
        close(&e["mean"], 100.0) && close(&e["ci95"][0], 100.0),
        "{e}"
    );
    // seq-power, n = 2: jerk 1 and 3, s = √2, t(0.975, 1) = 12.706205 → half-width 12.706205.
    let j = m(1, "avg_jerk");
    assert_eq!(j["n"], 2);
    assert!(
        close(&j["mean"], 2.0) && close(&j["ci95"][1], 2.0 + 12.706205),
        "{j}"
    );
    assert!(m(0, "ci95").is_null(), "the ci95 object is not a metric");
    assert_eq!(v["missing"], serde_json::json!(["c0"]));
    assert_eq!(v["failed"][0]["id"], "b2");
    assert!(v["failed"][0]["message"]
        .as_str()
        .unwrap()
        .contains("diverged"));

    let csv = std::fs::read_to_string(out.join("report.csv")).unwrap();
    assert!(
        csv.starts_with(
            "approach,reward.w_c,metric,n,mean,sd,ci95_low,ci95_high,ci95_half_width\n"
        ),
        "{csv}"
    );
    let row = csv
        .lines()
        .find(|l| l.starts_with("co-opt,0.005,success_rate,3,"))
        .expect("success row");
    let hw: f64 = row.rsplit(',').next().unwrap().parse().unwrap();
    assert!((hw - 0.2484138).abs() < 1e-6, "{row}");
    let md = d.join("report.md");
    assert!(run(
        &[
            "report",
            out.to_str().unwrap(),
            "--out",
            md.to_str().unwrap()
        ],
        &[]
    )
    .status
    .success());
    let md = std::fs::read_to_string(md).unwrap();
    assert!(
        md.contains("| co-opt | 0.005 | 3 | 100.0 ± 0 |") && md.contains("0.9000 ± 0.2484"),
        "{md}"
    );
    assert!(
        md.contains("- c0") && md.contains("- b2: failed: training: diverged"),
        "{md}"
    );
}

#[test]
fn real_runs_are_identical_across_shards_and_thread_counts() {
    // The real executor (train → checkpoint → eval): results do not depend on
    // the shard or the thread count. Timing lives outside eval.json.
    let d = tmp("real");
    let plan = write_plan(
        &d,
        "approaches = [\"co-opt\"]\nseeds = [0, 1]\n[set]\n\"run.steps\" = 800\n\"run.envs\" = 8\n\
         \"sac.learning_starts\" = 400\n\"sac.batch_size\" = 32\n\"traffic.warmup_s\" = 5\n\
         [eval]\nsteps = 2000\nepisodes = 10\nenvs = 8\n",
    );
    let p = plan.to_str().unwrap();
    let real = |args: &[&str]| {
        let o = batchsim(args, &[])
            .env_remove("BATCHSIM_SWEEP_FAKE")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
    };
    let (a, b) = (d.join("sharded"), d.join("single"));
    for shard in ["0/2", "1/2"] {
        real(&[
            "sweep",
            p,
            "--out",
            a.to_str().unwrap(),
            "--shard",
            shard,
            "--threads",
            "1",
            "--quiet",
        ]);
    }
    real(&[
        "sweep",
        p,
        "--out",
        b.to_str().unwrap(),
        "--threads",
        "2",
        "--quiet",
    ]);
    let (fa, fb) = (run_files(&a), run_files(&b));
    let mut compared = 0;
    for (k, v) in &fa {
        if k.ends_with("eval.json")
            || k.ends_with("checkpoint.safetensors")
            || k.ends_with("config.toml")
        {
            assert!(v == &fb[k], "{k} differs between shards/threads");
            compared += 1;
        }
    }
    assert_eq!(compared, 6, "{:?}", fa.keys());
    // Finished runs drop their resume state (≈ 114 MB each at the defaults).
    assert!(
        fa.keys().all(|k| !k.ends_with("resume.bin")),
        "{:?}",
        fa.keys()
    );
    let e: serde_json::Value =
        serde_json::from_slice(fa.iter().find(|(k, _)| k.ends_with("eval.json")).unwrap().1)
            .unwrap();
    assert_eq!(e["episodes"].as_u64(), Some(10));
}
