//! `oism.Plant` and `oism.MultiPlant`: thin wrappers over `oism_design::{Plant, MultiPlant}`.
#![allow(non_snake_case)] // Python argument and attribute names follow the maths (A, B, C, ...).
use crate::args;
use crate::convert::{finite, known_input, mat_to_py, matrix, opt_matrix, vec_to_py};
use crate::errors::{detached_with, guarded, new_slot, to_py, ErrorSlot, IntoPyResult};
use nalgebra::DMatrix;
use numpy::{Complex64, PyArray1, PyArray2};
use oism_core::Error;
use oism_design::{KnownInput, MultiPlant, Plant};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyList, PyType};

/// One plant x' = A x + B (u + γ) + d(t), y = C x, with LQ weights Q (running) and G (terminal).
///
/// The plant's cost is h = ½ x(T)'G x(T) + ½ ∫ (x'Q x + u'R u) dt (paper eq. (5); R is
/// common, see :class:`MultiPlant`). The assumptions are checked when plants are stacked.
///
/// Parameters
/// ----------
/// A : array_like, shape (n, n)
///     State matrix.
/// B : array_like, shape (n, m)
///     Input matrix (the control u and the matched uncertainty γ enter through it).
/// C : array_like, shape (p, n)
///     Output matrix: only y is measured.
/// Q, G : array_like, shape (n, n), optional
///     Running and terminal weights, ⪰ 0 (default: the identity).
/// d : None, array_like of shape (n,) or callable, optional
///     The known input d(t): zero, a constant or a callable t -> array of shape (n,).
///
/// Raises
/// ------
/// ShapeError
///     If the matrices do not fit together (the argument is named by ``.name``).
/// InvalidValueError
///     If an argument cannot be read as an array of floats, an entry is not finite, or Q, G
///     is not symmetric positive semidefinite.
///
/// Examples
/// --------
/// >>> pl = oism.Plant([[0, 1], [-2, -3]], [[0], [1]], [[1, 0], [0, 1]], d=[0, 0.1])
/// >>> pl.n, pl.m, pl.p
/// (2, 1, 2)
/// >>> pl.d_at(0.0)
/// array([0. , 0.1])
#[pyclass(name = "Plant", module = "oism._oism", frozen)]
pub struct PyPlant {
    /// The checked plant.
    pub inner: Plant,
    /// The `d` the user passed (None, an array or a callable), returned by the `d` attribute.
    d_obj: Option<Py<PyAny>>,
    /// Where a failing `d` callable leaves its exception (chained as `__cause__`).
    pub d_slot: ErrorSlot,
}

impl PyPlant {
    /// Wraps a Rust plant; a constant d is shown as an array, a function d as None.
    pub fn from_inner(py: Python<'_>, inner: Plant) -> Self {
        let d_obj = match &inner.d {
            KnownInput::Constant(v) => Some(vec_to_py(py, v.as_slice()).into_any().unbind()),
            _ => None,
        };
        PyPlant {
            inner,
            d_obj,
            d_slot: new_slot(),
        }
    }

    fn build(
        A: &Bound<'_, PyAny>,
        B: &Bound<'_, PyAny>,
        C: &Bound<'_, PyAny>,
        Q: Option<&Bound<'_, PyAny>>,
        G: Option<&Bound<'_, PyAny>>,
        d: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (inner, d_slot) = guarded(|| {
            let (d, slot) = known_input(d)?;
            let p = Plant::new(
                matrix(A, "A")?,
                matrix(B, "B")?,
                matrix(C, "C")?,
                opt_matrix(Q, "Q")?,
                opt_matrix(G, "G")?,
                d,
            )?;
            Ok((p, slot))
        })
        .py_err()?;
        let d_obj = d.filter(|o| !o.is_none()).map(|o| o.clone().unbind());
        Ok(PyPlant {
            inner,
            d_obj,
            d_slot,
        })
    }
}

#[pymethods]
impl PyPlant {
    #[new]
    #[pyo3(signature = (A, B, C, Q = None, G = None, d = None))]
    fn new(
        A: &Bound<'_, PyAny>,
        B: &Bound<'_, PyAny>,
        C: &Bound<'_, PyAny>,
        Q: Option<&Bound<'_, PyAny>>,
        G: Option<&Bound<'_, PyAny>>,
        d: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        Self::build(A, B, C, Q, G, d)
    }

    /// A plant from any object with `.A`, `.B`, `.C` attributes (e.g. a python-control
    /// `StateSpace`). A nonzero `.D` or a discrete-time `.dt` is refused.
    ///
    /// Parameters
    /// ----------
    /// sys : object
    ///     A continuous-time state-space system with ``.A``, ``.B``, ``.C`` (``.D`` zero).
    /// Q, G, d : optional
    ///     As for :class:`Plant`.
    ///
    /// Returns
    /// -------
    /// Plant
    ///
    /// Raises
    /// ------
    /// InvalidValueError
    ///     If ``sys.D`` is nonzero (``.name == "sys.D"``), ``sys.dt`` is not 0, or reading an
    ///     attribute raises.
    /// ShapeError
    ///     As for :class:`Plant`.
    /// TypeError
    ///     If sys has no ``.A``, ``.B`` or ``.C``.
    ///
    /// Examples
    /// --------
    /// >>> import control  # doctest: +SKIP
    /// >>> oism.Plant.from_statespace(control.ss([[0, 1], [-2, -3]], [[0], [1]], [[1, 0], [0, 1]], 0))  # doctest: +SKIP
    /// Plant(n=2, m=1, p=2, d=zero)
    #[classmethod]
    #[pyo3(signature = (sys, Q = None, G = None, d = None))]
    fn from_statespace(
        _cls: &Bound<'_, PyType>,
        sys: &Bound<'_, PyAny>,
        Q: Option<&Bound<'_, PyAny>>,
        G: Option<&Bound<'_, PyAny>>,
        d: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let py = sys.py();
        // A missing attribute is the wrong type of object (TypeError); one whose getter raises
        // is a bad value, named `sys.<attr>`, with the exception chained.
        let read = |attr: &str| -> PyResult<Option<Bound<'_, PyAny>>> {
            match sys.getattr(attr) {
                Ok(v) => Ok(Some(v)),
                Err(e) if e.is_instance_of::<pyo3::exceptions::PyAttributeError>(py) => Ok(None),
                Err(e) => {
                    let err = to_py(Error::value(
                        &format!("sys.{attr}"),
                        format!("reading it raised {}", args::exc_repr(py, &e)),
                    ));
                    err.set_cause(py, Some(e));
                    Err(err)
                }
            }
        };
        let get = |attr: &str| -> PyResult<Bound<'_, PyAny>> {
            read(attr)?.ok_or_else(|| PyTypeError::new_err(format!("from_statespace: the object has no attribute `{attr}` (expected a state-space system with .A, .B, .C)")))
        };
        let (a, b, c) = (get("A")?, get("B")?, get("C")?);
        if let Some(dm) = read("D")? {
            if !dm.is_none() {
                let dmat = matrix(&dm, "sys.D").py_err()?;
                if dmat.iter().any(|v| *v != 0.0) {
                    return Err(crate::errors::to_py(Error::value(
                        "sys.D",
                        "must be zero: the plants of oism have no direct feedthrough (y = C x)",
                    )));
                }
            }
        }
        if let Some(dt) = read("dt")? {
            if !dt.is_none() {
                let dtv: f64 = dt.extract().unwrap_or(f64::NAN);
                if dtv != 0.0 {
                    return Err(crate::errors::to_py(Error::value(
                        "sys.dt",
                        format!("must be 0 (continuous time), got {dtv}"),
                    )));
                }
            }
        }
        Self::build(&a, &b, &c, Q, G, d)
    }

    /// n×n state matrix.
    #[getter]
    fn A<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.a)
    }
    /// n×m input matrix.
    #[getter]
    fn B<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.b)
    }
    /// p×n output matrix.
    #[getter]
    fn C<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.c)
    }
    /// n×n running weight.
    #[getter]
    fn Q<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.q)
    }
    /// n×n terminal weight.
    #[getter]
    fn G<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.g)
    }
    /// The known input as given: None, an array or a callable.
    #[getter]
    fn d(&self, py: Python<'_>) -> Py<PyAny> {
        self.d_obj
            .as_ref()
            .map(|o| o.clone_ref(py))
            .unwrap_or_else(|| py.None())
    }
    /// State dimension.
    #[getter]
    fn n(&self) -> usize {
        self.inner.n()
    }
    /// Input dimension.
    #[getter]
    fn m(&self) -> usize {
        self.inner.m()
    }
    /// Output dimension.
    #[getter]
    fn p(&self) -> usize {
        self.inner.p()
    }
    /// d(t) as an array (checked: length n, finite).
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
    ///     If t is not finite, or the callable d fails or returns a non-finite value (its
    ///     exception chained as ``__cause__``).
    /// ShapeError
    ///     If the callable d returns the wrong length.
    fn d_at<'py>(
        &self,
        py: Python<'py>,
        #[pyo3(from_py_with = args::t)] t: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let t = finite(t, "t").py_err()?;
        let v = detached_with(py, std::slice::from_ref(&self.d_slot), || {
            self.inner.d.eval(t, self.inner.n(), "d")
        })?;
        Ok(vec_to_py(py, v.as_slice()))
    }
    fn __repr__(&self) -> String {
        let d = match &self.inner.d {
            KnownInput::Zero => "zero",
            KnownInput::Constant(_) => "constant",
            KnownInput::Function(_) => "callable",
        };
        format!(
            "Plant(n={}, m={}, p={}, d={d})",
            self.inner.n(),
            self.inner.m(),
            self.inner.p()
        )
    }
}

/// N plants stacked (A = blkdiag(A_a), B = [B_1; ...], C = blkdiag(C_a)) with a common m×m R,
/// checked for A1, A4 and A5 when it is made.
///
/// A1: each (A_a, B_a) controllable and (A_a, C_a) observable; A4: rank CB = m; A5: no
/// invariant zeros of (A, B, C), equivalently (Ã, C) observable with Ã = (I − B G C) A.
/// The plants may differ in n_a and p_a; m is common.
///
/// Parameters
/// ----------
/// plants : iterable of Plant
///     N ≥ 1 plants with the same m.
/// R : array_like, shape (m, m) or float, optional
///     Control weight, ≻ 0 (default: the identity).
///
/// Raises
/// ------
/// AssumptionError
///     If A1, A4 or A5 fails (``.assumption`` is ``"A1"``, ``"A4"`` or ``"A5"``).
/// ShapeError
///     If the plants' m differ or R is not m×m.
/// InvalidValueError
///     If R is not symmetric positive definite or there are no plants.
/// TypeError
///     If an item is not a Plant.
///
/// Examples
/// --------
/// >>> pl = oism.Plant([[0, 1], [-2, -3]], [[0], [1]], [[1, 0], [0, 1]])
/// >>> sys2 = oism.MultiPlant([pl, pl], R=1.0)
/// >>> sys2.N, sys2.n, sys2.m, sys2.p, sys2.x_offsets
/// (2, 4, 1, 4, [0, 2, 4])
#[pyclass(name = "MultiPlant", module = "oism._oism", frozen)]
pub struct PyMultiPlant {
    /// The checked stacked system.
    pub inner: MultiPlant,
    plants: Vec<Py<PyPlant>>,
}

impl PyMultiPlant {
    /// Wraps a Rust system (its plants are wrapped anew).
    pub fn from_inner(py: Python<'_>, inner: MultiPlant) -> PyResult<Self> {
        let plants = inner
            .plants
            .iter()
            .map(|p| Py::new(py, PyPlant::from_inner(py, p.clone())))
            .collect::<PyResult<_>>()?;
        Ok(PyMultiPlant { inner, plants })
    }

    /// The slots of the plants' `d` callables (see [`crate::errors::detached_with`]).
    pub fn d_slots(&self) -> Vec<ErrorSlot> {
        self.plants.iter().map(|p| p.get().d_slot.clone()).collect()
    }
}

#[pymethods]
impl PyMultiPlant {
    /// `R=None` means the m×m identity.
    #[new]
    #[pyo3(signature = (plants, R = None))]
    fn new(plants: &Bound<'_, PyAny>, R: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let py = plants.py();
        let mut handles: Vec<Py<PyPlant>> = Vec::new();
        let iter = plants.try_iter().map_err(|e| {
            let err = PyTypeError::new_err(format!(
                "plants must be an iterable of oism.Plant, got {}",
                plants
                    .get_type()
                    .name()
                    .map(|s| s.to_string())
                    .unwrap_or_default()
            ));
            err.set_cause(py, Some(e));
            err
        })?;
        for (i, item) in iter.enumerate() {
            let item = item.map_err(|e| iteration_error(py, e, "plants", i))?;
            let p = item.cast::<PyPlant>().map_err(|_| {
                PyTypeError::new_err(format!(
                    "plants[{i}] must be an oism.Plant, got {}",
                    item.get_type()
                        .name()
                        .map(|s| s.to_string())
                        .unwrap_or_default()
                ))
            })?;
            handles.push(p.clone().unbind());
        }
        let rust_plants: Vec<Plant> = handles.iter().map(|h| h.get().inner.clone()).collect();
        let inner = guarded(|| {
            let m = rust_plants.first().map(|p| p.m()).unwrap_or(1);
            let r = opt_matrix(R, "R")?.unwrap_or_else(|| DMatrix::identity(m, m));
            MultiPlant::new(rust_plants, r)
        })
        .py_err()?;
        Ok(PyMultiPlant {
            inner,
            plants: handles,
        })
    }

    /// Number of plants.
    #[getter]
    fn N(&self) -> usize {
        self.inner.n_plants()
    }
    /// n̄ = Σ n_a.
    #[getter]
    fn n(&self) -> usize {
        self.inner.n()
    }
    /// m (common).
    #[getter]
    fn m(&self) -> usize {
        self.inner.m()
    }
    /// p̄ = Σ p_a.
    #[getter]
    fn p(&self) -> usize {
        self.inner.p()
    }
    /// The plants.
    #[getter]
    fn plants<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        PyList::new(py, self.plants.iter().map(|p| p.clone_ref(py)))
    }
    /// m×m control weight.
    #[getter]
    fn R<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.r)
    }
    /// n̄×n̄ blkdiag(A_a).
    #[getter]
    fn A<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.a)
    }
    /// n̄×m [B_1; ...; B_N].
    #[getter]
    fn B<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.b)
    }
    /// p̄×n̄ blkdiag(C_a).
    #[getter]
    fn C<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.c)
    }
    /// G = (CB)⁺ (m×p̄), with G C B = I (not the plants' terminal weights).
    #[getter]
    fn G<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.g)
    }
    /// Ã = (I − B G C) A.
    #[getter]
    fn A_tilde<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.a_tilde)
    }
    /// H = [C; C Ã; ...; C Ã^l].
    #[getter]
    fn H<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.h)
    }
    /// H⁺.
    #[getter]
    fn H_pinv<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.h_pinv)
    }
    /// Observability index l of (Ã, C).
    #[getter]
    fn observability_index(&self) -> usize {
        self.inner.observability_index
    }
    /// State offsets of the plants in the stack (N+1 entries).
    #[getter]
    fn x_offsets(&self) -> Vec<usize> {
        self.inner.x_offsets.clone()
    }
    /// Output offsets of the plants in the stack (N+1 entries).
    #[getter]
    fn y_offsets(&self) -> Vec<usize> {
        self.inner.y_offsets.clone()
    }
    /// Invariant zeros of (A, B, C) (empty, since A5 is checked at construction).
    ///
    /// Returns
    /// -------
    /// ndarray of complex
    fn invariant_zeros<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<Complex64>> {
        let z: Vec<Complex64> = self
            .inner
            .invariant_zeros()
            .iter()
            .map(|c| Complex64::new(c.re, c.im))
            .collect();
        PyArray1::from_vec(py, z)
    }
    /// The stacked d(t) (n̄).
    ///
    /// Parameters
    /// ----------
    /// t : float
    ///
    /// Returns
    /// -------
    /// ndarray, shape (n̄,)
    ///
    /// Raises
    /// ------
    /// InvalidValueError
    ///     If t is not finite or a plant's d fails (as :meth:`Plant.d_at`).
    fn d<'py>(
        &self,
        py: Python<'py>,
        #[pyo3(from_py_with = args::t)] t: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let t = finite(t, "t").py_err()?;
        let v = detached_with(py, &self.d_slots(), || self.inner.d_at(t))?;
        Ok(vec_to_py(py, v.as_slice()))
    }
    fn __len__(&self) -> usize {
        self.inner.n_plants()
    }
    fn __repr__(&self) -> String {
        let i = &self.inner;
        format!(
            "MultiPlant(N={}, n={}, m={}, p={}, observability_index={})",
            i.n_plants(),
            i.n(),
            i.m(),
            i.p(),
            i.observability_index
        )
    }
}

/// An exception raised while iterating over a user's sequence (`plants`, `terms`): an
/// `InvalidValueError` naming the argument, with the exception chained.
pub(crate) fn iteration_error(py: Python<'_>, e: PyErr, name: &str, i: usize) -> PyErr {
    let err = to_py(Error::value(
        name,
        format!(
            "iterating over it raised {} (at item {i})",
            args::exc_repr(py, &e)
        ),
    ));
    err.set_cause(py, Some(e));
    err
}
