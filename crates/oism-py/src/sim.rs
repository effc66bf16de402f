//! `oism.simulate`, `oism.Trajectory` and the sweep bindings `oism._oism.sweep_runs` /
//! `oism._oism.replay_run`.
//!
//! The loop runs entirely in Rust (`oism_design::simulate::simulate_with`, exact ZOH plants)
//! with the GIL released; a Python γ callable re-attaches for each sample. Memory is
//! O(recorded samples): the recording (one buffer for every series) is moved, not copied, into
//! one numpy array at the end, and the trajectory's arrays are views on it.
#![allow(non_snake_case)]
use crate::args;
use crate::control::PyController;
use crate::convert::vector;
use crate::errors::{detached, guarded, to_py, IntoPyResult};
use crate::gamma::{gamma_arg, seed_arg};
use numpy::{PyArray1, PyArray2, PyUntypedArrayMethods};
use oism_core::{Error, Result};
use oism_design::simulate::{simulate_with, SimOptions, Summary, Trajectory};
use oism_design::sweep::{self, GammaDist, SweepSpec, X0Dist};
use oism_design::CostWeights;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PySlice, PyTuple};

/// The names of the recorded series, in order.
const SERIES: [&str; 9] = ["x", "x_hat", "y", "u", "u0", "u1", "s", "u0_true", "gamma"];

pub use oism_design::limits::{MAX_RECORDED_VALUES, MAX_STEPS};
/// Most sines per run of a sweep (`oism_design::limits::MAX_SINES`).
pub const MAX_SINES: i64 = oism_design::limits::MAX_SINES as i64;

/// Checks the length of a run before it starts (`oism_design::limits::check_run`).
fn check_run_size(horizon: f64, dt: f64, record_every: Option<usize>, width: usize) -> Result<()> {
    oism_design::limits::check_run(horizon, dt, record_every, width)
}

/// Floats recorded per sample: x, x̂ (n̄ each), y (p̄), u, u0, u1, s, u0(x), γ (m each).
fn recorded_width(c: &PyController) -> usize {
    2 * c.ctrl.n() + c.ctrl.p() + 6 * c.ctrl.m()
}

/// A recorded closed-loop run: rows are recorded samples (every `record_every`-th, and the
/// last). The arrays are the trajectory's own (not copied on access): column views on one
/// row-major (rows, 1 + 2n̄ + p̄ + 6m) recording, as the loop wrote it, so they are not
/// C-contiguous (``np.ascontiguousarray`` copies one where contiguous memory is needed).
///
/// Made by :func:`oism.simulate`. ``len(traj)`` is the number of recorded rows.
///
/// Attributes
/// ----------
/// t : ndarray, shape (rows,)
///     Times of the recorded samples.
/// x, x_hat : ndarray, shape (rows, n̄)
///     True stacked state and the observer's estimate x̂.
/// y : ndarray, shape (rows, p̄)
///     Outputs as the controller saw them.
/// u, u0, u1, s, u0_true, gamma : ndarray, shape (rows, m)
///     u = u0 + u1, the min-max part u0(x̂), the sliding part u1, the sliding variable s,
///     u0(x) at the true state and γ as applied.
/// costs : ndarray, shape (N,) or None
///     Achieved h_a over every sample (u0 only, as the design charges).
///
/// Examples
/// --------
/// >>> ex = oism.examples.paper()
/// >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-3)
/// >>> traj = oism.simulate(ctrl, ex.x0, gamma=oism.Sine(1.0), T=1.0, record_every=10)
/// >>> traj.t.shape, traj.x.shape, traj.s.shape, len(traj)
/// ((101,), (101, 9), (101, 1), 101)
/// >>> bool(traj.s[0, 0] == 0.0)   # s(0) = 0: no reaching phase
/// True
#[pyclass(name = "Trajectory", module = "oism._oism", frozen)]
pub struct PyTrajectory {
    t: Py<PyArray1<f64>>,
    series: Vec<Py<PyArray2<f64>>>,
    summary: Py<PyDict>,
    costs: Option<Py<PyArray1<f64>>>,
    dt: f64,
    divergence: Option<String>,
    samples: usize,
}

fn opt_vec<'py>(py: Python<'py>, v: &Option<Vec<f64>>) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Some(v) => PyArray1::from_slice(py, v).into_any(),
        None => py.None().into_bound(py),
    })
}

fn summary_dict<'py>(py: Python<'py>, s: &Summary, diverged: bool) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("steps", s.steps)?;
    d.set_item("max_abs_s", s.max_abs_s)?;
    d.set_item("max_beta_dt", s.max_beta_dt)?;
    d.set_item("max_state", s.max_state)?;
    d.set_item("error_window_start", s.settle_time)?;
    d.set_item("settled_error", s.settled_error)?;
    d.set_item(
        "settled_error_per_plant",
        PyArray1::from_slice(py, &s.settled_error_per_plant),
    )?;
    d.set_item("settled_u0_gap", s.settled_u0_gap)?;
    d.set_item("settle_tol", s.settle_tol)?;
    d.set_item("estimate_settling_time", s.settling_time)?;
    // Deprecated aliases (one release): the old, easily confused names.
    d.set_item("settle_time", s.settle_time)?;
    d.set_item("settling_time", s.settling_time)?;
    d.set_item("costs", opt_vec(py, &s.costs)?)?;
    d.set_item("worst_cost", s.worst_cost)?;
    d.set_item("designed_costs", opt_vec(py, &s.designed_costs)?)?;
    d.set_item("designed_value", s.designed_value)?;
    d.set_item("cost_rel_error", opt_vec(py, &s.cost_rel_error)?)?;
    d.set_item("worst_cost_rel_error", s.worst_cost_rel_error)?;
    d.set_item("effort_u0", s.effort_u0)?;
    d.set_item("effort_u", s.effort_u)?;
    d.set_item("applied_costs", opt_vec(py, &s.applied_costs)?)?;
    d.set_item("worst_applied_cost", s.worst_applied_cost)?;
    d.set_item("u1_variation_rate", s.u1_variation_rate)?;
    d.set_item("diverged", diverged)?;
    d.set_item("t_c", s.t_c)?;
    d.set_item("t_c_designed", s.t_c_designed)?;
    d.set_item("converged_error", s.converged_error)?;
    d.set_item("initial_error", s.initial_error)?;
    d.set_item("prior_error", s.prior_error)?;
    d.set_item("max_error_over_bound", s.max_error_over_bound)?;
    d.set_item("min_sliding_margin", s.min_sliding_margin)?;
    d.set_item("max_gamma", s.max_gamma)?;
    let checks = pyo3::types::PyList::empty(py);
    for c in &s.checks {
        let e = PyDict::new(py);
        e.set_item("name", &c.name)?;
        e.set_item("passed", c.passed)?;
        e.set_item("value", c.value)?;
        e.set_item("threshold", c.threshold)?;
        e.set_item("detail", &c.detail)?;
        checks.append(e)?;
    }
    d.set_item("checks", checks)?;
    Ok(d)
}

impl PyTrajectory {
    /// Hands a Rust trajectory's recording to numpy without a copy: its one row-major
    /// buffer becomes one (rows, stride) array, and `t` and the series are column views on
    /// it (its `diverged` is taken out first by the caller, if it is to be raised).
    pub fn from_rust(py: Python<'_>, mut tr: Trajectory, dt: f64) -> PyResult<Self> {
        let rows = tr.t.rows();
        let stride = tr.t.stride();
        let divergence = tr.diverged.as_ref().map(|e| e.to_string());
        let summary = summary_dict(py, &tr.summary, divergence.is_some())?.unbind();
        let costs = tr
            .summary
            .costs
            .as_ref()
            .map(|c| PyArray1::from_slice(py, c).unbind());
        let t_start = tr.t.start();
        let layout: Vec<(usize, usize)> = tr
            .series()
            .iter()
            .map(|s| (s.data.start(), s.width))
            .collect();
        let base =
            PyArray1::from_vec(py, tr.into_buffer()).call_method1("reshape", ((rows, stride),))?;
        let all = PySlice::full(py);
        let t = base
            .get_item((all.clone(), t_start))?
            .cast_into::<PyArray1<f64>>()?
            .unbind();
        let mut series = vec![];
        for (start, w) in layout {
            let cols = PySlice::new(py, start as isize, (start + w) as isize, 1);
            let a = base.get_item((all.clone(), cols))?;
            series.push(a.cast_into::<PyArray2<f64>>()?.unbind());
        }
        Ok(PyTrajectory {
            t,
            series,
            summary,
            costs,
            dt,
            divergence,
            samples: rows,
        })
    }

    fn get(&self, py: Python<'_>, i: usize) -> Py<PyArray2<f64>> {
        self.series[i].clone_ref(py)
    }
}

#[pymethods]
impl PyTrajectory {
    /// Times of the recorded samples (N,).
    #[getter]
    fn t(&self, py: Python<'_>) -> Py<PyArray1<f64>> {
        self.t.clone_ref(py)
    }
    /// True (stacked) state x (N, n̄).
    #[getter]
    fn x(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.get(py, 0)
    }
    /// Estimate x̂ (N, n̄); equal to x in a full-state run.
    #[getter]
    fn x_hat(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.get(py, 1)
    }
    /// Output y (N, p̄).
    #[getter]
    fn y(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.get(py, 2)
    }
    /// Applied control u = u0 + u1 (N, m).
    #[getter]
    fn u(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.get(py, 3)
    }
    /// u0 = −(K x̂ + k) (N, m).
    #[getter]
    fn u0(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.get(py, 4)
    }
    /// u1 = −β unit(s) (N, m).
    #[getter]
    fn u1(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.get(py, 5)
    }
    /// Sliding variable s (N, m).
    #[getter]
    fn s(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.get(py, 6)
    }
    /// u0(x) = −(K x + k) at the true state (N, m), for the Fig. 5 comparison.
    #[getter]
    fn u0_true(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.get(py, 7)
    }
    /// γ as applied (N, m).
    #[getter]
    fn gamma(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        self.get(py, 8)
    }
    /// Achieved h_a, one per plant (over every sample, not only the recorded ones); None if
    /// the run diverged or the controller has no cost weights. The design's functional: it
    /// charges u0 only, as the paper; `summary()["applied_costs"]` charges u = u0 + u1.
    #[getter]
    fn costs(&self, py: Python<'_>) -> Option<Py<PyArray1<f64>>> {
        self.costs.as_ref().map(|c| c.clone_ref(py))
    }
    /// Sample time of the run.
    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }
    /// True if the loop diverged (the arrays end at the failing sample).
    #[getter]
    fn diverged(&self) -> bool {
        self.divergence.is_some()
    }
    /// The divergence message, or None.
    #[getter]
    fn divergence(&self) -> Option<String> {
        self.divergence.clone()
    }
    /// Summary numbers over every sample (a new dict each call): `steps`, `max_abs_s`,
    /// `max_beta_dt`, `max_state`, `error_window_start`, `settled_error` (max |x − x̂| for
    /// t ≥ error_window_start), `settled_error_per_plant`, `settled_u0_gap` (max |u0(x̂) − u0(x)|
    /// for t ≥ error_window_start), `settle_tol`, `estimate_settling_time` (the first time from
    /// which |x − x̂| stays ≤ settle_tol; None if never settled), `costs`,
    /// `worst_cost`, `designed_costs`, `designed_value`, `cost_rel_error` (achieved/designed
    /// − 1; None when a designed cost is 0), `worst_cost_rel_error` (worst/value − 1; None when
    /// the designed value is 0); the effort: `effort_u0` (½∫u0'Ru0, the
    /// design's functional charges u0 only, as the paper, and so do `costs`), `effort_u`
    /// (½∫u'Ru with the applied u = u0 + u1), `applied_costs` and `worst_applied_cost` (h_a
    /// with u in place of u0), `u1_variation_rate` (chattering: total variation of u1 per
    /// second); `diverged`; over the whole run:
    /// `t_c` (the designed convergence time, or 0.05 T when `t_c_designed` is False),
    /// `converged_error` (max |x − x̂| for t ≥ t_c), `initial_error` (|x(0) − x̂(0)|),
    /// `prior_error` (|x(0) − x̃(0)|), `max_error_over_bound` (max |x − x̂| / 2 b(t), the
    /// finite-time observer only), `min_sliding_margin` (min β − |γ| − |GCA(x − x̂)|),
    /// `max_gamma`; and `checks`, a list of dicts `name`, `passed` (True, False or None when
    /// not applicable), `value`, `threshold`, `detail`: `estimate_converged`, `sliding_kept`,
    /// `cost`, `gamma_within_q`, `x0_within_mu`, `horizon_within_design` (and `diverged`,
    /// `estimate_consistent` when they fail). Deprecated aliases (removed in the next release):
    /// `settle_time` (= `error_window_start`), `settling_time` (= `estimate_settling_time`).
    /// See docs/observer.md.
    ///
    /// Returns
    /// -------
    /// dict
    ///     The numbers above (floats, arrays, None) and ``checks``.
    ///
    /// Examples
    /// --------
    /// >>> s = traj.summary()  # doctest: +SKIP
    /// >>> [c["name"] for c in s["checks"] if c["passed"] is False]  # doctest: +SKIP
    /// []
    fn summary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("copy")?
            .call_method1("deepcopy", (self.summary.bind(py),))
    }
    fn __len__(&self) -> usize {
        self.samples
    }
    fn __repr__(&self) -> String {
        Python::attach(|py| {
            let t = self.t.bind(py);
            let n = t.len();
            let last = if n > 0 {
                t.get_item(n - 1).map(|v| v.to_string()).unwrap_or_default()
            } else {
                "-".into()
            };
            format!(
                "Trajectory(samples={n}, t_end={last}, dt={:?}, diverged={})",
                self.dt,
                if self.divergence.is_some() {
                    "True"
                } else {
                    "False"
                }
            )
        })
    }
    /// Pickling: the arrays, the summary and the scalars.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let me = slf.get();
        let state = PyDict::new(py);
        state.set_item("t", me.t.bind(py))?;
        for (name, a) in SERIES.iter().zip(&me.series) {
            state.set_item(*name, a.bind(py))?;
        }
        state.set_item("summary", me.summary.bind(py))?;
        state.set_item("costs", me.costs.as_ref().map(|c| c.bind(py)))?;
        state.set_item("dt", me.dt)?;
        state.set_item("divergence", me.divergence.clone())?;
        let f = slf.get_type().getattr("_from_state")?;
        let args = PyTuple::new(py, [state])?;
        PyTuple::new(py, [f, args.into_any()])
    }
    /// Rebuilds a trajectory from the state written by `__reduce__` (checked: every key
    /// present, float64 arrays of one row per sample; a bad state is an `InvalidValueError`
    /// named `state.<key>`, a state of the wrong type a `TypeError`).
    #[staticmethod]
    fn _from_state(state: &Bound<'_, PyDict>) -> PyResult<Self> {
        let bad = |k: &str, what: String| to_py(Error::value(&format!("state.{k}"), what));
        let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
            state
                .get_item(k)?
                .ok_or_else(|| bad(k, "is missing from the trajectory state".into()))
        };
        let type_of = |o: &Bound<'_, PyAny>| {
            o.get_type()
                .name()
                .map(|s| s.to_string())
                .unwrap_or_default()
        };
        let t = get("t")?;
        let t = t
            .cast::<PyArray1<f64>>()
            .map_err(|_| {
                bad(
                    "t",
                    format!("must be a 1-D float64 array, got {}", type_of(&t)),
                )
            })?
            .clone()
            .unbind();
        let py = state.py();
        let samples = t.bind(py).len();
        let mut series = vec![];
        for name in SERIES {
            let a = get(name)?;
            let a = a
                .cast::<PyArray2<f64>>()
                .map_err(|_| {
                    bad(
                        name,
                        format!("must be a 2-D float64 array, got {}", type_of(&a)),
                    )
                })?
                .clone();
            if a.shape()[0] != samples {
                return Err(to_py(Error::shape(
                    &format!("state.{name}"),
                    format!("{samples} rows (one per sample of t)"),
                    format!("{:?}", a.shape()),
                )));
            }
            series.push(a.unbind());
        }
        let summary = get("summary")?;
        let summary = summary
            .cast::<PyDict>()
            .map_err(|_| {
                bad(
                    "summary",
                    format!("must be a dict, got {}", type_of(&summary)),
                )
            })?
            .clone()
            .unbind();
        let c = get("costs")?;
        let costs = if c.is_none() {
            None
        } else {
            Some(
                c.cast::<PyArray1<f64>>()
                    .map_err(|_| {
                        bad(
                            "costs",
                            format!("must be None or a 1-D float64 array, got {}", type_of(&c)),
                        )
                    })?
                    .clone()
                    .unbind(),
            )
        };
        let dt = args::real(&get("dt")?, "state.dt")?;
        let divergence_obj = get("divergence")?;
        let divergence: Option<String> = divergence_obj.extract().map_err(|_| {
            bad(
                "divergence",
                format!("must be None or a str, got {}", type_of(&divergence_obj)),
            )
        })?;
        Ok(PyTrajectory {
            samples,
            t,
            series,
            summary,
            costs,
            dt,
            divergence,
        })
    }
}

fn opt_nonneg(v: Option<f64>, name: &str) -> Result<Option<f64>> {
    match v {
        Some(x) if !(x.is_finite() && x >= 0.0) => Err(Error::value(
            name,
            format!("must be finite and >= 0, got {x}"),
        )),
        o => Ok(o),
    }
}

/// Runs the closed loop from the plant's true initial state `x0` (n̄; the controller never sees
/// it: its observer starts at `ctrl.x_tilde0`; None = the design's nominal x0).
///
/// Each plant is advanced exactly over a sample (matrix exponential, zero-order hold); the
/// controller sees the outputs only (unless ``full_state``).
///
/// Parameters
/// ----------
/// ctrl : Controller
/// x0 : array_like, shape (n̄,) or None
///     The true initial state, stacked.
/// gamma : None, float, array_like, signal or callable, optional
///     The matched uncertainty γ(t) (below).
/// T : float, optional
///     Final time (default: the design horizon).
/// full_state : bool, default False
///     Feed the controller the true state (the baseline).
/// record_every : int, default 1
///     Keep every k-th sample (and the last).
/// error_window_start, settle_tol : float, optional
///     Window start of ``settled_error`` and tolerance of ``estimate_settling_time``
///     (``settle_time``: the deprecated name of ``error_window_start``).
/// noise : float, default 0.0
///     Standard deviation of white noise on every output sample; ``noise_seed`` seeds it.
///
/// Returns
/// -------
/// Trajectory
///
/// Raises
/// ------
/// DivergenceError
///     If the loop diverges (``err.trajectory`` holds what was recorded).
/// ShapeError
///     If x0 or γ's value has the wrong length.
/// InvalidValueError
///     If an argument is out of range, the run is too large, or a γ callable fails.
///
/// Notes
/// -----
/// `gamma`: None (no uncertainty, γ = 0), a number or a length-m sequence (a constant γ), an
/// `oism` signal (`Constant`, `Sine`,
/// `Sines`, `RandomBounded`, `TanhState`), or any callable `gamma(t, x) -> array (m,)` (x the
/// stacked true state) — called once per sample with the GIL re-taken, so slower than the
/// built-in signals (measured on docs/method.md §6: ≈ 3 µs per sample against ≈ 0.6–0.8 µs for the whole
/// loop with a built-in γ); its exception becomes `InvalidValueError(name="gamma")`
/// (the original chained as `__cause__`), a wrong length a `ShapeError`. `T`: final time
/// (default the design horizon). `full_state`: feed the controller the true state (baseline).
/// `noise`: the standard deviation of white Gaussian noise added to every output sample the
/// controller sees (seeded by `noise_seed`; the recorded `y` is what it saw, x and the costs
/// are the plant's).
/// `record_every`: keep every k-th sample (and the last); summary numbers use every sample.
/// `error_window_start` (default T/2) starts the window of `settled_error`; `settle_tol`
/// (default 5 % of max |x|) defines `estimate_settling_time`. `settle_time` is the deprecated
/// name of `error_window_start` (a `DeprecationWarning`; both at once is an `InvalidValueError`).
/// A diverging loop raises `DivergenceError` with the partial trajectory as `err.trajectory`. Refused before the loop starts (`InvalidValueError`):
/// `T < dt`, more than 1e9 samples, or a recording of more than 2^29 floats (raise
/// `record_every`); see docs/errors.md.
///
/// Examples
/// --------
/// >>> ex = oism.examples.paper()
/// >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-3, q=1.0, mu=2.0)
/// >>> traj = oism.simulate(ctrl, ex.x0, gamma=oism.Sine(1.0, 1.0))
/// >>> s = traj.summary()
/// >>> s["steps"], s["converged_error"] < 1e-3, abs(s["worst_cost_rel_error"]) < 0.02
/// (5000, True, True)
#[pyfunction]
#[pyo3(signature = (ctrl, x0, gamma = None, T = None, full_state = false, record_every = 1, *, error_window_start = None, settle_tol = None, noise = 0.0, noise_seed = 0, settle_time = None))]
pub fn simulate(
    py: Python<'_>,
    ctrl: &Bound<'_, PyController>,
    x0: &Bound<'_, PyAny>,
    gamma: Option<&Bound<'_, PyAny>>,
    #[pyo3(from_py_with = args::opt_big_t)] T: Option<f64>,
    #[pyo3(from_py_with = args::full_state)] full_state: bool,
    #[pyo3(from_py_with = args::record_every)] record_every: i64,
    #[pyo3(from_py_with = args::opt_error_window_start)] error_window_start: Option<f64>,
    #[pyo3(from_py_with = args::opt_settle_tol)] settle_tol: Option<f64>,
    #[pyo3(from_py_with = args::noise)] noise: f64,
    noise_seed: u64,
    #[pyo3(from_py_with = args::opt_settle_time)] settle_time: Option<f64>,
) -> PyResult<PyTrajectory> {
    let settle_time = args::deprecated_alias(
        py,
        ("error_window_start", error_window_start),
        ("settle_time", settle_time),
    )?;
    let c = ctrl.get();
    let n = c.ctrl.n();
    let x0: Vec<f64> = guarded(|| {
        let v = if x0.is_none() {
            c.x0.clone()
                .ok_or_else(|| Error::value("x0", "is None and the controller has no nominal x0"))?
        } else {
            vector(x0, "x0")?.as_slice().to_vec()
        };
        // Its length, finiteness and norm: the plant simulator's check (PlantSim).
        Ok(v)
    })
    .py_err()?;
    let (gamma, slot) = gamma_arg(gamma)?;
    let opts = guarded(|| {
        let horizon = opt_nonneg(T, "T")?;
        if record_every < 1 {
            return Err(Error::value(
                "record_every",
                format!("must be >= 1, got {record_every}"),
            ));
        }
        check_run_size(
            horizon.unwrap_or(c.ctrl.config().horizon),
            c.ctrl.dt(),
            Some(record_every as usize),
            recorded_width(c),
        )?;
        let settle_time = opt_nonneg(settle_time, "error_window_start")?;
        if let Some(tol) = settle_tol {
            if !(tol.is_finite() && tol > 0.0) {
                return Err(Error::value(
                    "settle_tol",
                    format!("must be finite and > 0, got {tol}"),
                ));
            }
        }
        gamma.validate(c.ctrl.m(), n)?;
        if !(noise.is_finite() && noise >= 0.0) {
            return Err(Error::value(
                "noise",
                format!("must be finite and >= 0, got {noise}"),
            ));
        }
        Ok(SimOptions {
            horizon,
            full_state,
            record_every: record_every as usize,
            x_tilde0: c.x_tilde0.clone(),
            costs: c.costs.clone(),
            settle_time,
            settle_tol,
            noise,
            noise_seed,
            promise: Some(oism_design::simulate::Promise {
                q: c.q_bound,
                mu: c.mu,
                x0: c.x0.clone(),
            }),
            true_plant: None,
            metrics_only: false,
        })
    })
    .py_err()?;
    let tr = crate::errors::detached_with(py, std::slice::from_ref(&slot), || {
        simulate_with(&c.ctrl, &x0, &gamma, &opts)
    })?;
    let diverged = tr.diverged.clone();
    let ptr = PyTrajectory::from_rust(py, tr, c.ctrl.dt())?;
    match diverged {
        None => Ok(ptr),
        Some(e) => {
            let err = to_py(e);
            err.value(py).setattr("trajectory", Py::new(py, ptr)?)?;
            Err(err)
        }
    }
}

/// The weights for sweeps, refusing controllers the sweep cannot reproduce.
fn sweep_inputs(c: &PyController) -> Result<CostWeights> {
    if let Some(x) = &c.x_tilde0 {
        if x.iter().any(|v| *v != 0.0) {
            return Err(Error::value(
                "ctrl",
                "sweeps start the observer at x̃(0) = 0, but this controller has a nonzero x_tilde0; build it with x_tilde0=None",
            ));
        }
    }
    c.costs.clone().ok_or_else(|| {
        Error::value(
            "ctrl",
            "has no cost weights (a controller file saved without \"costs\"); sweeps need them",
        )
    })
}

#[allow(clippy::too_many_arguments)]
fn sweep_spec(
    c: &PyController,
    seed: &Bound<'_, PyAny>,
    mu: f64,
    q: f64,
    k: i64,
    omega_min: f64,
    omega_max: f64,
    T: Option<f64>,
    settle_time: Option<f64>,
) -> Result<SweepSpec> {
    let seed = seed_arg(seed, "seed")?;
    if !(mu.is_finite() && mu > 0.0) {
        return Err(Error::value(
            "mu",
            format!("must be finite and > 0, got {mu}"),
        ));
    }
    if !(q.is_finite() && q >= 0.0) {
        return Err(Error::value(
            "q",
            format!("must be finite and >= 0, got {q}"),
        ));
    }
    if !(1..=MAX_SINES).contains(&k) {
        return Err(Error::value(
            "k",
            format!("must be in [1, {MAX_SINES}], got {k}"),
        ));
    }
    if !(omega_min.is_finite() && omega_min >= 0.0) {
        return Err(Error::value(
            "omega_min",
            format!("must be finite and >= 0, got {omega_min}"),
        ));
    }
    if !(omega_max.is_finite() && omega_max >= omega_min) {
        return Err(Error::value(
            "omega_max",
            format!("must be finite and >= omega_min = {omega_min}, got {omega_max}"),
        ));
    }
    if let Some(t) = T {
        if !(t.is_finite() && t > 0.0) {
            return Err(Error::value(
                "T",
                format!("must be finite and > 0, got {t}"),
            ));
        }
    }
    let settle_time = opt_nonneg(settle_time, "settle_time")?;
    check_run_size(T.unwrap_or(c.ctrl.config().horizon), c.ctrl.dt(), None, 0)?;
    let spec = SweepSpec {
        seed,
        x0: X0Dist::Ball { mu },
        gamma: GammaDist::RandomSines {
            q,
            k: k as usize,
            omega_min,
            omega_max,
        },
        horizon: T,
        settle_time,
    };
    spec.validate()?;
    Ok(spec)
}

fn run_id_arg(obj: &Bound<'_, PyAny>, name: &str) -> Result<u64> {
    let v: i64 = if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(Error::value(name, "must be an integer, got a bool"));
    } else {
        obj.extract().map_err(|_| {
            let r = obj.repr().map(|r| r.to_string()).unwrap_or_default();
            Error::value(name, format!("must be an integer in [0, 2**63), got {r}"))
        })?
    };
    if v < 0 {
        return Err(Error::value(name, format!("must be >= 0, got {v}")));
    }
    Ok(v as u64)
}

/// Monte-Carlo runs `run_ids` of a sweep (`oism_design::sweep::sweep`, in parallel on rayon's
/// pool, GIL released): run i starts each plant uniformly in the ball |x_a(0)| ≤ mu and has
/// γ = a sum of k random sines with Σ|a_j| = q and ω_j ∈ [omega_min, omega_max]; its scenario
/// depends only on (seed, run_id), so results do not depend on threads or batching.
///
/// Returns columns (numpy arrays, one row per run id, in order): `run_id` (int64), `seed`
/// (uint64, the run's own seed), `max_abs_s`, `settled_error` (max |x − x̂| after settle_time,
/// default T/2), `worst_cost`, `diverged` (bool) and `cost_0` … `cost_{N-1}` (achieved h_a; NaN
/// for a diverged run, as is its worst_cost). The observer starts at x̃(0) = 0.
#[pyfunction]
#[pyo3(signature = (ctrl, run_ids, *, seed, mu, q, k = 3, omega_min = 0.2, omega_max = 5.0, T = None, settle_time = None))]
pub fn sweep_runs<'py>(
    py: Python<'py>,
    ctrl: &Bound<'py, PyController>,
    run_ids: &Bound<'py, PyAny>,
    seed: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::mu)] mu: f64,
    #[pyo3(from_py_with = args::q)] q: f64,
    #[pyo3(from_py_with = args::k)] k: i64,
    #[pyo3(from_py_with = args::omega_min)] omega_min: f64,
    #[pyo3(from_py_with = args::omega_max)] omega_max: f64,
    #[pyo3(from_py_with = args::opt_big_t)] T: Option<f64>,
    #[pyo3(from_py_with = args::opt_settle_time)] settle_time: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let c = ctrl.get();
    let (weights, spec, ids) = guarded(|| {
        let spec = sweep_spec(c, seed, mu, q, k, omega_min, omega_max, T, settle_time)?;
        let weights = sweep_inputs(c)?;
        let iter = run_ids
            .try_iter()
            .map_err(|_| Error::value("run_ids", "must be an iterable of integers"))?;
        let mut ids = vec![];
        for (i, item) in iter.enumerate() {
            let item = item.map_err(|e| Error::value("run_ids", e.to_string()))?;
            ids.push(run_id_arg(&item, &format!("run_ids[{i}]"))?);
        }
        Ok((weights, spec, ids))
    })
    .py_err()?;
    let rows = detached(py, || sweep::sweep(&c.ctrl, &weights, &spec, &ids))?;
    let np = c.ctrl.plant().n_plants();
    let out = PyDict::new(py);
    let col = |f: &dyn Fn(&sweep::RunMetrics) -> f64| -> Vec<f64> { rows.iter().map(f).collect() };
    out.set_item(
        "run_id",
        PyArray1::from_vec(
            py,
            rows.iter().map(|r| r.run_id as i64).collect::<Vec<i64>>(),
        ),
    )?;
    out.set_item(
        "seed",
        PyArray1::from_vec(py, rows.iter().map(|r| r.seed).collect::<Vec<u64>>()),
    )?;
    out.set_item("max_abs_s", PyArray1::from_vec(py, col(&|r| r.max_abs_s)))?;
    out.set_item(
        "settled_error",
        PyArray1::from_vec(py, col(&|r| r.settled_error)),
    )?;
    out.set_item(
        "worst_cost",
        PyArray1::from_vec(
            py,
            col(&|r| if r.diverged { f64::NAN } else { r.worst_cost }),
        ),
    )?;
    out.set_item(
        "diverged",
        PyArray1::from_vec(py, rows.iter().map(|r| r.diverged).collect::<Vec<bool>>()),
    )?;
    for a in 0..np {
        out.set_item(
            format!("cost_{a}"),
            PyArray1::from_vec(
                py,
                col(&|r| {
                    if r.diverged {
                        f64::NAN
                    } else {
                        r.costs.get(a).copied().unwrap_or(f64::NAN)
                    }
                }),
            ),
        )?;
    }
    Ok(out)
}

/// Replays run `run_id` of the sweep with the same arguments as `sweep_runs`, recording every
/// `record_every`-th sample: bit-identical to the sweep's run (its summary numbers equal the
/// sweep's row). A diverged run is returned (with `diverged` True), not raised.
#[pyfunction]
#[pyo3(signature = (ctrl, run_id, *, seed, mu, q, k = 3, omega_min = 0.2, omega_max = 5.0, T = None, settle_time = None, record_every = 1))]
pub fn replay_run(
    py: Python<'_>,
    ctrl: &Bound<'_, PyController>,
    run_id: &Bound<'_, PyAny>,
    seed: &Bound<'_, PyAny>,
    #[pyo3(from_py_with = args::mu)] mu: f64,
    #[pyo3(from_py_with = args::q)] q: f64,
    #[pyo3(from_py_with = args::k)] k: i64,
    #[pyo3(from_py_with = args::omega_min)] omega_min: f64,
    #[pyo3(from_py_with = args::omega_max)] omega_max: f64,
    #[pyo3(from_py_with = args::opt_big_t)] T: Option<f64>,
    #[pyo3(from_py_with = args::opt_settle_time)] settle_time: Option<f64>,
    #[pyo3(from_py_with = args::record_every)] record_every: i64,
) -> PyResult<PyTrajectory> {
    let c = ctrl.get();
    let (weights, spec, id) = guarded(|| {
        let spec = sweep_spec(c, seed, mu, q, k, omega_min, omega_max, T, settle_time)?;
        let weights = sweep_inputs(c)?;
        let id = run_id_arg(run_id, "run_id")?;
        if record_every < 1 {
            return Err(Error::value(
                "record_every",
                format!("must be >= 1, got {record_every}"),
            ));
        }
        check_run_size(
            T.unwrap_or(c.ctrl.config().horizon),
            c.ctrl.dt(),
            Some(record_every as usize),
            recorded_width(c),
        )?;
        Ok((weights, spec, id))
    })
    .py_err()?;
    let promise = oism_design::simulate::Promise {
        q: c.q_bound,
        mu: c.mu,
        x0: c.x0.clone(),
    };
    let (_, tr) = detached(py, || {
        sweep::run_with(
            &c.ctrl,
            &weights,
            &spec,
            id,
            record_every as usize,
            Some(promise),
        )
    })?;
    PyTrajectory::from_rust(py, tr, c.ctrl.dt())
}
