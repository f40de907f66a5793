//! `batchsim bench env|sac`: throughput of the batched environment
//! (`pipeline::bench`) and of the learner (`bench_sac`).

use crate::cli::{BenchArgs, BenchEnvArgs, BenchTarget, Schedule};
use anyhow::Result;
use batchsim::env::phases::PHASE_NAMES;
use batchsim::pipeline::bench::{self, bench_env, BenchEnvOptions, BenchEnvReport};
use std::process::ExitCode;

pub fn run(args: BenchArgs) -> Result<ExitCode> {
    match args.target {
        BenchTarget::Env(a) => env(a),
        BenchTarget::Sac(a) => super::bench_sac::run(a),
    }
}

fn env(args: BenchEnvArgs) -> Result<ExitCode> {
    let cfg = args.common.load()?;
    let opts = BenchEnvOptions {
        envs: args.envs,
        seconds: args.seconds,
        steps: args.steps,
        policy: args.policy.clone(),
        threads: args.threads,
        seed: args.seed,
        schedule: match args.schedule {
            Schedule::Auto => bench::Schedule::Auto,
            Schedule::Lockstep => bench::Schedule::Lockstep,
            Schedule::Blocks => bench::Schedule::Blocks,
        },
        phases: args.phases,
    };
    let r = bench_env(&cfg, &opts)?;
    if args.json {
        super::print_json(&r);
    } else {
        print_env(&r);
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench env`'s human-readable table.
fn print_env(r: &BenchEnvReport) {
    println!(
        "bench env: {} envs, {} threads, policy {}, schedule {}, approach {}",
        r.envs, r.threads, r.policy, r.schedule, r.approach
    );
    println!("  env-steps/s        {:>14.0}", r.env_steps_per_s);
    println!(
        "  (excluding fill)   {:>14.0}",
        r.env_steps_per_s_excluding_fill
    );
    let w = &r.windows;
    println!(
        "  per window (of {})  median {:.0}, range {:.0}–{:.0}",
        w.count, w.median_env_steps_per_s, w.min_env_steps_per_s, w.max_env_steps_per_s
    );
    let blocks = r.schedule == "blocks";
    if blocks {
        println!(
            "  fill / step           {:.3} s / {:.3} s (the policy runs inside the step)",
            r.fill_s, r.step_s
        );
    } else {
        println!(
            "  fill / policy / step  {:.3} s / {:.3} s / {:.3} s",
            r.fill_s, r.policy_s, r.step_s
        );
    }
    println!(
        "  traffic buffers       {:.3} core-s, ≈ {:.0} % of the step",
        r.buffer_core_s,
        100.0 * r.buffer_fraction_of_step
    );
    println!(
        "  episodes {} (collision {}, stop {}, success {})",
        r.episodes, r.collisions, r.stops, r.successes
    );
    if let (Some(b), Some(a)) = (r.probe_ghz.before, r.probe_ghz.after) {
        println!(
            "  core-speed probe      {b:.2} / {a:.2} GHz before / after \
             (dependent adds; a contended or throttled host reads low)"
        );
    }
    if let Some(ph) = &r.phases {
        println!(
            "  phases (a second, instrumented pass: {:.0} env-steps/s)",
            ph.env_steps_per_s
        );
        println!("    phase        ns per env-step and core   share of the step");
        for name in PHASE_NAMES {
            println!(
                "    {name:<12} {:>10.1} {:>24.1} %",
                ph.core_ns_per_env_step[name],
                100.0 * ph.fraction_of_step[name]
            );
        }
        println!(
            "    {:<12} {:>35.1} %",
            if blocks {
                "other+policy"
            } else {
                "unaccounted"
            },
            100.0 * ph.unaccounted_fraction
        );
    }
}
