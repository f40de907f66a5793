//! `bench env` as a library pipeline: merge env-steps per second of the
//! batched environment under a built-in policy (docs/DESIGN.md: the
//! schedules), with the per-window spread, the inter-episode buffers' share,
//! an optional per-phase split, and a core-speed probe before and after.
//! Env throughput counts merge steps taken by the policy; the time includes
//! the initial traffic fill and every inter-episode buffer.
//!
//! Shared and virtual machines drift in speed within a run, so the stepping
//! is split into windows (a tenth of the run each, at least one batch) and
//! the median and the range of their rates are reported: a wide range says
//! that the overall figure mixes fast and slow spells. With `phases`, a
//! second pass of the same length times every phase of the step on its own
//! clock (`env::phases`; the headline figure is the first, uninstrumented
//! pass). A probe of the core's speed before and after the run (a chain of
//! dependent integer adds, one per cycle) tells a slow host from a slow
//! build: on a contended virtual machine both it and the rates drop together.

use super::with_threads;
use crate::env::phases::{Calibration, PHASE_NAMES};
use crate::env::BatchEnv;
use crate::error::{Error, Result};
use crate::policy::Baseline;
use crate::Config;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Instant;

/// Order of work of a benchmark pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Schedule {
    /// `Blocks` where the policy allows it, else `Lockstep`.
    Auto,
    /// Every environment once per batch, the policy over the whole batch.
    Lockstep,
    /// Many steps of each block of environments in one task, policy included.
    Blocks,
}

/// What to measure.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchEnvOptions {
    pub envs: usize,
    /// Wall-clock seconds of stepping (after the fill), unless `steps`.
    pub seconds: f64,
    /// Exactly this many env-steps (rounded up to whole batches).
    pub steps: Option<u64>,
    /// A built-in policy name.
    pub policy: String,
    /// Worker threads (0 = all cores).
    pub threads: usize,
    pub seed: u64,
    pub schedule: Schedule,
    /// Also time every phase in a second, instrumented pass.
    pub phases: bool,
}

/// `bench env --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchEnvReport {
    pub envs: usize,
    pub threads: usize,
    pub policy: String,
    /// `blocks` or `lockstep`.
    pub schedule: String,
    pub approach: String,
    pub env_steps: u64,
    /// Env-steps per second of the whole run, fill included.
    pub env_steps_per_s: f64,
    pub env_steps_per_s_excluding_fill: f64,
    /// Creating the environments (their initial traffic) \[s].
    pub fill_s: f64,
    /// The policy's time outside the step (lockstep only) \[s].
    pub policy_s: f64,
    pub step_s: f64,
    /// Core time in the inter-episode buffers \[s].
    pub buffer_core_s: f64,
    pub buffer_fraction_of_step: f64,
    pub windows: Windows,
    pub episodes: u64,
    pub collisions: u64,
    pub stops: u64,
    pub successes: u64,
    /// The per-phase split (`phases` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phases: Option<PhaseSplit>,
    pub probe_ghz: Probe,
}

/// The run's windows: their count and rates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Windows {
    pub count: usize,
    pub median_env_steps_per_s: f64,
    pub min_env_steps_per_s: f64,
    pub max_env_steps_per_s: f64,
}

/// The instrumented pass: core time per phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseSplit {
    pub env_steps: u64,
    pub env_steps_per_s: f64,
    pub ticks_per_s: f64,
    /// Phase name → core nanoseconds per env-step.
    pub core_ns_per_env_step: BTreeMap<String, f64>,
    /// Phase name → share of the step's core time.
    pub fraction_of_step: BTreeMap<String, f64>,
    /// What the phases leave: fork/join, idle, and under blocks the policy.
    pub unaccounted_fraction: f64,
}

/// The core-speed probe before and after the run \[GHz] (x86-64 only).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Probe {
    pub before: Option<f64>,
    pub after: Option<f64>,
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
fn pass(args: &BenchEnvOptions, env: &mut BatchEnv, policy: &mut Baseline, blocks: bool) -> Pass {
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
    args: &BenchEnvOptions,
    env: &mut BatchEnv,
    policy: &mut Baseline,
    blocks: bool,
) -> PhaseSplit {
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
    let named = |f: &dyn Fn(f64) -> f64| -> BTreeMap<String, f64> {
        PHASE_NAMES
            .iter()
            .zip(core_s)
            .map(|(n, x)| (n.to_string(), f(x)))
            .collect()
    };
    PhaseSplit {
        env_steps: r.steps,
        env_steps_per_s: r.steps as f64 / (r.policy_s + r.step_s),
        ticks_per_s: hz,
        core_ns_per_env_step: named(&per_step),
        fraction_of_step: named(&|x| x / step_core_s),
        unaccounted_fraction: 1.0 - core_s.iter().sum::<f64>() / step_core_s,
    }
}

/// Whether `policy` runs block-major under `schedule` (an error for a
/// policy that cannot).
fn blocks_for(schedule: Schedule, policy: &Baseline, name: &str) -> Result<bool> {
    Ok(match schedule {
        Schedule::Lockstep => false,
        Schedule::Auto => policy.row_wise().is_some(),
        Schedule::Blocks if policy.row_wise().is_none() => {
            return Err(Error::Input(format!(
                "--schedule blocks needs a policy that acts on each observation row alone \
                 (constant:A or idm); `{name}` draws from one stream over the whole batch: \
                 use --schedule lockstep"
            )))
        }
        Schedule::Blocks => true,
    })
}

/// Measure `cfg`'s environment under `opts`.
pub fn bench_env(cfg: &Config, opts: &BenchEnvOptions) -> Result<BenchEnvReport> {
    if opts.envs == 0 {
        return Err(Error::invalid("--envs", 0, "≥ 1".into()));
    }
    if opts.steps == Some(0) {
        return Err(Error::invalid("--steps", 0, "≥ 1".into()));
    }
    if !(opts.seconds.is_finite() && opts.seconds > 0.0) {
        return Err(Error::invalid(
            "--seconds",
            opts.seconds,
            "a positive number".into(),
        ));
    }
    let mut policy = Baseline::parse(&opts.policy, cfg, opts.seed)?;
    let blocks = blocks_for(opts.schedule, &policy, &opts.policy)?;
    let mut need = vec![super::memory::envs(cfg, opts.envs, "--envs")];
    let a = cfg.run.approach;
    need.push(crate::mem::Item::new(
        "the action rows",
        (opts.envs as u64).saturating_mul(a.act_dim() as u64 * 4),
    ));
    crate::mem::ensure_fits(&need)?;
    let before = probe_ghz();
    let mut r = with_threads(opts.threads, || -> Result<BenchEnvReport> {
        let t0 = Instant::now();
        let mut env = BatchEnv::new(cfg, opts.envs, opts.seed)?;
        let fill_s = t0.elapsed().as_secs_f64();
        let mut p = pass(opts, &mut env, &mut policy, blocks);
        // Sorted in place: the first and last are the slowest and fastest.
        let median = median(&mut p.windows);
        let total = fill_s + p.policy_s + p.step_s;
        // Core time in the buffers, against the core time of the step (all
        // threads busy through it).
        let buffer_core_s = env.buffer_time().as_secs_f64();
        let threads = rayon::current_num_threads();
        let phases = opts
            .phases
            .then(|| phase_pass(opts, &mut env, &mut policy, blocks));
        Ok(BenchEnvReport {
            envs: opts.envs,
            threads,
            policy: opts.policy.clone(),
            schedule: if blocks { "blocks" } else { "lockstep" }.into(),
            approach: cfg.run.approach.name().into(),
            env_steps: p.steps,
            env_steps_per_s: p.steps as f64 / total,
            env_steps_per_s_excluding_fill: p.steps as f64 / (p.policy_s + p.step_s),
            fill_s,
            policy_s: p.policy_s,
            step_s: p.step_s,
            buffer_core_s,
            buffer_fraction_of_step: buffer_core_s / (threads as f64 * p.step_s),
            windows: Windows {
                count: p.windows.len(),
                median_env_steps_per_s: median,
                min_env_steps_per_s: p.windows.first().copied().unwrap_or(0.0),
                max_env_steps_per_s: p.windows.last().copied().unwrap_or(0.0),
            },
            episodes: p.episodes,
            collisions: p.collisions,
            stops: p.stops,
            successes: p.successes,
            phases,
            probe_ghz: Probe {
                before,
                after: None,
            },
        })
    })??;
    r.probe_ghz.after = probe_ghz();
    Ok(r)
}

/// The speed of one core in GHz, read as the rate of a chain of dependent
/// integer adds (one per cycle on x86-64 cores), best of five ≈ 10 ms
/// readings; `None` on other architectures.
pub fn probe_ghz() -> Option<f64> {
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
pub fn median(t: &mut [f64]) -> f64 {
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
