//! Scalar arguments of the bindings (issue 6), read with `#[pyo3(from_py_with = args::dt)]`.
//!
//! pyo3's own `f64`/`i64`/`usize` extraction lets through `OverflowError` (`dt=10**400`,
//! `m=-1`) and whatever an object's `__float__`/`__index__` raises. Here:
//!
//! * a value of the wrong Python type (a string, None where a number is required, a float
//!   where an integer is) is a `TypeError` naming the argument (the original chained as
//!   `__cause__`);
//! * a number that does not fit (an int too large for a float or for 64 bits) is an
//!   `InvalidValueError` naming the argument;
//! * an exception raised by the object's own conversion method is an `InvalidValueError`
//!   naming the argument, with that exception in the message and as `__cause__`.
//!
//! The range checks (finite, > 0, ...) stay with each binding, which knows what it needs.
use crate::errors::to_py;
use oism_core::Error;
use pyo3::exceptions::{PyOverflowError, PyTypeError};
use pyo3::prelude::*;
use std::path::PathBuf;

/// A short repr of `obj` (at most 60 characters), for messages.
pub fn short_repr(obj: &Bound<'_, PyAny>) -> String {
    let r = obj
        .repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| "<unprintable>".into());
    if r.chars().count() > 60 {
        let head: String = r.chars().take(57).collect();
        format!("{head}...")
    } else {
        r
    }
}

/// The repr of an exception (its type and message), for messages.
pub fn exc_repr(py: Python<'_>, e: &PyErr) -> String {
    e.value(py)
        .repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| e.to_string())
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// Maps a failed conversion of `obj` to `what` (see the module documentation).
fn conversion_error(obj: &Bound<'_, PyAny>, e: PyErr, name: &str, what: &str) -> PyErr {
    let py = obj.py();
    let err = if e.is_instance_of::<PyTypeError>(py) {
        PyTypeError::new_err(format!(
            "`{name}` must be {what}, got {} ({})",
            type_name(obj),
            short_repr(obj)
        ))
    } else if e.is_instance_of::<PyOverflowError>(py) {
        to_py(Error::value(
            name,
            format!("must be {what}, got {} (out of range)", short_repr(obj)),
        ))
    } else {
        to_py(Error::value(
            name,
            format!(
                "cannot be read as {what}: converting {} raised {}",
                short_repr(obj),
                exc_repr(py, &e)
            ),
        ))
    };
    err.set_cause(py, Some(e));
    err
}

/// True for a numpy complex scalar or array, which `float()` would truncate to its real part
/// with only a warning.
fn is_numpy_complex(obj: &Bound<'_, PyAny>) -> bool {
    obj.getattr("dtype")
        .and_then(|d| d.getattr("kind"))
        .and_then(|k| k.extract::<String>())
        .map(|k| k == "c")
        .unwrap_or(false)
}

/// A real number (any float, int or object with `__float__`/`__index__`; not complex).
pub fn real(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<f64> {
    if obj.is_exact_instance_of::<pyo3::types::PyFloat>() {
        return obj.extract::<f64>();
    }
    if is_numpy_complex(obj) {
        return Err(PyTypeError::new_err(format!(
            "`{name}` must be a real number, got a complex {} ({})",
            type_name(obj),
            short_repr(obj)
        )));
    }
    obj.extract::<f64>()
        .map_err(|e| conversion_error(obj, e, name, "a real number"))
}

/// A real number or None.
pub fn opt_real(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Option<f64>> {
    if obj.is_none() {
        Ok(None)
    } else {
        real(obj, name).map(Some)
    }
}

/// An integer in the range of i64 (an int, or an object with `__index__`; not a float).
pub fn int(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<i64> {
    obj.extract::<i64>()
        .map_err(|e| conversion_error(obj, e, name, "an integer in [-2**63, 2**63)"))
}

/// An integer or None.
pub fn opt_int(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Option<i64>> {
    if obj.is_none() {
        Ok(None)
    } else {
        int(obj, name).map(Some)
    }
}

/// A bool (`True`/`False` or a numpy bool; not an int, which may be a mistyped count).
pub fn boolean(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<bool> {
    obj.extract::<bool>()
        .map_err(|e| conversion_error(obj, e, name, "a bool (True or False)"))
}

/// A file system path (str or `os.PathLike`).
pub fn path(obj: &Bound<'_, PyAny>) -> PyResult<PathBuf> {
    obj.extract::<PathBuf>()
        .map_err(|e| conversion_error(obj, e, "path", "a path (str or os.PathLike)"))
}

/// A keyword renamed for clarity: the new one's value, else the deprecated one's with a
/// `DeprecationWarning`; both at once is an `InvalidValueError` naming the new keyword.
pub fn deprecated_alias<T>(
    py: Python<'_>,
    new: (&str, Option<T>),
    old: (&str, Option<T>),
) -> PyResult<Option<T>> {
    match (new.1, old.1) {
        (Some(_), Some(_)) => Err(to_py(Error::value(
            new.0,
            format!(
                "given together with its deprecated alias `{}`; pass only `{}`",
                old.0, new.0
            ),
        ))),
        (Some(v), None) => Ok(Some(v)),
        (None, Some(v)) => {
            let msg = std::ffi::CString::new(format!(
                "`{}` is deprecated and will be removed in the next release; use `{}`",
                old.0, new.0
            ))
            .unwrap_or_default();
            let category = py.get_type::<pyo3::exceptions::PyDeprecationWarning>();
            PyErr::warn(py, &category, &msg, 1)?;
            Ok(Some(v))
        }
        (None, None) => Ok(None),
    }
}

/// `fn name(obj) -> PyResult<T>` extractors for `from_py_with`, one per argument name.
macro_rules! extractors {
    ($($f:ident: $kind:ident($name:literal);)*) => {
        $(
            #[doc = concat!("`", $name, "` (see the module documentation).")]
            pub fn $f(obj: &Bound<'_, PyAny>) -> PyResult<extractors!(@ty $kind)> {
                $kind(obj, $name)
            }
        )*
    };
    (@ty real) => { f64 };
    (@ty opt_real) => { Option<f64> };
    (@ty int) => { i64 };
    (@ty opt_int) => { Option<i64> };
    (@ty boolean) => { bool };
}

extractors! {
    t: real("t");
    big_t: real("T");
    opt_big_t: opt_real("T");
    tol: real("tol");
    dt: real("dt");
    q: real("q");
    mu: real("mu");
    opt_tau: opt_real("tau");
    omega: real("omega");
    phase: real("phase");
    interval: real("interval");
    c: real("c");
    opt_settle_time: opt_real("settle_time");
    opt_error_window_start: opt_real("error_window_start");
    opt_settle_tol: opt_real("settle_tol");
    omega_min: real("omega_min");
    omega_max: real("omega_max");
    opt_grid: opt_int("grid");
    max_iterations: int("max_iterations");
    record_every: int("record_every");
    k: int("k");
    index: int("index");
    m: int("m");
    noise: real("noise");
    full_state: boolean("full_state");
    smooth: boolean("smooth");
}
