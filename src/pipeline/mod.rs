//! The library's pipelines: what the command line, sweeps, `reproduce` and
//! the Python package all do with a config, one way each.
//!
//! * [`train`]: train SAC into a run folder (with validation, so the run's
//!   policy is its validated best), on a thread pool of its own;
//! * [`policy`]: the policy a run folder, a checkpoint file or a built-in
//!   name stands for, with the config it was trained under;
//! * [`evaluate`]: evaluate a trained policy and write `eval.json`;
//! * [`reproduce`]: the paper's study end to end;
//! * [`bench`](mod@bench): env-steps per second of the batched environment;
//! * [`memory`]: what each of them allocates, checked before it does.
//!
//! Nothing here parses command lines or prints tables: the binary does that.

pub mod bench;
pub mod evaluate;
pub mod memory;
pub mod policy;
pub mod reproduce;
pub mod train;

pub use evaluate::{evaluate_into, EvalRecord};
pub use policy::{load_policy, PolicySource};
pub use train::{train_run, TrainRecord, TrainSummary};

use crate::error::{Error, Result};

/// Run `f` on a rayon pool of `threads` workers (0 = one per core); the
/// engine's parallel loops inside `f` use this pool.
pub fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> Result<T> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::Input(format!("cannot start {threads} worker threads: {e}")))?;
    Ok(pool.install(f))
}
