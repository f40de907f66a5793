//! `batchsim bench env|sac`: throughput of the batched environment and of the
//! learner. Env throughput counts merge steps taken by the policy; the time
//! includes the initial traffic fill and every inter-episode buffer.
//!
//! Shared and virtual machines drift in speed within a run, so `bench env`
//! also splits the stepping into windows (a tenth of the run each, at least
//! one batch) and reports the median and the range of their rates: a wide
//! range says that the overall figure mixes fast and slow spells. With
//! `--phases`, a second pass of the same length times every phase of the
//! step on its own clock (`env::phases`; the headline figure is the first,
//! uninstrumented pass). A probe of the core's speed before and after the
//! run (a chain of dependent integer adds, one per cycle) tells a slow host
//! from a slow build: on a contended virtual machine both it and the rates
//! drop together.

use crate::cli::{BenchArgs, BenchEnvArgs, BenchTarget, Schedule};
use crate::env::phases::{Calibration, PHASE_NAMES};
use crate::env::BatchEnv;
use crate::policy::Baseline;
use anyhow::{bail, Result};
use std::process::ExitCode;
use std::time::Instant;

pub fn run(args: BenchArgs) -> Result<ExitCode> {
    match args.target {
        BenchTarget::Env(a) => env(a),
        BenchTarget::Sac(a) => super::bench_sac::run(a),
    }
}

/// What one stepping pass measured.
#[derive(Default)]
struct Pass {
    steps: u64,
    policy_s: f64,
    step_s: f64,
    /// Per-window rates (env-steps per second of policy + step time).
    windows: Vec<f64>,
    episodes: u64,
    collisions: u64,
    stops: u64,
    successes: u64,
}

/// Steps per block per task under `--schedule blocks`: a round of work
/// between two clock reads, ≈ 0.1 s at 4096 environments and 10 M
/// env-steps/s. Long rounds pay the cold start of each block (its columns
/// come back from L3) and the uneven end of a parallel region rarely:
/// measured in one process on the 2-core Zen 5, a step took 9 % less in
/// rounds of 64 than of 16, and 3 % less again in rounds of 256.
const ROUND_STEPS: u64 = 256;

/// Step `env` under `policy` for `args.seconds` of wall time (or
/// `args.steps` env-steps), in ten windows; with `blocks`, in block-major
/// rounds of [`ROUND_STEPS`] steps (`BatchEnv::rollout`, the policy inside
/// the step's time), else one lockstep batch at a time.
fn pass(args: &BenchEnvArgs, env: &mut BatchEnv, policy: &mut Baseline, blocks: bool) -> Pass {
    let approach = env.params().approach;
    let pt = env.params().powertrain.clone();
    let simd = crate::traffic::simd_enabled();
    let row_wise = policy.row_wise().filter(|_| blocks);
    let mut actions = vec![0f32; args.envs * approach.act_dim()];
    let mut r = Pass::default();
    let start = Instant::now();
    let batches = args.steps.map(|s| s.div_ceil(args.envs as u64));
    let mut done = 0u64;
    let window_s = args.seconds / 10.0;
    let window_batches = batches.map(|b| b.div_ceil(10));
    let (mut w_steps, mut w_s, mut w_batches) = (0u64, 0.0f64, 0u64);
    let count = |r: &mut Pass, s: &crate::env::EpisodeStats| {
        r.episodes += 1;
        use crate::env::Outcome::*;
        match s.outcome {
            Collision => r.collisions += 1,
            Stop => r.stops += 1,
            Success => r.successes += 1,
            _ => {}
        }
    };
    while match batches {
        Some(b) => done < b,
        None => start.elapsed().as_secs_f64() < args.seconds,
    } {
        let t = Instant::now();
        let k = match row_wise {
            Some(rp) => {
                // With --steps, a round ends at the run's and the window's end.
                let k = match (batches, window_batches) {
                    (Some(b), Some(wb)) => ROUND_STEPS.min(b - done).min(wb - w_batches),
                    _ => ROUND_STEPS,
                };
                let eps = env.rollout(k as u32, &|obs: &[f32], out: &mut [f32]| {
                    rp.act_rows(&pt, approach, simd, obs, out)
                });
                r.step_s += t.elapsed().as_secs_f64();
                eps.iter().for_each(|s| count(&mut r, s));
                k
            }
            None => {
                policy.act(
                    &pt,
                    approach,
                    crate::vecenv::VecEnv::observations(env),
                    &mut actions,
                );
                let t1 = Instant::now();
                env.step_unchecked(&actions);
                r.policy_s += (t1 - t).as_secs_f64();
                r.step_s += t1.elapsed().as_secs_f64();
                env.finished().for_each(|s| count(&mut r, s));
                1
            }
        };
        let dt = t.elapsed().as_secs_f64();
        done += k;
        r.steps += k * args.envs as u64;
        w_steps += k * args.envs as u64;
        w_s += dt;
        w_batches += k;
        let full = match window_batches {
            Some(b) => w_batches >= b,
            None => w_s >= window_s,
        };
        if full {
            r.windows.push(w_steps as f64 / w_s);
            (w_steps, w_s, w_batches) = (0, 0.0, 0);
        }
    }
    if w_batches > 0 {
        r.windows.push(w_steps as f64 / w_s);
    }
    r
}

/// `--phases`: a second pass as long as the first with every phase of the
/// step on its own clock. Core seconds per phase (summed over threads), as
/// nanoseconds per env-step and as fractions of the step's core time; what
/// the phases leave (`unaccounted`) is the rayon fork/join and idle time (and,
/// under `--schedule blocks`, the policy, which runs inside the step).
fn phase_pass(
    args: &BenchEnvArgs,
    env: &mut BatchEnv,
    policy: &mut Baseline,
    blocks: bool,
) -> serde_json::Value {
    env.set_phase_timing(true);
    let cal = Calibration::start();
    let r = pass(args, env, policy, blocks);
    let hz = cal.ticks_per_second();
    let ticks = env.phase_ticks();
    env.set_phase_timing(false);
    let threads = rayon::current_num_threads() as f64;
    let core_s = ticks.map(|t| t as f64 / hz);
    let step_core_s = threads * r.step_s;
    let per_step = |x: f64| 1e9 * x / r.steps.max(1) as f64;
    let named = |f: &dyn Fn(f64) -> f64| {
        let m: serde_json::Map<String, serde_json::Value> = PHASE_NAMES
            .iter()
            .zip(core_s)
            .map(|(n, x)| (n.to_string(), f(x).into()))
            .collect();
        serde_json::Value::Object(m)
    };
    serde_json::json!({
        "env_steps": r.steps,
        "env_steps_per_s": r.steps as f64 / (r.policy_s + r.step_s),
        "ticks_per_s": hz,
        "core_ns_per_env_step": named(&per_step),
        "fraction_of_step": named(&|x| x / step_core_s),
        "unaccounted_fraction": 1.0 - core_s.iter().sum::<f64>() / step_core_s,
    })
}

fn env(args: BenchEnvArgs) -> Result<ExitCode> {
    let cfg = super::load_config(&args.common)?;
    if args.envs == 0 {
        bail!("--envs must be at least 1");
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds must be a positive number, got {}", args.seconds);
    }
    let mut policy = Baseline::parse(&args.policy, &cfg.idm, cfg.run.dt, args.seed)?;
    let blocks = match args.schedule {
        Schedule::Lockstep => false,
        Schedule::Auto => policy.row_wise().is_some(),
        Schedule::Blocks if policy.row_wise().is_none() => bail!(
            "--schedule blocks needs a policy that acts on each observation row alone \
             (constant:A or idm); `{}` draws from one stream over the whole batch: \
             use --schedule lockstep",
            args.policy
        ),
        Schedule::Blocks => true,
    };
    let threads = args.threads;
    let probe_before = probe_ghz();
    let mut r = super::with_threads(threads, || -> Result<serde_json::Value> {
        let t0 = Instant::now();
        let mut env = BatchEnv::new(&cfg, args.envs, args.seed)?;
        let fill_s = t0.elapsed().as_secs_f64();
        let mut p = pass(&args, &mut env, &mut policy, blocks);
        // Sorted in place: the first and last are the slowest and fastest.
        let median = median(&mut p.windows);
        let total = fill_s + p.policy_s + p.step_s;
        // Core time in the buffers, against the core time of the step (all
        // threads busy through it).
        let buffer_core_s = env.buffer_time().as_secs_f64();
        let threads = rayon::current_num_threads();
        let mut r = serde_json::json!({
            "envs": args.envs,
            "threads": threads,
            "policy": args.policy,
            "schedule": if blocks { "blocks" } else { "lockstep" },
            "approach": cfg.run.approach.name(),
            "env_steps": p.steps,
            "env_steps_per_s": p.steps as f64 / total,
            "env_steps_per_s_excluding_fill": p.steps as f64 / (p.policy_s + p.step_s),
            "fill_s": fill_s,
            "policy_s": p.policy_s,
            "step_s": p.step_s,
            "buffer_core_s": buffer_core_s,
            "buffer_fraction_of_step": buffer_core_s / (threads as f64 * p.step_s),
            "windows": {
                "count": p.windows.len(),
                "median_env_steps_per_s": median,
                "min_env_steps_per_s": p.windows.first().copied().unwrap_or(0.0),
                "max_env_steps_per_s": p.windows.last().copied().unwrap_or(0.0),
            },
            "episodes": p.episodes,
            "collisions": p.collisions,
            "stops": p.stops,
            "successes": p.successes,
        });
        if args.phases {
            r["phases"] = phase_pass(&args, &mut env, &mut policy, blocks);
        }
        Ok(r)
    })??;
    r["probe_ghz"] = serde_json::json!({ "before": probe_before, "after": probe_ghz() });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print_env(&r);
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench env`'s human-readable table.
fn print_env(r: &serde_json::Value) {
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(0.0);
    println!(
        "bench env: {} envs, {} threads, policy {}, schedule {}, approach {}",
        r["envs"],
        r["threads"],
        r["policy"].as_str().unwrap_or(""),
        r["schedule"].as_str().unwrap_or(""),
        r["approach"]
    );
    println!("  env-steps/s        {:>14.0}", f(&r["env_steps_per_s"]));
    println!(
        "  (excluding fill)   {:>14.0}",
        f(&r["env_steps_per_s_excluding_fill"])
    );
    let w = &r["windows"];
    println!(
        "  per window (of {})  median {:.0}, range {:.0}–{:.0}",
        w["count"],
        f(&w["median_env_steps_per_s"]),
        f(&w["min_env_steps_per_s"]),
        f(&w["max_env_steps_per_s"])
    );
    if r["schedule"] == "blocks" {
        println!(
            "  fill / step           {:.3} s / {:.3} s (the policy runs inside the step)",
            f(&r["fill_s"]),
            f(&r["step_s"])
        );
    } else {
        println!(
            "  fill / policy / step  {:.3} s / {:.3} s / {:.3} s",
            f(&r["fill_s"]),
            f(&r["policy_s"]),
            f(&r["step_s"])
        );
    }
    println!(
        "  traffic buffers       {:.3} core-s, ≈ {:.0} % of the step",
        f(&r["buffer_core_s"]),
        100.0 * f(&r["buffer_fraction_of_step"])
    );
    println!(
        "  episodes {} (collision {}, stop {}, success {})",
        r["episodes"], r["collisions"], r["stops"], r["successes"]
    );
    let pr = &r["probe_ghz"];
    if let (Some(b), Some(a)) = (pr["before"].as_f64(), pr["after"].as_f64()) {
        println!(
            "  core-speed probe      {b:.2} / {a:.2} GHz before / after \
             (dependent adds; a contended or throttled host reads low)"
        );
    }
    let ph = &r["phases"];
    if !ph.is_null() {
        println!(
            "  phases (a second, instrumented pass: {:.0} env-steps/s)",
            f(&ph["env_steps_per_s"])
        );
        println!("    phase        ns per env-step and core   share of the step");
        for name in PHASE_NAMES {
            println!(
                "    {name:<12} {:>10.1} {:>24.1} %",
                f(&ph["core_ns_per_env_step"][name]),
                100.0 * f(&ph["fraction_of_step"][name])
            );
        }
        println!(
            "    {:<12} {:>35.1} %",
            if r["schedule"] == "blocks" {
                "other+policy"
            } else {
                "unaccounted"
            },
            100.0 * f(&ph["unaccounted_fraction"])
        );
    }
}

/// The speed of one core in GHz, read as the rate of a chain of dependent
/// integer adds (one per cycle on x86-64 cores), best of five ≈ 10 ms
/// readings; `None` on other architectures.
pub(super) fn probe_ghz() -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        const BLOCKS: u64 = 4_000_000;
        let best = (0..5)
            .map(|_| {
                let t = Instant::now();
                let mut x = 0u64;
                for _ in 0..BLOCKS {
                    // SAFETY: register arithmetic only.
                    unsafe {
                        std::arch::asm!(
                            "add {0}, 1", "add {0}, 1", "add {0}, 1", "add {0}, 1",
                            "add {0}, 1", "add {0}, 1", "add {0}, 1", "add {0}, 1",
                            inout(reg) x,
                            options(nomem, nostack)
                        )
                    };
                }
                assert_eq!(x, 8 * BLOCKS);
                8.0 * BLOCKS as f64 / t.elapsed().as_secs_f64() / 1e9
            })
            .fold(0.0, f64::max);
        Some(best)
    }
    #[cfg(not(target_arch = "x86_64"))]
    None
}

/// The median of `t`, which it sorts (the mean of the middle two for an even
/// count; 0 for none): `bench env`'s windows and `bench sac`'s timed blocks.
pub(super) fn median(t: &mut [f64]) -> f64 {
    t.sort_by(f64::total_cmp);
    match t.len() {
        0 => 0.0,
        k if k % 2 == 1 => t[k / 2],
        k => 0.5 * (t[k / 2 - 1] + t[k / 2]),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn median_of_odd_even_and_empty() {
        assert_eq!(super::median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(super::median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(super::median(&mut []), 0.0);
        let mut t = [5.0, 4.0, 1.0, 3.0, 2.0];
        assert_eq!(super::median(&mut t), 3.0);
        assert_eq!(t, [1.0, 2.0, 3.0, 4.0, 5.0]);
    }

    /// The probe reads a plausible clock (any core of this century runs
    /// between 0.3 and 7 GHz; a broken chain or timer lands far outside).
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn probe_reads_a_plausible_clock() {
        let g = super::probe_ghz().unwrap();
        assert!((0.3..7.0).contains(&g), "{g} GHz");
    }
}
