//! Python ⇄ nalgebra conversions. Inputs: any float-convertible array-like, any strides, any
//! byte order; every failure is an `oism_core::Error` naming the argument.
//!
//! Copies: each input is passed through `numpy.asarray(x, dtype=float64)` (a copy only when the
//! input is not already a native float64 array), then copied once, element by element from the
//! strided view, into nalgebra's column-major storage. Outputs are fresh numpy arrays (one copy).
use crate::errors::{keep, new_slot, ErrorSlot};
use nalgebra::{DMatrix, DVector};
use numpy::ndarray::{Array1, Array2};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use oism_core::{Error, Result};
use oism_design::KnownInput;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Arc;

/// `numpy.asarray(obj, dtype=float64)`, refusing complex input (numpy would drop the imaginary
/// part with only a warning).
pub(crate) fn as_float_array<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> Result<Bound<'py, PyAny>> {
    let py = obj.py();
    let fail = |e: PyErr| Error::value(name, format!("cannot be read as an array of floats: {e}"));
    let np = py.import("numpy").map_err(fail)?;
    let raw = np.call_method1("asarray", (obj,)).map_err(fail)?;
    let kind: String = raw
        .getattr("dtype")
        .and_then(|d| d.getattr("kind"))
        .and_then(|k| k.extract())
        .map_err(fail)?;
    if kind == "c" {
        return Err(Error::value(name, "must be real (got a complex array)"));
    }
    let kw = PyDict::new(py);
    kw.set_item("dtype", "float64").map_err(fail)?;
    np.call_method("asarray", (raw,), Some(&kw)).map_err(fail)
}

fn shape_of(arr: &Bound<'_, PyAny>) -> String {
    arr.getattr("shape")
        .and_then(|s| s.str())
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// A matrix: a 2-D array-like, or a scalar (read as 1x1).
pub fn matrix(obj: &Bound<'_, PyAny>, name: &str) -> Result<DMatrix<f64>> {
    let arr = as_float_array(obj, name)?;
    let internal =
        |e: PyErr| Error::value(name, format!("cannot be read as an array of floats: {e}"));
    let ndim: usize = arr
        .getattr("ndim")
        .and_then(|n| n.extract())
        .map_err(internal)?;
    match ndim {
        0 => {
            let v: f64 = arr
                .call_method0("item")
                .and_then(|v| v.extract())
                .map_err(internal)?;
            Ok(DMatrix::from_element(1, 1, v))
        }
        2 => {
            let a = arr
                .cast::<PyArray2<f64>>()
                .map_err(|e| internal(e.into()))?;
            let ro = a
                .try_readonly()
                .map_err(|e| Error::value(name, format!("cannot be borrowed: {e}")))?;
            let v = ro.as_array();
            let (r, c) = v.dim();
            Ok(DMatrix::from_fn(r, c, |i, j| v[[i, j]]))
        }
        _ => Err(Error::shape(
            name,
            "a 2-D array",
            format!("a {ndim}-D array of shape {}", shape_of(&arr)),
        )),
    }
}

/// An optional matrix (`None` → `None`).
pub fn opt_matrix(obj: Option<&Bound<'_, PyAny>>, name: &str) -> Result<Option<DMatrix<f64>>> {
    match obj {
        None => Ok(None),
        Some(o) if o.is_none() => Ok(None),
        Some(o) => matrix(o, name).map(Some),
    }
}

/// A vector: a 1-D array-like, or a scalar (read as length 1).
pub fn vector(obj: &Bound<'_, PyAny>, name: &str) -> Result<DVector<f64>> {
    let arr = as_float_array(obj, name)?;
    let internal =
        |e: PyErr| Error::value(name, format!("cannot be read as an array of floats: {e}"));
    let ndim: usize = arr
        .getattr("ndim")
        .and_then(|n| n.extract())
        .map_err(internal)?;
    match ndim {
        0 => {
            let v: f64 = arr
                .call_method0("item")
                .and_then(|v| v.extract())
                .map_err(internal)?;
            Ok(DVector::from_element(1, v))
        }
        1 => {
            let a = arr
                .cast::<PyArray1<f64>>()
                .map_err(|e| internal(e.into()))?;
            let ro = a
                .try_readonly()
                .map_err(|e| Error::value(name, format!("cannot be borrowed: {e}")))?;
            let v = ro.as_array();
            Ok(DVector::from_iterator(v.len(), v.iter().copied()))
        }
        _ => Err(Error::shape(
            name,
            "a 1-D array",
            format!("a {ndim}-D array of shape {}", shape_of(&arr)),
        )),
    }
}

/// A finite float argument.
pub fn finite(v: f64, name: &str) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::value(name, format!("must be finite, got {v}")))
    }
}

/// A known input `d`: `None` (zero), a constant vector, or a callable `t -> vector`, and the
/// slot where a failing callable leaves its exception.
///
/// A callable is wrapped into a closure that re-attaches to the interpreter for each call (the
/// Rust work around it runs detached); an exception it raises (an `Exception`; a
/// `KeyboardInterrupt` or `SystemExit` propagates as itself) becomes
/// `Error::Value { name: "d", message: "the d callable raised: <repr> (at t = ..)" }`, the
/// exception itself kept in the slot (the bindings chain it as `__cause__`, see
/// [`crate::errors::detached_with`]). The value's length and finiteness are checked by
/// `KnownInput::eval` at each use. Nothing is cached between calls, so a failure leaves
/// nothing behind: the next call evaluates the callable afresh.
pub fn known_input(obj: Option<&Bound<'_, PyAny>>) -> Result<(KnownInput, ErrorSlot)> {
    let slot = new_slot();
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok((KnownInput::Zero, slot));
    };
    if obj.is_callable() {
        let f: Py<PyAny> = obj.clone().unbind();
        let kept = slot.clone();
        let func = move |t: f64| {
            Python::attach(|py| {
                let out = f.bind(py).call1((t,)).map_err(|e| {
                    if crate::errors::is_base_only(py, &e) {
                        keep(&kept, e); // KeyboardInterrupt, SystemExit: re-raised as itself
                        return Error::Interrupted;
                    }
                    let repr = crate::args::exc_repr(py, &e);
                    keep(&kept, e);
                    Error::value("d", format!("the d callable raised: {repr} (at t = {t})"))
                })?;
                vector(&out, "d").map_err(|e| match e {
                    Error::Value { message, .. } => Error::value(
                        "d",
                        format!("the d callable returned a value (at t = {t}) that {message}"),
                    ),
                    other => other,
                })
            })
        };
        return Ok((KnownInput::Function(Arc::new(func)), slot));
    }
    Ok((KnownInput::Constant(vector(obj, "d")?), slot))
}

/// A matrix as a new numpy array.
pub fn mat_to_py<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    PyArray2::from_owned_array(
        py,
        Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]),
    )
}

/// A vector (or slice) as a new 1-D numpy array.
pub fn vec_to_py<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_owned_array(py, Array1::from(v.to_vec()))
}

/// A non-negative integer option (`None` → `None`), refusing negatives with a named error.
pub fn opt_count(v: Option<i64>, name: &str) -> Result<Option<usize>> {
    match v {
        None => Ok(None),
        Some(k) if k < 0 => Err(Error::value(name, format!("must be >= 0, got {k}"))),
        Some(k) => Ok(Some(k as usize)),
    }
}
