//! Evaluate a trained policy into its run folder (docs/MODEL.md §8):
//! `eval.json` holds only results (Table II, its counts and intervals, and
//! what was evaluated — identical bits for any thread count, shard or
//! machine), `eval_timing.json` how long it took.

use super::with_threads;
use crate::error::Result;
use crate::eval::{evaluate, EvalOptions, EvalReport, RunId, Table};
use crate::fsio::write_json;
use crate::policy::Policy;
use crate::Config;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The results file of an evaluation (`eval.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    /// The metrics (flattened into the top level).
    #[serde(flatten)]
    pub table: Table,
    /// What was evaluated.
    pub run: RunId,
}

/// Name of a run folder's evaluation (`eval.json`, `eval_timing.json`).
pub const EVAL: &str = "eval";

/// Evaluate `policy` (loaded from `checkpoint`) under `cfg` on `threads`
/// workers and write `dir/<name>.json` and `dir/<name>_timing.json`. The
/// policy is named by its checkpoint's file name (`actor:best.safetensors`),
/// not its absolute path, so the results do not depend on where the run
/// folder lies.
pub fn evaluate_into(
    dir: &Path,
    name: &str,
    cfg: &Config,
    policy: &mut dyn Policy,
    checkpoint: &Path,
    opts: &EvalOptions,
    threads: usize,
) -> Result<EvalReport> {
    let option = "a sweep plan's [eval] envs, else run.envs";
    crate::mem::ensure_fits(&super::memory::eval(cfg, opts.envs, option))?;
    let report = with_threads(threads, || evaluate(cfg, policy, opts))??;
    let file = checkpoint.file_name().map(|f| f.to_string_lossy());
    let mut id = report.run.id.clone();
    id.policy = format!("actor:{}", file.as_deref().unwrap_or("?"));
    let record = EvalRecord {
        table: report.table,
        run: id,
    };
    write_json(&dir.join(format!("{name}_timing.json")), &report.run.timing)?;
    write_json(&dir.join(format!("{name}.json")), &record)?;
    Ok(report)
}

/// Read `dir/eval.json`.
pub fn read_eval(dir: &Path) -> Result<EvalRecord> {
    read_eval_named(dir, EVAL)
}

/// Read `dir/<name>.json`.
pub fn read_eval_named(dir: &Path, name: &str) -> Result<EvalRecord> {
    crate::fsio::read_json(&dir.join(format!("{name}.json")))
}
