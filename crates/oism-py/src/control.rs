//! `oism.Controller`: the tuned closed-loop controller of a min-max design (docs/method.md §2–§5), with its
//! JSON form (save/load, pickling).
//!
//! The JSON is the `oism_design::io` format (`"format": "oism-controller"`, version 2, loadable
//! by `cargo run -p oism-design --example run_saved -- file.json`) with two extra top-level keys
//! that the Rust loader ignores: `"x_tilde0"` (the observer's initial estimate, or null) and
//! `"mu"` (the A3 bound the gains were tuned for, or null); its checksum covers them too. The
//! `"gains"` record is read back by `PyController::from_json` so that `ctrl.gains` survives a
//! round trip.
//!
//! Files: a path that cannot be read or written (missing, a directory, a FIFO or device, over
//! `MAX_FILE_BYTES`, not UTF-8, no permission) is an `InvalidValueError` named `path` with the
//! reason — not an `OSError` — and a file that is not a valid controller document raises the error of what is wrong in
//! it (`InvalidValueError` named after the bad field, `json` for a syntax error, ...) with the
//! file's path in the message.
#![allow(non_snake_case)]
use crate::args;
use crate::convert::{finite, mat_to_py, vec_to_py, vector};
use crate::design::PyMinMaxDesign;
use crate::errors::{guarded, to_py, IntoPyResult};
use crate::pyjson;
use numpy::PyArray1;
use oism_core::{Controller, Error, Profile, Result};
use oism_design::tuning::options::{self, profile, Deprecation, GainOptions};
use oism_design::tuning::{Bound as QBound, ControllerSpec};
use oism_design::{CostWeights, MinMaxDesign, SavedController};
use pyo3::exceptions::PyDeprecationWarning;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple, PyType};
use serde_json::Value;
use std::path::PathBuf;

/// The bound q on |γ|: a number, or a table `{"h", "values"[, "t0"]}` of q(t).
fn q_bound(obj: &Bound<'_, PyAny>) -> Result<QBound> {
    let v = pyjson::from_py(obj, "q")?;
    let b = match &v {
        Value::Number(n) => QBound::Constant(n.as_f64().unwrap_or(f64::NAN)),
        Value::Object(_) => match profile(&v, "q")? {
            Profile::Constant(c) => QBound::Constant(c),
            Profile::Table(t) => QBound::Table(t),
            Profile::Exp { .. } => {
                return Err(Error::value(
                    "q",
                    "must be a number or a table {\"h\", \"values\"[, \"t0\"]}",
                ))
            }
        },
        _ => {
            return Err(Error::value(
                "q",
                "must be a number or a table {\"h\", \"values\"[, \"t0\"]}",
            ))
        }
    };
    match &b {
        QBound::Constant(c) if !(c.is_finite() && *c >= 0.0) => Err(Error::value(
            "q",
            format!("must be finite and >= 0, got {c}"),
        )),
        QBound::Table(t) if t.values.iter().any(|v| *v < 0.0) => {
            Err(Error::value("q", "table entries must be >= 0"))
        }
        _ => Ok(b),
    }
}

/// The tuning inputs of `oism.Controller(...)`, converted and checked (no work done yet).
pub struct Tuning {
    /// The spec handed to `ControllerSpec::from_design`.
    pub spec: ControllerSpec,
    /// The `gains=` options (to name the tuning's errors as the user gave them).
    pub options: GainOptions,
    /// Where each flat key of an earlier release's `gains=` went (empty for the nested form).
    pub deprecations: Vec<Deprecation>,
    /// True if τ came from the `tau=` argument.
    pub tau_arg: bool,
}

/// A conversion error inside a `gains=` value names its key (`gains.L`, not `gains.L[0][0]`).
fn whole_key(e: Error) -> Error {
    match e {
        Error::Value { name, message } if name.starts_with("gains.") && name.contains('[') => {
            let key = name.split('[').next().unwrap_or(&name).to_string();
            Error::Value { name: key, message }
        }
        other => other,
    }
}

/// Reads the arguments of `oism.Controller(des, dt, q, mu, tau, gains, x_tilde0)` for a design
/// of n̄ states and p̄ outputs: conversion only, the options and their checks are
/// `oism_design::tuning::options` (dt against the horizon is the spec's rule, checked by the
/// tuning).
#[allow(clippy::too_many_arguments)]
pub fn tuning(
    n: usize,
    p: usize,
    dt: f64,
    q: &Bound<'_, PyAny>,
    mu: f64,
    tau: Option<f64>,
    gains: Option<&Bound<'_, PyAny>>,
    x_tilde0: Option<&Bound<'_, PyAny>>,
) -> Result<Tuning> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::value(
            "dt",
            format!("must be finite and > 0, got {dt}"),
        ));
    }
    let q = q_bound(q)?;
    if !(mu.is_finite() && mu > 0.0) {
        return Err(Error::value(
            "mu",
            format!("must be finite and > 0, got {mu}"),
        ));
    }
    if let Some(t) = tau {
        if !(t.is_finite() && t > dt) {
            return Err(Error::value(
                "tau",
                format!("must be finite and > dt = {dt}, got {t}"),
            ));
        }
    }
    let (options, deprecations) = match gains.filter(|g| !g.is_none()) {
        None => (GainOptions::default(), vec![]),
        Some(g) => GainOptions::from_value(&pyjson::from_py(g, "gains").map_err(whole_key)?)?,
    };
    let mut spec = options
        .spec(q, mu, dt, tau, n, p)
        .map_err(|e| options.rename(e, &deprecations, tau.is_some()))?;
    if let Some(x) = x_tilde0.filter(|x| !x.is_none()) {
        let v = vector(x, "x_tilde0")?;
        if v.len() != n {
            return Err(Error::shape(
                "x_tilde0",
                format!("({n},)"),
                format!("({},)", v.len()),
            ));
        }
        oism_core::error::check_finite("x_tilde0", v.as_slice())?;
        if !oism_core::num::norm(v.as_slice()).is_finite() {
            return Err(Error::value(
                "x_tilde0",
                "its norm overflows (entries too large for floating point)",
            ));
        }
        spec.x_tilde0 = Some(v);
    }
    Ok(Tuning {
        spec,
        options,
        deprecations,
        tau_arg: tau.is_some(),
    })
}

/// The closed-loop controller: OISM + hierarchical observer + the min-max LQ schedule of a design,
/// tuned for a sample time dt, a bound q ≥ |γ(t)| (A2) and μ ≥ |x_a(0)| (A3).
///
/// u = u0(x̂) + u1: u0 = −(K(t) x̂ + k(t)) from the design's schedule on the observer's
/// estimate x̂, and u1 = −β(t) s/|s| on the output integral sliding variable s = G y + σ
/// (s(0) = 0), which cancels γ from t = 0.
///
/// Parameters
/// ----------
/// des : MinMaxDesign
///     From :func:`oism.minmax_lq`.
/// dt : float, default 1e-4
///     Sample time of the loop, 0 < dt ≤ T.
/// q : float or Constant, Sine, ... , default 1.0
///     A2: the bound q ≥ sup |γ(t)| (a number, or a signal whose ``bound()`` is used).
/// mu : float, default 2.0
///     A3: the bound μ ≥ |x_a(0)| of every plant's initial state.
/// tau : float, optional
///     Filter time constant τ of the observer (default: from dt).
/// gains : "auto", "paper" or dict, default "auto"
///     How the gains are chosen (below).
/// x_tilde0 : array_like, shape (n̄,), optional
///     The observer's initial estimate x̃(0) (default zero).
///
/// Raises
/// ------
/// InvalidValueError
///     If dt, q, mu, tau or a gain is out of range (``.name`` is ``"dt"``, ``"gains.tau"``, ...).
/// ShapeError
///     If x_tilde0 or a matrix gain has the wrong shape.
/// DesignError
///     If the tuning fails (a solver of the gain design).
/// TypeError
///     If des is not a MinMaxDesign.
///
/// Notes
/// -----
/// ``gains``: ``"auto"`` (the finite-time observer of docs/observer.md: the estimate converges
/// by a designed ``t_c`` ≤ 0.05 T, projected onto the a-priori bound ``b(t)``, with a β that
/// covers it), ``"paper"`` (the paper's realisation: first-order filter, τ = √dt, constant
/// gains, paper coordinates, unit vector, u1 = −β unit(s)), or a dict of options nested along
/// the method's parts (docs/gains.md): ``preset`` ("auto"/"paper", the base), ``observer``
/// (``coordinates``, ``L``, ``tau``, ``filter_order``, ``lag_compensation``, ``estimator``: one
/// of ``{"kind": "auto"}``, ``{"kind": "finite_time", "t_c", "noise"}``, ``{"kind":
/// "unit_vector", "M", "delta_term", "margin", "floor"}``, ``{"kind": "super_twisting",
/// "alpha", "lambda", "delta_term", "margin", "floor"}``, ``{"kind": "differentiator",
/// "lipschitz", "margin", "floor"}``), ``sliding`` (``beta``, ``eps_s``, ``margin``,
/// ``switching``: ``{"law": "boundary_layer", "width": 1.0}``, the default, or ``{"law":
/// "unit"}``), ``bound`` (``kind`` "envelope"/"lyapunov", ``kappa``, ``eta``,
/// ``time_varying``) and ``divergence_limit``. An unknown key is an error. A gain profile is a
/// number (constant), ``{"c0", "c1", "rate"}`` (c0 + c1·exp(−rate·t)), ``{"h", "values",
/// "t0"}`` (a table) or a profile as reported in ``ctrl.gains``. The flat keys of earlier
/// releases (``{"tau": ..., "M": ..., "u1": ...}``) still work, with a ``DeprecationWarning``
/// naming the new path. ``x_tilde0``: the observer's initial estimate x̃(0) (default zero; it
/// enters r0 = √N μ + |x̃(0)|).
///
/// Examples
/// --------
/// >>> ex = oism.examples.paper()
/// >>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
/// >>> ctrl = oism.Controller(des, dt=1e-3, q=1.0, mu=2.0)
/// >>> ctrl.N, ctrl.n, ctrl.m, ctrl.p, ctrl.dt
/// (3, 9, 1, 6, 0.001)
/// >>> K, k = ctrl.gain(0.0)
/// >>> K.shape, k.shape
/// ((1, 9), (1,))
#[pyclass(name = "Controller", module = "oism._oism", frozen)]
pub struct PyController {
    /// The validated loop.
    pub ctrl: Controller,
    /// LQ weights and designed costs (for achieved costs and sweeps).
    pub costs: Option<CostWeights>,
    /// The design's nominal x(0).
    pub x0: Option<Vec<f64>>,
    /// The bound q the gains were tuned for (its max if a table).
    pub q_bound: Option<f64>,
    /// μ the gains were tuned for.
    pub mu: Option<f64>,
    /// The tuning record (`tuning::Gains` as JSON).
    pub gains: Option<Value>,
    /// The observer's initial estimate x̃(0) (None = zero).
    pub x_tilde0: Option<Vec<f64>>,
    /// The design it was made from (None after loading).
    pub design: Option<Py<PyMinMaxDesign>>,
}

impl PyController {
    /// Builds and tunes a controller for a design (the work runs detached).
    pub fn build(py: Python<'_>, des: &Bound<'_, PyMinMaxDesign>, t: &Tuning) -> PyResult<Self> {
        let d: &MinMaxDesign = &des.get().inner;
        let spec = &t.spec;
        let (saved, ctrl, _) =
            crate::errors::detached_raw(py, &[], || SavedController::tune(d, spec))?
                .map_err(|e| to_py(t.options.rename(e, &t.deprecations, t.tau_arg)))?;
        Ok(PyController {
            ctrl,
            costs: saved.costs,
            x0: saved.x0,
            q_bound: saved.q_bound,
            mu: saved.mu,
            gains: saved.gains,
            x_tilde0: saved.x_tilde0,
            design: Some(des.clone().unbind()),
        })
    }

    /// The JSON document (see the module documentation).
    pub fn json(&self) -> Result<String> {
        let mut saved = SavedController::new(
            &self.ctrl,
            self.costs.clone(),
            self.x0.clone(),
            self.q_bound,
            None,
        );
        saved.mu = self.mu;
        saved.x_tilde0 = self.x_tilde0.clone();
        saved.gains = self.gains.clone();
        saved.to_json()
    }

    /// Parses and rebuilds (re-validating) a controller from its JSON document.
    pub fn parse(s: &str) -> Result<Self> {
        let saved = SavedController::from_json(s)?;
        let ctrl = saved.build()?;
        // Records of earlier releases are flat: reported in the nested shape.
        let gains = match saved.gains {
            Some(Value::Object(g)) => Some(options::nest(g, ctrl.config())),
            _ => None,
        };
        Ok(PyController {
            ctrl,
            costs: saved.costs,
            x0: saved.x0,
            q_bound: saved.q_bound,
            mu: saved.mu,
            gains,
            x_tilde0: saved.x_tilde0,
            design: None,
        })
    }

    fn write(&self, path: &PathBuf) -> Result<()> {
        oism_design::io::write_text(path, &self.json()?)
    }
}

#[pymethods]
impl PyController {
    #[new]
    #[pyo3(
        signature = (des, dt = 1e-4, q = None, mu = 2.0, tau = None, gains = None, x_tilde0 = None),
        text_signature = "(des, dt=0.0001, q=1.0, mu=2.0, tau=None, gains='auto', x_tilde0=None)"
    )]
    fn new(
        py: Python<'_>,
        des: &Bound<'_, PyAny>,
        #[pyo3(from_py_with = args::dt)] dt: f64,
        q: Option<&Bound<'_, PyAny>>,
        #[pyo3(from_py_with = args::mu)] mu: f64,
        #[pyo3(from_py_with = args::opt_tau)] tau: Option<f64>,
        gains: Option<&Bound<'_, PyAny>>,
        x_tilde0: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let des = des.cast::<PyMinMaxDesign>().map_err(|_| {
            pyo3::exceptions::PyTypeError::new_err(format!(
                "des must be an oism.MinMaxDesign (from oism.minmax_lq), got {}",
                des.get_type()
                    .name()
                    .map(|s| s.to_string())
                    .unwrap_or_default()
            ))
        })?;
        let inner = &des.get().inner;
        let (n, p) = (inner.system.n(), inner.system.p());
        let one = 1.0f64.into_pyobject(py)?.into_any();
        let q = q.filter(|q| !q.is_none()).unwrap_or(&one);
        let t = guarded(|| tuning(n, p, dt, q, mu, tau, gains, x_tilde0)).py_err()?;
        // The flat `gains=` keys of earlier releases (translated by the design crate).
        for d in &t.deprecations {
            let msg = match &d.new {
                Some(new) if d.old == "preset" || d.old == "divergence_limit" => {
                    let _ = new;
                    continue;
                }
                Some(new) => format!(
                    "gains[{:?}] is deprecated: use gains[{}] (the flat gains keys are removed in the next release)",
                    d.old,
                    new.split(' ').next().unwrap_or(new).split('.').map(|k| format!("{k:?}")).collect::<Vec<_>>().join("][")
                ),
                None => format!(
                    "gains[{:?}] is deprecated, and has no effect with the estimator in use (see gains[\"observer\"][\"estimator\"])",
                    d.old
                ),
            };
            let msg = std::ffi::CString::new(msg.replace('\0', " ")).unwrap_or_default();
            PyErr::warn(py, &py.get_type::<PyDeprecationWarning>(), &msg, 1)?;
        }
        let c = Self::build(py, des, &t)?;
        // What the tuning found the estimate cannot be trusted for (tuning::Gains::warnings).
        let warnings: Vec<String> = c
            .gains
            .as_ref()
            .and_then(|g| g.pointer("/diagnostics/warnings"))
            .and_then(Value::as_array)
            .map(|ws| {
                ws.iter()
                    .filter_map(|w| w.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default();
        if !warnings.is_empty() {
            let cls = py
                .import(crate::errors::ERRORS_MODULE)?
                .getattr("ConditioningWarning")?;
            for w in warnings {
                let msg = std::ffi::CString::new(w.replace('\0', " ")).unwrap_or_default();
                PyErr::warn(py, &cls, &msg, 1)?;
            }
        }
        Ok(c)
    }

    /// Every value the tuning chose (or was given), in the shape of ``gains=``: ``observer``,
    /// ``sliding``, ``bound``, ``divergence_limit``, plus ``diagnostics`` (r0, the norms, the
    /// poles, the rules, the windows, ``warnings``, ...; docs/gains.md). Matrices and vectors as
    /// numpy arrays, gain profiles as ``{"constant": c}``, ``{"exp": {"c0", "c1", "rate"}}`` or
    /// ``{"table": {"t0", "h", "width", "values"}}``. Empty if unknown (a file written without
    /// it). A new dict each call; the flat keys of earlier releases are answered with a
    /// ``DeprecationWarning``.
    #[getter]
    fn gains<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        match &self.gains {
            Some(v) => pyjson::to_py(py, v),
            None => Ok(PyDict::new(py).into_any()),
        }
    }
    /// Sample time.
    #[getter]
    fn dt(&self) -> f64 {
        self.ctrl.dt()
    }
    /// Horizon T of the design (the default final time of `oism.simulate`).
    #[getter]
    fn horizon(&self) -> f64 {
        self.ctrl.config().horizon
    }
    /// Number of plants.
    #[getter]
    fn N(&self) -> usize {
        self.ctrl.plant().n_plants()
    }
    /// n̄.
    #[getter]
    fn n(&self) -> usize {
        self.ctrl.n()
    }
    /// m.
    #[getter]
    fn m(&self) -> usize {
        self.ctrl.m()
    }
    /// p̄.
    #[getter]
    fn p(&self) -> usize {
        self.ctrl.p()
    }
    /// Observability index l.
    #[getter]
    fn observability_index(&self) -> usize {
        self.ctrl.observability_index()
    }
    /// State offsets of the plants in the stack (N+1 entries).
    #[getter]
    fn x_offsets(&self) -> Vec<usize> {
        self.ctrl.plant().x_offsets().to_vec()
    }
    /// Output offsets of the plants in the stack (N+1 entries).
    #[getter]
    fn y_offsets(&self) -> Vec<usize> {
        self.ctrl.plant().y_offsets().to_vec()
    }
    /// The design's nominal x(0) (None if unknown).
    #[getter]
    fn x0<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.x0.as_ref().map(|v| vec_to_py(py, v))
    }
    /// The observer's initial estimate x̃(0) (None = zero).
    #[getter]
    fn x_tilde0<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.x_tilde0.as_ref().map(|v| vec_to_py(py, v))
    }
    /// The bound q on |γ| the gains were tuned for (its max if q was a table; None if unknown).
    #[getter]
    fn q(&self) -> Option<f64> {
        self.q_bound
    }
    /// The bound μ on |x_a(0)| the gains were tuned for (None if unknown).
    #[getter]
    fn mu(&self) -> Option<f64> {
        self.mu
    }
    /// The designed h_a(λ*) (None if unknown).
    #[getter]
    fn designed_costs<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.costs
            .as_ref()
            .and_then(|c| c.designed.as_ref())
            .map(|v| vec_to_py(py, v))
    }
    /// The designed value J(λ*) (None if unknown).
    #[getter]
    fn designed_value(&self) -> Option<f64> {
        self.costs.as_ref().and_then(|c| c.designed_value)
    }
    /// The design it was made from (None after loading from JSON).
    #[getter]
    fn design(&self, py: Python<'_>) -> Option<Py<PyMinMaxDesign>> {
        self.design.as_ref().map(|d| d.clone_ref(py))
    }
    /// The Luenberger gain L (n̄×p̄) in use.
    #[getter]
    fn L<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray2<f64>> {
        mat_to_py(py, &self.ctrl.config().observer.l_gain)
    }
    /// `(K(t), k(t))` of the schedule in use, u0 = −(K x + k).
    ///
    /// Parameters
    /// ----------
    /// t : float
    ///
    /// Returns
    /// -------
    /// K : ndarray, shape (m, n̄)
    /// k : ndarray, shape (m,)
    ///
    /// Raises
    /// ------
    /// InvalidValueError
    ///     If t is not finite.
    fn gain<'py>(
        &self,
        py: Python<'py>,
        #[pyo3(from_py_with = args::t)] t: f64,
    ) -> PyResult<crate::design::Gain<'py>> {
        finite(t, "t").py_err()?;
        let (k, kv) = oism_design::minmax::schedule_gain(
            &self.ctrl.config().schedule,
            self.ctrl.m(),
            self.ctrl.n(),
            t,
        );
        Ok((mat_to_py(py, &k), vec_to_py(py, kv.as_slice())))
    }
    /// The JSON document (format `oism-controller` v2, plus `x_tilde0` and `mu`, checksummed).
    ///
    /// Returns
    /// -------
    /// str
    ///
    /// Raises
    /// ------
    /// InvalidValueError
    ///     If the controller cannot be serialised (a non-finite value).
    fn to_json(&self) -> PyResult<String> {
        self.json().py_err()
    }
    /// A controller from `to_json()` output (re-validated).
    ///
    /// Parameters
    /// ----------
    /// s : str
    ///     The JSON document.
    ///
    /// Returns
    /// -------
    /// Controller
    ///     Without ``.design`` (the schedule and the designed costs are inside).
    ///
    /// Raises
    /// ------
    /// InvalidValueError, ShapeError
    ///     If the document is not a valid controller (``.name`` names the bad field).
    #[staticmethod]
    fn from_json(s: &str) -> PyResult<Self> {
        guarded(|| Self::parse(s)).py_err()
    }
    /// Writes the JSON document to `path` (loadable by `Controller.load` and by the Rust
    /// example `cargo run -p oism-design --example run_saved -- path`). A path that cannot be
    /// written is an `InvalidValueError` named `path`.
    ///
    /// Parameters
    /// ----------
    /// path : str or os.PathLike
    ///
    /// Raises
    /// ------
    /// InvalidValueError
    ///     If the file cannot be written (``.name == "path"``).
    ///
    /// Examples
    /// --------
    /// >>> ctrl.save("ctrl.json")  # doctest: +SKIP
    /// >>> oism.Controller.load("ctrl.json").dt  # doctest: +SKIP
    /// 0.001
    fn save(&self, #[pyo3(from_py_with = args::path)] path: PathBuf) -> PyResult<()> {
        self.write(&path).py_err()
    }
    /// Reads a controller saved by `save` (or by Rust's `oism_design::save`). A file that
    /// cannot be read (missing, a directory, a FIFO or device, over `MAX_FILE_BYTES`, not
    /// UTF-8: `oism_design::io::read_text`) is an `InvalidValueError` named `path`
    /// (not a `FileNotFoundError`); a document that is not a valid controller raises the error
    /// of its bad field (named as in `from_json`) with the path in the message.
    ///
    /// Parameters
    /// ----------
    /// path : str or os.PathLike
    ///
    /// Returns
    /// -------
    /// Controller
    ///
    /// Raises
    /// ------
    /// InvalidValueError
    ///     If the file cannot be read (``.name == "path"``) or a field is invalid.
    /// ShapeError
    ///     If a saved array has the wrong shape.
    #[staticmethod]
    fn load(#[pyo3(from_py_with = args::path)] path: PathBuf) -> PyResult<Self> {
        let shown = path.display().to_string();
        let s = oism_design::io::read_text(&path).py_err()?;
        guarded(|| Self::parse(&s))
            .map_err(|e| oism_design::io::in_file(e, &shown))
            .py_err()
    }
    /// Exports the controller as firmware source (docs/embedded.md): its tables as `static`
    /// data for `oism_core::embedded` (Rust) or the oism-ffi C ABI (C), each file headed by
    /// the design (λ*, V*, dt, T, q, μ) and the bytes of each table. Only the default
    /// (finite-time) estimator is supported.
    ///
    /// Parameters
    /// ----------
    /// rust : str or os.PathLike, optional
    ///     A Rust file to write (`static` arrays and `pub static CONTROLLER`, to `include!`).
    /// c : str or os.PathLike, optional
    ///     A folder to write `oism_controller.h`, `oism_controller.c` and `oism_plant.c` into
    ///     (created if missing).
    /// f32 : bool
    ///     Tables in single precision (default double).
    /// max_bytes : int, optional
    ///     A flash budget for the tables: the time tables (schedule, d, tabulated gains) are
    ///     resampled on coarser grids to fit, and the cost is measured on the design's x(0).
    ///
    /// Returns
    /// -------
    /// dict
    ///     ``precision``, ``sizes`` (bytes per table), ``total_bytes``, ``state_len`` (scalars
    ///     of caller storage), ``files`` written, ``report`` (the header text) and
    ///     ``coarsening`` (None, or ``max_bytes``, ``full_bytes``, ``rows`` per table as
    ///     (before, after) and ``accuracy``: worst costs and max |x − x̂| after t_c, full and
    ///     coarse, ``max_du``), ``precision_check`` (f32 only, None otherwise: the f32 and f64
    ///     embedded loops from x(0) with γ = 0 — ``error_f32``/``error_f64`` max |x − x̂|
    ///     after t_c, ``worst_cost_f32``/``worst_cost_f64``, ``fallback_f32``/``fallback_f64``
    ///     (the time the estimator fell back to its prior, or None), ``diverged_f32``) and
    ///     ``warnings`` (what the export cannot promise, one sentence each).
    ///
    /// Warns
    /// -----
    /// OismWarning
    ///     For each entry of ``warnings``: an f32 loop that diverges, falls back to the prior
    ///     where f64 does not, or moves the worst cost by more than 1 %. The files are written.
    ///
    /// Raises
    /// ------
    /// InvalidValueError
    ///     If the estimator is not the finite-time one (``.name == "observer.injection"``),
    ///     the budget cannot hold the fixed tables (``"max_bytes"``) or a path cannot be
    ///     written (``"path"``).
    ///
    /// Examples
    /// --------
    /// >>> ex = oism.examples.paper()
    /// >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-3, q=1.0, mu=2.0)
    /// >>> rep = ctrl.export(rust="controller.rs", c="controller_c")
    /// >>> rep["precision"], rep["total_bytes"] == sum(rep["sizes"].values())
    /// ('f64', True)
    /// >>> small = ctrl.export(f32=True, max_bytes=rep["total_bytes"] // 4)
    /// >>> small["total_bytes"] <= rep["total_bytes"] // 4, small["coarsening"]["accuracy"]["diverged"]
    /// (True, False)
    #[pyo3(signature = (rust = None, c = None, *, f32 = false, max_bytes = None))]
    fn export<'py>(
        &self,
        py: Python<'py>,
        rust: Option<&Bound<'py, PyAny>>,
        c: Option<&Bound<'py, PyAny>>,
        #[pyo3(from_py_with = crate::export::f32_flag)] f32: bool,
        #[pyo3(from_py_with = crate::export::max_bytes)] max_bytes: Option<i64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let path =
            |p: Option<&Bound<'py, PyAny>>| p.filter(|p| !p.is_none()).map(args::path).transpose();
        crate::export::run(py, self, path(rust)?, path(c)?, f32, max_bytes)
    }
    /// Pickles through the JSON document (so it can be sent to other processes, e.g. Dask).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let cls: Bound<'py, PyType> = slf.get_type();
        let f = cls.getattr("from_json")?;
        let s = slf.get().json().py_err()?;
        let args = PyTuple::new(py, [s])?;
        PyTuple::new(py, [f, args.into_any()])
    }
    fn __repr__(&self) -> String {
        let inj = self
            .gains
            .as_ref()
            .and_then(|g| g.pointer("/observer/estimator/kind"))
            .and_then(Value::as_str)
            .unwrap_or("?");
        let tau = self.ctrl.config().observer.tau;
        format!(
            "Controller(N={}, n={}, m={}, p={}, dt={:?}, T={:?}, tau={:.4e}, injection={inj})",
            self.ctrl.plant().n_plants(),
            self.ctrl.n(),
            self.ctrl.m(),
            self.ctrl.p(),
            self.ctrl.dt(),
            self.ctrl.config().horizon,
            tau
        )
    }
}
