//! `batchsim._core`: the Python extension module, a thin layer over the
//! `batchsim` library (no model logic here).
//!
//! * [`Env`] (`env.rs`) owns a [`batchsim::env::BatchEnv`] and a rayon pool kept alive across steps;
//!   its size is refused beyond [`MAX_ENVS`] or the memory available
//!   (`pipeline::memory`, as the command line checks `--envs`) before
//!   anything is allocated; `step` validates the actions (shape, dtype, finiteness), releases the
//!   GIL and steps every environment on the pool. The output columns are
//!   the environment's own buffers, handed to Python once as numpy views
//!   (`views`): a step writes into them in place and allocates nothing.
//!   One thread at a time steps or reseeds it: another thread's call
//!   meanwhile raises `RuntimeError` at once (`env::in_use`), it never waits.
//!   Episodes that ended in the last step are copied into per-environment
//!   columns (zero where no episode ended) with a mask, also views.
//! * [`Policy`] (`policy.rs`) is a trained actor (`pipeline::load_policy`, the run's
//!   config) or a built-in policy, acting on numpy observations.
//! * [`bench_env`] is `batchsim bench env` (`pipeline::bench::bench_env`).
//! * `convert.rs` turns config dicts, config arguments and integer
//!   arguments (checked against their ranges) into the library's inputs,
//!   `arrays.rs` numpy action and observation batches, naming what is
//!   wrong (numpy masked arrays are refused: their mask would be ignored).
//!
//! Every library error becomes a Python exception carrying the message the
//! command line prints after `error: ` (`FileNotFoundError` / `OSError` for
//! files, `ValueError` for everything else).

// The API docs are read with their private items (`cargo doc
// --document-private-items`, as CI builds them).
#![allow(rustdoc::private_intra_doc_links)]

mod arrays;
mod convert;
mod env;
mod episodes;
mod policy;

use batchsim::pipeline::bench::{bench_env as lib_bench_env, BenchEnvOptions, Schedule};
use batchsim::Error;
use convert::ConfigArgs;
use env::Env;
use policy::Policy;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};
use pyo3::prelude::*;

/// The most environments one `Env` steps: the limit of the config's
/// `run.envs`, as `batchsim train --envs`.
pub(crate) const MAX_ENVS: u64 = batchsim::config::MAX_ENVS as u64;

/// The most worker threads an `Env` starts: the library's limit of one
/// pool, as the command line's `--threads`.
pub(crate) const MAX_THREADS: u64 = batchsim::pipeline::MAX_THREADS as u64;

/// A library error as the Python exception with the command line's message.
pub(crate) fn py_err(e: Error) -> PyErr {
    let msg = e.to_string();
    match &e {
        Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(msg)
        }
        Error::Io { .. } => PyOSError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

pub(crate) fn value_err(msg: String) -> PyErr {
    PyValueError::new_err(msg)
}

/// A rayon pool of `threads` workers (0 = one per core).
pub(crate) fn pool(threads: usize) -> PyResult<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| value_err(format!("cannot start {threads} worker threads: {e}")))
}

/// `batchsim bench env` (`pipeline::bench::bench_env`): its `--json` report
/// as a JSON string.
#[pyfunction]
#[pyo3(signature = (envs=4096, seconds=3.0, policy="constant:0", threads=0, seed=0, schedule="lockstep", approach=None, config=None, overrides=None))]
#[allow(clippy::too_many_arguments)]
fn bench_env(
    py: Python<'_>,
    envs: usize,
    seconds: f64,
    policy: &str,
    threads: usize,
    seed: u64,
    schedule: &str,
    approach: Option<&Bound<'_, PyAny>>,
    config: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let cfg = ConfigArgs::new(approach, config, overrides)?.load()?;
    let schedule = match schedule {
        "auto" => Schedule::Auto,
        "lockstep" => Schedule::Lockstep,
        "blocks" => Schedule::Blocks,
        s => {
            return Err(py_err(Error::invalid(
                "schedule",
                s,
                "auto, lockstep, blocks".into(),
            )))
        }
    };
    let opts = BenchEnvOptions {
        envs,
        seconds,
        steps: None,
        policy: policy.to_string(),
        threads,
        seed,
        schedule,
        phases: false,
    };
    let report = py.detach(|| lib_bench_env(&cfg, &opts)).map_err(py_err)?;
    Ok(serde_json::to_string(&report).expect("the report serialises"))
}

/// The effective config of the arguments as TOML (`batchsim config`).
#[pyfunction]
#[pyo3(signature = (approach=None, config=None, overrides=None))]
fn config_toml(
    approach: Option<&Bound<'_, PyAny>>,
    config: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    Ok(ConfigArgs::new(approach, config, overrides)?
        .load()?
        .to_toml())
}

/// `seed` checked as every entry point checks it (an integer in [0, 2^64),
/// not a bool), as an int: the one rule the Python layer calls before it
/// seeds anything itself.
#[pyfunction]
fn check_seed(seed: &Bound<'_, PyAny>) -> PyResult<u64> {
    convert::seed_arg(Some(seed))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<Policy>()?;
    m.add_function(wrap_pyfunction!(bench_env, m)?)?;
    m.add_function(wrap_pyfunction!(config_toml, m)?)?;
    m.add_function(wrap_pyfunction!(check_seed, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("IN_USE", env::IN_USE)?;
    m.add("MASKED_ARRAY", arrays::MASKED_ARRAY)?;
    let keys: Vec<&str> = episodes::EPISODE.iter().map(|&(name, _, _)| name).collect();
    m.add("EPISODE_KEYS", pyo3::types::PyTuple::new(m.py(), keys)?)?;
    Ok(())
}
