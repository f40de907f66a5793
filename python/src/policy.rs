//! `batchsim._core.Policy`: a trained actor or a built-in policy acting on
//! numpy observations.

use crate::convert::{copy_rows, ConfigArgs};
use crate::{py_err, value_err};
use batchsim::pipeline::policy::{load_policy, PolicySource};
use batchsim::policy::{BaselinePolicy, Policy as LibPolicy};
use batchsim::{Approach, Config};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::PyFileNotFoundError;
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::Mutex;

/// A policy acting on observations: a trained actor or a built-in one.
#[pyclass(module = "batchsim._core")]
pub(crate) struct Policy {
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
