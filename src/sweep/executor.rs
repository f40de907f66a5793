//! The per-run work of a sweep behind one trait: the real executor trains
//! (`pipeline::train_run`), loads the actor (`policy::from_checkpoint`)
//! and evaluates it (`pipeline::evaluate_into`); the fake one — a testing
//! aid selected by `BATCHSIM_SWEEP_FAKE=1` — writes deterministic outputs
//! computed from the config, so the sweep machinery can be tested in seconds.

use super::fnv1a64;
use super::plan::RunSpec;
use crate::eval::metrics::{Counts, Table, Tally};
use crate::eval::{EvalOptions, RunId};
use crate::fsio::write_json;
use crate::pipeline::{evaluate_into, train_run, EvalRecord, TrainRecord, TrainSummary};
use crate::sac::TrainOptions;
use anyhow::{Context, Result};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// What the runner hands an executor for one run.
#[derive(Debug, Clone)]
pub struct RunContext<'a> {
    /// The run folder (exists; holds `config.toml`).
    pub dir: &'a Path,
    /// Worker threads for this run (≥ 1; already split between `--jobs`).
    pub threads: usize,
    /// Continue from the folder's last checkpoint (`--resume-incomplete`).
    pub resume: bool,
}

/// The work of one run: read `spec.config`, write outputs into `ctx.dir`,
/// including `eval.json` (an [`EvalRecord`]) and, for the report's
/// wall-time column, `train.json` (a [`TrainRecord`]).
/// The runner writes the completion marker after `run` returns `Ok`.
pub trait RunExecutor: Sync {
    fn run(&self, spec: &RunSpec, ctx: &RunContext<'_>) -> Result<()>;

    /// Bytes one run takes at its peak, with what sets them (checked for
    /// the runs that go at once before the sweep starts); 0 by default.
    fn memory(&self, _spec: &RunSpec) -> (u64, String) {
        (0, String::new())
    }
}

/// Train, load the final checkpoint, evaluate deterministically.
#[derive(Debug, Clone, Default)]
pub struct RealExecutor;

/// The peak memory of a sweep run that trains, then evaluates: the larger
/// of the two, with what sets it.
pub fn train_eval_memory(spec: &RunSpec) -> (u64, String) {
    use crate::pipeline::memory;
    let cfg = &spec.config;
    let envs = spec.eval.envs.unwrap_or(cfg.run.envs);
    let train = memory::total(&memory::train(cfg, 0));
    let eval = memory::total(&memory::eval(cfg, envs, "[eval] envs"));
    let what = format!(
        "run.envs = {}, sac.buffer_size = {}, [eval] envs = {envs}",
        cfg.run.envs, cfg.sac.buffer_size
    );
    (train.max(eval), what)
}

/// Train a sweep run into its folder with `train` (no resume state kept:
/// the run is final) and write its `train.json`.
pub fn train_into(
    spec: &RunSpec,
    ctx: &RunContext<'_>,
    train: &dyn Fn(&crate::Config, usize, &TrainOptions) -> Result<TrainSummary>,
) -> Result<TrainSummary> {
    let cfg = &spec.config;
    let opts = TrainOptions {
        resume: ctx.resume,
        quiet: true,
        keep_resume_state: false,
        ..TrainOptions::new(ctx.dir)
    };
    let summary = train(cfg, ctx.threads, &opts).context("training")?;
    write_json(
        &ctx.dir.join("train.json"),
        &TrainRecord::of(&summary, cfg.run.steps),
    )?;
    Ok(summary)
}

impl RunExecutor for RealExecutor {
    fn memory(&self, spec: &RunSpec) -> (u64, String) {
        train_eval_memory(spec)
    }

    fn run(&self, spec: &RunSpec, ctx: &RunContext<'_>) -> Result<()> {
        let cfg = &spec.config;
        let summary = train_into(spec, ctx, &|c, t, o| Ok(train_run(c, t, o)?))?;
        let mut policy = crate::policy::from_checkpoint(&summary.checkpoint, cfg)
            .context("loading the trained actor")?;
        let opts = EvalOptions {
            episodes: spec.eval.episodes,
            steps: spec.eval.steps,
            seed: spec.seed.wrapping_add(spec.eval.seed_offset),
            envs: spec.eval.envs.unwrap_or(cfg.run.envs),
            progress: false,
        };
        evaluate_into(
            ctx.dir,
            crate::pipeline::evaluate::EVAL,
            cfg,
            policy.as_mut(),
            &summary.checkpoint,
            &opts,
            ctx.threads,
        )
        .context("evaluation")?;
        Ok(())
    }
}

/// Deterministic stand-in for train + eval (testing aid, `BATCHSIM_SWEEP_FAKE=1`).
///
/// Outputs are a pure function of the effective config, so any sharding or
/// job count gives byte-identical files. Two more variables steer it:
/// `BATCHSIM_SWEEP_FAKE_FAIL=S` makes runs whose id contains `S` fail, and
/// `BATCHSIM_SWEEP_FAKE_EXIT_AFTER=K` ends the process (exit 137, as if
/// killed) in the middle of its (K+1)-th run, after a partial `train.json`.
/// `BATCHSIM_SWEEP_FAKE_LOG=FILE` appends each executed run id to FILE.
#[derive(Debug, Default)]
pub struct FakeExecutor {
    /// Fail runs whose id contains this.
    pub fail: Option<String>,
    /// Exit the process during run number `exit_after + 1` of this process.
    pub exit_after: Option<usize>,
    /// Append executed run ids here.
    pub log: Option<std::path::PathBuf>,
    started: AtomicUsize,
}

impl FakeExecutor {
    /// The fake executor if `BATCHSIM_SWEEP_FAKE=1`, configured from the environment.
    pub fn from_env() -> Option<Self> {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        (var("BATCHSIM_SWEEP_FAKE").as_deref() == Some("1")).then(|| FakeExecutor {
            fail: var("BATCHSIM_SWEEP_FAKE_FAIL"),
            exit_after: var("BATCHSIM_SWEEP_FAKE_EXIT_AFTER").and_then(|v| v.parse().ok()),
            log: var("BATCHSIM_SWEEP_FAKE_LOG").map(Into::into),
            started: AtomicUsize::new(0),
        })
    }
}

/// SplitMix64: a tiny deterministic generator for the fake metrics.
fn splitmix(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

impl RunExecutor for FakeExecutor {
    fn run(&self, spec: &RunSpec, ctx: &RunContext<'_>) -> Result<()> {
        let n = self.started.fetch_add(1, Ordering::SeqCst);
        if let Some(log) = &self.log {
            use std::io::Write;
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(log)?;
            writeln!(f, "{}", spec.id)?;
        }
        let cfg = &spec.config;
        let mut state = fnv1a64(cfg.to_toml().as_bytes());
        let wall_s = 10.0 + (cfg.run.steps as f64).sqrt() * splitmix(&mut state);
        let train = TrainRecord {
            checkpoint: None,
            steps: cfg.run.steps,
            wall_s,
            phase_s: None,
            fake: Some(true),
        };
        write_json(&ctx.dir.join("train.json"), &train)?;
        if self.exit_after.is_some_and(|k| n >= k) {
            eprintln!(
                "fake executor: exiting in the middle of run {} (BATCHSIM_SWEEP_FAKE_EXIT_AFTER)",
                spec.id
            );
            std::process::exit(137);
        }
        if self.fail.as_deref().is_some_and(|s| spec.id.contains(s)) {
            anyhow::bail!(
                "fake executor: failing {} on purpose (BATCHSIM_SWEEP_FAKE_FAIL)",
                spec.id
            );
        }
        let record = EvalRecord {
            table: fake_table(spec, &mut state),
            run: RunId {
                policy: "fake".into(),
                approach: spec.approach.name().into(),
                seed: spec.seed,
                envs: spec.eval.envs.unwrap_or(cfg.run.envs),
            },
        };
        write_json(&ctx.dir.join("eval.json"), &record)?;
        Ok(())
    }
}

/// Fake Table II figures drawn from `state` (rates that add up, costs that
/// fall with `reward.w_c`, saturation only under seq-accel).
fn fake_table(spec: &RunSpec, state: &mut u64) -> Table {
    let episodes = 100 + (splitmix(state) * 50.0) as u64;
    let success = 0.8 + 0.2 * splitmix(state);
    let collision = (1.0 - success) * splitmix(state);
    let fuel = 0.01 + 0.004 * splitmix(state) - spec.config.reward.w_c * 0.1;
    let elec = -0.002 + 0.004 * splitmix(state);
    let saturation = match spec.approach {
        crate::Approach::SeqAccel => 0.25 * splitmix(state),
        _ => 0.0,
    };
    let jerk = 0.8 + 0.4 * splitmix(state);
    let behind = 0.1 * splitmix(state);
    let ahead = 0.05 * splitmix(state);
    let count = |rate: f64| (rate * episodes as f64).round() as u64;
    Table {
        episodes,
        env_steps: spec.eval.steps,
        saturation_rate: saturation,
        collision_rate: collision,
        stop_rate: 1.0 - success - collision,
        success_rate: success,
        truncated_rate: 0.0,
        cost_fuel_usd: fuel,
        cost_electricity_usd: elec,
        cost_combined_usd: fuel + elec,
        avg_jerk: jerk,
        merge_behind_rate: behind,
        merge_ahead_p1_rate: ahead,
        counts: Counts {
            collision: count(collision),
            stop: count(1.0 - success - collision),
            success: count(success),
            truncated: 0,
            saturated: count(saturation),
            merge_behind: count(behind),
            merge_ahead_p1: count(ahead),
            saturated_steps: count(saturation) * 10,
        },
        ..Table::new(&Tally::default(), 0)
    }
}
