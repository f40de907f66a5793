//! Evaluation of a policy over test episodes: the paper's Table II metrics
//! (SPEC.md §8) with 95 % confidence intervals, and episode traces (§9).

use crate::policy::Policy;
use crate::Config;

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

/// Table II of one evaluation; `to_json()` gives the keys of `batchsim eval --json`.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalReport {
    pub json: serde_json::Value,
}

impl EvalReport {
    /// The report as JSON (keys: episodes, saturation_rate, collision_rate,
    /// stop_rate, success_rate, cost_fuel_usd, cost_electricity_usd,
    /// cost_combined_usd, avg_jerk, merge_behind_rate, merge_ahead_p1_rate,
    /// ci95 {…}).
    pub fn to_json(&self) -> serde_json::Value {
        self.json.clone()
    }
}

/// Evaluate `policy` on fresh environments of `cfg`.
pub fn evaluate(
    _cfg: &Config,
    _policy: &mut dyn Policy,
    _opts: &EvalOptions,
) -> crate::Result<EvalReport> {
    Err(crate::Error::Input(
        "evaluation is not implemented yet".into(),
    ))
}
