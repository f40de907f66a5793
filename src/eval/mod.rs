//! Evaluation of a policy over test episodes: the paper's Table II metrics
//! (docs/MODEL.md §8, [`metrics`]) with 95 % confidence intervals
//! ([`intervals`]), and episode traces (§9, [`trace`]).
//!
//! [`evaluate`] steps `envs` environments with the policy until `episodes`
//! episodes have finished (the first ones in step order, then environment
//! order, so the result does not depend on thread count) or, without
//! `episodes`, for `steps` environment steps (rounded up to whole batch
//! steps); episodes still running at the end are not counted.

pub mod intervals;
pub mod metrics;
pub mod trace;

pub use metrics::{paper_figure, Table, Tally};

use crate::config::validation_seed;
use crate::env::BatchEnv;
use crate::policy::{ActorPolicy, Policy};
use crate::sac::{Learner, Validation};
use crate::vecenv::VecEnv;
use crate::{Config, Error};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// How much to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// Stop after this many finished episodes (takes precedence over `steps`).
    pub episodes: Option<u64>,
    /// Otherwise stop after this many environment steps (paper: 1 000 000).
    pub steps: u64,
    /// Seed of the evaluation environments.
    pub seed: u64,
    /// Parallel environments.
    pub envs: usize,
    /// Show a progress bar.
    pub progress: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            episodes: None,
            steps: 1_000_000,
            seed: 0,
            envs: 256,
            progress: false,
        }
    }
}

/// What was evaluated: the deterministic part of a report's `run`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunId {
    pub policy: String,
    pub approach: String,
    pub seed: u64,
    pub envs: usize,
}

/// How fast an evaluation ran (not part of the deterministic metrics).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalTiming {
    pub threads: usize,
    /// Wall time including environment creation \[s].
    pub wall_s: f64,
    /// Of which: creating the environments (traffic warm-up) \[s].
    pub setup_s: f64,
    /// Of which: the policy's `act` \[s].
    pub policy_s: f64,
    /// Of which: stepping the environments \[s].
    pub env_s: f64,
    /// Environment steps per second of wall time.
    pub env_steps_per_s: f64,
}

/// What was evaluated and how fast.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunInfo {
    #[serde(flatten)]
    pub id: RunId,
    #[serde(flatten)]
    pub timing: EvalTiming,
}

/// Table II of one evaluation; `to_json()` gives the keys of `batchsim eval --json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// The metrics (flattened into the top level of the JSON).
    #[serde(flatten)]
    pub table: Table,
    /// Policy, approach, seed, and measured speed.
    pub run: RunInfo,
}

impl EvalReport {
    /// The report as JSON (keys: episodes, env_steps, saturation_rate,
    /// collision_rate, stop_rate, success_rate, truncated_rate,
    /// cost_fuel_usd, cost_electricity_usd, cost_combined_usd, avg_jerk,
    /// merge_behind_rate, merge_ahead_p1_rate, mean_return,
    /// mean_episode_steps, counts {…}, ci95 {key: [lo, hi]}, run {…}).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("the report serialises")
    }
}

/// Evaluate `policy` on fresh environments of `cfg`.
pub fn evaluate(
    cfg: &Config,
    policy: &mut dyn Policy,
    opts: &EvalOptions,
) -> crate::Result<EvalReport> {
    if opts.envs == 0 {
        return Err(Error::invalid("envs", 0, "≥ 1".into()));
    }
    if opts.episodes == Some(0) {
        return Err(Error::invalid("episodes", 0, "≥ 1".into()));
    }
    if opts.episodes.is_none() && opts.steps == 0 {
        return Err(Error::invalid("steps", 0, "≥ 1".into()));
    }
    let t0 = Instant::now();
    let mut env = BatchEnv::new(cfg, opts.envs, opts.seed)?;
    run(cfg, policy, opts, &mut env, t0)
}

/// Evaluate `policy` on `env`, environments in the state [`BatchEnv::new`]
/// gives for `opts` (a clone of such a pristine batch gives the same result:
/// the validator fills its environments once and evaluates on clones).
/// `t0` is when setting up the environments began (for `setup_s`).
fn run(
    cfg: &Config,
    policy: &mut dyn Policy,
    opts: &EvalOptions,
    env: &mut BatchEnv,
    t0: Instant,
) -> crate::Result<EvalReport> {
    let n = opts.envs as u64;
    let mut actions = vec![0f32; opts.envs * env.act_dim()];
    let setup_s = t0.elapsed().as_secs_f64();
    let (mut policy_s, mut env_s) = (0.0, 0.0);
    let bar = progress_bar(opts);
    let mut tally = Tally::default();
    let mut steps = 0u64;
    loop {
        let done = match opts.episodes {
            Some(k) => tally.episodes >= k,
            None => steps >= opts.steps,
        };
        if done {
            break;
        }
        let t = Instant::now();
        policy.act(env.observations(), &mut actions);
        let t1 = Instant::now();
        env.check_actions(&actions)
            .map_err(|e| Error::Input(format!("policy {}: {e}", policy.name())))?;
        env.step_unchecked(&actions);
        policy_s += (t1 - t).as_secs_f64();
        env_s += t1.elapsed().as_secs_f64();
        steps += n;
        for s in env.finished() {
            if opts.episodes.is_some_and(|k| tally.episodes >= k) {
                break;
            }
            tally.add(s);
        }
        bar.set_position(match opts.episodes {
            Some(_) => tally.episodes,
            None => steps.min(opts.steps),
        });
    }
    bar.finish_and_clear();
    if tally.episodes == 0 {
        return Err(Error::Input(format!(
            "no episode finished within {steps} environment steps; evaluate more steps"
        )));
    }
    let wall_s = t0.elapsed().as_secs_f64();
    Ok(EvalReport {
        table: Table::new(&tally, steps),
        run: RunInfo {
            id: RunId {
                policy: policy.name(),
                approach: cfg.run.approach.name().to_string(),
                seed: opts.seed,
                envs: opts.envs,
            },
            timing: EvalTiming {
                threads: rayon::current_num_threads(),
                wall_s,
                setup_s,
                policy_s,
                env_s,
                env_steps_per_s: steps as f64 / wall_s.max(1e-9),
            },
        },
    })
}

/// Environments of a validation run (many, for batched inference).
pub const VALIDATION_ENVS: usize = 1024;

/// The validator of a training run on the merge environment
/// (`sac::validation`): the learner's evaluated policy, deterministic, for
/// `run.validate_episodes` episodes of traffic of seed
/// [`validation_seed`]`(run.seed)` in [`VALIDATION_ENVS`] environments.
///
/// Every validation starts from the same traffic, so the environments are
/// created (and their 60 s of initial traffic run) once, and each
/// validation evaluates on a copy of them: the result is that of
/// [`evaluate`] on fresh environments, without 41 fills in a 1M-step run.
pub fn validator(
    cfg: &Config,
) -> crate::Result<impl FnMut(&Learner) -> crate::Result<Validation> + '_> {
    let mut policy = ActorPolicy::for_validation(cfg)?;
    let opts = validation_options(cfg);
    let fresh = BatchEnv::new(cfg, opts.envs, opts.seed)?;
    Ok(move |l: &Learner| {
        policy.set_from(l)?;
        let t0 = Instant::now();
        let mut env = fresh.clone();
        Ok(validation_of(
            &run(cfg, &mut policy, &opts, &mut env, t0)?.table,
        ))
    })
}

/// What a validation evaluates: `run.validate_episodes` episodes of traffic
/// of seed [`validation_seed`]`(run.seed)` in [`VALIDATION_ENVS`] environments.
fn validation_options(cfg: &Config) -> EvalOptions {
    EvalOptions {
        episodes: Some(cfg.run.validate_episodes.max(1)),
        steps: 0,
        seed: validation_seed(cfg.run.seed),
        envs: VALIDATION_ENVS,
        progress: false,
    }
}

/// A validation's score from its evaluation table.
fn validation_of(t: &Table) -> Validation {
    Validation {
        episodes: t.episodes,
        collisions: t.counts.collision,
        stops: t.counts.stop,
        mean_return: t.mean_return,
    }
}

fn progress_bar(opts: &EvalOptions) -> indicatif::ProgressBar {
    if !opts.progress {
        return indicatif::ProgressBar::hidden();
    }
    let (len, unit) = match opts.episodes {
        Some(k) => (k, "episodes"),
        None => (opts.steps, "steps"),
    };
    let bar = indicatif::ProgressBar::new(len);
    let style = indicatif::ProgressStyle::with_template(&format!(
        "eval {{bar:40}} {{pos}}/{{len}} {unit} ({{per_sec}}, eta {{eta}})"
    ))
    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    bar.set_style(style);
    bar
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sac::Backend;

    /// The validator's copies of its once-filled environments give what
    /// fresh environments give, at every call (a copy that kept the
    /// previous validation's traffic, or a fill with another seed, would
    /// change the counts or the mean return).
    #[test]
    fn validation_on_copies_equals_fresh_evaluation() {
        let mut cfg = Config::default();
        cfg.run.validate_episodes = 300;
        let (od, ad) = (cfg.run.approach.obs_dim(), cfg.run.approach.act_dim());
        let learners = [3, 4].map(|s| Learner::new(&cfg, od, ad, s, Backend::Fused).unwrap());
        let mut validate = validator(&cfg).unwrap();
        let fresh = |l: &Learner| {
            let mut policy = ActorPolicy::for_validation(&cfg).unwrap();
            policy.set_from(l).unwrap();
            let opts = validation_options(&cfg);
            validation_of(&evaluate(&cfg, &mut policy, &opts).unwrap().table)
        };
        let want = learners.each_ref().map(fresh);
        assert_ne!(want[0], want[1], "the two actors should act differently");
        for l in [0, 1, 0] {
            assert_eq!(validate(&learners[l]).unwrap(), want[l], "actor {l}");
        }
    }
}
