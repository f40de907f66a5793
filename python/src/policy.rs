//! `batchsim._core.Policy`: a trained actor or a built-in policy acting on
//! numpy observations, from any number of Python threads (the policy's lock
//! is never waited for while the GIL is held).

use crate::arrays::{copy_rows, fmt_shape, Narrow};
use crate::convert::{repr, seed_arg, ConfigArgs};
use crate::{py_err, value_err};
use batchsim::pipeline::policy::{load_policy, PolicySource};
use batchsim::policy::{BaselinePolicy, Policy as LibPolicy};
use batchsim::{Approach, Config};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::PyFileNotFoundError;
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::{Mutex, TryLockError};

/// A policy acting on observations: a trained actor or a built-in one.
#[pyclass(module = "batchsim._core")]
pub(crate) struct Policy {
    /// Locked only without the GIL or with `try_lock` (see `act`).
    policy: Mutex<Box<dyn LibPolicy>>,
    obs_dim: usize,
    act_dim: usize,
    name: String,
    approach: Approach,
    cfg_toml: String,
}

fn poisoned() -> PyErr {
    value_err("the policy failed in another thread".into())
}

impl Policy {
    fn new(cfg: &Config, policy: Box<dyn LibPolicy>) -> Self {
        let a = cfg.run.approach;
        Self {
            name: policy.name(),
            policy: Mutex::new(policy),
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
        approach: Option<&Bound<'_, PyAny>>,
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
    /// assembled from the arguments; `seed` (an integer in [0, 2^64), 0 by
    /// default) seeds `random`.
    #[staticmethod]
    #[pyo3(
        signature = (name, approach=None, config=None, overrides=None, seed=None),
        text_signature = "(name, approach=None, config=None, overrides=None, seed=0)"
    )]
    fn builtin(
        name: &Bound<'_, PyAny>,
        approach: Option<&Bound<'_, PyAny>>,
        config: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyAny>>,
        seed: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let name: String = name.extract().map_err(|_| {
            py_err(batchsim::Error::invalid(
                "name",
                repr(name),
                format!("{} (a str)", batchsim::policy::baselines::POLICY_NAMES),
            ))
        })?;
        let seed = seed_arg(seed)?;
        let cfg = ConfigArgs::new(approach, config, overrides)?.load()?;
        let pol = BaselinePolicy::new(&name, &cfg, seed).map_err(py_err)?;
        Ok(Self::new(&cfg, Box::new(pol)))
    }

    /// Actions for one observation `(obs_dim,)` → `(act_dim,)` or a batch
    /// `(n, obs_dim)` → `(n, act_dim)`; float32 or float64 in (finite and
    /// within float32's range), float32 out (a new array). A trained actor
    /// and `constant` / `idm` are deterministic, `random` draws from its
    /// seeded stream. Safe to call from several threads: one call acts at a
    /// time, and a call waits for another without holding the GIL.
    fn act<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let ndim = obs.cast::<PyUntypedArray>().map(|a| a.ndim()).unwrap_or(0);
        if ndim > 2 {
            let shape = obs.cast::<PyUntypedArray>()?.shape().to_vec();
            return Err(value_err(format!(
                "obs: expected shape ({od},) or (n, {od}), got {}",
                fmt_shape(&shape)
            )));
        }
        let rows = match ndim {
            2 => obs.cast::<PyUntypedArray>()?.shape()[0],
            _ => 1,
        };
        // The rows are copied without the lock (which is taken without the
        // GIL, or only tried with it: a thread holding the GIL never waits
        // for the lock, so the holder can always take the GIL back).
        let mut x = vec![0.0f32; rows * od];
        let shape: &[usize] = if ndim == 2 { &[rows, od] } else { &[od] };
        copy_rows("obs", obs, shape, &mut x, Narrow::Exact)?;
        if let Some(k) = x.iter().position(|v| !v.is_finite()) {
            return Err(value_err(format!(
                "obs: non-finite value {} in row {} (index {k})",
                x[k],
                k / od
            )));
        }
        let out = if ndim == 2 {
            PyArray2::<f32>::zeros(py, [rows, ad], false).into_any()
        } else {
            PyArray1::<f32>::zeros(py, ad, false).into_any()
        };
        let arr = out.cast::<PyUntypedArray>()?;
        let arr = arr.cast::<numpy::PyArrayDyn<f32>>()?;
        let mut w = arr.try_readwrite()?;
        let o = w.as_slice_mut().expect("a new array is contiguous");
        let act = |o: &mut [f32]| -> PyResult<()> {
            let mut pol = self.policy.lock().map_err(|_| poisoned())?;
            pol.act(&x, o);
            Ok(())
        };
        if rows > 64 {
            py.detach(|| act(o))?;
        } else {
            match self.policy.try_lock() {
                Ok(mut pol) => pol.act(&x, o),
                Err(TryLockError::WouldBlock) => py.detach(|| act(o))?,
                Err(TryLockError::Poisoned(_)) => return Err(poisoned()),
            }
        }
        if let Some(k) = o.iter().position(|v| !v.is_finite()) {
            return Err(value_err(format!(
                "obs: the policy's action {} for row {} (index {k}) is not finite \
                 (observation values too large for it?)",
                o[k],
                k / ad
            )));
        }
        drop(w);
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
