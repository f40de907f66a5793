//! Python values into the library's inputs: a config dict into a TOML
//! table (numpy scalars included, nesting bounded), the config arguments of
//! every entry point, and integer arguments checked against their ranges
//! (each with an error that names what is wrong; numpy arrays are in
//! `arrays.rs`). numpy masked arrays are refused everywhere, 0-d ones and
//! `numpy.ma.masked` included: their value would be taken with the mask
//! ignored.

use crate::arrays::is_masked;
use crate::{py_err, value_err};
use batchsim::pipeline::policy::ConfigSource;
use batchsim::{Approach, Config, Error};
use numpy::{PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::path::PathBuf;

/// How deep a config dict may nest: a file's dicts are sections of values
/// (2–3 levels); deeper means a dict or list that contains itself, which
/// would otherwise recurse until the stack overflows.
const MAX_DEPTH: usize = 16;

/// `repr(v)` for messages.
pub(crate) fn repr(v: &Bound<'_, PyAny>) -> String {
    v.repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// A Python value of a config dict (`what`: `config` or `overrides`) as
/// TOML; `key` names it in errors, `depth` is how deep it sits.
fn toml_value(v: &Bound<'_, PyAny>, what: &str, key: &str, depth: usize) -> PyResult<toml::Value> {
    if depth > MAX_DEPTH {
        return Err(value_err(format!(
            "{what}: `{key}`: nested more than {MAX_DEPTH} levels deep (allowed: sections of \
             values; does a dict or list contain itself?)"
        )));
    }
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v.extract().map_err(|_| {
            value_err(format!(
                "{what}: `{key}`: integer {v} out of range (allowed: a 64-bit signed integer)"
            ))
        })?;
        return Ok(toml::Value::Integer(i));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        return Ok(toml::Value::Table(toml_table(d, what, key, depth + 1)?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: PyResult<Vec<_>> = v
            .try_iter()?
            .map(|x| toml_value(&x?, what, key, depth + 1))
            .collect();
        return Ok(toml::Value::Array(items?));
    }
    if is_masked(v)? {
        return Err(value_err(format!(
            "{what}: `{key}`: a numpy masked array is not a TOML value (its mask would be \
             ignored; allowed: a scalar — bool, int, float, str, numpy scalars included — or a \
             list or dict)"
        )));
    }
    // A numpy array: a 0-d one is a scalar, any other is refused by name.
    if let Ok(a) = v.cast::<PyUntypedArray>() {
        if a.ndim() == 0 {
            return toml_value(&v.call_method0("item")?, what, key, depth + 1);
        }
        let dims: Vec<String> = a.shape().iter().map(|d| d.to_string()).collect();
        let comma = if dims.len() == 1 { "," } else { "" };
        return Err(value_err(format!(
            "{what}: `{key}`: a numpy array of shape ({}{comma}) is not a TOML value \
             (allowed: a scalar — bool, int, float, str, numpy scalars included — or a list or dict)",
            dims.join(", ")
        )));
    }
    // numpy scalars (np.int64, np.float32, np.bool_, ...): their Python value.
    let generic = v.py().import("numpy")?.getattr("generic")?;
    if v.is_instance(&generic)? {
        return toml_value(&v.call_method0("item")?, what, key, depth + 1);
    }
    // Other numbers: integers have __index__, the others convert to float.
    if let Ok(i) = v.call_method0("__index__").and_then(|i| i.extract::<i64>()) {
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(x) = v.extract::<f64>() {
        return Ok(toml::Value::Float(x));
    }
    let ty = v.get_type().name()?;
    Err(value_err(format!(
        "{what}: `{key}`: a value of type {ty} is not a TOML value (allowed: bool, int, float, \
         str, list or dict)"
    )))
}

/// A Python dict (a config file's sections) as a TOML table.
fn toml_table(
    d: &Bound<'_, PyDict>,
    what: &str,
    prefix: &str,
    depth: usize,
) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let k: String = k
            .extract()
            .map_err(|_| value_err(format!("{what}: key {k} of `{prefix}` is not a string")))?;
        let name = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        let v = toml_value(&v, what, &name, depth)?;
        t.insert(k, v);
    }
    Ok(t)
}

/// An integer argument `name` in `[lo, hi]`: a Python int or a numpy
/// integer, not a bool nor a masked array; anything else, or a value out of
/// range, is a `ValueError` naming the argument, its value and the range.
pub(crate) fn int_arg(v: &Bound<'_, PyAny>, name: &str, lo: u64, hi: u64) -> PyResult<u64> {
    let bad = |value: String| {
        let allowed = if hi == u64::MAX {
            format!("an integer in [{lo}, 2^64)")
        } else {
            format!("an integer in [{lo}, {hi}]")
        };
        py_err(Error::invalid(name, value, allowed))
    };
    if is_masked(v)? {
        return Err(bad("a numpy masked array".into()));
    }
    if v.is_instance_of::<PyBool>() {
        return Err(bad(repr(v)));
    }
    match v.extract::<u64>() {
        Ok(i) if (lo..=hi).contains(&i) => Ok(i),
        _ => Err(bad(repr(v))),
    }
}

/// `seed` (any u64; `None` is 0).
pub(crate) fn seed_arg(v: Option<&Bound<'_, PyAny>>) -> PyResult<u64> {
    match v.filter(|v| !v.is_none()) {
        None => Ok(0),
        Some(v) => int_arg(v, "seed", 0, u64::MAX),
    }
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
        approach: Option<&Bound<'_, PyAny>>,
        config: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let approach = match approach.filter(|a| !a.is_none()) {
            None => None,
            Some(a) => {
                let s: String = a.extract().map_err(|_| {
                    py_err(Error::invalid(
                        "approach",
                        repr(a),
                        "one of co-opt, seq-power, seq-accel (a str), or None".into(),
                    ))
                })?;
                Some(Approach::parse(&s).map_err(py_err)?)
            }
        };
        let (mut file, mut table) = (None, None);
        if let Some(c) = config.filter(|c| !c.is_none()) {
            if let Ok(d) = c.cast::<PyDict>() {
                table = Some(toml_table(d, "config", "", 1)?);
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
                    sets.push(format!("{k}={}", toml_value(&v, "overrides", &k, 1)?));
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
