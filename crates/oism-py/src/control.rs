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
use crate::convert::{finite, mat_to_py, matrix, vec_to_py, vector};
use crate::design::PyMinMaxDesign;
use crate::errors::{guarded, to_py, IntoPyResult};
use crate::pyjson;
use numpy::PyArray1;
use oism_core::{Controller, Coordinates, Error, Profile, Result, Switching, Table};
use oism_design::tuning::{Bound as QBound, BoundKind, ControllerSpec, InjectionKind};
use oism_design::{CostWeights, MinMaxDesign, SavedController};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString, PyTuple, PyType};
use serde_json::Value;
use std::path::PathBuf;

/// The keys of the `gains=` override dict.
pub const GAIN_KEYS: &[&str] = &[
    "preset",
    "beta",
    "M",
    "L",
    "tau",
    "filter_order",
    "injection",
    "coordinates",
    "bound",
    "time_varying",
    "lag_compensation",
    "delta_term",
    "eps_s",
    "beta_margin",
    "m_margin",
    "m_floor",
    "kappa",
    "eta",
    "st_alpha",
    "st_lambda",
    "lipschitz",
    "divergence_limit",
    "t_c",
    "noise",
    "u1",
    "u1_width",
];

/// A gain profile from its JSON form: a number (constant), `{"c0", "c1", "rate"}`
/// (c0 + c1 e^{−rate t}), `{"h", "values"[, "t0"]}` (a table), or the tagged form that
/// `ctrl.gains` reports (`{"constant": ..}`, `{"exp": {..}}`, `{"table": {..}}`).
pub fn profile(v: &Value, name: &str) -> Result<Profile> {
    let bad = || {
        Error::value(
            name,
            "must be a number, {\"c0\", \"c1\", \"rate\"}, {\"h\", \"values\"[, \"t0\"]} or a profile as reported in ctrl.gains",
        )
    };
    let num = |o: &serde_json::Map<String, Value>, k: &str, default: Option<f64>| -> Result<f64> {
        match o.get(k) {
            Some(x) => x
                .as_f64()
                .ok_or_else(|| Error::value(name, format!("`{k}` must be a number"))),
            None => default.ok_or_else(|| Error::value(name, format!("`{k}` is missing"))),
        }
    };
    let p = match v {
        Value::Number(n) => Profile::Constant(n.as_f64().ok_or_else(bad)?),
        Value::Object(o) => {
            if o.len() == 1
                && ["constant", "exp", "table"]
                    .iter()
                    .any(|k| o.contains_key(*k))
            {
                let mut v = v.clone();
                if let Some(t) = v.get_mut("table").and_then(|t| t.as_object_mut()) {
                    t.entry("width").or_insert(Value::from(1));
                    t.entry("t0").or_insert(Value::from(0.0));
                }
                serde_json::from_value::<Profile>(v)
                    .map_err(|e| Error::value(name, format!("not a gain profile: {e}")))?
            } else if o.contains_key("values") {
                for k in o.keys() {
                    if !["t0", "h", "values"].contains(&k.as_str()) {
                        return Err(Error::value(name, format!("unknown table key `{k}`")));
                    }
                }
                let vals: Vec<f64> = o["values"]
                    .as_array()
                    .and_then(|a| a.iter().map(Value::as_f64).collect())
                    .ok_or_else(|| Error::value(name, "`values` must be a list of numbers"))?;
                let h = if vals.len() == 1 {
                    num(o, "h", Some(1.0))?
                } else {
                    num(o, "h", None)?
                };
                if !(h.is_finite() && h > 0.0) {
                    return Err(Error::value(name, format!("`h` must be > 0, got {h}")));
                }
                Profile::Table(
                    Table::new(num(o, "t0", Some(0.0))?, h, 1, vals)
                        .map_err(|e| Error::value(name, e.to_string()))?,
                )
            } else if o.contains_key("rate") || o.contains_key("c1") {
                for k in o.keys() {
                    if !["c0", "c1", "rate"].contains(&k.as_str()) {
                        return Err(Error::value(name, format!("unknown key `{k}`")));
                    }
                }
                Profile::Exp {
                    c0: num(o, "c0", Some(0.0))?,
                    c1: num(o, "c1", None)?,
                    rate: num(o, "rate", None)?,
                }
            } else {
                return Err(bad());
            }
        }
        _ => return Err(bad()),
    };
    p.validate(name)?;
    Ok(p)
}

/// One profile, or a list of them (one per hierarchy level, or one for all).
fn profiles(v: &Value, name: &str) -> Result<Vec<Profile>> {
    match v {
        Value::Array(a) => {
            if a.is_empty() {
                return Err(Error::value(name, "must not be empty"));
            }
            a.iter()
                .enumerate()
                .map(|(i, x)| profile(x, &format!("{name}[{i}]")))
                .collect()
        }
        other => Ok(vec![profile(other, name)?]),
    }
}

fn string<'a>(v: &'a Value, name: &str, allowed: &[&str]) -> Result<&'a str> {
    let s = v.as_str().unwrap_or("");
    if allowed.contains(&s) {
        Ok(s)
    } else {
        Err(Error::value(
            name,
            format!("must be one of {allowed:?}, got {v}"),
        ))
    }
}

fn boolean(v: &Value, name: &str) -> Result<bool> {
    v.as_bool()
        .ok_or_else(|| Error::value(name, format!("must be True or False, got {v}")))
}

fn number(v: &Value, name: &str) -> Result<f64> {
    v.as_f64()
        .ok_or_else(|| Error::value(name, format!("must be a number, got {v}")))
}

/// The bound q on |γ|: a number, or a table `{"h", "values"[, "t0"]}` of q(t).
fn q_bound(obj: &Bound<'_, PyAny>) -> Result<QBound> {
    let v = pyjson::from_py(obj, "q")?;
    let b = match &v {
        Value::Number(_) => QBound::Constant(number(&v, "q")?),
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
    /// μ.
    pub mu: f64,
    /// The largest q (for the saved `q_bound`).
    pub q_max: f64,
    /// The keys of the `gains=` overrides given (to name them in the tuning's errors).
    pub given: Vec<String>,
    /// True if τ came from the `tau=` argument.
    pub tau_arg: bool,
}

/// The name the user gave for a value the tuning refused: the tuning names its own fields
/// (`filter_order`, `observer.tau`, ...), which come from `tau=` or from a `gains=` key.
fn user_name(name: &str, t: &Tuning) -> Option<String> {
    let given = |k: &str| t.given.iter().any(|g| g == k);
    let key = match name {
        "observer.tau" | "tau" if t.tau_arg => return Some("tau".into()),
        "observer.tau" | "tau" => "tau",
        "observer.injection.gains" => "M",
        "l_gain" | "observer.l_gain" => "L",
        "kappa/eta" if given("kappa") => "kappa",
        "kappa/eta" => "eta",
        other => other,
    };
    given(key).then(|| format!("gains.{key}"))
}

/// [`user_name`] applied to an error of the tuning.
fn rename(e: Error, t: &Tuning) -> Error {
    match e {
        Error::Value { name, message } => match user_name(&name, t) {
            Some(n) => Error::Value { name: n, message },
            None => Error::Value { name, message },
        },
        Error::Shape {
            name,
            expected,
            got,
        } => Error::Shape {
            name: user_name(&name, t).unwrap_or(name),
            expected,
            got,
        },
        other => other,
    }
}

/// Reads the arguments of `oism.Controller(des, dt, q, mu, tau, gains, x_tilde0)` for a design
/// of n̄ states and p̄ outputs (dt against the horizon is the spec's rule, checked by the tuning).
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
    let q_max = match &q {
        QBound::Constant(c) => *c,
        QBound::Table(t) => t.values.iter().copied().fold(0.0, f64::max),
    };
    // The override dict (or a preset name).
    let mut l_gain = None;
    let (preset, overrides) = match gains.filter(|g| !g.is_none()) {
        None => ("auto".to_string(), serde_json::Map::new()),
        Some(g) => {
            if let Ok(s) = g.cast::<PyString>() {
                let s = s.to_string();
                string(&Value::String(s.clone()), "gains", &["auto", "paper"])?;
                (s, serde_json::Map::new())
            } else if let Ok(d) = g.cast::<PyDict>() {
                let mut map = serde_json::Map::new();
                let mut l_obj = None;
                for (k, v) in d.iter() {
                    let key: String = k
                        .extract()
                        .map_err(|_| Error::value("gains", "keys must be strings"))?;
                    if !GAIN_KEYS.contains(&key.as_str()) {
                        return Err(Error::value(
                            "gains",
                            format!("unknown key {key:?}; the keys are {GAIN_KEYS:?}"),
                        ));
                    }
                    if key == "L" {
                        l_obj = Some(v);
                        continue;
                    }
                    let val = pyjson::from_py(&v, &format!("gains.{key}"))?;
                    map.insert(key, val);
                }
                let preset = match map.remove("preset") {
                    Some(p) => string(&p, "gains.preset", &["auto", "paper"])?.to_string(),
                    None => "auto".into(),
                };
                if let Some(l) = l_obj {
                    l_gain = Some(matrix(&l, "gains.L")?);
                }
                (preset, map)
            } else {
                return Err(Error::value(
                    "gains",
                    "must be \"auto\", \"paper\" or a dict of overrides",
                ));
            }
        }
    };
    let mut spec = if preset == "paper" {
        ControllerSpec::paper(q, mu, dt)
    } else {
        ControllerSpec::new(q, mu, dt)
    };
    spec.tau = tau;
    if let Some(l) = l_gain {
        if l.nrows() != n || l.ncols() != p {
            return Err(Error::shape(
                "gains.L",
                format!("({n}, {p})"),
                format!("({}, {})", l.nrows(), l.ncols()),
            ));
        }
        oism_core::error::check_finite("gains.L", l.as_slice())?;
        spec.l_gain = Some(l);
    }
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
    // u1's law: "u1" names it, "u1_width" sets the boundary layer's φ / (β dt).
    let (mut u1_kind, mut u1_width): (Option<&str>, Option<f64>) = (None, None);
    for (key, v) in &overrides {
        let name = format!("gains.{key}");
        let name = name.as_str();
        match key.as_str() {
            "beta" => spec.beta = Some(profile(v, name)?),
            "M" => spec.m_gains = Some(profiles(v, name)?),
            "st_alpha" => spec.st_alpha = Some(profiles(v, name)?),
            "st_lambda" => spec.st_lambda = Some(profiles(v, name)?),
            "lipschitz" => spec.lipschitz = Some(profile(v, name)?),
            "tau" => {
                if tau.is_some() {
                    return Err(Error::value(
                        "tau",
                        "given twice (as tau= and as gains[\"tau\"])",
                    ));
                }
                let t = number(v, name)?;
                if !(t.is_finite() && t > dt) {
                    return Err(Error::value(
                        name,
                        format!("must be finite and > dt = {dt}, got {t}"),
                    ));
                }
                spec.tau = Some(t);
            }
            "filter_order" => {
                let k = v.as_u64().ok_or_else(|| {
                    Error::value(name, format!("must be an integer >= 0, got {v}"))
                })?;
                spec.filter_order = k as usize;
            }
            "injection" => {
                spec.injection = match string(
                    v,
                    name,
                    &[
                        "auto",
                        "finite_time",
                        "unit_vector",
                        "super_twisting",
                        "differentiator",
                    ],
                )? {
                    "finite_time" => InjectionKind::FiniteTime,
                    "unit_vector" => InjectionKind::UnitVector,
                    "super_twisting" => InjectionKind::SuperTwisting,
                    "differentiator" => InjectionKind::Differentiator,
                    _ => InjectionKind::Auto,
                }
            }
            "coordinates" => {
                spec.coordinates = match string(v, name, &["sliding_compensated", "paper"])? {
                    "paper" => Coordinates::Paper,
                    _ => Coordinates::SlidingCompensated,
                }
            }
            "bound" => {
                spec.bound = match string(v, name, &["envelope", "lyapunov"])? {
                    "lyapunov" => BoundKind::Lyapunov,
                    _ => BoundKind::Envelope,
                }
            }
            "time_varying" => spec.time_varying_gains = boolean(v, name)?,
            "lag_compensation" => spec.lag_compensation = boolean(v, name)?,
            "delta_term" => spec.delta_term = Some(boolean(v, name)?),
            "eps_s" => spec.eps_s = number(v, name)?,
            "beta_margin" => spec.beta_margin = number(v, name)?,
            "m_margin" => spec.m_margin = number(v, name)?,
            "m_floor" => spec.m_floor = number(v, name)?,
            "kappa" => spec.kappa = Some(number(v, name)?),
            "t_c" => {
                let t = number(v, name)?;
                if !(t.is_finite() && t > 0.0) {
                    return Err(Error::value(
                        name,
                        format!("must be finite and > 0, got {t}"),
                    ));
                }
                spec.t_c = Some(t);
            }
            "noise" => {
                let s = number(v, name)?;
                if !(s.is_finite() && s >= 0.0) {
                    return Err(Error::value(
                        name,
                        format!("must be finite and >= 0, got {s}"),
                    ));
                }
                spec.noise = s;
            }
            "eta" => spec.eta = Some(number(v, name)?),
            "u1" => u1_kind = Some(string(v, name, &["boundary_layer", "unit"])?),
            "u1_width" => {
                let w = number(v, name)?;
                if !(w.is_finite() && w >= 0.5) {
                    return Err(Error::value(
                        name,
                        format!("the boundary layer's width in units of β·dt must be finite and >= 0.5, got {w}"),
                    ));
                }
                u1_width = Some(w);
            }
            "divergence_limit" => {
                let d = number(v, name)?;
                if d <= 0.0 {
                    return Err(Error::value(name, format!("must be > 0, got {d}")));
                }
                spec.divergence_limit = Some(d);
            }
            other => {
                return Err(Error::value(
                    "gains",
                    format!("unknown key {other:?}; the keys are {GAIN_KEYS:?}"),
                ))
            }
        }
    }
    spec.switching = match (u1_kind, u1_width, spec.switching) {
        (Some("unit"), Some(_), _) => {
            return Err(Error::value(
                "gains.u1_width",
                "applies to u1 = \"boundary_layer\" only (gains.u1 is \"unit\")",
            ))
        }
        (Some("unit"), None, _) => Switching::Unit,
        (Some(_), w, _) | (None, w @ Some(_), _) => Switching::BoundaryLayer {
            width: w.unwrap_or(1.0),
        },
        (None, None, law) => law,
    };
    let mut given: Vec<String> = overrides.keys().cloned().collect();
    if spec.l_gain.is_some() {
        given.push("L".into());
    }
    Ok(Tuning {
        spec,
        mu,
        q_max,
        given,
        tau_arg: tau.is_some(),
    })
}

/// Adds the chosen values that `tuning::Gains` does not record (the observer's coordinates and
/// the divergence limit) from the controller's configuration.
fn with_config(mut g: Value, ctrl: &Controller) -> Value {
    if let Value::Object(o) = &mut g {
        let cfg = ctrl.config();
        o.entry("coordinates").or_insert_with(|| {
            serde_json::to_value(cfg.observer.coordinates).unwrap_or(Value::Null)
        });
        o.entry("divergence_limit")
            .or_insert_with(|| serde_json::to_value(cfg.divergence_limit).unwrap_or(Value::Null));
        let (u1, width) = match cfg.switching {
            Switching::Unit => ("unit", Value::Null),
            Switching::BoundaryLayer { width } => ("boundary_layer", width.into()),
        };
        o.entry("u1").or_insert_with(|| u1.into());
        o.entry("u1_width").or_insert(width);
    }
    g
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
/// gains, paper coordinates, unit vector), or a dict of overrides — ``preset`` ("auto"/"paper",
/// the base), ``t_c`` (seconds), ``noise`` (the output noise σ that t_c is designed for),
/// ``beta``, ``M`` (one profile or one per level), ``L`` (n̄×p̄), ``tau``, ``filter_order``,
/// ``injection`` ("auto", "finite_time", "unit_vector", "super_twisting", "differentiator"), ``coordinates`` ("sliding_compensated", "paper"),
/// ``bound`` ("envelope", "lyapunov"), ``time_varying``, ``lag_compensation``, ``delta_term``,
/// ``eps_s``, ``beta_margin``, ``m_margin``, ``m_floor``, ``kappa``, ``eta``, ``st_alpha``,
/// ``st_lambda``, ``lipschitz``, ``divergence_limit``, ``u1`` ("boundary_layer", the default:
/// u1 = −β s / max(|s|, φ); "unit": the paper's −β unit(s), the "paper" preset's), ``u1_width``
/// (φ in units of β(t)·dt, default 1, ≥ 0.5; docs/sliding.md). A gain profile is a number (constant),
/// ``{"c0", "c1", "rate"}`` (c0 + c1·exp(−rate·t)), ``{"h", "values", "t0"}`` (a table) or a
/// profile as reported in ``ctrl.gains``. ``x_tilde0``: the observer's initial estimate x̃(0)
/// (default zero; it enters r0 = √N μ + |x̃(0)|).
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
    design: Option<Py<PyMinMaxDesign>>,
}

impl PyController {
    /// Builds and tunes a controller for a design (the work runs detached).
    pub fn build(py: Python<'_>, des: &Bound<'_, PyMinMaxDesign>, t: Tuning) -> PyResult<Self> {
        let d: &MinMaxDesign = &des.get().inner;
        let spec = &t.spec;
        let (ctrl, gains) = crate::errors::detached_raw(py, &[], || spec.from_design(d))?
            .map_err(|e| to_py(rename(e, &t)))?;
        let spec = &t.spec;
        let gains = serde_json::to_value(&gains)
            .ok()
            .map(|g| with_config(g, &ctrl));
        Ok(PyController {
            ctrl,
            costs: Some(CostWeights::from_system(&d.system, Some(d))),
            x0: Some(d.x0.as_slice().to_vec()),
            q_bound: Some(t.q_max),
            mu: Some(t.mu),
            gains,
            x_tilde0: spec.x_tilde0.as_ref().map(|v| v.as_slice().to_vec()),
            design: Some(des.clone().unbind()),
        })
    }

    /// The JSON document (see the module documentation).
    pub fn json(&self) -> Result<String> {
        let saved = SavedController {
            format: oism_design::io::FORMAT.into(),
            version: oism_design::io::VERSION,
            controller: self.ctrl.config().clone(),
            costs: self.costs.clone(),
            x0: self.x0.clone(),
            q_bound: self.q_bound,
            gains: self.gains.clone(),
        };
        let mut v = serde_json::to_value(&saved)
            .map_err(|e| Error::value("controller", format!("cannot serialise: {e}")))?;
        if let Value::Object(o) = &mut v {
            o.insert(
                "x_tilde0".into(),
                serde_json::to_value(&self.x_tilde0).unwrap_or(Value::Null),
            );
            o.insert(
                "mu".into(),
                serde_json::to_value(self.mu).unwrap_or(Value::Null),
            );
        }
        oism_design::io::seal(&mut v);
        serde_json::to_string_pretty(&v)
            .map_err(|e| Error::value("controller", format!("cannot serialise: {e}")))
    }

    /// Parses and rebuilds (re-validating) a controller from its JSON document.
    pub fn parse(s: &str) -> Result<Self> {
        let saved = SavedController::from_json(s)?;
        let v: Value = serde_json::from_str(s)
            .map_err(|e| Error::value("json", format!("not an oism controller: {e}")))?;
        let ctrl = saved.build()?;
        let n = ctrl.n();
        let x_tilde0 = match v.get("x_tilde0") {
            None | Some(Value::Null) => None,
            Some(x) => {
                let xs: Option<Vec<f64>> = x
                    .as_array()
                    .and_then(|a| a.iter().map(Value::as_f64).collect());
                match xs {
                    Some(xs) if xs.len() == n => Some(xs),
                    _ => {
                        return Err(Error::value(
                            "x_tilde0",
                            format!("must be a list of {n} numbers"),
                        ))
                    }
                }
            }
        };
        if let Some(x0) = &saved.x0 {
            if x0.len() != n {
                return Err(Error::shape(
                    "x0",
                    format!("({n},)"),
                    format!("({},)", x0.len()),
                ));
            }
        }
        let gains = v
            .get("gains")
            .filter(|g| !g.is_null())
            .cloned()
            .map(|g| with_config(g, &ctrl));
        let mu = v.get("mu").and_then(Value::as_f64);
        Ok(PyController {
            ctrl,
            costs: saved.costs,
            x0: saved.x0,
            q_bound: saved.q_bound,
            mu,
            gains,
            x_tilde0,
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
        let c = Self::build(py, des, t)?;
        // What the tuning found the estimate cannot be trusted for (tuning::Gains::warnings).
        let warnings: Vec<String> = c
            .gains
            .as_ref()
            .and_then(|g| g.get("warnings"))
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

    /// Every value the tuning chose (or was given): `tuning::Gains` as a dict (plus the
    /// observer's `coordinates` and the `divergence_limit` of the configuration), matrices and
    /// vectors as numpy arrays, gain profiles as `{"constant": c}`, `{"exp": {"c0", "c1",
    /// "rate"}}` or `{"table": {"t0", "h", "width", "values"}}`. Empty if unknown (a file
    /// written without it). A new dict each call.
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
            .and_then(|g| g.get("injection"))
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

/// `MinMaxDesign.save`: the controller JSON of `Controller(des, dt, q, mu)` (default tuning).
pub fn save_design(
    des: &Bound<'_, PyMinMaxDesign>,
    path: PathBuf,
    dt: f64,
    q: f64,
    mu: f64,
) -> PyResult<()> {
    let py = des.py();
    let inner = &des.get().inner;
    let (n, p) = (inner.system.n(), inner.system.p());
    let qo = q.into_pyobject(py)?.into_any();
    let t = guarded(|| tuning(n, p, dt, &qo, mu, None, None, None)).py_err()?;
    let c = PyController::build(py, des, t)?;
    c.write(&path).map_err(to_py)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn profile_forms() {
        assert_eq!(profile(&json!(4.0), "b").unwrap(), Profile::Constant(4.0));
        assert_eq!(
            profile(&json!({"c1": 2.0, "rate": 0.5}), "b").unwrap(),
            Profile::Exp {
                c0: 0.0,
                c1: 2.0,
                rate: 0.5
            }
        );
        let t = profile(&json!({"h": 0.5, "values": [3.0, 2.0]}), "b").unwrap();
        assert_eq!(t.eval(0.25), 2.5);
        // The tagged form that ctrl.gains reports, with or without width/t0.
        let back = profile(&json!({"table": {"h": 0.5, "values": [3.0, 2.0]}}), "b").unwrap();
        assert_eq!(back, t);
        assert_eq!(
            profile(&json!({"constant": 1.5}), "b").unwrap(),
            Profile::Constant(1.5)
        );
        for bad in [
            json!(-1.0),
            json!("x"),
            json!({"values": [1.0, 2.0]}),
            json!({"h": 1.0, "values": [1.0], "x": 1}),
            json!({"c1": 1.0}),
            json!({"exp": {"c0": 1.0}}),
        ] {
            match profile(&bad, "gains.beta") {
                Err(Error::Value { name, .. }) => assert_eq!(name, "gains.beta", "{bad}"),
                other => panic!("{bad}: {other:?}"),
            }
        }
        assert_eq!(profiles(&json!([1.0, 2.0]), "M").unwrap().len(), 2);
        assert!(profiles(&json!([]), "M").is_err());
    }
}
