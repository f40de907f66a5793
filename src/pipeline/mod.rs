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

/// Most worker threads of one pool: far more than any machine's cores, few
/// enough that a mistyped count is refused instead of starting threads for
/// minutes.
pub const MAX_THREADS: usize = 1024;

/// Run `f` on a rayon pool of `threads` workers (0 = one per core, at most
/// [`MAX_THREADS`]); the engine's parallel loops inside `f` use this pool.
pub fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> Result<T> {
    if threads > MAX_THREADS {
        return Err(Error::invalid(
            "threads",
            threads,
            format!("0 (one per core) to {MAX_THREADS}"),
        ));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::Input(format!("cannot start {threads} worker threads: {e}")))?;
    Ok(pool.install(f))
}
