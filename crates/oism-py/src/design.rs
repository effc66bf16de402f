//! `oism.minmax_lq`, `oism.MinMaxDesign`, `oism.finite_horizon_lq` and `oism.LqSchedule`.
#![allow(non_snake_case)] // Python argument and attribute names follow the maths (A, B, T, ...).
use crate::args;
use crate::convert::{
    finite, known_input, mat_to_py, matrix, opt_count, opt_matrix, vec_to_py, vector,
};
use crate::errors::{detached, detached_with, guarded, IntoPyResult};
use crate::model::PyMultiPlant;
use nalgebra::DMatrix;
use numpy::ndarray::{Array2, Array3};
use numpy::{PyArray1, PyArray2, PyArray3};
use oism_design::riccati::{self, LqSchedule};
use oism_design::{MinMaxDesign, MinMaxOptions};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

pub use oism_design::limits::{MAX_GRID, MAX_GRID_VALUES, MAX_ITERATIONS};

/// A user-given grid: `None`, or a count within `oism_design::limits::check_grid`.
pub fn grid_arg(grid: Option<i64>, n: usize, min: usize) -> oism_core::Result<Option<usize>> {
    let Some(k) = opt_count(grid, "grid")? else {
        return Ok(None);
    };
    oism_design::limits::check_grid(k, n, min)?;
    Ok(Some(k))
}

/// `(K, k)` as numpy arrays.
pub(crate) type Gain<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>);
/// `(t, K, k)` of a stored schedule.
type Schedule<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray2<f64>>,
);

fn gain_to_py<'py>(py: Python<'py>, k: &DMatrix<f64>, kv: &nalgebra::DVector<f64>) -> Gain<'py> {
    (mat_to_py(py, k), vec_to_py(py, kv.as_slice()))
}

/// The min-max LQ design: λ* with the certified bracket lower_bound ≤ V* ≤ value,
/// and the gain schedule of u0 = −(K(t) x + k(t)).
///
/// Made by :func:`oism.minmax_lq`, not constructed directly. V* = min_u max_a h_a(u) is the
/// worst plant's LQ cost (paper eq. (5)); λ* on the simplex maximises the dual D(λ).
///
/// Attributes
/// ----------
/// weights : ndarray, shape (N,)
///     λ* on the simplex.
/// costs : ndarray, shape (N,)
///     h_a(u_λ*), the cost of each plant under the designed u0.
/// value : float
///     J(λ*) = max_a h_a(u_λ*), an upper bound on V*.
/// lower_bound, gap : float
///     max D(λ) over the iterates (a lower bound on V*) and value − lower_bound.
/// system : MultiPlant
///     The system designed for; ``x0`` and ``T`` are the nominal x(0) and the horizon.
///
/// Examples
/// --------
/// >>> ex = oism.examples.paper()
/// >>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
/// >>> print(des.weights.round(3), round(des.value, 4), des.gap <= 1e-9 * des.value)
/// [0.    0.431 0.569] 2.5815 True
#[pyclass(name = "MinMaxDesign", module = "oism._oism", frozen)]
pub struct PyMinMaxDesign {
    /// The Rust design.
    pub inner: MinMaxDesign,
    system: Py<PyMultiPlant>,
}

#[pymethods]
impl PyMinMaxDesign {
    /// λ* on the simplex.
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec_to_py(py, &self.inner.weights)
    }
    /// h_a(u_λ*), one per plant.
    #[getter]
    fn costs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec_to_py(py, &self.inner.costs)
    }
    /// J(λ*) = max_a h_a(u_λ*), an upper bound on V*.
    #[getter]
    fn value(&self) -> f64 {
        self.inner.value
    }
    /// max over iterates of D(λ), a lower bound on V*.
    #[getter]
    fn lower_bound(&self) -> f64 {
        self.inner.lower_bound
    }
    /// value − lower_bound ≥ 0 (the certified gap).
    #[getter]
    fn gap(&self) -> f64 {
        self.inner.gap
    }
    /// Riccati solves used.
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.iterations
    }
    /// Max relative Riccati residual over the grid.
    #[getter]
    fn riccati_residual(&self) -> f64 {
        self.inner.riccati_residual
    }
    /// The estimated error of the known input d between the schedule's nodes, where the design
    /// and the loop interpolate it linearly: max over steps of |d(t_k + h/2) − (d_k + d_{k+1})/2|
    /// (max norm of the stacked d; 0 for a constant d). With ``grid=None`` the grid is refined
    /// for a callable d until this is at most 1e-6·max|d| (up to 50 000 steps); a given ``grid``
    /// is kept, and this says what it leaves. See docs/schedule.md.
    #[getter]
    fn d_error(&self) -> f64 {
        self.inner.d_error
    }
    /// Nominal x(0) used for λ*.
    #[getter]
    fn x0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec_to_py(py, self.inner.x0.as_slice())
    }
    /// Horizon T.
    #[getter]
    fn T(&self) -> f64 {
        self.inner.horizon
    }
    /// The system designed for.
    #[getter]
    fn system(&self, py: Python<'_>) -> Py<PyMultiPlant> {
        self.system.clone_ref(py)
    }
    /// Every iterate: dicts with `lambda`, `costs` (arrays), `dual` = D(λ), `upper` = J(λ).
    #[getter]
    fn history<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for it in &self.inner.history {
            let d = PyDict::new(py);
            d.set_item("lambda", vec_to_py(py, &it.lambda))?;
            d.set_item("costs", vec_to_py(py, &it.costs))?;
            d.set_item("dual", it.dual)?;
            d.set_item("upper", it.upper)?;
            list.append(d)?;
        }
        Ok(list)
    }
    /// `(K(t), k(t))`, u0 = −(K x + k): K is m×n̄, k has m entries (interpolation of the
    /// stored schedule; t is clamped to [0, T]).
    ///
    /// Parameters
    /// ----------
    /// t : float
    ///     Time.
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
    /// TypeError
    ///     If t is not a real number.
    fn gain<'py>(
        &self,
        py: Python<'py>,
        #[pyo3(from_py_with = args::t)] t: f64,
    ) -> PyResult<Gain<'py>> {
        finite(t, "t").py_err()?;
        let (k, kv) = self.inner.gain(t);
        Ok(gain_to_py(py, &k, &kv))
    }
    /// The stored schedule: `(t, K, k)` with t of shape (rows,), K (rows, m, n̄), k (rows, m).
    ///
    /// Returns
    /// -------
    /// t : ndarray, shape (rows,)
    ///     Uniform nodes on [0, T].
    /// K : ndarray, shape (rows, m, n̄)
    /// k : ndarray, shape (rows, m)
    fn schedule<'py>(&self, py: Python<'py>) -> Schedule<'py> {
        let tab = &self.inner.schedule;
        let (m, n) = (self.inner.system.m(), self.inner.system.n());
        let rows = tab.rows();
        let t: Vec<f64> = (0..rows).map(|i| tab.t0 + i as f64 * tab.h).collect();
        let k_mat = Array3::from_shape_fn((rows, m, n), |(r, i, j)| tab.row(r)[i * n + j]);
        let k_vec = Array2::from_shape_fn((rows, m), |(r, i)| tab.row(r)[m * n + i]);
        (
            vec_to_py(py, &t),
            PyArray3::from_owned_array(py, k_mat),
            PyArray2::from_owned_array(py, k_vec),
        )
    }
    /// Writes a design file: the controller JSON (format `oism-controller` v1) of
    /// `oism.Controller(self, dt=dt, q=q, mu=mu)` with the default tuning — what
    /// `oism.Controller.load(path)` and the Rust example
    /// `cargo run -p oism-design --example run_saved -- path` load. (The min-max design itself —
    /// λ*, the schedule, the designed costs — is inside: the schedule drives u0 and the costs
    /// are kept for comparison.)
    ///
    /// Parameters
    /// ----------
    /// path : str or os.PathLike
    ///     The file to write.
    /// dt, q, mu : float
    ///     Sample time, A2 bound (|γ(t)| ≤ q) and A3 bound (|x_a(0)| ≤ μ) of the controller.
    ///
    /// Raises
    /// ------
    /// InvalidValueError
    ///     If dt, q or mu is out of range, or the file cannot be written (``.name == "path"``).
    /// DesignError
    ///     If the tuning fails.
    #[pyo3(signature = (path, dt = 1e-4, q = 1.0, mu = 2.0))]
    fn save(
        slf: &Bound<'_, Self>,
        #[pyo3(from_py_with = args::path)] path: std::path::PathBuf,
        #[pyo3(from_py_with = args::dt)] dt: f64,
        #[pyo3(from_py_with = args::q)] q: f64,
        #[pyo3(from_py_with = args::mu)] mu: f64,
    ) -> PyResult<()> {
        let des = &slf.get().inner;
        crate::errors::detached(slf.py(), || {
            oism_design::io::save_tuned(&path, des, dt, q, mu)
        })
    }
    fn __repr__(&self) -> String {
        let i = &self.inner;
        format!(
            "MinMaxDesign(weights={:?}, value={:.10}, gap={:.3e}, iterations={})",
            i.weights, i.value, i.gap, i.iterations
        )
    }
}

/// The min-max LQ design of the common control u0 for all the plants.
///
/// Finds λ* on the simplex that maximises the dual D(λ) of min_u max_a h_a(u), with
/// h_a = ½ x_a(T)'G_a x_a(T) + ½ ∫ (x_a'Q_a x_a + u'R u) dt (paper eq. (5)), and the schedule
/// of u0 = −(K(t) x + k(t)) from the Riccati equations of the weights λ*. The result carries a
/// certified bracket D(λ*) ≤ V* ≤ J(λ*).
///
/// Parameters
/// ----------
/// system : MultiPlant
///     The plants (A1, A4, A5 already checked).
/// x0 : array_like, shape (n̄,)
///     The nominal initial state, stacked plant by plant (an estimate in practice): λ*
///     depends on it.
/// T : float
///     Horizon of the cost, > 0.
/// tol : float, default 1e-9
///     Relative target of the certified gap (J − D) / J.
/// grid : int, optional
///     Steps of the gain schedule over [0, T] (default: chosen from the data's scale).
/// max_iterations : int, default 100
///     Most Riccati solves.
///
/// Returns
/// -------
/// MinMaxDesign
///     λ* (``.weights``), the costs h_a (``.costs``), V* (``.value``), ``.gap`` and the schedule.
///
/// Raises
/// ------
/// ShapeError
///     If x0 does not have n̄ entries.
/// InvalidValueError
///     If x0 is not finite, T ≤ 0, tol, grid or max_iterations is out of range.
/// DesignError
///     If the gap target is not reached in max_iterations solves, or a solver fails.
///
/// Examples
/// --------
/// >>> ex = oism.examples.paper()
/// >>> des = oism.minmax_lq(ex.system, ex.x0, T=5.0)
/// >>> des.weights.round(3).tolist(), des.costs.round(4).tolist()
/// ([0.0, 0.431, 0.569], [2.1087, 2.5815, 2.5815])
#[pyfunction]
#[pyo3(signature = (system, x0, T, tol = 1e-9, *, grid = None, max_iterations = 100))]
pub fn minmax_lq(
    py: Python<'_>,
    system: &Bound<'_, PyMultiPlant>,
    x0: &Bound<'_, PyAny>,
    #[pyo3(from_py_with = args::big_t)] T: f64,
    #[pyo3(from_py_with = args::tol)] tol: f64,
    #[pyo3(from_py_with = args::opt_grid)] grid: Option<i64>,
    #[pyo3(from_py_with = args::max_iterations)] max_iterations: i64,
) -> PyResult<PyMinMaxDesign> {
    let sys = &system.get().inner;
    // Conversion only: oism_design::minmax_lq checks x0, T, the grid, the iterations and the
    // scale of the data (one validator per argument).
    let (x0, opts) = guarded(|| {
        let x0 = vector(x0, "x0")?;
        let grid = opt_count(grid, "grid")?;
        let max_iterations = opt_count(Some(max_iterations), "max_iterations")?.unwrap_or(0);
        Ok((
            x0,
            MinMaxOptions {
                tol,
                max_iterations,
                grid,
                ..Default::default()
            },
        ))
    })
    .py_err()?;
    let slots = system.get().d_slots();
    let inner = detached_with(py, &slots, || oism_design::minmax_lq(sys, &x0, T, &opts))?;
    Ok(PyMinMaxDesign {
        inner,
        system: system.clone().unbind(),
    })
}

impl PyLqSchedule {
    /// An initial state for `cost` / `trajectory`: n finite entries with a finite norm.
    fn x0_arg(&self, x0: &Bound<'_, PyAny>) -> oism_core::Result<nalgebra::DVector<f64>> {
        let x0 = vector(x0, "x0")?;
        oism_design::linalg::check_vec("x0", x0.as_slice(), self.q.nrows())?;
        if !oism_core::num::norm(x0.as_slice()).is_finite() {
            return Err(oism_core::Error::value(
                "x0",
                "its norm overflows (entries too large for floating point)",
            ));
        }
        Ok(x0)
    }
}

/// A solved finite-horizon LQ problem on a uniform grid: P(t), p(t) and the gain schedule.
///
/// Made by :func:`oism.finite_horizon_lq`.
///
/// Attributes
/// ----------
/// t : ndarray, shape (K+1,)
///     Grid nodes; ``steps`` is K, ``T`` the horizon.
/// residual : float
///     Max relative residual of the Riccati and shift equations over the nodes.
///
/// Examples
/// --------
/// >>> lq = oism.finite_horizon_lq([[0.0]], [[1.0]], [[1.0]], [[1.0]], T=20.0)
/// >>> round(float(lq.P(0.0)[0, 0]), 6)   # tanh(T) → 1, the algebraic Riccati solution
/// 1.0
#[pyclass(name = "LqSchedule", module = "oism._oism", frozen)]
pub struct PyLqSchedule {
    /// The Rust schedule.
    pub inner: LqSchedule,
    q: DMatrix<f64>,
    g: DMatrix<f64>,
    r: DMatrix<f64>,
}

#[pymethods]
impl PyLqSchedule {
    /// Grid nodes (K+1).
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec_to_py(py, &self.inner.t)
    }
    /// Horizon T.
    #[getter]
    fn T(&self) -> f64 {
        self.inner.horizon
    }
    /// Grid steps K.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps()
    }
    /// Max relative residual of the Riccati and shift equations over the nodes.
    #[getter]
    fn residual(&self) -> f64 {
        self.inner.residual
    }
    /// P(t) (n×n), cubic Hermite between nodes, t clamped to [0, T].
    ///
    /// Parameters
    /// ----------
    /// t : float
    ///
    /// Returns
    /// -------
    /// ndarray, shape (n, n)
    ///
    /// Raises
    /// ------
    /// InvalidValueError
    ///     If t is not finite.
    fn P<'py>(
        &self,
        py: Python<'py>,
        #[pyo3(from_py_with = args::t)] t: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        finite(t, "t").py_err()?;
        Ok(mat_to_py(py, &self.inner.at(t).0))
    }
    /// p(t), the shift of the cost-to-go from a known input d.
    ///
    /// Parameters
    /// ----------
    /// t : float
    ///
    /// Returns
    /// -------
    /// ndarray, shape (n,)
    ///
    /// Raises
    /// ------
    /// InvalidValueError
    ///     If t is not finite.
    fn p<'py>(
        &self,
        py: Python<'py>,
        #[pyo3(from_py_with = args::t)] t: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        finite(t, "t").py_err()?;
        Ok(vec_to_py(py, self.inner.at(t).1.as_slice()))
    }
    /// `(K(t), k(t)) = (R⁻¹B'P(t), R⁻¹B'p(t))`, u = −(K x + k).
    ///
    /// Parameters
    /// ----------
    /// t : float
    ///
    /// Returns
    /// -------
    /// K : ndarray, shape (m, n)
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
    ) -> PyResult<Gain<'py>> {
        finite(t, "t").py_err()?;
        let (k, kv) = self.inner.gain(t);
        Ok(gain_to_py(py, &k, &kv))
    }
    /// The optimal cost from x0: ½ x(T)'G x(T) + ½ ∫ x'Qx + u'Ru dt.
    ///
    /// Parameters
    /// ----------
    /// x0 : array_like, shape (n,)
    ///
    /// Returns
    /// -------
    /// float
    ///
    /// Raises
    /// ------
    /// ShapeError
    ///     If x0 does not have n entries.
    /// InvalidValueError
    ///     If x0 is not finite.
    fn cost(&self, py: Python<'_>, x0: &Bound<'_, PyAny>) -> PyResult<f64> {
        let x0 = self.x0_arg(x0).py_err()?;
        detached(py, || {
            let c = self.inner.motion(&x0)?.cost(0, &self.q, &self.g, &self.r);
            if !c.is_finite() {
                return Err(oism_core::Error::design(format!(
                    "the optimal cost from x0 is {c}: the motion is too large for floating point (|x0| = {:.3e}); scale x0 and d down (the cost scales as their square)",
                    oism_design::linalg::safe_norm_vec(x0.as_slice())
                )));
            }
            Ok(c)
        })
    }
    /// The optimal motion from x0, sampled uniformly (the grid nodes and the points between
    /// them that the cost quadrature uses): `(t, X, U)` with X of shape (len, n), U (len, m).
    ///
    /// Parameters
    /// ----------
    /// x0 : array_like, shape (n,)
    ///
    /// Returns
    /// -------
    /// t : ndarray, shape (len,)
    /// X : ndarray, shape (len, n)
    /// U : ndarray, shape (len, m)
    ///
    /// Raises
    /// ------
    /// ShapeError
    ///     If x0 does not have n entries.
    /// InvalidValueError
    ///     If x0 is not finite.
    fn trajectory<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'_, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let x0 = self.x0_arg(x0).py_err()?;
        let motion = detached(py, || self.inner.motion(&x0))?;
        let len = motion.x.len();
        let (n, m) = (x0.len(), self.r.nrows());
        let t: Vec<f64> = (0..len)
            .map(|i| self.inner.horizon * i as f64 / (len.max(2) - 1) as f64)
            .collect();
        let x = Array2::from_shape_fn((len, n), |(k, i)| motion.x[k][i]);
        let u = Array2::from_shape_fn((len, m), |(k, i)| motion.u[k][i]);
        PyTuple::new(
            py,
            [
                vec_to_py(py, &t).into_any(),
                PyArray2::from_owned_array(py, x).into_any(),
                PyArray2::from_owned_array(py, u).into_any(),
            ],
        )
    }
    fn __repr__(&self) -> String {
        format!(
            "LqSchedule(n={}, T={}, steps={}, residual={:.3e})",
            self.q.nrows(),
            self.inner.horizon,
            self.inner.steps(),
            self.inner.residual
        )
    }
}

/// Finite-horizon LQ for any (A, B, Q, R, G, d).
///
/// Minimises ½ x(T)'G x(T) + ½ ∫ (x'Q x + u'R u) dt over [0, T] for x' = A x + B u + d(t):
/// the Riccati equation for P(t) and the shift equation for p(t), u = −R⁻¹B'(P x + p).
///
/// Parameters
/// ----------
/// A, B, Q, R : array_like
///     n×n, n×m, n×n (⪰ 0) and m×m (≻ 0).
/// T : float
///     Horizon, > 0.
/// G : array_like, optional
///     n×n terminal weight (default zero).
/// d : None, array_like of shape (n,) or callable
///     A known input: a constant vector or a callable t -> vector (sampled at the grid
///     nodes; its exception is chained as ``__cause__`` of the InvalidValueError named d).
/// grid : int, optional
///     Steps of the grid, 8 to 10^7 (default: chosen from the data's scale).
///
/// Returns
/// -------
/// LqSchedule
///
/// Raises
/// ------
/// ShapeError
///     If the matrices do not fit together.
/// InvalidValueError
///     If an entry is not finite, R is not positive definite, T ≤ 0 or grid is out of range.
///
/// Examples
/// --------
/// >>> lq = oism.finite_horizon_lq([[0.0]], [[1.0]], [[1.0]], [[1.0]], T=1.0)
/// >>> round(lq.cost([1.0]), 6)  # ½ P(0) x0², P(0) = tanh(1)
/// 0.380797
#[pyfunction]
#[pyo3(signature = (A, B, Q, R, T, G = None, d = None, grid = None))]
pub fn finite_horizon_lq(
    py: Python<'_>,
    A: &Bound<'_, PyAny>,
    B: &Bound<'_, PyAny>,
    Q: &Bound<'_, PyAny>,
    R: &Bound<'_, PyAny>,
    #[pyo3(from_py_with = args::big_t)] T: f64,
    G: Option<&Bound<'_, PyAny>>,
    d: Option<&Bound<'_, PyAny>>,
    #[pyo3(from_py_with = args::opt_grid)] grid: Option<i64>,
) -> PyResult<PyLqSchedule> {
    // Every argument is checked before a d callable is ever called (and a grid too fine is
    // refused before d is sampled on it).
    let (a, b, q, r, g, (d, slot), steps) = guarded(|| {
        let a = matrix(A, "A")?;
        let n = a.nrows();
        if n == 0 {
            return Err(oism_core::Error::shape("A", "n x n with n >= 1", "0x0"));
        }
        let (b, q, r) = (matrix(B, "B")?, matrix(Q, "Q")?, matrix(R, "R")?);
        let g = opt_matrix(G, "G")?.unwrap_or_else(|| DMatrix::zeros(n, n));
        oism_design::linalg::check_lq_scale(&a, &b, &r, &q, &g, T)?;
        // At least 8 steps: the residual check's sixth-order one-sided stencils read 7 nodes
        // past the first three (riccati.rs accepts 6 and then indexes past the end).
        let steps = grid_arg(grid, n, 8)?;
        Ok((a, b, q, r, g, known_input(d)?, steps))
    })
    .py_err()?;
    let inner = detached_with(py, std::slice::from_ref(&slot), || {
        riccati::finite_horizon_lq_input(&a, &b, &q, &r, T, &g, &d, steps)
    })?;
    Ok(PyLqSchedule { inner, q, g, r })
}

/// The system, nominal x(0) and horizon of docs/method.md §6 (from `oism_design::examples`).
#[pyfunction]
#[pyo3(name = "_paper_example")]
pub fn paper_example(py: Python<'_>) -> PyResult<(PyMultiPlant, Bound<'_, PyArray1<f64>>, f64)> {
    let sys = guarded(|| Ok(oism_design::examples::paper_system())).py_err()?;
    let x0 = oism_design::examples::paper_x0();
    Ok((
        PyMultiPlant::from_inner(py, sys)?,
        vec_to_py(py, x0.as_slice()),
        oism_design::examples::PAPER_T,
    ))
}
