//! The matched uncertainty γ(t, x) of `oism.simulate`: one small frozen class per variant of
//! `oism_design::simulate::Gamma`, and any Python callable `gamma(t, x) -> array (m,)`.
//!
//! Amplitudes are a scalar (the same on every channel) or a length-m sequence. Each class checks
//! its own numbers when it is made; the amplitude's length (m) and `TanhState.index` (n̄) are
//! checked against the controller by `oism.simulate`, before the loop starts.
use crate::args;
use crate::convert::as_float_array;
use crate::convert::vector;
pub use crate::errors::ErrorSlot;
use crate::errors::{keep, new_slot, IntoPyResult};
use numpy::PyArray1;
use oism_core::{Error, Result};
use oism_design::simulate::{Amplitude, Gamma, Sine};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyList, PyTuple};
use std::sync::Arc;

/// Reads an amplitude: a real scalar, or a 1-D sequence (one value per channel), finite.
fn amplitude(obj: &Bound<'_, PyAny>, name: &str) -> Result<Amplitude> {
    let arr = as_float_array(obj, name)?;
    let ndim: usize = arr
        .getattr("ndim")
        .and_then(|n| n.extract())
        .map_err(|e| Error::value(name, e.to_string()))?;
    let a = if ndim == 0 {
        let v: f64 = arr
            .call_method0("item")
            .and_then(|v| v.extract())
            .map_err(|e| Error::value(name, e.to_string()))?;
        Amplitude::Scalar(v)
    } else {
        let v = vector(obj, name)?;
        if v.is_empty() {
            return Err(Error::value(name, "must not be empty"));
        }
        Amplitude::Vector(v.as_slice().to_vec())
    };
    match &a {
        Amplitude::Scalar(v) => oism_core::error::check_finite(name, &[*v])?,
        Amplitude::Vector(v) => oism_core::error::check_finite(name, v)?,
    }
    Ok(a)
}

fn amplitude_to_py<'py>(py: Python<'py>, a: &Amplitude) -> PyResult<Bound<'py, PyAny>> {
    Ok(match a {
        Amplitude::Scalar(v) => v.into_pyobject(py)?.into_any(),
        Amplitude::Vector(v) => PyArray1::from_slice(py, v).into_any(),
    })
}

fn amplitude_repr(a: &Amplitude) -> String {
    match a {
        Amplitude::Scalar(v) => format!("{v:?}"),
        Amplitude::Vector(v) => format!("{v:?}"),
    }
}

fn amplitude_args<'py>(py: Python<'py>, a: &Amplitude) -> PyResult<Bound<'py, PyAny>> {
    Ok(match a {
        Amplitude::Scalar(v) => v.into_pyobject(py)?.into_any(),
        Amplitude::Vector(v) => PyList::new(py, v)?.into_any(),
    })
}

/// A bound as a float, or a named error when it is beyond the float range.
fn finite_bound(b: f64) -> Result<f64> {
    if b.is_finite() {
        Ok(b)
    } else {
        Err(Error::value(
            "amplitude",
            format!("the bound on |γ| is {b}: the amplitudes are too large for floating point"),
        ))
    }
}

fn finite(name: &str, v: f64) -> Result<f64> {
    oism_core::error::check_finite(name, &[v]).map(|_| v)
}

/// Most channels `bound(m)` accepts.
const MAX_CHANNELS: i64 = oism_design::limits::MAX_CHANNELS as i64;

/// Checks the `m` of `bound(m)` against an amplitude: 1 ≤ m ≤ 10⁶, and equal to the length of a
/// per-channel amplitude.
fn channels(m: i64, amplitudes: &[&Amplitude]) -> Result<usize> {
    if !(1..=MAX_CHANNELS).contains(&m) {
        return Err(Error::value(
            "m",
            format!("must be in [1, {MAX_CHANNELS}], got {m}"),
        ));
    }
    for a in amplitudes {
        if let Amplitude::Vector(v) = a {
            if v.len() as i64 != m {
                return Err(Error::shape(
                    "m",
                    format!("{} (the amplitude has one value per channel)", v.len()),
                    m,
                ));
            }
        }
    }
    Ok(m as usize)
}

/// A constant γ = amplitude (a scalar for every channel, or one value per channel).
///
/// Parameters
/// ----------
/// amplitude : float or array_like, shape (m,)
///     The value γ.
///
/// Raises
/// ------
/// InvalidValueError
///     If a value is not finite or out of range (``.name`` names it).
/// ShapeError
///     If an amplitude is not a number or a vector.
///
/// Examples
/// --------
/// >>> oism.Constant(0.5).bound(), oism.Constant([3.0, 4.0]).bound(m=2)
/// (0.5, 5.0)
#[pyclass(name = "Constant", module = "oism._oism", frozen, eq)]
#[derive(PartialEq)]
pub struct PyConstant {
    amplitude: Amplitude,
}

#[pymethods]
impl PyConstant {
    #[new]
    fn new(amplitude: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyConstant {
            amplitude: self::amplitude(amplitude, "amplitude").py_err()?,
        })
    }
    /// The value (float or array).
    #[getter]
    fn amplitude<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        amplitude_to_py(py, &self.amplitude)
    }
    /// A bound on |γ| for m channels (the Euclidean norm of the amplitudes).
    ///
    /// Parameters
    /// ----------
    /// m : int, default 1
    ///     Number of channels (a scalar amplitude is used on each).
    ///
    /// Returns
    /// -------
    /// float
    ///     sup_t |γ(t)|, the least q that satisfies A2 for this signal.
    ///
    /// Raises
    /// ------
    /// ShapeError
    ///     If an amplitude vector's length is not m.
    /// InvalidValueError
    ///     If m < 1.
    #[pyo3(signature = (m = 1))]
    fn bound(&self, #[pyo3(from_py_with = args::m)] m: i64) -> PyResult<f64> {
        let m = channels(m, &[&self.amplitude]).py_err()?;
        finite_bound(self.amplitude.norm(m)).py_err()
    }
    fn __repr__(&self) -> String {
        format!("Constant({})", amplitude_repr(&self.amplitude))
    }
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let args = PyTuple::new(py, [amplitude_args(py, &slf.get().amplitude)?])?;
        PyTuple::new(py, [slf.get_type().into_any(), args.into_any()])
    }
}

/// One sine γ_i = amplitude_i · sin(omega·t + phase) (omega in rad/s, phase in rad).
///
/// Parameters
/// ----------
/// amplitude : float or array_like, shape (m,)
/// omega : float, default 1.0
///     Frequency, rad/s.
/// phase : float, default 0.0
///     Phase, rad.
///
/// Raises
/// ------
/// InvalidValueError
///     If a value is not finite or out of range (``.name`` names it).
/// ShapeError
///     If an amplitude is not a number or a vector.
///
/// Examples
/// --------
/// >>> g = oism.Sine(1.0, omega=2.0)
/// >>> g, g.bound()
/// (Sine(1.0, omega=2.0, phase=0.0), 1.0)
#[pyclass(name = "Sine", module = "oism._oism", frozen, eq)]
#[derive(PartialEq)]
pub struct PySine {
    inner: Sine,
}

impl PySine {
    fn make(amplitude_obj: &Bound<'_, PyAny>, omega: f64, phase: f64) -> Result<Sine> {
        Ok(Sine {
            amplitude: amplitude(amplitude_obj, "amplitude")?,
            omega: finite("omega", omega)?,
            phase: finite("phase", phase)?,
        })
    }
}

#[pymethods]
impl PySine {
    #[new]
    #[pyo3(signature = (amplitude, omega = 1.0, phase = 0.0))]
    fn new(
        amplitude: &Bound<'_, PyAny>,
        #[pyo3(from_py_with = args::omega)] omega: f64,
        #[pyo3(from_py_with = args::phase)] phase: f64,
    ) -> PyResult<Self> {
        Ok(PySine {
            inner: Self::make(amplitude, omega, phase).py_err()?,
        })
    }
    /// Amplitude (float or array).
    #[getter]
    fn amplitude<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        amplitude_to_py(py, &self.inner.amplitude)
    }
    /// Frequency ω (rad/s).
    #[getter]
    fn omega(&self) -> f64 {
        self.inner.omega
    }
    /// Phase φ (rad).
    #[getter]
    fn phase(&self) -> f64 {
        self.inner.phase
    }
    /// A bound on |γ| for m channels.
    ///
    /// Parameters
    /// ----------
    /// m : int, default 1
    ///     Number of channels (a scalar amplitude is used on each).
    ///
    /// Returns
    /// -------
    /// float
    ///     sup_t |γ(t)|, the least q that satisfies A2 for this signal.
    ///
    /// Raises
    /// ------
    /// ShapeError
    ///     If an amplitude vector's length is not m.
    /// InvalidValueError
    ///     If m < 1.
    #[pyo3(signature = (m = 1))]
    fn bound(&self, #[pyo3(from_py_with = args::m)] m: i64) -> PyResult<f64> {
        let m = channels(m, &[&self.inner.amplitude]).py_err()?;
        finite_bound(self.inner.amplitude.norm(m)).py_err()
    }
    fn __repr__(&self) -> String {
        format!(
            "Sine({}, omega={:?}, phase={:?})",
            amplitude_repr(&self.inner.amplitude),
            self.inner.omega,
            self.inner.phase
        )
    }
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let s = &slf.get().inner;
        let args = PyTuple::new(
            py,
            [
                amplitude_args(py, &s.amplitude)?,
                s.omega.into_pyobject(py)?.into_any(),
                s.phase.into_pyobject(py)?.into_any(),
            ],
        )?;
        PyTuple::new(py, [slf.get_type().into_any(), args.into_any()])
    }
}

/// A sum of sines, γ = Σ_j `terms[j]` (each an `oism.Sine`). Also exported as `SumOfSines`.
///
/// Parameters
/// ----------
/// terms : iterable of Sine
///     At least one term.
///
/// Raises
/// ------
/// InvalidValueError
///     If iterating over terms fails (the exception chained).
/// TypeError
///     If an item is not a Sine.
///
/// Examples
/// --------
/// >>> g = oism.Sines([oism.Sine(0.5), oism.Sine(0.25, omega=3.0)])
/// >>> len(g), g.bound()
/// (2, 0.75)
#[pyclass(name = "Sines", module = "oism._oism", frozen, eq)]
#[derive(PartialEq)]
pub struct PySines {
    terms: Vec<Sine>,
}

#[pymethods]
impl PySines {
    #[new]
    fn new(terms: &Bound<'_, PyAny>) -> PyResult<Self> {
        let py = terms.py();
        let mut out = vec![];
        let iter = terms.try_iter().map_err(|e| {
            let err = PyTypeError::new_err(format!(
                "terms must be an iterable of oism.Sine, got {}",
                terms
                    .get_type()
                    .name()
                    .map(|s| s.to_string())
                    .unwrap_or_default()
            ));
            err.set_cause(py, Some(e));
            err
        })?;
        for (i, item) in iter.enumerate() {
            let item = item.map_err(|e| crate::model::iteration_error(py, e, "terms", i))?;
            let s = item.cast::<PySine>().map_err(|_| {
                PyTypeError::new_err(format!(
                    "terms[{i}] must be an oism.Sine, got {}",
                    item.get_type()
                        .name()
                        .map(|s| s.to_string())
                        .unwrap_or_default()
                ))
            })?;
            out.push(s.get().inner.clone());
        }
        Ok(PySines { terms: out })
    }
    /// The terms.
    #[getter]
    fn terms(&self) -> Vec<PySine> {
        self.terms
            .iter()
            .map(|s| PySine { inner: s.clone() })
            .collect()
    }
    /// A bound on |γ| for m channels (the sum of the terms' bounds).
    ///
    /// Parameters
    /// ----------
    /// m : int, default 1
    ///     Number of channels (a scalar amplitude is used on each).
    ///
    /// Returns
    /// -------
    /// float
    ///     sup_t |γ(t)|, the least q that satisfies A2 for this signal.
    ///
    /// Raises
    /// ------
    /// ShapeError
    ///     If an amplitude vector's length is not m.
    /// InvalidValueError
    ///     If m < 1.
    #[pyo3(signature = (m = 1))]
    fn bound(&self, #[pyo3(from_py_with = args::m)] m: i64) -> PyResult<f64> {
        let amps: Vec<&Amplitude> = self.terms.iter().map(|s| &s.amplitude).collect();
        let m = channels(m, &amps).py_err()?;
        finite_bound(self.terms.iter().map(|s| s.amplitude.norm(m)).sum()).py_err()
    }
    fn __len__(&self) -> usize {
        self.terms.len()
    }
    fn __repr__(&self) -> String {
        let parts: Vec<String> = self
            .terms
            .iter()
            .map(|s| {
                format!(
                    "Sine({}, omega={:?}, phase={:?})",
                    amplitude_repr(&s.amplitude),
                    s.omega,
                    s.phase
                )
            })
            .collect();
        format!("Sines([{}])", parts.join(", "))
    }
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let list = PyList::new(py, slf.get().terms())?;
        let args = PyTuple::new(py, [list.into_any()])?;
        PyTuple::new(py, [slf.get_type().into_any(), args.into_any()])
    }
}

/// Bounded random γ_i(t) = amplitude_i · ρ_i(t), ρ_i ∈ [−1, 1]: independent uniform values on
/// knots every `interval` seconds (a stateless hash of (seed, knot, channel), so reproducible),
/// piecewise constant or (`smooth`) blended by (1 − cos πw)/2.
///
/// Parameters
/// ----------
/// amplitude : float or array_like, shape (m,)
/// seed : int, default 0
///     Seed of the values (≥ 0).
/// interval : float, default 0.1
///     Seconds between knots, > 0.
/// smooth : bool, default True
///     Blend between knots (else piecewise constant).
///
/// Raises
/// ------
/// InvalidValueError
///     If a value is not finite or out of range (``.name`` names it).
/// ShapeError
///     If an amplitude is not a number or a vector.
///
/// Examples
/// --------
/// >>> oism.RandomBounded(0.8, seed=3).bound()
/// 0.8
#[pyclass(name = "RandomBounded", module = "oism._oism", frozen, eq)]
#[derive(PartialEq)]
pub struct PyRandomBounded {
    amplitude: Amplitude,
    seed: u64,
    interval: f64,
    smooth: bool,
}

#[pymethods]
impl PyRandomBounded {
    #[new]
    #[pyo3(
        signature = (amplitude, seed = None, interval = 0.1, smooth = true),
        text_signature = "(amplitude, seed=0, interval=0.1, smooth=True)"
    )]
    fn new(
        amplitude: &Bound<'_, PyAny>,
        seed: Option<&Bound<'_, PyAny>>,
        #[pyo3(from_py_with = args::interval)] interval: f64,
        #[pyo3(from_py_with = args::smooth)] smooth: bool,
    ) -> PyResult<Self> {
        let a = self::amplitude(amplitude, "amplitude").py_err()?;
        let seed = match seed {
            Some(s) if !s.is_none() => seed_arg(s, "seed").py_err()?,
            _ => 0,
        };
        if !(interval.is_finite() && interval > 0.0) {
            return Err(crate::to_py(Error::value(
                "interval",
                format!("must be finite and > 0, got {interval}"),
            )));
        }
        Ok(PyRandomBounded {
            amplitude: a,
            seed,
            interval,
            smooth,
        })
    }
    /// Amplitude (float or array).
    #[getter]
    fn amplitude<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        amplitude_to_py(py, &self.amplitude)
    }
    /// Seed.
    #[getter]
    fn seed(&self) -> u64 {
        self.seed
    }
    /// Knot spacing (s).
    #[getter]
    fn interval(&self) -> f64 {
        self.interval
    }
    /// Smooth blend between knots.
    #[getter]
    fn smooth(&self) -> bool {
        self.smooth
    }
    /// A bound on |γ| for m channels.
    ///
    /// Parameters
    /// ----------
    /// m : int, default 1
    ///     Number of channels (a scalar amplitude is used on each).
    ///
    /// Returns
    /// -------
    /// float
    ///     sup_t |γ(t)|, the least q that satisfies A2 for this signal.
    ///
    /// Raises
    /// ------
    /// ShapeError
    ///     If an amplitude vector's length is not m.
    /// InvalidValueError
    ///     If m < 1.
    #[pyo3(signature = (m = 1))]
    fn bound(&self, #[pyo3(from_py_with = args::m)] m: i64) -> PyResult<f64> {
        let m = channels(m, &[&self.amplitude]).py_err()?;
        finite_bound(self.amplitude.norm(m)).py_err()
    }
    fn __repr__(&self) -> String {
        format!(
            "RandomBounded({}, seed={}, interval={:?}, smooth={})",
            amplitude_repr(&self.amplitude),
            self.seed,
            self.interval,
            if self.smooth { "True" } else { "False" }
        )
    }
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let s = slf.get();
        let args = PyTuple::new(
            py,
            [
                amplitude_args(py, &s.amplitude)?,
                s.seed.into_pyobject(py)?.into_any(),
                s.interval.into_pyobject(py)?.into_any(),
                pyo3::types::PyBool::new(py, s.smooth).to_owned().into_any(),
            ],
        )?;
        PyTuple::new(py, [slf.get_type().into_any(), args.into_any()])
    }
}

/// State dependent γ_i = amplitude_i · tanh(c · `x[index]`), x the stacked true state (n̄).
///
/// Parameters
/// ----------
/// amplitude : float or array_like, shape (m,)
/// c : float, default 1.0
///     Slope.
/// index : int, default 0
///     Index into the stacked true state (checked against n̄ when simulated).
///
/// Raises
/// ------
/// InvalidValueError
///     If a value is not finite or out of range (``.name`` names it).
/// ShapeError
///     If an amplitude is not a number or a vector.
///
/// Examples
/// --------
/// >>> oism.TanhState(0.5, c=2.0, index=3).bound()
/// 0.5
#[pyclass(name = "TanhState", module = "oism._oism", frozen, eq)]
#[derive(PartialEq)]
pub struct PyTanhState {
    amplitude: Amplitude,
    c: f64,
    index: usize,
}

#[pymethods]
impl PyTanhState {
    #[new]
    #[pyo3(signature = (amplitude, c = 1.0, index = 0))]
    fn new(
        amplitude: &Bound<'_, PyAny>,
        #[pyo3(from_py_with = args::c)] c: f64,
        #[pyo3(from_py_with = args::index)] index: i64,
    ) -> PyResult<Self> {
        let a = self::amplitude(amplitude, "amplitude").py_err()?;
        let c = finite("c", c).py_err()?;
        if index < 0 {
            return Err(crate::to_py(Error::value(
                "index",
                format!("must be >= 0, got {index}"),
            )));
        }
        Ok(PyTanhState {
            amplitude: a,
            c,
            index: index as usize,
        })
    }
    /// Amplitude (float or array).
    #[getter]
    fn amplitude<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        amplitude_to_py(py, &self.amplitude)
    }
    /// Slope c.
    #[getter]
    fn c(&self) -> f64 {
        self.c
    }
    /// Index into the stacked state.
    #[getter]
    fn index(&self) -> usize {
        self.index
    }
    /// A bound on |γ| for m channels.
    ///
    /// Parameters
    /// ----------
    /// m : int, default 1
    ///     Number of channels (a scalar amplitude is used on each).
    ///
    /// Returns
    /// -------
    /// float
    ///     sup_t |γ(t)|, the least q that satisfies A2 for this signal.
    ///
    /// Raises
    /// ------
    /// ShapeError
    ///     If an amplitude vector's length is not m.
    /// InvalidValueError
    ///     If m < 1.
    #[pyo3(signature = (m = 1))]
    fn bound(&self, #[pyo3(from_py_with = args::m)] m: i64) -> PyResult<f64> {
        let m = channels(m, &[&self.amplitude]).py_err()?;
        finite_bound(self.amplitude.norm(m)).py_err()
    }
    fn __repr__(&self) -> String {
        format!(
            "TanhState({}, c={:?}, index={})",
            amplitude_repr(&self.amplitude),
            self.c,
            self.index
        )
    }
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let s = slf.get();
        let args = PyTuple::new(
            py,
            [
                amplitude_args(py, &s.amplitude)?,
                s.c.into_pyobject(py)?.into_any(),
                s.index.into_pyobject(py)?.into_any(),
            ],
        )?;
        PyTuple::new(py, [slf.get_type().into_any(), args.into_any()])
    }
}

/// A non-negative integer < 2^64 (Python int or numpy integer).
pub fn seed_arg(obj: &Bound<'_, PyAny>, name: &str) -> Result<u64> {
    if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(Error::value(name, "must be an integer, got a bool"));
    }
    obj.extract::<u64>().map_err(|_| {
        let r = obj.repr().map(|r| r.to_string()).unwrap_or_default();
        Error::value(name, format!("must be an integer in [0, 2**64), got {r}"))
    })
}

/// A Python γ argument as a Rust `Gamma`. `None` means no uncertainty (γ = 0, as a config
/// without `[gamma]`); a number or a length-m sequence is a constant γ (`Constant`); a callable `gamma(t, x)` (x: the stacked true state as a float64 array of n̄) becomes
/// `Gamma::Function`, which re-attaches to the interpreter for each sample: its exception (an
/// `Exception`; a `KeyboardInterrupt` or `SystemExit` propagates as itself) becomes
/// `InvalidValueError(name="gamma")` with the exception's repr and t in the message (the
/// original is kept in the returned slot), a value of the wrong length a `ShapeError` (checked
/// by the simulator).
pub fn gamma_arg(obj: Option<&Bound<'_, PyAny>>) -> PyResult<(Gamma, ErrorSlot)> {
    let slot: ErrorSlot = new_slot();
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok((Gamma::Constant(Amplitude::Scalar(0.0)), slot));
    };
    // Numbers and arrays are constants; a bool is a type error, not the number 0 or 1.
    let numeric = !obj.is_instance_of::<pyo3::types::PyBool>()
        && (obj.is_instance_of::<pyo3::types::PyFloat>()
            || obj.is_instance_of::<pyo3::types::PyInt>()
            || obj.hasattr("__array__").unwrap_or(false)
            || obj.is_instance_of::<pyo3::types::PyList>()
            || obj.is_instance_of::<pyo3::types::PyTuple>()
            || obj.hasattr("__float__").unwrap_or(false));
    if numeric && !obj.is_callable() {
        return Ok((Gamma::Constant(amplitude(obj, "gamma").py_err()?), slot));
    }
    if let Ok(c) = obj.cast::<PyConstant>() {
        return Ok((Gamma::Constant(c.get().amplitude.clone()), slot));
    }
    if let Ok(s) = obj.cast::<PySine>() {
        return Ok((Gamma::Sine(s.get().inner.clone()), slot));
    }
    if let Ok(s) = obj.cast::<PySines>() {
        return Ok((Gamma::Sines(s.get().terms.clone()), slot));
    }
    if let Ok(r) = obj.cast::<PyRandomBounded>() {
        let r = r.get();
        return Ok((
            Gamma::Random {
                amplitude: r.amplitude.clone(),
                seed: r.seed,
                interval: r.interval,
                smooth: r.smooth,
            },
            slot,
        ));
    }
    if let Ok(r) = obj.cast::<PyTanhState>() {
        let r = r.get();
        return Ok((
            Gamma::Tanh {
                amplitude: r.amplitude.clone(),
                c: r.c,
                index: r.index,
            },
            slot,
        ));
    }
    if obj.is_callable() {
        let f: Py<PyAny> = obj.clone().unbind();
        let kept = slot.clone();
        let func = move |t: f64, x: &[f64]| -> Result<Vec<f64>> {
            Python::attach(|py| {
                let xa = PyArray1::from_slice(py, x);
                let out = f.bind(py).call1((t, xa)).map_err(|e| {
                    if crate::errors::is_base_only(py, &e) {
                        keep(&kept, e); // KeyboardInterrupt, SystemExit: re-raised as itself
                        return Error::Interrupted;
                    }
                    let repr = args::exc_repr(py, &e);
                    keep(&kept, e);
                    Error::value(
                        "gamma",
                        format!("the gamma callable raised: {repr} (at t = {t})"),
                    )
                })?;
                let v = vector(&out, "gamma").map_err(|e| match e {
                    Error::Value { message, .. } => Error::value(
                        "gamma",
                        format!("the gamma callable returned a value (at t = {t}) that {message}"),
                    ),
                    Error::Shape { expected, got, .. } => Error::Shape {
                        name: "gamma(t, x)".into(),
                        expected: format!("{expected} of length m"),
                        got,
                    },
                    other => other,
                })?;
                Ok(v.as_slice().to_vec())
            })
        };
        return Ok((Gamma::Function(Arc::new(func)), slot));
    }
    let ty = obj
        .get_type()
        .name()
        .map(|s| s.to_string())
        .unwrap_or_default();
    Err(PyTypeError::new_err(format!(
        "gamma must be an oism γ signal (Constant, Sine, Sines, RandomBounded, TanhState), a callable gamma(t, x) -> array of m floats, a number or a length-m sequence (a constant), or None (no uncertainty); got {ty}"
    )))
}
