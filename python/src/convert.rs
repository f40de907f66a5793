//! Python values into the library's inputs: a config dict into a TOML
//! table, the config arguments of every entry point, and numpy action
//! batches into the environment's action rows (each with an error that
//! names what is wrong).

use crate::{py_err, value_err};
use batchsim::pipeline::policy::ConfigSource;
use batchsim::{Approach, Config};
use numpy::{PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::path::PathBuf;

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
pub(crate) struct ConfigArgs {
    pub(crate) source: ConfigSource,
    pub(crate) table: Option<toml::Table>,
}

impl ConfigArgs {
    pub(crate) fn new(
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

    pub(crate) fn load(&self) -> PyResult<Config> {
        match &self.table {
            Some(t) => self.source.load_table(t.clone(), "config dict"),
            None => self.source.load(),
        }
        .map_err(py_err)
    }
}

/// Copy an action batch (numpy, float32 or float64, `shape`) into `out`,
/// naming what is wrong otherwise.
pub(crate) fn copy_rows(
    what: &str,
    x: &Bound<'_, PyAny>,
    shape: &[usize],
    out: &mut [f32],
) -> PyResult<()> {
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
