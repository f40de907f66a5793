//! numpy arrays into the library's inputs: an action batch or an
//! observation batch (float32 or float64, any strides) copied into the f32
//! rows the engine reads, naming what is wrong otherwise.
//!
//! float64 values are narrowed as [`Narrow`] says: actions are clipped to
//! [−1, 1] first (the engine clips them anyway, so a finite 1e300 is the
//! action 1 rather than an overflow to inf), observations must fit in
//! float32. NaN and ±inf pass through unchanged for the caller's own
//! finiteness check.
//!
//! numpy masked arrays are refused ([`is_masked`]): their data would be
//! read with the mask ignored. Unaligned arrays are read from an aligned
//! copy; float32 / float64 in non-native byte order is refused by name.

use crate::value_err;
use numpy::{PyArrayDescrMethods, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;

/// Why a numpy masked array is refused (`_core.MASKED_ARRAY`:
/// `batchsim.MergeEnv` raises it too).
pub(crate) const MASKED_ARRAY: &str = "a numpy masked array is not supported (its mask would be \
                                       ignored; pass a plain array, e.g. x.filled(value))";

/// Whether `x` is a numpy masked array (`numpy.ma.MaskedArray`, of any
/// shape, `numpy.ma.masked` included), whose mask every reader of its data
/// here would ignore.
pub(crate) fn is_masked(x: &Bound<'_, PyAny>) -> PyResult<bool> {
    static MASKED: PyOnceLock<Py<PyType>> = PyOnceLock::new();
    x.is_instance(MASKED.import(x.py(), "numpy.ma", "MaskedArray")?)
}

/// How float64 input becomes float32.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Narrow {
    /// Finite values clipped to [−1, 1] before the cast. For values inside
    /// the float32 range this gives the bits the engine's own clip of the
    /// cast value gives (the cast is monotone and ±1 are exact).
    Clip,
    /// Finite values beyond float32's range (|x| > 3.4028235e38 after
    /// rounding) are an error.
    Exact,
}

/// `(d0, d1)` / `(d0,)` as numpy prints a shape.
pub(crate) fn fmt_shape(shape: &[usize]) -> String {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let comma = if shape.len() == 1 { "," } else { "" };
    format!("({}{comma})", dims.join(", "))
}

/// Copy a batch (numpy, float32 or float64, `shape`) into `out`, naming
/// what is wrong otherwise (`what`: `actions`, `obs`); float64 values are
/// narrowed as `narrow` says.
pub(crate) fn copy_rows(
    what: &str,
    x: &Bound<'_, PyAny>,
    shape: &[usize],
    out: &mut [f32],
    narrow: Narrow,
) -> PyResult<()> {
    if is_masked(x)? {
        return Err(value_err(format!("{what}: {MASKED_ARRAY}")));
    }
    let arr = x.cast::<PyUntypedArray>().map_err(|_| {
        let ty = x
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_default();
        value_err(format!(
            "{what}: expected a numpy array of shape {} and dtype float32 or float64, got {ty}",
            fmt_shape(shape)
        ))
    })?;
    if arr.shape() != shape {
        return Err(value_err(format!(
            "{what}: expected shape {}, got {}",
            fmt_shape(shape),
            fmt_shape(arr.shape())
        )));
    }
    if !arr.is_aligned() {
        // rust-numpy's views need aligned data; numpy's copy is aligned.
        return copy_rows(what, &x.call_method0("copy")?, shape, out, narrow);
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
        let v = a.as_array();
        match narrow {
            Narrow::Clip => out.iter_mut().zip(v.iter()).for_each(|(o, &x)| {
                // NaN and ±inf stay as they are (refused by the caller).
                *o = if x.is_finite() { x.clamp(-1.0, 1.0) } else { x } as f32;
            }),
            Narrow::Exact => {
                for (k, (o, &x)) in out.iter_mut().zip(v.iter()).enumerate() {
                    *o = x as f32;
                    if x.is_finite() && !o.is_finite() {
                        let cols = shape.last().copied().unwrap_or(1).max(1);
                        return Err(value_err(format!(
                            "{what}: value {x:e} in row {} (index {k}) is outside the float32 \
                             range (allowed: |x| ≤ {:e})",
                            k / cols,
                            f32::MAX
                        )));
                    }
                }
            }
        }
        return Ok(());
    }
    let dtype = arr.dtype();
    let float = match (dtype.kind(), dtype.itemsize()) {
        (b'f', 4) => Some("float32"),
        (b'f', 8) => Some("float64"),
        _ => None,
    };
    if let (Some(name), Some(false)) = (float, dtype.is_native_byteorder()) {
        return Err(value_err(format!(
            "{what}: dtype {} is {name} in non-native byte order (allowed: native byte order; \
             convert with x.astype(np.{name}))",
            dtype.str()?
        )));
    }
    Err(value_err(format!(
        "{what}: dtype {} is not float32 or float64",
        dtype.str()?
    )))
}
