//! `batchsim._core.Env`: a `BatchEnv` with its output columns as numpy
//! views and the episodes that ended in the last step as columns; its
//! size, seed and thread count checked before anything is allocated. One
//! thread at a time steps it: a call that finds another thread's step or
//! reseed running (it released the GIL) raises [`in_use`]'s error at once
//! instead of waiting.

use crate::arrays::{copy_rows, Narrow};
use crate::convert::{int_arg, seed_arg, ConfigArgs};
use crate::episodes::{Column, EpisodeColumns, EPISODE};
use crate::{pool, py_err, MAX_ENVS, MAX_THREADS};
use batchsim::env::BatchEnv;
use batchsim::mem::Item;
use batchsim::pipeline::memory;
use batchsim::vecenv::VecEnv;
use batchsim::Config;
use numpy::ndarray::{ArrayView1, ArrayView2};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// `num_envs` merge environments stepped together (the engine behind
/// `batchsim.VectorEnv`).
#[pyclass(module = "batchsim._core")]
pub(crate) struct Env {
    env: BatchEnv,
    cfg: Config,
    pool: rayon::ThreadPool,
    actions: Vec<f32>,
    /// Environments whose episode ended in the last step (first `ended_n`).
    ended: Vec<i64>,
    ended_n: usize,
    episodes: EpisodeColumns,
}

/// Why a `step` or `reset` is refused while another thread's runs
/// (`_core.IN_USE`: `batchsim.VectorEnv` and `batchsim.MergeEnv` raise it
/// too).
pub(crate) const IN_USE: &str = "the environment is in use by another thread (step and reset \
                                 one environment from one thread at a time; give each thread \
                                 its own)";

/// The error of `what` (`step`, `reset`) on an environment another thread
/// is stepping or resetting.
pub(crate) fn in_use(what: &str) -> PyErr {
    PyRuntimeError::new_err(format!("{what}: {IN_USE}"))
}

/// A numpy view of `data` (`shape`) whose memory `owner` keeps alive.
///
/// SAFETY (callers): `data` lives in `owner`'s Rust object and is never
/// reallocated while `owner` lives (the columns of `BatchEnv` keep their
/// addresses, `BatchEnv::reseed` included, and `Env`'s own columns never
/// change length).
unsafe fn view2<'py, T: numpy::Element>(
    owner: &Bound<'py, Env>,
    data: &[T],
    rows: usize,
    cols: usize,
) -> Bound<'py, PyArray2<T>> {
    let v = ArrayView2::from_shape((rows, cols), data).expect("column length");
    unsafe { PyArray2::borrow_from_array(&v, owner.clone().into_any()) }
}

unsafe fn view1<'py, T: numpy::Element>(
    owner: &Bound<'py, Env>,
    data: &[T],
) -> Bound<'py, PyArray1<T>> {
    let v = ArrayView1::from(data);
    unsafe { PyArray1::borrow_from_array(&v, owner.clone().into_any()) }
}

/// A 0/1 byte column as `bool`s (the same memory).
fn as_bools(x: &[u8]) -> &[bool] {
    assert!(x.iter().all(|&b| b <= 1));
    // SAFETY: every byte is 0 or 1, valid `bool`s of the same size and
    // alignment.
    unsafe { std::slice::from_raw_parts(x.as_ptr().cast(), x.len()) }
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (num_envs, seed=None, approach=None, config=None, overrides=None, threads=None))]
    fn new(
        py: Python<'_>,
        num_envs: &Bound<'_, PyAny>,
        seed: Option<&Bound<'_, PyAny>>,
        approach: Option<&Bound<'_, PyAny>>,
        config: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyAny>>,
        threads: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let n = int_arg(num_envs, "num_envs", 1, MAX_ENVS)? as usize;
        let seed = seed_arg(seed)?;
        let threads = match threads.filter(|t| !t.is_none()) {
            None => 0,
            Some(t) => int_arg(t, "threads", 0, MAX_THREADS)? as usize,
        };
        let cfg = ConfigArgs::new(approach, config, overrides)?.load()?;
        // Refused before anything is allocated when it cannot fit (as the
        // command line refuses `--envs`).
        // Per environment: the episode columns (≤ 8 bytes each), the mask,
        // `ended` and the action row.
        let row = EPISODE.len() * 8 + 1 + 8 + cfg.run.approach.act_dim() * 4;
        batchsim::mem::ensure_fits(&[
            memory::envs(&cfg, n, "num_envs"),
            Item::new("their episode columns and actions", (n * row) as u64),
        ])
        .map_err(py_err)?;
        let pool = pool(threads)?;
        let env = py
            .detach(|| pool.install(|| BatchEnv::new(&cfg, n, seed)))
            .map_err(py_err)?;
        let act_dim = env.act_dim();
        Ok(Self {
            env,
            cfg,
            pool,
            actions: vec![0.0; n * act_dim],
            ended: vec![0; n],
            ended_n: 0,
            episodes: EpisodeColumns::new(n),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.env.num_envs()
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    #[getter]
    fn act_dim(&self) -> usize {
        self.env.act_dim()
    }
    /// `co-opt`, `seq-power` or `seq-accel`.
    #[getter]
    fn approach(&self) -> &'static str {
        self.cfg.run.approach.name()
    }
    /// Worker threads of the env's pool.
    #[getter]
    fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }
    /// The effective config as TOML (what `batchsim config` prints).
    #[getter]
    fn config_toml(&self) -> String {
        self.cfg.to_toml()
    }
    /// Steps per episode before truncation (`run.episode_s / run.dt`).
    #[getter]
    fn max_episode_steps(&self) -> u32 {
        self.env.params().max_steps
    }
    /// Number of environments whose episode ended in the last step.
    #[getter]
    fn ended_count(&self) -> usize {
        self.ended_n
    }

    /// The output columns as numpy views of the engine's own buffers, which
    /// every step and reset overwrite in place: `obs` and `final_obs`
    /// (num_envs × obs_dim, float32), `reward` (float32), `terminated`,
    /// `truncated` (bool), `ended` (int64, the first `ended_count` entries
    /// are the environments whose episode ended in the last step, in
    /// order), `episode_mask` (bool) and `episode.NAME` for every column of
    /// the ended episodes' statistics (zero where none ended).
    fn views<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyDict>> {
        let py = slf.py();
        let d = PyDict::new(py);
        let this = slf.try_borrow().map_err(|_| in_use("views"))?;
        let (n, od) = (this.env.num_envs(), this.env.obs_dim());
        // SAFETY: every slice below is a column of `this`, see `view2`.
        unsafe {
            d.set_item("obs", view2(slf, this.env.observations(), n, od))?;
            d.set_item(
                "final_obs",
                view2(slf, this.env.final_observations(), n, od),
            )?;
            d.set_item("reward", view1(slf, this.env.rewards()))?;
            d.set_item("terminated", view1(slf, as_bools(this.env.terminated())))?;
            d.set_item("truncated", view1(slf, as_bools(this.env.truncated())))?;
            d.set_item("ended", view1(slf, &this.ended))?;
            d.set_item("episode_mask", view1(slf, &this.episodes.mask))?;
            for (name, c) in this.episodes.columns() {
                let key = format!("episode.{name}");
                match c {
                    Column::F64(c) => d.set_item(key, view1(slf, c))?,
                    Column::I64(c) => d.set_item(key, view1(slf, c))?,
                    Column::Bool(c) => d.set_item(key, view1(slf, c))?,
                }
            }
        }
        Ok(d)
    }

    /// Step every environment with `actions` (num_envs × act_dim, float32
    /// or float64, finite; values outside [−1, 1] are clipped, float64 ones
    /// before they become float32); returns how many episodes ended. The GIL is released while
    /// the engine's threads step; a `step` or `reseed` from another thread meanwhile raises
    /// `RuntimeError` (`in_use`).
    fn step(slf: &Bound<'_, Self>, actions: &Bound<'_, PyAny>) -> PyResult<usize> {
        let mut this = slf.try_borrow_mut().map_err(|_| in_use("step"))?;
        this.step_actions(slf.py(), actions)
    }

    /// Start every environment afresh from `seed`, as `Env(num_envs,
    /// seed, ...)` would, into the same buffers.
    fn reseed(slf: &Bound<'_, Self>, seed: u64) -> PyResult<()> {
        let mut this = slf.try_borrow_mut().map_err(|_| in_use("reset"))?;
        let this = &mut *this;
        let (env, pool) = (&mut this.env, &this.pool);
        slf.py().detach(|| pool.install(|| env.reseed(seed)));
        this.clear_episodes();
        Ok(())
    }
}

impl Env {
    /// `step` on the borrowed env.
    fn step_actions(&mut self, py: Python<'_>, actions: &Bound<'_, PyAny>) -> PyResult<usize> {
        let shape = [self.env.num_envs(), self.env.act_dim()];
        copy_rows("actions", actions, &shape, &mut self.actions, Narrow::Clip)?;
        self.env.check_actions(&self.actions).map_err(py_err)?;
        let (env, pool, acts) = (&mut self.env, &self.pool, &self.actions);
        if env.num_envs() <= env.block_size() {
            // One block runs on the calling thread (rayon does not split a
            // single task): no hand-over to the pool.
            py.detach(|| env.step_unchecked(acts));
        } else {
            py.detach(|| pool.install(|| env.step_unchecked(acts)));
        }
        self.collect_episodes();
        Ok(self.ended_n)
    }

    fn clear_episodes(&mut self) {
        for &e in &self.ended[..self.ended_n] {
            self.episodes.clear(e as usize);
        }
        self.ended_n = 0;
    }

    fn collect_episodes(&mut self) {
        self.clear_episodes();
        for s in self.env.finished() {
            self.ended[self.ended_n] = s.env as i64;
            self.ended_n += 1;
            self.episodes.write(s);
        }
    }
}
