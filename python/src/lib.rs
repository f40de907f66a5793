//! `batchsim._core`: the Python extension module, a thin layer over the
//! `batchsim` library (no model logic here).
//!
//! * [`Env`] owns a [`BatchEnv`] and a rayon pool kept alive across steps;
//!   `step` validates the actions (shape, dtype, finiteness), releases the
//!   GIL and steps every environment on the pool. The output columns are
//!   the environment's own buffers, handed to Python once as numpy views
//!   (`views`): a step writes into them in place and allocates nothing.
//!   Episodes that ended in the last step are copied into per-environment
//!   columns (zero where no episode ended) with a mask, also views.
//! * [`Policy`] is a trained actor (`pipeline::load_policy`, the run's
//!   config) or a built-in policy, acting on numpy observations.
//! * [`bench_env`] is `batchsim bench env` (`pipeline::bench::bench_env`).
//!
//! Every library error becomes a Python exception carrying the message the
//! command line prints after `error: ` (`FileNotFoundError` / `OSError` for
//! files, `ValueError` for everything else).

use batchsim::env::{BatchEnv, EpisodeStats, Outcome};
use batchsim::pipeline::bench::{bench_env as lib_bench_env, BenchEnvOptions, Schedule};
use batchsim::pipeline::policy::{load_policy, ConfigSource, PolicySource};
use batchsim::policy::{BaselinePolicy, Policy as LibPolicy};
use batchsim::vecenv::VecEnv;
use batchsim::{Approach, Config, Error};
use numpy::ndarray::{ArrayView1, ArrayView2};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::path::PathBuf;
use std::sync::Mutex;

/// A library error as the Python exception with the command line's message.
fn py_err(e: Error) -> PyErr {
    let msg = e.to_string();
    match &e {
        Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(msg)
        }
        Error::Io { .. } => PyOSError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

fn value_err(msg: String) -> PyErr {
    PyValueError::new_err(msg)
}

/// A Python value of a config dict as TOML (`key` names it in errors).
fn toml_value(v: &Bound<'_, PyAny>, key: &str) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v
            .extract()
            .map_err(|_| value_err(format!("config: `{key}`: integer {v} out of range")))?;
        return Ok(toml::Value::Integer(i));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        return Ok(toml::Value::Table(toml_table(d, key)?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: PyResult<Vec<_>> = v.try_iter()?.map(|x| toml_value(&x?, key)).collect();
        return Ok(toml::Value::Array(items?));
    }
    // numpy scalars: integers have __index__, floating ones convert to float.
    if v.hasattr("__index__")? {
        if let Ok(i) = v.call_method0("__index__")?.extract::<i64>() {
            return Ok(toml::Value::Integer(i));
        }
    }
    if let Ok(x) = v.extract::<f64>() {
        return Ok(toml::Value::Float(x));
    }
    let ty = v.get_type().name()?;
    Err(value_err(format!(
        "config: `{key}`: a value of type {ty} is not a TOML value (bool, int, float, str, list or dict)"
    )))
}

/// A Python dict (a config file's sections) as a TOML table.
fn toml_table(d: &Bound<'_, PyDict>, prefix: &str) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let k: String = k
            .extract()
            .map_err(|_| value_err(format!("config: key {k} of `{prefix}` is not a string")))?;
        let name = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        t.insert(k, toml_value(&v, &name)?);
    }
    Ok(t)
}

/// How a config is assembled from the Python arguments, exactly as
/// `--config` / `--set` / `--approach` on the command line: `config` a TOML
/// file path or a dict of sections (a file's contents), `overrides` a dict
/// `{"section.key": value}` or a list of `"section.key=value"` strings.
struct ConfigArgs {
    source: ConfigSource,
    table: Option<toml::Table>,
}

impl ConfigArgs {
    fn new(
        approach: Option<&str>,
        config: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let approach = approach.map(Approach::parse).transpose().map_err(py_err)?;
        let (mut file, mut table) = (None, None);
        if let Some(c) = config.filter(|c| !c.is_none()) {
            if let Ok(d) = c.cast::<PyDict>() {
                table = Some(toml_table(d, "")?);
            } else if let Ok(p) = c.extract::<PathBuf>() {
                file = Some(p);
            } else {
                let ty = c.get_type().name()?;
                return Err(value_err(format!(
                    "config: expected a TOML file path or a dict of sections, got {ty}"
                )));
            }
        }
        let mut sets = Vec::new();
        if let Some(o) = overrides.filter(|o| !o.is_none()) {
            if let Ok(d) = o.cast::<PyDict>() {
                for (k, v) in d.iter() {
                    let k: String = k.extract().map_err(|_| {
                        value_err(format!("overrides: key {k} is not a string `section.key`"))
                    })?;
                    // `--set section.key=value`, the value in TOML syntax.
                    sets.push(format!("{k}={}", toml_value(&v, &k)?));
                }
            } else if o.is_instance_of::<PyString>() {
                return Err(value_err(
                    "overrides: expected a dict {\"section.key\": value} or a list of \
                     \"section.key=value\" strings, got one string"
                        .into(),
                ));
            } else if let Ok(list) = o.extract::<Vec<String>>() {
                sets = list;
            } else {
                let ty = o.get_type().name()?;
                return Err(value_err(format!(
                    "overrides: expected a dict {{\"section.key\": value}} or a list of \
                     \"section.key=value\" strings, got {ty}"
                )));
            }
        }
        Ok(Self {
            source: ConfigSource {
                file,
                sets,
                approach,
            },
            table,
        })
    }

    fn load(&self) -> PyResult<Config> {
        match &self.table {
            Some(t) => self.source.load_table(t.clone(), "config dict"),
            None => self.source.load(),
        }
        .map_err(py_err)
    }
}

/// A rayon pool of `threads` workers (0 = one per core).
fn pool(threads: usize) -> PyResult<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| value_err(format!("cannot start {threads} worker threads: {e}")))
}

/// Copy an action batch (numpy, float32 or float64, `shape`) into `out`,
/// naming what is wrong otherwise.
fn copy_rows(what: &str, x: &Bound<'_, PyAny>, shape: &[usize], out: &mut [f32]) -> PyResult<()> {
    let want = || {
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        format!(
            "({})",
            dims.join(", ") + if shape.len() == 1 { "," } else { "" }
        )
    };
    let arr = x.cast::<PyUntypedArray>().map_err(|_| {
        let ty = x
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_default();
        value_err(format!(
            "{what}: expected a numpy array of shape {} and dtype float32 or float64, got {ty}",
            want()
        ))
    })?;
    if arr.shape() != shape {
        let got: Vec<String> = arr.shape().iter().map(|d| d.to_string()).collect();
        let got = format!(
            "({})",
            got.join(", ") + if got.len() == 1 { "," } else { "" }
        );
        return Err(value_err(format!(
            "{what}: expected shape {}, got {got}",
            want()
        )));
    }
    if let Ok(a) = arr.cast::<numpy::PyArrayDyn<f32>>() {
        let a = a.try_readonly()?;
        let v = a.as_array();
        match v.as_slice() {
            Some(s) => out.copy_from_slice(s),
            None => out.iter_mut().zip(v.iter()).for_each(|(o, &x)| *o = x),
        }
        return Ok(());
    }
    if let Ok(a) = arr.cast::<numpy::PyArrayDyn<f64>>() {
        let a = a.try_readonly()?;
        out.iter_mut()
            .zip(a.as_array().iter())
            .for_each(|(o, &x)| *o = x as f32);
        return Ok(());
    }
    Err(value_err(format!(
        "{what}: dtype {} is not float32 or float64",
        arr.dtype().str()?
    )))
}

/// Names of the per-episode columns (`Env::views`, key `episode.NAME`):
/// floats, integers, flags.
const F64_COLS: [&str; 14] = [
    "return",
    "cost_fuel_usd",
    "cost_electricity_usd",
    "cost_combined_usd",
    "mean_abs_jerk",
    "init_speed",
    "init_soc",
    "final_soc",
    "r_merge",
    "r_braking",
    "r_gap",
    "r_jerk",
    "r_energy",
    "r_terminal",
];
const I64_COLS: [&str; 2] = ["length", "saturated_steps"];
const BOOL_COLS: [&str; 8] = [
    "collision",
    "stop",
    "success",
    "truncated",
    "saturated",
    "merge_behind",
    "merge_ahead_p1",
    "reached_merge",
];

/// The statistics of the episodes that ended in the last step, one row per
/// environment (zeros where none ended).
struct EpisodeColumns {
    mask: Vec<bool>,
    f64s: Vec<Vec<f64>>,
    i64s: Vec<Vec<i64>>,
    bools: Vec<Vec<bool>>,
}

impl EpisodeColumns {
    fn new(n: usize) -> Self {
        Self {
            mask: vec![false; n],
            f64s: vec![vec![0.0; n]; F64_COLS.len()],
            i64s: vec![vec![0; n]; I64_COLS.len()],
            bools: vec![vec![false; n]; BOOL_COLS.len()],
        }
    }

    fn clear(&mut self, e: usize) {
        self.mask[e] = false;
        self.f64s.iter_mut().for_each(|c| c[e] = 0.0);
        self.i64s.iter_mut().for_each(|c| c[e] = 0);
        self.bools.iter_mut().for_each(|c| c[e] = false);
    }

    fn write(&mut self, s: &EpisodeStats) {
        let e = s.env;
        self.mask[e] = true;
        let t = &s.terms;
        let f = [
            s.ret,
            s.cost_fuel,
            s.cost_elec,
            s.cost(),
            s.mean_abs_jerk,
            s.init_speed,
            s.init_soc,
            s.final_soc,
            t.merge,
            t.braking,
            t.gap,
            t.jerk,
            t.energy,
            t.terminal,
        ];
        let i = [s.steps as i64, s.saturated_steps as i64];
        let b = [
            s.outcome == Outcome::Collision,
            s.outcome == Outcome::Stop,
            s.outcome == Outcome::Success,
            s.outcome == Outcome::Truncated,
            s.saturated_steps > 0,
            s.merge_behind,
            s.merge_ahead_p1,
            s.reached_merge,
        ];
        self.f64s.iter_mut().zip(f).for_each(|(c, x)| c[e] = x);
        self.i64s.iter_mut().zip(i).for_each(|(c, x)| c[e] = x);
        self.bools.iter_mut().zip(b).for_each(|(c, x)| c[e] = x);
    }
}

/// `num_envs` merge environments stepped together (the engine behind
/// `batchsim.VectorEnv`).
#[pyclass(module = "batchsim._core")]
struct Env {
    env: BatchEnv,
    cfg: Config,
    pool: rayon::ThreadPool,
    actions: Vec<f32>,
    /// Environments whose episode ended in the last step (first `ended_n`).
    ended: Vec<i64>,
    ended_n: usize,
    episodes: EpisodeColumns,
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
    #[pyo3(signature = (num_envs, seed=0, approach=None, config=None, overrides=None, threads=None))]
    fn new(
        py: Python<'_>,
        num_envs: i64,
        seed: u64,
        approach: Option<&str>,
        config: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyAny>>,
        threads: Option<i64>,
    ) -> PyResult<Self> {
        if num_envs < 1 {
            return Err(py_err(Error::invalid("num_envs", num_envs, "≥ 1".into())));
        }
        let threads = match threads {
            None => 0,
            Some(t) if t >= 0 => t as usize,
            Some(t) => {
                return Err(py_err(Error::invalid(
                    "threads",
                    t,
                    "≥ 1, or None / 0 for one per core".into(),
                )))
            }
        };
        let n = num_envs as usize;
        let cfg = ConfigArgs::new(approach, config, overrides)?.load()?;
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
        let this = slf.borrow();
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
            for (name, c) in F64_COLS.iter().zip(&this.episodes.f64s) {
                d.set_item(format!("episode.{name}"), view1(slf, c))?;
            }
            for (name, c) in I64_COLS.iter().zip(&this.episodes.i64s) {
                d.set_item(format!("episode.{name}"), view1(slf, c))?;
            }
            for (name, c) in BOOL_COLS.iter().zip(&this.episodes.bools) {
                d.set_item(format!("episode.{name}"), view1(slf, c))?;
            }
        }
        Ok(d)
    }

    /// Step every environment with `actions` (num_envs × act_dim, float32
    /// or float64, finite; values outside [−1, 1] are clipped by the
    /// engine); returns how many episodes ended. The GIL is released while
    /// the engine's threads step.
    fn step(&mut self, py: Python<'_>, actions: &Bound<'_, PyAny>) -> PyResult<usize> {
        let shape = [self.env.num_envs(), self.env.act_dim()];
        copy_rows("actions", actions, &shape, &mut self.actions)?;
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

    /// Start every environment afresh from `seed`, as `Env(num_envs,
    /// seed, ...)` would, into the same buffers.
    fn reseed(&mut self, py: Python<'_>, seed: u64) {
        let (env, pool) = (&mut self.env, &self.pool);
        py.detach(|| pool.install(|| env.reseed(seed)));
        self.clear_episodes();
    }
}

impl Env {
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

/// A policy acting on observations: a trained actor or a built-in one.
#[pyclass(module = "batchsim._core")]
struct Policy {
    inner: Mutex<PolicyState>,
    obs_dim: usize,
    act_dim: usize,
    name: String,
    approach: Approach,
    cfg_toml: String,
}

struct PolicyState {
    policy: Box<dyn LibPolicy>,
    obs: Vec<f32>,
}

impl Policy {
    fn new(cfg: &Config, policy: Box<dyn LibPolicy>) -> Self {
        let a = cfg.run.approach;
        Self {
            name: policy.name(),
            inner: Mutex::new(PolicyState {
                policy,
                obs: Vec::new(),
            }),
            obs_dim: a.obs_dim(),
            act_dim: a.act_dim(),
            approach: a,
            cfg_toml: cfg.to_toml(),
        }
    }
}

#[pymethods]
impl Policy {
    /// The trained actor of a run folder (its `best.safetensors`, else
    /// `checkpoint.safetensors`) or of a checkpoint file, under its run's
    /// `config.toml` unless `config` names another file; as `batchsim eval
    /// --checkpoint`.
    #[staticmethod]
    #[pyo3(signature = (path, approach=None, config=None, overrides=None))]
    fn load(
        path: PathBuf,
        approach: Option<&str>,
        config: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let args = ConfigArgs::new(approach, config, overrides)?;
        if args.table.is_some() {
            return Err(value_err(
                "Policy.load: config must be a TOML file path (a trained policy runs under \
                 its run folder's config.toml by default)"
                    .into(),
            ));
        }
        if !path.exists() {
            return Err(PyFileNotFoundError::new_err(format!(
                "{}: no such checkpoint or run folder",
                path.display()
            )));
        }
        let (cfg, pol) =
            load_policy(&PolicySource::Checkpoint(path), &args.source, 0).map_err(py_err)?;
        Ok(Self::new(&cfg, pol))
    }

    /// A built-in policy (`constant:A`, `idm`, `random`) for the config
    /// assembled from the arguments; `seed` seeds `random`.
    #[staticmethod]
    #[pyo3(signature = (name, approach=None, config=None, overrides=None, seed=0))]
    fn builtin(
        name: &str,
        approach: Option<&str>,
        config: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyAny>>,
        seed: u64,
    ) -> PyResult<Self> {
        let cfg = ConfigArgs::new(approach, config, overrides)?.load()?;
        let pol = BaselinePolicy::new(name, &cfg, seed).map_err(py_err)?;
        Ok(Self::new(&cfg, Box::new(pol)))
    }

    /// Deterministic actions for one observation `(obs_dim,)` → `(act_dim,)`
    /// or a batch `(n, obs_dim)` → `(n, act_dim)`; float32 or float64 in,
    /// float32 out (a new array).
    fn act<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let ndim = obs.cast::<PyUntypedArray>().map(|a| a.ndim()).unwrap_or(0);
        let rows = match ndim {
            2 => obs.cast::<PyUntypedArray>()?.shape()[0],
            _ => 1,
        };
        let mut st = self
            .inner
            .lock()
            .map_err(|_| value_err("the policy failed in another thread".into()))?;
        let st = &mut *st;
        st.obs.resize(rows * od, 0.0);
        let shape: &[usize] = if ndim == 2 { &[rows, od] } else { &[od] };
        copy_rows("obs", obs, shape, &mut st.obs)?;
        if let Some(k) = st.obs.iter().position(|x| !x.is_finite()) {
            return Err(value_err(format!(
                "obs: non-finite value {} in row {} (index {k})",
                st.obs[k],
                k / od
            )));
        }
        let out = if ndim == 2 {
            let out = PyArray2::<f32>::zeros(py, [rows, ad], false);
            let mut w = out.try_readwrite()?;
            let o = w.as_slice_mut().expect("a new array is contiguous");
            let (pol, x) = (&mut st.policy, &st.obs);
            if rows > 64 {
                py.detach(|| pol.act(x, o));
            } else {
                pol.act(x, o);
            }
            drop(w);
            out.into_any()
        } else {
            let out = PyArray1::<f32>::zeros(py, ad, false);
            let mut w = out.try_readwrite()?;
            st.policy.act(
                &st.obs,
                w.as_slice_mut().expect("a new array is contiguous"),
            );
            drop(w);
            out.into_any()
        };
        Ok(out)
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    #[getter]
    fn act_dim(&self) -> usize {
        self.act_dim
    }
    /// The policy's name in reports (`actor:PATH`, `constant:0`, ...).
    #[getter]
    fn name(&self) -> String {
        self.name.clone()
    }
    #[getter]
    fn approach(&self) -> &'static str {
        self.approach.name()
    }
    /// The config the policy runs under, as TOML.
    #[getter]
    fn config_toml(&self) -> String {
        self.cfg_toml.clone()
    }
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
    approach: Option<&str>,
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
    approach: Option<&str>,
    config: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    Ok(ConfigArgs::new(approach, config, overrides)?
        .load()?
        .to_toml())
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<Policy>()?;
    m.add_function(wrap_pyfunction!(bench_env, m)?)?;
    m.add_function(wrap_pyfunction!(config_toml, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
