//! `batchsim bench env|sac`: throughput of the batched environment and of the
//! learner. Env throughput counts merge steps taken by the policy; the time
//! includes the initial traffic fill and every inter-episode buffer.
//!
//! Shared and virtual machines drift in speed within a run, so `bench env`
//! also splits the stepping into windows (a tenth of the run each, at least
//! one batch) and reports the median and the range of their rates: a wide
//! range says that the overall figure mixes fast and slow spells.

use crate::cli::{BenchArgs, BenchEnvArgs, BenchTarget};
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

fn env(args: BenchEnvArgs) -> Result<ExitCode> {
    let cfg = super::load_config(&args.common)?;
    if args.envs == 0 {
        bail!("--envs must be at least 1");
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds must be a positive number, got {}", args.seconds);
    }
    let mut policy = Baseline::parse(&args.policy, &cfg.idm, cfg.run.dt, args.seed)?;
    let threads = args.threads;
    let r = super::with_threads(threads, || -> Result<serde_json::Value> {
        let t0 = Instant::now();
        let mut env = BatchEnv::new(&cfg, args.envs, args.seed)?;
        let fill_s = t0.elapsed().as_secs_f64();
        let approach = cfg.run.approach;
        let mut actions = vec![0f32; args.envs * approach.act_dim()];
        let (mut policy_s, mut step_s) = (0.0, 0.0);
        let mut steps = 0u64;
        let (mut episodes, mut collisions, mut stops, mut successes) = (0u64, 0u64, 0u64, 0u64);
        let start = Instant::now();
        let batches = args.steps.map(|s| s.div_ceil(args.envs as u64));
        let mut done = 0u64;
        // Per-window rates: (steps, policy + step seconds) of each window.
        let window_s = args.seconds / 10.0;
        let window_batches = batches.map(|b| b.div_ceil(10));
        let mut windows: Vec<f64> = Vec::new();
        let (mut w_steps, mut w_s, mut w_batches) = (0u64, 0.0f64, 0u64);
        while match batches {
            Some(b) => done < b,
            None => start.elapsed().as_secs_f64() < args.seconds,
        } {
            done += 1;
            let t = Instant::now();
            policy.act(
                &env.params().powertrain,
                approach,
                crate::vecenv::VecEnv::observations(&env),
                &mut actions,
            );
            let t1 = Instant::now();
            env.step_unchecked(&actions);
            let t2 = Instant::now();
            policy_s += (t1 - t).as_secs_f64();
            step_s += (t2 - t1).as_secs_f64();
            steps += args.envs as u64;
            w_steps += args.envs as u64;
            w_s += (t2 - t).as_secs_f64();
            w_batches += 1;
            let full = match window_batches {
                Some(b) => w_batches >= b,
                None => w_s >= window_s,
            };
            if full {
                windows.push(w_steps as f64 / w_s);
                (w_steps, w_s, w_batches) = (0, 0.0, 0);
            }
            for s in env.finished() {
                episodes += 1;
                use crate::env::Outcome::*;
                match s.outcome {
                    Collision => collisions += 1,
                    Stop => stops += 1,
                    Success => successes += 1,
                    _ => {}
                }
            }
        }
        if w_batches > 0 {
            windows.push(w_steps as f64 / w_s);
        }
        // Sorted in place: the first and last are the slowest and fastest.
        let median = median(&mut windows);
        let total = fill_s + policy_s + step_s;
        // Core time in the buffers, against the core time of the step (all
        // threads busy through it).
        let buffer_core_s = env.buffer_time().as_secs_f64();
        let threads = rayon::current_num_threads();
        Ok(serde_json::json!({
            "envs": args.envs,
            "threads": threads,
            "policy": args.policy,
            "approach": approach.name(),
            "env_steps": steps,
            "env_steps_per_s": steps as f64 / total,
            "env_steps_per_s_excluding_fill": steps as f64 / (policy_s + step_s),
            "fill_s": fill_s,
            "policy_s": policy_s,
            "step_s": step_s,
            "buffer_core_s": buffer_core_s,
            "buffer_fraction_of_step": buffer_core_s / (threads as f64 * step_s),
            "windows": {
                "count": windows.len(),
                "median_env_steps_per_s": median,
                "min_env_steps_per_s": windows.first().copied().unwrap_or(0.0),
                "max_env_steps_per_s": windows.last().copied().unwrap_or(0.0),
            },
            "episodes": episodes,
            "collisions": collisions,
            "stops": stops,
            "successes": successes,
        }))
    })??;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!(
            "bench env: {} envs, {} threads, policy {}, approach {}",
            r["envs"], r["threads"], args.policy, r["approach"]
        );
        println!(
            "  env-steps/s        {:>14.0}",
            r["env_steps_per_s"].as_f64().unwrap_or(0.0)
        );
        println!(
            "  (excluding fill)   {:>14.0}",
            r["env_steps_per_s_excluding_fill"].as_f64().unwrap_or(0.0)
        );
        let w = &r["windows"];
        println!(
            "  per window (of {})  median {:.0}, range {:.0}–{:.0}",
            w["count"],
            w["median_env_steps_per_s"].as_f64().unwrap_or(0.0),
            w["min_env_steps_per_s"].as_f64().unwrap_or(0.0),
            w["max_env_steps_per_s"].as_f64().unwrap_or(0.0)
        );
        println!(
            "  fill / policy / step  {:.3} s / {:.3} s / {:.3} s",
            r["fill_s"].as_f64().unwrap_or(0.0),
            r["policy_s"].as_f64().unwrap_or(0.0),
            r["step_s"].as_f64().unwrap_or(0.0)
        );
        println!(
            "  traffic buffers       {:.3} core-s, ≈ {:.0} % of the step",
            r["buffer_core_s"].as_f64().unwrap_or(0.0),
            100.0 * r["buffer_fraction_of_step"].as_f64().unwrap_or(0.0)
        );
        println!(
            "  episodes {} (collision {}, stop {}, success {})",
            r["episodes"], r["collisions"], r["stops"], r["successes"]
        );
    }
    Ok(ExitCode::SUCCESS)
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
}
