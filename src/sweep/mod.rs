//! Seeded sweeps: many training + evaluation runs of one study, on one machine
//! or spread over a cluster, and reports with intervals across seeds.
//!
//! A sweep is described by a [`plan::Plan`] (TOML: base config, approaches,
//! seeds, fixed `[set]` overrides and `[axes]` whose lists are crossed). The
//! plan expands, in a stable order, into [`plan::RunSpec`]s, each with a stable
//! id derived from its settings. [`runner`] executes one shard of them (see
//! [`shard`]) into `OUT/<run id>/`, writing a completion marker last, so that
//! shards running anywhere share nothing but the output folder and a re-run
//! skips what is complete. [`report`] aggregates finished runs (mean and
//! Student-t 95 % interval across seeds of every Table II metric, docs/MODEL.md §8).
//!
//! Run-folder layout (`docs/SWEEPS.md`): `config.toml` (effective config),
//! `train.json` (training summary), the trainer's own files (checkpoint,
//! `training.csv`), `eval.json` (`EvalReport::to_json()`), then
//! `complete.json` (the marker, renamed into place) — or `error.txt` when the
//! run failed.

pub mod executor;
pub mod id;
pub mod plan;
pub mod report;
pub mod runner;
pub mod shard;

pub use executor::{FakeExecutor, RealExecutor, RunContext, RunExecutor};
pub use id::fnv1a64;
pub use plan::{Plan, RunSpec};
pub use shard::Shard;

/// Name of a run folder's completion marker.
pub const MARKER: &str = "complete.json";
/// Name of a failed run's error file.
pub const ERROR_FILE: &str = "error.txt";
/// The expansion of the plan, written into the output folder by `sweep --out`.
pub const RUNS_FILE: &str = "runs.json";
/// A copy of the plan text, written into the output folder by `sweep --out`.
pub const PLAN_COPY: &str = "plan.toml";

/// The completion marker of a finished run (`complete.json`), written last.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Marker {
    /// The run id (content-derived, `plan::RunSpec::id`).
    pub id: String,
    /// The run's index in the plan's expansion.
    pub index: usize,
    pub approach: String,
    pub seed: u64,
    /// The swept values of this run, `(key, value)` in plan order.
    pub axes: Vec<(String, String)>,
    /// FNV-1a 64 of the run's effective config text, in hex.
    pub config_fnv1a64: String,
}
