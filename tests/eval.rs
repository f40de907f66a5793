//! Evaluation, traces, figures and the reproduction pipeline (docs/MODEL.md §8–§9):
//! Table II keys and invariants, eval/episode agreement on costs, episode
//! selection and its bound, decoded PNG figures, CLI errors, and
//! `reproduce` with a stand-in trainer.

mod common;
use common::Tmp;

use batchsim::eval::trace::{record_episode, Kind, Select};
use batchsim::eval::{evaluate, EvalOptions};
use batchsim::pipeline::reproduce::{reproduce, ReproduceOptions};
use batchsim::pipeline::TrainSummary;
use batchsim::policy::{BaselinePolicy, Policy};
use batchsim::sac::{PhaseTimes, TrainOptions};
use batchsim::{Approach, Config};
use std::path::Path;
use std::process::{Command, Output};

const RATES: [&str; 7] = [
    "saturation_rate",
    "collision_rate",
    "stop_rate",
    "success_rate",
    "truncated_rate",
    "merge_behind_rate",
    "merge_ahead_p1_rate",
];
const MEANS: [&str; 6] = [
    "cost_fuel_usd",
    "cost_electricity_usd",
    "cost_combined_usd",
    "avg_jerk",
    "mean_return",
    "mean_episode_steps",
];

fn cfg(sets: &[&str]) -> Config {
    let s: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Config::load(None, &s).unwrap()
}

fn bin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_batchsim"))
        .args(args)
        .output()
        .expect("run batchsim")
}

fn ok_json(args: &[&str]) -> serde_json::Value {
    let out = bin(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON output")
}

fn tmp(name: &str) -> Tmp {
    common::tmp("eval", name)
}

fn check_table(j: &serde_json::Value) {
    let n = j["episodes"].as_u64().expect("episodes");
    assert!(n > 0);
    for k in RATES.iter().chain(&MEANS) {
        let v = j[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{k} missing in {j}"));
        let ci = j["ci95"][k]
            .as_array()
            .unwrap_or_else(|| panic!("ci95.{k}"));
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        assert!(lo <= v && v <= hi, "{k}: {v} outside [{lo}, {hi}]");
        if RATES.contains(k) {
            assert!((0.0..=1.0).contains(&v), "{k} = {v}");
            assert!(0.0 <= lo && hi <= 1.0, "{k}: [{lo}, {hi}]");
        }
    }
    let c = &j["counts"];
    let sum: u64 = ["success", "collision", "stop", "truncated"]
        .iter()
        .map(|k| c[k].as_u64().unwrap())
        .sum();
    assert_eq!(sum, n, "outcome counts must add up: {c}");
    let rsum: f64 = [
        "success_rate",
        "collision_rate",
        "stop_rate",
        "truncated_rate",
    ]
    .iter()
    .map(|k| j[k].as_f64().unwrap())
    .sum();
    assert!((rsum - 1.0).abs() < 1e-9, "rates sum to {rsum}");
    let comb = j["cost_fuel_usd"].as_f64().unwrap() + j["cost_electricity_usd"].as_f64().unwrap();
    assert!((comb - j["cost_combined_usd"].as_f64().unwrap()).abs() < 1e-12);
}

#[test]
fn eval_idm_and_constant_give_table_ii() {
    let c = cfg(&["traffic.warmup_s=20"]);
    for (name, approach) in [
        ("idm", Approach::CoOpt),
        ("constant:0", Approach::CoOpt),
        ("constant:2.6", Approach::SeqAccel),
    ] {
        let mut c = c.clone();
        c.run.approach = approach;
        let mut pol = BaselinePolicy::new(name, &c, 0).unwrap();
        let opts = EvalOptions {
            steps: 60_000,
            envs: 64,
            ..Default::default()
        };
        let r = evaluate(&c, &mut pol, &opts).unwrap();
        assert!(r.table.env_steps >= 60_000 && r.table.env_steps < 60_064);
        check_table(&r.to_json());
        if name == "constant:2.6" {
            // Full throttle at ~25 m/s exceeds the powertrain's limits.
            assert!(r.table.saturation_rate > 0.5, "{}", r.table.saturation_rate);
        }
    }
}

#[test]
fn eval_counts_exact_episodes_deterministically() {
    let c = cfg(&["traffic.warmup_s=20"]);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let mut pol = BaselinePolicy::new("idm", &c, 0).unwrap();
                let opts = EvalOptions {
                    episodes: Some(150),
                    envs: 40,
                    seed: 5,
                    ..Default::default()
                };
                evaluate(&c, &mut pol, &opts).unwrap().table
            })
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.episodes, 150);
    assert_eq!(a, b, "evaluation depends on the thread count");
    let mut pol = BaselinePolicy::new("idm", &c, 0).unwrap();
    let bad = EvalOptions {
        episodes: Some(0),
        ..Default::default()
    };
    assert!(evaluate(&c, &mut pol, &bad).is_err());
}

#[test]
fn episode_and_eval_agree_on_costs() {
    let d = tmp("agree");
    let csv = d.join("t.csv");
    let csv_s = csv.to_str().unwrap();
    for seed in ["3", "11"] {
        let ep = ok_json(&[
            "episode", "--policy", "idm", "--seed", seed, "--out", csv_s, "--json",
        ]);
        let ev = ok_json(&[
            "eval",
            "--policy",
            "idm",
            "--seed",
            seed,
            "--envs",
            "1",
            "--episodes",
            "1",
            "--json",
        ]);
        let text = std::fs::read_to_string(&csv).unwrap();
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
        let (kf, ke, kc) = (col("cost_fuel"), col("cost_elec"), col("c"));
        let (mut f, mut e, mut c, mut rows) = (0.0, 0.0, 0.0, 0u64);
        for l in lines {
            let x: Vec<&str> = l.split(',').collect();
            f += x[kf].parse::<f64>().unwrap();
            e += x[ke].parse::<f64>().unwrap();
            c += x[kc].parse::<f64>().unwrap();
            rows += 1;
        }
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + b.abs());
        assert_eq!(ev["episodes"], 1);
        assert_eq!(rows as f64, ev["mean_episode_steps"].as_f64().unwrap());
        assert!(
            close(f, ev["cost_fuel_usd"].as_f64().unwrap()),
            "{f} vs {ev}"
        );
        assert!(close(e, ev["cost_electricity_usd"].as_f64().unwrap()));
        assert!(close(c, ev["cost_combined_usd"].as_f64().unwrap()));
        assert!(close(f, ep["cost_fuel_usd"].as_f64().unwrap()));
        assert_eq!(ep["steps"].as_u64(), Some(rows));
    }
}

#[test]
fn select_collision_within_a_bound_and_fail_beyond_it() {
    let d = tmp("select");
    let out = d.join("c.csv");
    let o = out.to_str().unwrap();
    let busy = ["--set", "traffic.arrival_rate=5", "--policy", "constant:0"];
    let mut args = vec![
        "episode",
        "--select",
        "collision",
        "--max-episodes",
        "200",
        "--out",
        o,
        "--json",
    ];
    args.extend(busy);
    let j = ok_json(&args);
    assert_eq!(j["outcome"], "collision");
    assert!(j["episodes_tried"].as_u64().unwrap() <= 200);
    let last = std::fs::read_to_string(&out).unwrap();
    assert!(
        last.trim_end().ends_with("collision"),
        "last row: {:?}",
        last.lines().last()
    );
    // co-opt actions are powers, so nothing saturates: any bound is too small.
    let r = bin(&[
        "episode",
        "--policy",
        "idm",
        "--select",
        "saturated",
        "--max-episodes",
        "3",
        "--out",
        o,
    ]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("3 episodes tried"), "{err}");
    // Library level: the same search returns a collision episode.
    let c = cfg(&["traffic.arrival_rate=5", "traffic.warmup_s=20"]);
    let mut pol = BaselinePolicy::new("constant:0", &c, 0).unwrap();
    let tr = record_episode(&c, &mut pol, 1, Select::of(&[Kind::Collision]), 200).unwrap();
    assert_eq!(tr.rows.len() as u32, tr.stats.steps);
}

#[test]
fn bad_policy_name_lists_accepted_ones() {
    for cmd in [&["eval"][..], &["episode", "--out", "/nonexistent/x.csv"]] {
        let r = bin(&[cmd, &["--policy", "greedy"]].concat());
        assert_eq!(r.status.code(), Some(2), "{cmd:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        for name in ["constant:A", "random", "idm"] {
            assert!(err.contains(name), "{cmd:?}: {err}");
        }
    }
    let r = bin(&[
        "episode", "--policy", "idm", "--select", "crash", "--out", "x.csv",
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("merge-behind"));
}

/// Decode a PNG; check its size and that it is not a blank canvas.
fn check_png(path: &Path, min_w: u32, min_h: u32) {
    let f = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut dec = png::Decoder::new(std::io::BufReader::new(f));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert!(
        info.width >= min_w && info.height >= min_h,
        "{}x{}",
        info.width,
        info.height
    );
    let px = info.color_type.samples();
    let mut colours = std::collections::HashSet::new();
    let mut non_white = 0usize;
    for p in buf[..info.buffer_size()].chunks_exact(px) {
        colours.insert(p.to_vec());
        non_white += p.iter().take(3).any(|&c| c < 250) as usize;
    }
    assert!(
        colours.len() > 100,
        "{}: only {} colours",
        path.display(),
        colours.len()
    );
    let frac = non_white as f64 / (info.width * info.height) as f64;
    assert!(
        frac > 0.02,
        "{}: {frac:.3} of the pixels are drawn",
        path.display()
    );
}

fn write_training_csv(path: &Path, shift: f64) {
    let mut s = String::from(
        "env_step,episodes,episodic_reward,critic_loss,actor_loss,alpha,collision_rate,stop_rate,success_rate,near_miss_reward,steps_per_s\n",
    );
    for i in 0..400u64 {
        let x = i as f64 / 400.0;
        let r = -2.0
            + 2.5 * (1.0 - (-5.0 * x).exp())
            + shift
            + 0.3 * ((i * 7919 % 13) as f64 / 13.0 - 0.5);
        s += &format!("{},{},{r},0.1,0.2,0.05,0,0,1,-0.01,1e5\n", i * 2500, i * 30);
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn figures_are_non_trivial_pngs() {
    let d = tmp("fig");
    let (csv, png) = (d.join("e.csv"), d.join("e.png"));
    let r = bin(&[
        "episode",
        "--approach",
        "seq-accel",
        "--policy",
        "constant:2.6",
        "--select",
        "saturated",
        "--out",
        csv.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    check_png(&png, 1200, 1200);
    let run = d.join("runs");
    for k in 0..2 {
        std::fs::create_dir_all(run.join(format!("seed{k}"))).unwrap();
        write_training_csv(&run.join(format!("seed{k}/training.csv")), 0.2 * k as f64);
    }
    let out = d.join("curve.png");
    let r = bin(&[
        "plot",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(String::from_utf8_lossy(&r.stdout).contains("2 training logs"));
    check_png(&out, 1000, 700);
    // A folder without any log is an input error.
    let r = bin(&["plot", d.join("e.csv").to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
}

/// The stand-in trainer of the reproduce tests: a training log, a final
/// and a "best" checkpoint naming the approach (the stand-in loader checks
/// it), and a validation log whose last row fails for even seeds only.
fn stand_in_train(
    cfg: &Config,
    _threads: usize,
    run: &TrainOptions,
) -> anyhow::Result<TrainSummary> {
    let dir = &run.run_dir;
    write_training_csv(&dir.join("training.csv"), 0.1 * cfg.run.seed as f64);
    for f in ["checkpoint.safetensors", "best.safetensors"] {
        std::fs::write(dir.join(f), cfg.run.approach.name())?;
    }
    let fails = if cfg.run.seed.is_multiple_of(2) { 3 } else { 0 };
    std::fs::write(
        dir.join("validation.csv"),
        format!(
            "env_step,episodes,collisions,stops,collision_rate,stop_rate,mean_return,best\n\
             500,100,0,0,0,0,0.5,1\n1000,100,{fails},0,0,0,0.4,0\n"
        ),
    )?;
    Ok(TrainSummary {
        checkpoint: dir.join("best.safetensors"),
        wall_s: 1.5,
        times: PhaseTimes {
            env_s: 0.5,
            inference_s: 0.25,
            update_s: 0.75,
            validate_s: 0.125,
            total_s: 1.5,
        },
        best: None,
    })
}

fn stand_in_load(ck: &Path, cfg: &Config) -> batchsim::Result<Box<dyn Policy>> {
    assert_eq!(
        std::fs::read_to_string(ck).unwrap(),
        cfg.run.approach.name()
    );
    Ok(Box::new(BaselinePolicy::new("idm", cfg, 0)?))
}

fn repro_options(out: &Path, shard: &str) -> ReproduceOptions {
    ReproduceOptions {
        out: out.to_path_buf(),
        approaches: Approach::ALL.to_vec(),
        seeds: 2,
        steps: 1000,
        eval_steps: 20_000,
        eval_seed: 1000,
        shard: batchsim::sweep::Shard::parse(shard).unwrap(),
        jobs: 1,
        threads: 2,
        resume_incomplete: false,
        quiet: true,
        command: "test".into(),
    }
}

/// Both studies, three selection rules, the runs without limits and the
/// findings, from runs made by a stand-in trainer and evaluated for real;
/// the numbers of report.json are those of the runs' eval.json files, the
/// paper's rule keeps the seed whose final validation has no failure, and
/// two shards give the report one process gives.
#[test]
fn reproduce_with_a_stand_in_trainer() {
    use batchsim::pipeline::reproduce::{ReproReport, Selection};
    let d = tmp("repro");
    let base = cfg(&["traffic.warmup_s=20", "run.validate_episodes=300"]);
    let s = reproduce(
        &base,
        &repro_options(&d, "0/1"),
        &stand_in_train,
        &stand_in_load,
    )
    .unwrap();
    assert_eq!((s.planned, s.complete), (12, 12));
    let md = std::fs::read_to_string(d.join("REPORT.md")).unwrap();
    for want in [
        "## Study: the paper's reward",
        "## Study: the default reward",
        "### Table II, selection `validated-best`",
        "### Table II, selection `final`",
        "### Table II, selection `paper-rule`",
        "| *paper* |",
        "merge-ahead-p1",
        "cost vs seq-power",
        "### Seq-accel without power limits",
        "seq-accel without power limits does not collide",
        "### The paper's findings, checked",
        "## How the verdicts are reached",
        "figures/fig4-paper.png",
        "figures/fig5-default.png",
        // The validation protocol as configured.
        "validated every 25 000 steps on 300 episodes of validation traffic",
    ] {
        assert!(md.contains(want), "REPORT.md lacks {want}");
    }
    let r: ReproReport =
        serde_json::from_str(&std::fs::read_to_string(d.join("report.json")).unwrap()).unwrap();
    assert_eq!(r.studies.len(), 2);
    assert_eq!(r.studies[0].w_gap, 0.0);
    for st in &r.studies {
        check_png(&d.join(&st.figures[0].0), 1000, 700);
        let best = &st.tables[0];
        assert_eq!(best.selection, Selection::ValidatedBest);
        for row in &best.rows {
            // Pooled episodes = the sum over the runs' own eval.json files.
            let mut episodes = 0;
            for seed in &row.seeds {
                let id = std::fs::read_dir(d.join("runs"))
                    .unwrap()
                    .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
                    .find(|n| {
                        n.starts_with(&format!("{}_", row.approach))
                            && n.contains(&format!("w_gap={}", toml::Value::Float(st.w_gap)))
                            && n.contains(&format!("seed{seed}-"))
                    })
                    .unwrap();
                let j: serde_json::Value = serde_json::from_str(
                    &std::fs::read_to_string(d.join("runs").join(&id).join("eval.json")).unwrap(),
                )
                .unwrap();
                check_table(&j);
                episodes += j["episodes"].as_u64().unwrap();
            }
            assert_eq!(row.episodes, episodes, "{}", row.approach);
        }
        let paper = &st.tables[2];
        assert!(
            paper.rows.iter().all(|r| r.seeds == [1]),
            "{:?}",
            paper.rows
        );
        assert!(!st.no_limits.is_empty());
        assert_eq!(st.findings.len(), 3);
        assert!(st.findings[0].findings.len() >= 20);
    }
    // Two shards into another folder: the same report but for timing and command.
    let d2 = tmp("repro-shards");
    let s0 = reproduce(
        &base,
        &repro_options(&d2, "0/2"),
        &stand_in_train,
        &stand_in_load,
    )
    .unwrap();
    assert!(s0.report.is_none() && s0.complete == 6);
    let s1 = reproduce(
        &base,
        &repro_options(&d2, "1/2"),
        &stand_in_train,
        &stand_in_load,
    )
    .unwrap();
    assert!(s1.report.is_some() && s1.complete == 12);
    let r2: ReproReport =
        serde_json::from_str(&std::fs::read_to_string(d2.join("report.json")).unwrap()).unwrap();
    let strip = |r: &ReproReport| {
        let mut v = serde_json::to_value(r).unwrap();
        for k in ["wall_s", "runs_wall_s", "date"] {
            v[k] = serde_json::Value::Null;
        }
        v
    };
    assert_eq!(strip(&r), strip(&r2));
}

/// `--set phev.limits=false` with `--approach seq-accel` (the paper's test
/// without power limits): full-throttle demands still count as would-be
/// saturated, the demanded 2.6 m/s² is reported beside what the limits
/// would give, and the vehicle now gets it (it crosses the zone sooner);
/// under co-opt the switch is refused, naming it.
#[test]
fn power_limits_switch_from_the_command_line() {
    let run = |limits: &str, approach: &str| {
        bin(&[
            "eval",
            "--policy",
            "constant:2.6",
            "--approach",
            approach,
            "--steps",
            "20000",
            "--seed",
            "3",
            "--json",
            "--quiet",
            "--set",
            &format!("phev.limits={limits}"),
        ])
    };
    let json = |o: Output| -> serde_json::Value {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let (on, off) = (
        json(run("true", "seq-accel")),
        json(run("false", "seq-accel")),
    );
    for j in [&on, &off] {
        assert!(j["saturation_rate"].as_f64().unwrap() > 0.9, "{j}");
        let demand = j["saturated_accel_demand_mps2"].as_f64().unwrap();
        let limited = j["saturated_accel_limited_mps2"].as_f64().unwrap();
        assert!(
            (demand - 2.6).abs() < 1e-9 && limited < 2.4,
            "{demand} {limited}"
        );
    }
    let steps = |j: &serde_json::Value| j["mean_episode_steps"].as_f64().unwrap();
    let succ = |j: &serde_json::Value| j["counts"]["success"].as_u64().unwrap();
    assert!(succ(&off) > 0 && succ(&on) > 0);
    assert_ne!(on["mean_episode_steps"], off["mean_episode_steps"]);
    assert!(
        steps(&off) < steps(&on) + 1e-9 || succ(&off) != succ(&on),
        "{on} {off}"
    );
    let o = run("false", "co-opt");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("phev.limits") && err.contains("seq-accel"),
        "{err}"
    );
}
