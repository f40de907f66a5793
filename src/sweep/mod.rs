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

use std::io::Write;
use std::path::Path;

/// Name of a run folder's completion marker.
pub const MARKER: &str = "complete.json";
/// Name of a failed run's error file.
pub const ERROR_FILE: &str = "error.txt";
/// The expansion of the plan, written into the output folder by `sweep --out`.
pub const RUNS_FILE: &str = "runs.json";
/// A copy of the plan text, written into the output folder by `sweep --out`.
pub const PLAN_COPY: &str = "plan.toml";

/// Write `bytes` to `path` atomically: a temp file in the same folder (named
/// after this process, so concurrent writers never share one), then rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(
        ".{name}.tmp.{}.{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_atomic_replaces_and_leaves_no_temp() {
        let dir = std::env::temp_dir().join(format!("batchsim-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let n = std::fs::read_dir(&dir).unwrap().count();
        assert_eq!(n, 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
