//! The per-run work of a sweep behind one trait: the real executor trains
//! (`commands::train::train_run`), loads the actor (`policy::from_checkpoint`)
//! and evaluates it (`eval::evaluate`); the fake one — a testing aid selected
//! by `BATCHSIM_SWEEP_FAKE=1` — writes deterministic outputs computed from the
//! config, so the sweep machinery can be tested in seconds.

use super::plan::RunSpec;
use super::{fnv1a64, write_atomic};
use crate::commands::train::{train_run, TrainRun};
use crate::eval::{evaluate, EvalOptions};
use crate::sac::trainer::CHECKPOINT;
use anyhow::{Context, Result};
use serde_json::json;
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
/// including `eval.json` (Table II as `EvalReport::to_json()`) and, for the
/// report's wall-time column, `train.json` with a numeric `wall_s`.
/// The runner writes the completion marker after `run` returns `Ok`.
pub trait RunExecutor: Sync {
    fn run(&self, spec: &RunSpec, ctx: &RunContext<'_>) -> Result<()>;
}

/// Train, load the final checkpoint, evaluate deterministically.
#[derive(Debug, Clone, Default)]
pub struct RealExecutor;

impl RunExecutor for RealExecutor {
    fn run(&self, spec: &RunSpec, ctx: &RunContext<'_>) -> Result<()> {
        let cfg = &spec.config;
        let summary = train_run(
            cfg,
            &TrainRun {
                out: ctx.dir.to_path_buf(),
                threads: ctx.threads,
                resume: ctx.resume,
                quiet: true,
                keep_resume_state: false,
            },
        )
        .context("training")?;
        let train = json!({
            "checkpoint": summary.checkpoint.display().to_string(),
            "steps": cfg.run.steps,
            "wall_s": summary.wall_s,
            "phase_s": {"env": summary.phase_s[0], "inference": summary.phase_s[1], "update": summary.phase_s[2], "validation": summary.phase_s[3]},
        });
        write_json(&ctx.dir.join("train.json"), &train)?;
        let mut policy = crate::policy::from_checkpoint(&summary.checkpoint, cfg)
            .context("loading the trained actor")?;
        let opts = EvalOptions {
            episodes: spec.eval.episodes,
            steps: spec.eval.steps,
            seed: spec.seed.wrapping_add(spec.eval.seed_offset),
            envs: spec.eval.envs.unwrap_or(cfg.run.envs),
            progress: false,
        };
        let report =
            crate::commands::with_threads(ctx.threads, || evaluate(cfg, policy.as_mut(), &opts))?
                .context("evaluation")?;
        // eval.json holds only results (bit-identical across threads and
        // shards); the evaluation's timings go to eval_timing.json.
        let mut eval = report.to_json();
        if let Some(run) = eval.get_mut("run").and_then(|r| r.as_object_mut()) {
            let mut timing = serde_json::Map::new();
            for key in [
                "threads",
                "wall_s",
                "setup_s",
                "policy_s",
                "env_s",
                "env_steps_per_s",
            ] {
                if let Some(v) = run.remove(key) {
                    timing.insert(key.to_string(), v);
                }
            }
            write_json(&ctx.dir.join("eval_timing.json"), &timing.into())?;
            // The actor's name holds the absolute checkpoint path: keep it relative.
            let file = summary.checkpoint.file_name().map(|f| f.to_string_lossy());
            let file = file.as_deref().unwrap_or(CHECKPOINT);
            run.insert("policy".into(), json!(format!("actor:{file}")));
        }
        write_json(&ctx.dir.join("eval.json"), &eval)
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
        write_json(
            &ctx.dir.join("train.json"),
            &json!({"steps": cfg.run.steps, "wall_s": wall_s, "fake": true}),
        )?;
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
        let episodes = 100 + (splitmix(&mut state) * 50.0) as u64;
        let success = 0.8 + 0.2 * splitmix(&mut state);
        let collision = (1.0 - success) * splitmix(&mut state);
        let fuel = 0.01 + 0.004 * splitmix(&mut state) - cfg.reward.w_c * 0.1;
        let elec = -0.002 + 0.004 * splitmix(&mut state);
        let eval = json!({
            "episodes": episodes,
            "saturation_rate": if spec.approach == crate::Approach::SeqAccel { 0.25 * splitmix(&mut state) } else { 0.0 },
            "collision_rate": collision,
            "stop_rate": 1.0 - success - collision,
            "success_rate": success,
            "cost_fuel_usd": fuel,
            "cost_electricity_usd": elec,
            "cost_combined_usd": fuel + elec,
            "avg_jerk": 0.8 + 0.4 * splitmix(&mut state),
            "merge_behind_rate": 0.1 * splitmix(&mut state),
            "merge_ahead_p1_rate": 0.05 * splitmix(&mut state),
        });
        write_json(&ctx.dir.join("eval.json"), &eval)
    }
}

/// Pretty JSON with a trailing newline, written atomically.
pub fn write_json(path: &Path, v: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(v)? + "\n";
    write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}
