//! `oism_core::Error` → Python exception, one class per variant (polars/cryptography style).
//!
//! The classes are plain Python (`python/oism/_errors.py`), so they can inherit from both
//! `OismError` and a builtin (`ShapeError(OismError, ValueError)`), carry typed attributes and
//! pickle. Rust imports them lazily at the first error, when `oism` is necessarily loaded.
use oism_core::Error;
use pyo3::exceptions::{PyException, PyKeyboardInterrupt};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Mutex};

/// The Python module that defines the exception classes.
pub const ERRORS_MODULE: &str = "oism._errors";

/// The Python class of each variant, matched here (the core knows nothing of Python; the
/// match is exhaustive, so a variant added to `oism_core::Error` does not compile until it is
/// given its class). `Error::Value` is `InvalidValueError` (exported as `oism.OismValueError`
/// too) so it does not shadow the builtin `ValueError`, from which it also inherits.
/// `Error::Interrupted` re-raises Python's exception or is a plain `KeyboardInterrupt` (see
/// [`to_py`]); its entry here is the base class.
pub fn class_name(err: &Error) -> &'static str {
    match err {
        Error::Shape { .. } => "ShapeError",
        Error::Value { .. } => "InvalidValueError",
        Error::Assumption { .. } => "AssumptionError",
        Error::Design { .. } => "DesignError",
        Error::Divergence { .. } => "DivergenceError",
        Error::Interrupted => "OismError",
    }
}

/// Converts an oism error into the Python exception of its class, with its attributes.
/// `Error::Interrupted` with no Python exception to re-raise is a plain `KeyboardInterrupt`.
pub fn to_py(err: Error) -> PyErr {
    if matches!(err, Error::Interrupted) {
        return PyKeyboardInterrupt::new_err("interrupted");
    }
    Python::attach(|py| build(py, &err).unwrap_or_else(|e| e))
}

fn build(py: Python<'_>, err: &Error) -> PyResult<PyErr> {
    let cls = py.import(ERRORS_MODULE)?.getattr(class_name(err))?;
    let kw = PyDict::new(py);
    match err {
        Error::Shape {
            name,
            expected,
            got,
        } => {
            kw.set_item("name", name)?;
            kw.set_item("expected", expected)?;
            kw.set_item("got", got)?;
        }
        Error::Value { name, .. } => kw.set_item("name", name)?,
        Error::Assumption { assumption, .. } => kw.set_item("assumption", *assumption)?,
        Error::Design { .. } | Error::Interrupted => {}
        Error::Divergence {
            t,
            step,
            plant,
            quantity,
            value,
        } => {
            kw.set_item("t", *t)?;
            kw.set_item("step", *step)?;
            kw.set_item(
                "plant",
                if *plant == usize::MAX {
                    None
                } else {
                    Some(*plant)
                },
            )?;
            kw.set_item("quantity", quantity)?;
            kw.set_item("value", *value)?;
        }
    }
    let exc = cls.call((err.to_string(),), Some(&kw))?;
    Ok(PyErr::from_value(exc))
}

/// Extension trait: `result.py()?` maps an oism error at the boundary.
pub trait IntoPyResult<T> {
    /// Maps the error with [`to_py`].
    fn py_err(self) -> PyResult<T>;
}

impl<T> IntoPyResult<T> for oism_core::Result<T> {
    fn py_err(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// Runs `f`, turning a Rust panic (a bug: every input is validated first) into a
/// `DesignError` rather than letting pyo3's `PanicException` reach Python.
pub fn guarded<T>(f: impl FnOnce() -> oism_core::Result<T>) -> oism_core::Result<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(Error::design(format!(
                "internal error in oism (please report it): {msg}"
            )))
        }
    }
}

/// Runs long Rust work with the GIL released (`py.detach`), guarded against panics and
/// interruptible (see [`detached_raw`]).
///
/// Safe with Python callables inside (a `d` callable): their closures re-attach with
/// `Python::attach` for each call.
pub fn detached<T: Send>(
    py: Python<'_>,
    f: impl FnOnce() -> oism_core::Result<T> + Send,
) -> PyResult<T> {
    detached_with(py, &[], f)
}

/// The interrupt check of the bindings (see `oism_design::interrupt`): takes the GIL and runs
/// Python's signal handlers (`PyErr_CheckSignals`, which acts on the main thread only); the
/// exception a handler raises (`KeyboardInterrupt` for Ctrl-C) is kept in `slot`.
fn signal_check(slot: &ErrorSlot) -> oism_design::interrupt::Check {
    let kept = slot.clone();
    std::sync::Arc::new(move || {
        Python::attach(|py| match py.check_signals() {
            Ok(()) => false,
            Err(e) => {
                keep(&kept, e);
                true
            }
        })
    })
}

/// True for an exception that must propagate as itself: a `BaseException` that is not an
/// `Exception` (`KeyboardInterrupt`, `SystemExit`, `GeneratorExit`).
pub fn is_base_only(py: Python<'_>, e: &PyErr) -> bool {
    !e.is_instance_of::<PyException>(py)
}

/// Runs `f` detached and guarded, with Python's signal handlers run every
/// `oism_design::interrupt::INTERVAL` from inside the long loops: on Ctrl-C the work stops
/// and the outer `Err` is the handler's exception itself (the `KeyboardInterrupt`), also when
/// the work finished regardless. `Error::Interrupted` from a Python callable that raised a
/// `KeyboardInterrupt`/`SystemExit` (kept in one of `slots`) is that exception itself.
/// Otherwise the work's own result.
pub fn detached_raw<T: Send>(
    py: Python<'_>,
    slots: &[ErrorSlot],
    f: impl FnOnce() -> oism_core::Result<T> + Send,
) -> PyResult<oism_core::Result<T>> {
    let signal = new_slot();
    let check = signal_check(&signal);
    let r = py.detach(|| oism_design::interrupt::with_check(check, || guarded(f)));
    if let Some(e) = signal.lock().ok().and_then(|mut g| g.take()) {
        clear_slots(slots);
        return Err(e);
    }
    if matches!(r, Err(Error::Interrupted)) {
        for s in slots {
            if let Some(e) = s.lock().ok().and_then(|mut g| g.take()) {
                clear_slots(slots);
                return Err(e);
            }
        }
        return Err(to_py(Error::Interrupted));
    }
    Ok(r)
}

/// Where a failing Python callable (a `d` or a `gamma`) leaves its exception, so that the
/// oism error it becomes can chain it as `__cause__`.
pub type ErrorSlot = Arc<Mutex<Option<PyErr>>>;

/// An empty slot.
pub fn new_slot() -> ErrorSlot {
    Arc::new(Mutex::new(None))
}

/// Keeps `e` in the slot (the first one wins until the slot is taken).
pub fn keep(slot: &ErrorSlot, e: PyErr) {
    if let Ok(mut g) = slot.lock() {
        if g.is_none() {
            *g = Some(e);
        }
    }
}

/// Empties the slots (before a call, so that an old failure is never chained to a new error).
pub fn clear_slots<'a>(slots: impl IntoIterator<Item = &'a ErrorSlot>) {
    for s in slots {
        if let Ok(mut g) = s.lock() {
            *g = None;
        }
    }
}

/// Maps `err` with [`to_py`] and chains the first exception kept in `slots` as its
/// `__cause__`; every slot is emptied.
pub fn with_cause<'a>(
    py: Python<'_>,
    err: Error,
    slots: impl IntoIterator<Item = &'a ErrorSlot>,
) -> PyErr {
    let out = to_py(err);
    let mut cause = None;
    for s in slots {
        if let Some(e) = s.lock().ok().and_then(|mut g| g.take()) {
            cause.get_or_insert(e);
        }
    }
    if let Some(c) = cause {
        out.set_cause(py, Some(c));
    }
    out
}

/// Like [`detached`], chaining a callable's exception kept in `slots` to the error (the slots
/// are emptied first).
pub fn detached_with<T: Send>(
    py: Python<'_>,
    slots: &[ErrorSlot],
    f: impl FnOnce() -> oism_core::Result<T> + Send,
) -> PyResult<T> {
    clear_slots(slots);
    let r = detached_raw(py, slots, f)?;
    match r {
        Ok(v) => {
            clear_slots(slots);
            Ok(v)
        }
        Err(e) => Err(with_cause(py, e, slots)),
    }
}

/// A sample error of each kind (named after its variant: `ShapeError`, `ValueError`, ...).
pub fn sample(kind: &str) -> Option<Error> {
    Some(match kind {
        "ShapeError" => Error::shape("A", "3x3", "3x2"),
        "ValueError" => Error::value(
            "R",
            "must be positive definite (smallest eigenvalue -1.000e0)",
        ),
        "AssumptionError" => Error::Assumption {
            assumption: "A4",
            message: "rank(CB) = 0 < m = 1".into(),
        },
        "DesignError" => Error::design("clarabel could not solve the master problem"),
        "DivergenceError" => Error::Divergence {
            t: 1.5,
            step: 15,
            plant: 2,
            quantity: "x".into(),
            value: f64::INFINITY,
        },
        _ => return None,
    })
}

/// Test hook: raises the Python exception that a sample error of `kind` maps to (built only
/// with the `test-hooks` feature, which the wheel does not enable).
#[cfg(feature = "test-hooks")]
#[pyfunction]
#[pyo3(name = "_raise_error")]
pub fn raise_error(kind: &str) -> PyResult<()> {
    match sample(kind) {
        Some(e) => Err(to_py(e)),
        None => Err(to_py(Error::value(
            "kind",
            format!("unknown error kind {kind:?}; expected one of ShapeError, ValueError, AssumptionError, DesignError, DivergenceError"),
        ))),
    }
}

/// Test hook: panics inside a guarded call, to check that a panic becomes a `DesignError`
/// (built only with the `test-hooks` feature).
#[cfg(feature = "test-hooks")]
#[pyfunction]
#[pyo3(name = "_panic")]
pub fn panic_hook(py: Python<'_>) -> PyResult<()> {
    detached(py, || -> oism_core::Result<()> {
        panic!("deliberate panic from oism._oism._panic")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_variant_maps_to_its_class() {
        let cases = [
            ("ShapeError", "ShapeError"),
            ("ValueError", "InvalidValueError"),
            ("AssumptionError", "AssumptionError"),
            ("DesignError", "DesignError"),
            ("DivergenceError", "DivergenceError"),
        ];
        for (kind, class) in cases {
            let e = sample(kind).expect("sample exists");
            assert_eq!(class_name(&e), class, "{kind}");
        }
        assert!(sample("nope").is_none());
    }

    /// The Python class of a variant, by an exhaustive match (no wildcard): a variant added to
    /// `oism_core::Error` does not compile here until it is given its class, its sample and
    /// its row in `python/oism/_errors.py`.
    fn intended_class(e: &Error) -> &'static str {
        match e {
            Error::Shape { .. } => "ShapeError",
            Error::Value { .. } => "InvalidValueError",
            Error::Assumption { .. } => "AssumptionError",
            Error::Design { .. } => "DesignError",
            Error::Divergence { .. } => "DivergenceError",
            // Not an oism class: the builtin, or the Python exception it stands for.
            Error::Interrupted => "KeyboardInterrupt",
        }
    }

    #[test]
    fn every_variant_has_a_sample_and_a_class_of_its_own() {
        let kinds = [
            "ShapeError",
            "ValueError",
            "AssumptionError",
            "DesignError",
            "DivergenceError",
        ];
        let mut classes = std::collections::BTreeSet::new();
        for kind in kinds {
            let e = sample(kind).expect("every kind has a sample");
            let class = class_name(&e);
            assert_eq!(class, intended_class(&e), "{kind}");
            assert_ne!(class, "OismError", "{kind} falls back to the base class");
            assert!(!e.to_string().is_empty());
            classes.insert(class);
        }
        assert_eq!(classes.len(), kinds.len(), "two variants share a class");
        // The Python module defines every class (read from the source, no interpreter).
        let src = include_str!("../../../python/oism/_errors.py");
        for class in classes {
            assert!(
                src.contains(&format!("class {class}(")),
                "python/oism/_errors.py has no class {class}"
            );
        }
    }

    #[test]
    fn guarded_turns_a_panic_into_a_design_error() {
        let r: oism_core::Result<()> = guarded(|| panic!("boom"));
        match r {
            Err(Error::Design { message }) => assert!(message.contains("boom")),
            other => panic!("unexpected {other:?}"),
        }
    }
}
