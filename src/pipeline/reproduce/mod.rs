//! The paper's study end to end (docs/MODEL.md §7–§9), as a sweep: every
//! approach × training seed × reward — the paper's (`reward.w_gap = 0`) and
//! the configured default (with the near-miss term) — is trained and
//! evaluated into `OUT/runs/<run id>/` by the sweep runner (so a study can be
//! sharded over processes or a cluster, and a re-run skips finished runs);
//! when every run is complete, [`results`] selects policies by three rules
//! ([`selection`]),
//! [`findings`] checks the paper's claims, [`figures`] draws Figs. 4–6, and
//! `OUT/REPORT.md` ([`markdown`]) and `OUT/report.json` are written.
//!
//! Each run is evaluated on the same test traffic (seed `eval_seed + k` for
//! training seed k, whatever the approach or reward, so approaches compare
//! pairwise) with its validated best checkpoint (`eval.json`) and its final
//! one (`eval-final.json`); a seq-accel run also with the power limits
//! lifted (`eval-nolimits.json`, `eval-final-nolimits.json`).
//!
//! Training and checkpoint loading are passed in, so the pipeline can be
//! tested with a stand-in trainer and a built-in policy.

pub mod executor;
pub mod figures;
pub mod findings;
pub mod markdown;
pub mod results;
pub mod selection;

pub use executor::{LoadFn, ReproduceExecutor, TrainFn};
pub use results::ReproReport;
pub use selection::Selection;

use crate::error::Error;
use crate::fsio::{write_atomic, write_json};
use crate::sweep::runner::{run_sweep, SweepOptions};
use crate::sweep::{Plan, Shard};
use crate::{Approach, Config};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// What to reproduce.
#[derive(Debug, Clone)]
pub struct ReproduceOptions {
    pub out: PathBuf,
    pub approaches: Vec<Approach>,
    /// Training seeds 0..seeds per approach and reward.
    pub seeds: u64,
    /// Training budget per run [env steps].
    pub steps: u64,
    /// Test budget per run and checkpoint [env steps].
    pub eval_steps: u64,
    /// Test environments of training seed k use seed `eval_seed + k`.
    pub eval_seed: u64,
    /// Which runs this process takes.
    pub shard: Shard,
    /// Runs trained at once in this process.
    pub jobs: usize,
    /// Worker threads in total (0 = all cores).
    pub threads: usize,
    /// Continue an incomplete run from its checkpoint (a stopped study) instead
    /// of redoing it (`SweepOptions::resume_incomplete`).
    pub resume_incomplete: bool,
    pub quiet: bool,
    /// The command line, for the report.
    pub command: String,
}

/// Parallel environments of every test run (the paper's protocol does not
/// depend on it; 256 keeps the test runs short).
pub const EVAL_ENVS: usize = 256;

/// What `reproduce` did.
#[derive(Debug, Clone)]
pub struct ReproduceSummary {
    /// Runs planned, and of them complete now.
    pub planned: usize,
    pub complete: usize,
    /// Runs of this shard that failed (their `error.txt` says why).
    pub failed: Vec<String>,
    /// `OUT/REPORT.md`, once every run is complete.
    pub report: Option<PathBuf>,
    pub notes: Vec<String>,
    pub wall_s: f64,
}

/// The rewards of the study: the paper's (no near-miss term) and, when the
/// base config has one, the base config's.
pub fn study_rewards(base: &Config) -> Vec<f64> {
    let mut w = vec![0.0];
    if base.reward.w_gap != 0.0 {
        w.push(base.reward.w_gap);
    }
    w
}

/// The sweep plan of the study (written to `OUT/study.toml`; its base config
/// is `OUT/base.toml`).
fn plan_text(base: &Config, opts: &ReproduceOptions) -> String {
    let names: Vec<String> = opts
        .approaches
        .iter()
        .map(|a| format!("\"{}\"", a.name()))
        .collect();
    let seeds: Vec<String> = (0..opts.seeds).map(|k| k.to_string()).collect();
    let rewards: Vec<String> = study_rewards(base)
        .iter()
        .map(|w| toml::Value::Float(*w).to_string())
        .collect();
    let mut t = String::from("# The study of `batchsim reproduce` (written by it).\n");
    let _ = writeln!(t, "base = \"base.toml\"");
    let _ = writeln!(t, "approaches = [{}]", names.join(", "));
    let _ = writeln!(t, "seeds = [{}]", seeds.join(", "));
    let _ = writeln!(t, "[set]\n\"run.steps\" = {}", opts.steps);
    let _ = writeln!(t, "[axes]\n\"reward.w_gap\" = [{}]", rewards.join(", "));
    let _ = writeln!(
        t,
        "[eval]\nsteps = {}\nenvs = {EVAL_ENVS}\nseed_offset = {}",
        opts.eval_steps, opts.eval_seed
    );
    t
}

/// Run this shard of the study under `base`, then, once every run of the
/// study is complete, write the report.
pub fn reproduce(
    base: &Config,
    opts: &ReproduceOptions,
    train: TrainFn<'_>,
    load: LoadFn<'_>,
) -> anyhow::Result<ReproduceSummary> {
    if opts.seeds == 0 {
        return Err(Error::invalid("--seeds", 0, "≥ 1".into()).into());
    }
    if opts.eval_steps == 0 {
        return Err(Error::invalid("--eval-steps", 0, "≥ 1".into()).into());
    }
    if opts.eval_seed > i64::MAX as u64 {
        return Err(Error::invalid(
            "--eval-seed",
            opts.eval_seed,
            format!(
                "0 to {} (the study's plan stores it as a TOML integer)",
                i64::MAX
            ),
        )
        .into());
    }
    if opts.approaches.is_empty() {
        return Err(Error::Input("reproduce: no approach to run".into()).into());
    }
    let t0 = Instant::now();
    let out = &opts.out;
    crate::fsio::create_dir_all(out)?;
    write_atomic(&out.join("base.toml"), base.to_toml().as_bytes())?;
    let text = plan_text(base, opts);
    let plan_path = out.join("study.toml");
    write_atomic(&plan_path, text.as_bytes())?;
    let plan = Plan::from_str(&text, &plan_path.display().to_string(), out)?;
    let runs = plan.expand()?;
    let sweep = SweepOptions {
        out: out.join("runs"),
        shard: opts.shard,
        jobs: opts.jobs,
        threads: opts.threads,
        resume_incomplete: opts.resume_incomplete,
        progress: !opts.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr()),
    };
    let exec = ReproduceExecutor { train, load };
    let outcome = run_sweep(&plan, &runs, &sweep, &exec)?;
    let failed: Vec<String> = outcome
        .runs
        .iter()
        .filter(|(_, o)| matches!(o, crate::sweep::runner::Outcome::Failed(_)))
        .map(|(id, _)| id.clone())
        .collect();
    let complete = runs
        .iter()
        .filter(|r| crate::sweep::runner::is_complete(&sweep.out.join(&r.id)))
        .count();
    let mut summary = ReproduceSummary {
        planned: runs.len(),
        complete,
        failed,
        report: None,
        notes: Vec::new(),
        wall_s: 0.0,
    };
    if complete == runs.len() {
        let mut report = results::collect(base, opts, &runs, &sweep.out)?;
        report.notes = figures::draw(&mut report, opts, &runs, &sweep.out, load);
        summary.notes = report.notes.clone();
        report.wall_s = t0.elapsed().as_secs_f64();
        write_json(&out.join("report.json"), &report)?;
        let md = out.join("REPORT.md");
        write_atomic(&md, markdown::render(&report).as_bytes())?;
        summary.report = Some(md);
    }
    summary.wall_s = t0.elapsed().as_secs_f64();
    Ok(summary)
}
