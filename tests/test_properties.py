"""Property tests across the API (GitHub issue 6): good and bad inputs mixed, zero crashes.

Every call goes through :func:`good` (the input is valid: the call must succeed and return
finite numbers), :func:`bad` (the input is invalid: the call must raise the named oism error, with
``.name`` the argument) or :func:`either` (random systems that may break an assumption: a result
with finite numbers, or an ``AssumptionError``/``DesignError``). Each counts its calls in ``CALLS``;
the last test asserts that a full run of this file made at least 10 000 of them.

Reproducible: every test is ``derandomize=True`` with no example database, ``deadline=None``. Cheap
systems only (n ≤ 3, short horizons, coarse grids), so the file runs in well under a minute.
"""

from __future__ import annotations

import json
import math
from typing import Any, Callable, Optional

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import oism

CALLS = {"good": 0, "bad": 0, "either": 0}
RAN: set[str] = set()
MIN_CALLS = 10_000


def fast(max_examples: int) -> Callable[[Any], Any]:
    return settings(
        max_examples=max_examples,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
    )


def _finite(value: Any, what: str) -> None:
    """Every number in value (arrays, floats, tuples, lists, dicts of them) is finite."""
    if value is None or isinstance(value, (str, bool)):
        return
    if isinstance(value, dict):
        for k, v in value.items():
            _finite(v, f"{what}[{k!r}]")
        return
    if isinstance(value, (tuple, list)):
        for i, v in enumerate(value):
            _finite(v, f"{what}[{i}]")
        return
    arr = np.asarray(value)
    if arr.dtype.kind in "fc":
        assert np.all(np.isfinite(arr)), f"{what} is not finite: {value!r}"


def good(f: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """A valid call: must return, with finite numbers."""
    CALLS["good"] += 1
    out = f(*args, **kwargs)
    _finite(out, getattr(f, "__name__", "result"))
    return out


def bad(cls: type, name: Optional[str], f: Callable[..., Any], *args: Any, **kwargs: Any) -> BaseException:
    """An invalid call: must raise cls (an oism error) naming the argument."""
    CALLS["bad"] += 1
    with pytest.raises(cls) as info:
        f(*args, **kwargs)
    e = info.value
    assert isinstance(e, oism.OismError) and str(e)
    if name is not None:
        assert getattr(e, "name", None) == name, (name, str(e))
    return e


def either(f: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """A call on random but well-formed data: a finite result, or an assumption/design error,
    or (plants so badly scaled that a derived matrix overflows, e.g. B ~ 1e-309 makes (CB)⁺
    infinite) an InvalidValueError named ``plants``."""
    CALLS["either"] += 1
    try:
        out = f(*args, **kwargs)
    except (oism.AssumptionError, oism.DesignError) as e:
        assert str(e)
        return None
    except oism.InvalidValueError as e:
        assert e.name == "plants" and "overflows" in str(e), str(e)
        return None
    _finite(out, getattr(f, "__name__", "result"))
    return out


# --- strategies -----------------------------------------------------------------------------


def _entries(lo: float, hi: float) -> st.SearchStrategy[float]:
    # Subnormal entries are valid input, but make derived matrices overflow (1/1e-309): the
    # badly scaled cases have their own tests (test_hostile.py, hostile.rs).
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def mat(rows: int, cols: int, lo: float = -2.0, hi: float = 2.0) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, (rows, cols), elements=_entries(lo, hi))


def vec(n: int, lo: float = -2.0, hi: float = 2.0) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, (n,), elements=_entries(lo, hi))


@st.composite
def psd(draw: Any, n: int, definite: bool = False) -> np.ndarray:
    L = draw(mat(n, n, -1.5, 1.5))
    return L @ L.T + (0.1 if definite else 0.0) * np.eye(n)


@st.composite
def plant_data(draw: Any, n: Optional[int] = None, m: Optional[int] = None, p: Optional[int] = None) -> dict[str, Any]:
    n = draw(st.integers(1, 3)) if n is None else n
    m = draw(st.integers(1, 2)) if m is None else m
    p = draw(st.integers(1, 3)) if p is None else p
    return dict(
        A=draw(mat(n, n)),
        B=draw(mat(n, m)),
        C=draw(mat(p, n)),
        Q=draw(psd(n)),
        G=draw(psd(n)),
        d=draw(st.one_of(st.none(), vec(n, -0.5, 0.5))),
    )


times = st.floats(-1.0, 5.0, allow_nan=False)
bad_reals = st.sampled_from([math.nan, math.inf, -math.inf])


def _with(base: dict[str, Any], /, **changes: Any) -> dict[str, Any]:
    out = dict(base)
    out.update(changes)
    return out


def _nan_at(a: np.ndarray, value: float = math.nan) -> np.ndarray:
    b = np.array(a, dtype=float, copy=True)
    if b.size:
        b.flat[b.size // 2] = value
    return b


# --- plants -----------------------------------------------------------------------------------


PLANT_MUTATIONS = [
    "A_nan", "B_inf", "C_nan", "Q_nan", "G_inf", "d_nan", "A_shape", "B_rows", "C_cols", "Q_shape",
    "G_shape", "d_len", "A_3d", "Q_nonsym", "Q_negative", "G_negative", "A_text", "C_complex", "B_empty",
]


def plant_mutation(kind: str, d: dict[str, Any]) -> tuple[dict[str, Any], type, str]:
    n, m, p = d["A"].shape[0], d["B"].shape[1], d["C"].shape[0]
    V, S = oism.InvalidValueError, oism.ShapeError
    table: dict[str, tuple[dict[str, Any], type, str]] = {
        "A_nan": (dict(A=_nan_at(d["A"])), V, "A"),
        "B_inf": (dict(B=_nan_at(d["B"], math.inf)), V, "B"),
        "C_nan": (dict(C=_nan_at(d["C"])), V, "C"),
        "Q_nan": (dict(Q=_nan_at(d["Q"])), V, "Q"),
        "G_inf": (dict(G=_nan_at(d["G"], -math.inf)), V, "G"),
        "d_nan": (dict(d=_nan_at(np.zeros(n))), V, "d"),
        "A_shape": (dict(A=np.zeros((n, n + 1))), S, "A"),
        "B_rows": (dict(B=np.zeros((n + 1, m))), S, "B"),
        "C_cols": (dict(C=np.zeros((p, n + 1))), S, "C"),
        "Q_shape": (dict(Q=np.eye(n + 1)), S, "Q"),
        "G_shape": (dict(G=np.eye(n + 1)), S, "G"),
        "d_len": (dict(d=np.zeros(n + 1)), S, "d"),
        "A_3d": (dict(A=np.zeros((n, n, 1))), S, "A"),
        "Q_nonsym": (dict(Q=d["Q"] + np.triu(np.ones((n, n)), 1) * 0.5 + 0.0), V, "Q"),
        "Q_negative": (dict(Q=-np.eye(n)), V, "Q"),
        "G_negative": (dict(G=-np.eye(n) - 0.5 * np.ones((n, n))), V, "G"),
        "A_text": (dict(A="not a matrix"), V, "A"),
        "C_complex": (dict(C=d["C"] * 1j), V, "C"),
        "B_empty": (dict(B=np.zeros((n, 0))), S, "B"),
    }
    changes, cls, name = table[kind]
    if kind == "Q_nonsym" and n == 1:  # a 1x1 matrix is symmetric: use a negative one instead
        changes = dict(Q=-np.eye(1))
    return _with(d, **changes), cls, name


@fast(500)
@given(
    data=plant_data(),
    mutations=st.lists(st.sampled_from(PLANT_MUTATIONS), min_size=3, max_size=6),
    ts=st.lists(times, min_size=1, max_size=3),
)
def test_plants(data: dict[str, Any], mutations: list[str], ts: list[float]) -> None:
    RAN.add("plants")
    plant = good(oism.Plant, **data)
    assert (plant.n, plant.m, plant.p) == (data["A"].shape[0], data["B"].shape[1], data["C"].shape[0])
    np.testing.assert_array_equal(plant.A, data["A"])
    for t in ts:
        v = good(plant.d_at, t)
        assert v.shape == (plant.n,)
    bad(oism.InvalidValueError, "t", plant.d_at, math.nan)
    for kind in mutations:
        args, cls, name = plant_mutation(kind, data)
        bad(cls, name, oism.Plant, **args)


# --- systems and min-max designs ---------------------------------------------------------------


@st.composite
def small_system(draw: Any) -> tuple[list[dict[str, Any]], np.ndarray]:
    ns = draw(st.lists(st.integers(1, 2), min_size=2, max_size=2))
    plants = [draw(plant_data(n=n, m=1, p=n + 1)) for n in ns]
    R = draw(psd(1, definite=True))
    return plants, R


@fast(200)
@given(
    sysdata=small_system(),
    T=st.floats(0.1, 1.0),
    grid=st.one_of(st.none(), st.integers(24, 60)),
    ts=st.lists(times, min_size=2, max_size=4),
    x0scale=st.floats(0.1, 2.0),
)
def test_systems_and_designs(
    sysdata: tuple[list[dict[str, Any]], np.ndarray], T: float, grid: Optional[int], ts: list[float], x0scale: float
) -> None:
    RAN.add("designs")
    plants_data, R = sysdata
    plants = [good(oism.Plant, **d) for d in plants_data]
    system = either(oism.MultiPlant, plants, R)
    bad(oism.InvalidValueError, "R", oism.MultiPlant, plants, -R)
    bad(oism.ShapeError, "R", oism.MultiPlant, plants, np.eye(2))
    bad(oism.InvalidValueError, "plants", oism.MultiPlant, [])
    if system is None:
        return
    n = system.n
    _finite((system.A_tilde, system.H, system.H_pinv, system.G), "system")
    x0 = np.linspace(-1.0, 1.0, n) * x0scale
    des = either(oism.minmax_lq, system, x0, T, grid=grid, max_iterations=60)
    for kwargs, cls, name in [
        (dict(x0=np.ones(n + 1)), oism.ShapeError, "x0"),
        (dict(x0=_nan_at(x0)), oism.InvalidValueError, "x0"),
        (dict(T=-T), oism.InvalidValueError, "T"),
        (dict(T=math.nan), oism.InvalidValueError, "T"),
        (dict(tol=0.0), oism.InvalidValueError, "tol"),
        (dict(grid=5), oism.InvalidValueError, "grid"),
        (dict(max_iterations=0), oism.InvalidValueError, "max_iterations"),
    ]:
        args: dict[str, Any] = dict(system=system, x0=x0, T=T, grid=grid)
        args.update(kwargs)
        bad(cls, name, oism.minmax_lq, **args)
    if des is None:
        return
    assert abs(des.weights.sum() - 1.0) < 1e-9 and (des.weights >= 0).all()
    assert des.gap >= 0.0 and des.value >= -1e-12
    for t in ts:
        K, k = good(des.gain, t)
        assert K.shape == (system.m, n) and k.shape == (system.m,)
    bad(oism.InvalidValueError, "t", des.gain, math.inf)
    good(des.schedule)


# --- finite-horizon LQ -------------------------------------------------------------------------


@st.composite
def lq_data(draw: Any) -> dict[str, Any]:
    n = draw(st.integers(1, 3))
    m = draw(st.integers(1, 2))
    return dict(
        A=draw(mat(n, n)),
        B=draw(mat(n, m)),
        Q=draw(psd(n)),
        R=draw(psd(m, definite=True)),
        T=draw(st.floats(0.05, 2.0)),
        G=draw(st.one_of(st.none(), psd(n))),
        d=draw(st.one_of(st.none(), vec(n, -0.5, 0.5))),
        grid=draw(st.one_of(st.none(), st.integers(8, 40))),
    )


LQ_MUTATIONS = ["R_indef", "R_shape", "Q_nonsym", "T_zero", "T_nan", "grid_coarse", "d_len", "A_nan", "d_raises", "d_junk"]


def _raises_d(t: float) -> Any:
    raise ArithmeticError("d is undefined here")


@fast(300)
@given(
    data=lq_data(),
    mutations=st.lists(st.sampled_from(LQ_MUTATIONS), min_size=2, max_size=5),
    ts=st.lists(times, min_size=2, max_size=4),
    x0=vec(3),
)
def test_finite_horizon_lq(data: dict[str, Any], mutations: list[str], ts: list[float], x0: np.ndarray) -> None:
    RAN.add("lq")
    n, m = data["B"].shape
    sched = good(oism.finite_horizon_lq, **data)
    for t in ts:
        P = good(sched.P, t)
        assert P.shape == (n, n) and np.allclose(P, P.T, atol=1e-8 * max(1.0, np.abs(P).max()))
        good(sched.p, t)
        K, k = good(sched.gain, t)
        assert K.shape == (m, n) and k.shape == (m,)
    cost = good(sched.cost, x0[:n])
    assert np.isfinite(cost)
    good(sched.trajectory, x0[:n])
    bad(oism.ShapeError, "x0", sched.cost, np.ones(n + 1))
    bad(oism.InvalidValueError, "t", sched.P, math.nan)
    V, S = oism.InvalidValueError, oism.ShapeError
    for kind in mutations:
        changes, cls, name = {
            "R_indef": (dict(R=-data["R"]), V, "R"),
            "R_shape": (dict(R=np.eye(m + 1)), S, "R"),
            "Q_nonsym": (dict(Q=data["Q"] + np.diag(np.ones(n - 1), 1)) if n > 1 else dict(Q=-np.eye(1)), V, "Q"),
            "T_zero": (dict(T=0.0), V, "T"),
            "T_nan": (dict(T=math.nan), V, "T"),
            "grid_coarse": (dict(grid=3), V, "grid"),
            "d_len": (dict(d=np.zeros(n + 2)), S, "d"),
            "A_nan": (dict(A=_nan_at(data["A"])), V, "A"),
            "d_raises": (dict(d=_raises_d), V, "d"),
            "d_junk": (dict(d=lambda t: "junk"), V, "d"),
        }[kind]
        e = bad(cls, name, oism.finite_horizon_lq, **_with(data, **changes))
        if kind == "d_raises":
            # The callable's own exception is in the message and chained as the cause.
            assert "ArithmeticError('d is undefined here')" in str(e)
            assert isinstance(e.__cause__, ArithmeticError)
    # After a failing d callable, the same call with a good d works (nothing left broken).
    again = good(oism.finite_horizon_lq, **data)
    np.testing.assert_array_equal(again.P(0.0), sched.P(0.0))


# --- γ signals ------------------------------------------------------------------------------------


amplitudes = st.one_of(
    st.floats(-3, 3, allow_nan=False),
    st.lists(st.floats(-3, 3, allow_nan=False), min_size=1, max_size=3),
)


@fast(700)
@given(
    amp=amplitudes,
    omega=st.floats(-20, 20, allow_nan=False),
    phase=st.floats(-7, 7, allow_nan=False),
    seed=st.integers(0, 2**64 - 1),
    interval=st.floats(1e-3, 5.0),
    c=st.floats(-5, 5, allow_nan=False),
    index=st.integers(0, 100),
    badval=bad_reals,
)
def test_gamma_signals(
    amp: Any, omega: float, phase: float, seed: int, interval: float, c: float, index: int, badval: float
) -> None:
    RAN.add("gamma")
    m = len(amp) if isinstance(amp, list) else 2
    signals = [
        good(oism.Constant, amp),
        good(oism.Sine, amp, omega, phase),
        good(oism.RandomBounded, amp, seed=seed, interval=interval, smooth=bool(seed % 2)),
        good(oism.TanhState, amp, c=c, index=index),
    ]
    signals.append(good(oism.Sines, [signals[1], oism.Sine(amp, 2 * omega)]))
    for s in signals:
        b = good(s.bound, m)
        assert b >= 0.0
        bad(oism.InvalidValueError, "m", s.bound, 0)
        if isinstance(amp, list):
            bad(oism.ShapeError, "m", s.bound, m + 1)
    bad_amp = [badval] if isinstance(amp, list) else badval
    bad(oism.InvalidValueError, "amplitude", oism.Constant, bad_amp)
    bad(oism.InvalidValueError, "omega", oism.Sine, amp, badval)
    bad(oism.InvalidValueError, "phase", oism.Sine, amp, omega, badval)
    bad(oism.InvalidValueError, "interval", oism.RandomBounded, amp, interval=-interval)
    bad(oism.InvalidValueError, "seed", oism.RandomBounded, amp, seed=-1 - seed)
    bad(oism.InvalidValueError, "c", oism.TanhState, amp, c=badval)
    bad(oism.InvalidValueError, "index", oism.TanhState, amp, index=-1 - index)
    bad(oism.InvalidValueError, "amplitude", oism.Sine, [])


# --- the closed loop -------------------------------------------------------------------------------


A2 = np.array([[0.0, 1.0], [-1.0, -1.0]])
B2 = np.array([[0.0], [1.0]])


@pytest.fixture(scope="module")
def loop_world() -> dict[str, Any]:
    p1 = oism.Plant(A2, B2, np.eye(2))
    p2 = oism.Plant(1.1 * A2, 1.2 * B2, np.eye(2), d=np.array([0.0, 0.1]))
    system = oism.MultiPlant([p1, p2])
    des = oism.minmax_lq(system, np.full(4, 0.5), 1.0)
    ctrls = [oism.Controller(des, dt=dt) for dt in (2e-3, 1e-2)]
    return dict(system=system, des=des, ctrls=ctrls)


class Junk(Exception):
    pass


def _gamma(kind: str, a: float, w: float) -> Any:
    return {
        "none": None,
        "constant": oism.Constant(a),
        "sine": oism.Sine(a, w),
        "random": oism.RandomBounded(a, seed=3, interval=0.05),
        "tanh": oism.TanhState(a, c=2.0, index=1),
        "sines": oism.Sines([oism.Sine(a, w), oism.Sine(a / 2, 2 * w)]),
        "callable": lambda t, x: np.array([a * math.sin(w * t) + 0.1 * math.tanh(x[0])]),
    }[kind]


@settings(
    max_examples=250, derandomize=True, database=None, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    which=st.integers(0, 1),
    x0=vec(4, -1.5, 1.5),
    gamma_kind=st.sampled_from(["none", "constant", "sine", "random", "tanh", "sines", "callable"]),
    a=st.floats(0.0, 1.0),
    w=st.floats(0.0, 5.0),
    steps=st.integers(1, 30),
    record_every=st.integers(1, 5),
    full_state=st.booleans(),
    settle=st.one_of(st.none(), st.floats(0.0, 0.3)),
    ts=st.lists(times, min_size=1, max_size=3),
)
def test_closed_loop(
    loop_world: dict[str, Any], which: int, x0: np.ndarray, gamma_kind: str, a: float, w: float, steps: int,
    record_every: int, full_state: bool, settle: Optional[float], ts: list[float],
) -> None:
    RAN.add("loop")
    ctrl = loop_world["ctrls"][which]
    T = steps * ctrl.dt
    gamma = _gamma(gamma_kind, a, w)
    tr = good(oism.simulate, ctrl, x0, gamma, T=T, full_state=full_state, record_every=record_every, error_window_start=settle)
    arrays = [tr.t, tr.x, tr.x_hat, tr.y, tr.u, tr.u0, tr.u1, tr.s, tr.u0_true, tr.gamma]
    _finite(arrays, "trajectory")
    assert all(len(x) == len(tr) for x in arrays) and not tr.diverged
    summary = tr.summary()
    _finite({k: v for k, v in summary.items() if v is not None}, "summary")
    for t in ts:
        good(ctrl.gain, t)
    bad(oism.InvalidValueError, "t", ctrl.gain, math.nan)
    bad(oism.ShapeError, "x0", oism.simulate, ctrl, np.ones(5), gamma, T=T)
    bad(oism.InvalidValueError, "x0", oism.simulate, ctrl, _nan_at(x0), gamma, T=T)
    bad(oism.InvalidValueError, "T", oism.simulate, ctrl, x0, gamma, T=-T)
    bad(oism.InvalidValueError, "record_every", oism.simulate, ctrl, x0, gamma, T=T, record_every=1 - record_every)
    bad(oism.InvalidValueError, "settle_tol", oism.simulate, ctrl, x0, gamma, T=T, settle_tol=-a)

    def raising(t: float, x: np.ndarray) -> Any:
        if t >= 0.5 * T:
            raise Junk(f"no gamma at t = {t}")
        return [a]

    e = bad(oism.InvalidValueError, "gamma", oism.simulate, ctrl, x0, raising, T=T)
    assert "Junk(" in str(e) and isinstance(e.__cause__, Junk)
    bad(oism.ShapeError, "gamma(t, x)", oism.simulate, ctrl, x0, lambda t, x: np.ones(3), T=T)
    # The controller is not left broken by the failures: the same run gives the same numbers.
    again = good(oism.simulate, ctrl, x0, gamma, T=T, full_state=full_state, record_every=record_every, error_window_start=settle)
    np.testing.assert_array_equal(again.x, tr.x)


def _gains_with(gains: dict[str, Any], part: str, **values: Any) -> dict[str, Any]:
    """``gains`` with ``values`` set in its part ``part`` (``gains`` itself unchanged)."""
    return dict(gains, **{part: dict(gains.get(part, {}), **values)})


@settings(
    max_examples=60, derandomize=True, database=None, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    dt=st.floats(1e-3, 2e-2),
    q=st.floats(0.0, 2.0),
    mu=st.floats(0.1, 3.0),
    gains=st.fixed_dictionaries(
        {},
        optional={
            "observer": st.fixed_dictionaries({}, optional={"filter_order": st.integers(1, 3)}),
            "sliding": st.fixed_dictionaries({}, optional={"beta": st.floats(0.5, 5.0), "eps_s": st.floats(0.0, 1e-3)}),
            "bound": st.fixed_dictionaries({}, optional={"kind": st.sampled_from(["envelope", "lyapunov"])}),
            "divergence_limit": st.floats(10.0, 1e6),
        },
    ),
    badval=bad_reals,
)
def test_controllers(loop_world: dict[str, Any], dt: float, q: float, mu: float, gains: dict[str, Any], badval: float) -> None:
    RAN.add("controllers")
    des = loop_world["des"]
    ctrl = good(oism.Controller, des, dt=dt, q=q, mu=mu, gains=gains)
    assert ctrl.dt == dt and ctrl.q == q and ctrl.mu == mu
    _finite(ctrl.gains, "gains")
    back = good(oism.Controller.from_json, ctrl.to_json())
    assert back.to_json() == ctrl.to_json()
    for kwargs, name in [
        (dict(dt=badval), "dt"),
        (dict(dt=2.0), "dt"),
        (dict(q=-1.0 - q), "q"),
        (dict(mu=-mu), "mu"),
        (dict(mu=0.0), "mu"),
        (dict(tau=dt / 2), "tau"),
        (dict(x_tilde0=np.full(4, badval)), "x_tilde0"),
        (dict(gains=_gains_with(gains, "sliding", beta=-1.0)), "gains.sliding.beta"),
        (dict(gains=dict(gains, divergence_limit=-1.0)), "gains.divergence_limit"),
        (dict(gains=_gains_with(gains, "observer", filter_order=-1)), "gains.observer.filter_order"),
        (dict(gains=_gains_with(gains, "observer", L=np.full((4, 4), badval))), "gains.observer.L"),
    ]:
        args: dict[str, Any] = dict(dt=dt, q=q, mu=mu, gains=gains)
        args.update(kwargs)
        bad(oism.InvalidValueError, name, oism.Controller, des, **args)
    bad(oism.ShapeError, "x_tilde0", oism.Controller, des, dt=dt, x_tilde0=np.ones(3))


# --- saved controllers ---------------------------------------------------------------------------


json_junk = st.one_of(
    st.none(), st.booleans(), st.integers(-(10**6), 10**6), st.floats(-1e6, 1e6, allow_nan=False),
    st.text(max_size=5), st.lists(st.floats(-5, 5, allow_nan=False), max_size=3), st.just({}),
)


def _leaves(doc: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out: list[tuple[Any, ...]] = [path]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _leaves(v, path + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:2]):
            out += _leaves(v, path + (i,))
    return out


@settings(
    max_examples=300, derandomize=True, database=None, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(pick=st.integers(0, 10**6), junk=json_junk, delete=st.booleans())
def test_saved_controller_documents(loop_world: dict[str, Any], pick: int, junk: Any, delete: bool) -> None:
    RAN.add("json")
    text = loop_world["ctrls"][1].to_json()
    doc = json.loads(text)
    # Unsealed (no checksum, version 1), so that the field checks are reached.
    del doc["checksum"]
    doc["version"] = 1
    leaves = _leaves(doc)[1:]
    path = leaves[pick % len(leaves)]
    cur = doc
    for k in path[:-1]:
        cur = cur[k]
    if delete and isinstance(cur, dict):
        del cur[path[-1]]
    else:
        cur[path[-1]] = junk
    CALLS["either"] += 1
    try:
        c = oism.Controller.from_json(json.dumps(doc))
    except oism.OismError as e:
        assert str(e)
        return
    # A document that loads runs, or refuses to run, with oism errors only.
    CALLS["either"] += 1
    try:
        tr = oism.simulate(c, None if c.x0 is not None else np.zeros(c.n), T=5 * c.dt)
    except oism.OismError as e:
        assert str(e)
        return
    _finite([tr.t, tr.x], "trajectory")


@settings(
    max_examples=300, derandomize=True, database=None, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(where=st.floats(0.0, 1.0, exclude_max=True), byte=st.integers(0, 255))
def test_sealed_documents_with_one_changed_byte(loop_world: dict[str, Any], where: float, byte: int) -> None:
    """Issue 13 item 8: one byte of a saved controller replaced — an oism error, or (a digit past
    a double's precision, a space) a document with the very same content."""
    RAN.add("json")
    text = loop_world["ctrls"][1].to_json()
    raw = bytearray(text.encode())
    i = int(where * len(raw))
    if raw[i] == byte:
        return
    raw[i] = byte
    CALLS["either"] += 1
    try:
        changed = raw.decode("utf-8")
    except UnicodeDecodeError:
        return
    try:
        c = oism.Controller.from_json(changed)
    except oism.OismError as e:
        assert str(e)
        return
    assert json.loads(changed) == json.loads(text), f"byte {i} changed to {byte} and the document loaded"
    assert c.to_json() == text


_BIG_INT = st.one_of(st.integers(20, 1000).map(lambda k: 10**k), st.integers(20, 1000).map(lambda k: -(10**k)))


@settings(
    max_examples=300, derandomize=True, database=None, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(pick=st.integers(0, 10**6), value=_BIG_INT)
def test_config_numbers_beyond_range(pick: int, value: int) -> None:
    """Issue 13 item 5: an integer beyond the float (or 64-bit) range in any numeric key of a
    configuration is a ConfigError naming a key (or, if the key takes it, a configuration)."""
    RAN.add("json")
    from pathlib import Path

    from oism import config

    text = (Path(__file__).parents[1] / "examples" / "paper.toml").read_text()
    data = config.tomllib.loads(text)
    leaves = [p for p in _leaves(data) if isinstance(_get(data, p), (int, float)) and not isinstance(_get(data, p), bool)]
    path = leaves[pick % len(leaves)]
    cur = data
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = value
    CALLS["either"] += 1
    try:
        config.from_dict(data)
    except oism.ConfigError as e:
        assert str(e) and e.key
    except oism.OismError as e:  # a check of the design or controller itself
        assert str(e)


def _get(doc: Any, path: tuple[Any, ...]) -> Any:
    for k in path:
        doc = doc[k]
    return doc


# --- sweeps ------------------------------------------------------------------------------------------


@settings(
    max_examples=150, derandomize=True, database=None, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    ids=st.lists(st.integers(0, 10**9), min_size=1, max_size=3),
    seed=st.integers(0, 2**64 - 1),
    mu=st.floats(0.1, 2.0),
    q=st.floats(0.0, 1.0),
    k=st.integers(1, 4),
    omega=st.tuples(st.floats(0.0, 3.0), st.floats(0.0, 3.0)),
    steps=st.integers(1, 20),
)
def test_sweeps(loop_world: dict[str, Any], ids: list[int], seed: int, mu: float, q: float, k: int,
                omega: tuple[float, float], steps: int) -> None:
    RAN.add("sweeps")
    ctrl = loop_world["ctrls"][1]
    lo, hi = sorted(omega)
    spec = dict(seed=seed, mu=mu, q=q, k=k, omega_min=lo, omega_max=hi, T=steps * ctrl.dt)
    cols = good(oism._oism.sweep_runs, ctrl, ids, **spec)
    assert cols["run_id"].tolist() == ids and not cols["diverged"].any()
    tr = good(oism._oism.replay_run, ctrl, ids[0], **spec)
    assert tr.summary()["max_abs_s"] == cols["max_abs_s"][0]
    for change, name in [
        (dict(mu=-mu), "mu"), (dict(q=-1.0 - q), "q"), (dict(k=0), "k"), (dict(omega_min=-1.0), "omega_min"),
        (dict(omega_max=lo - 1.0), "omega_max"), (dict(T=-1.0), "T"), (dict(seed=-1), "seed"),
    ]:
        bad(oism.InvalidValueError, name, oism._oism.sweep_runs, ctrl, ids, **_with(spec, **change))
    bad(oism.InvalidValueError, "run_ids[0]", oism._oism.sweep_runs, ctrl, [-1], **spec)


@settings(
    max_examples=40, derandomize=True, database=None, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    part=st.integers(0, 2), where=st.floats(0.0, 1.0, exclude_max=True), xor=st.integers(1, 255),
    cut=st.booleans(),
)
def test_checkpoint_parts_with_a_damaged_byte(
    loop_world: dict[str, Any], part: int, where: float, xor: int, cut: bool
) -> None:
    """Issue 13 item 6: any one byte of a part changed (or the part cut there) is detected, set
    aside with a CheckpointWarning and recomputed; the results equal an uninterrupted run."""
    pytest.importorskip("pyarrow")
    import tempfile
    import warnings
    from pathlib import Path

    RAN.add("sweeps")
    ctrl = loop_world["ctrls"][1]
    kw = dict(n=6, seed=3, x0=oism.Ball(0.5), gamma=oism.RandomSines(0.5), T=5 * ctrl.dt, progress=False, chunk_size=2)
    ref = oism.sweep(ctrl, **kw)
    with tempfile.TemporaryDirectory() as d:
        ck = Path(d) / "ck"
        oism.sweep(ctrl, checkpoint=ck, **kw)
        p = ck / f"part-{2 * part:010d}.parquet"
        raw = bytearray(p.read_bytes())
        i = int(where * len(raw))
        if cut:
            raw = raw[:i]
        else:
            raw[i] ^= xor
        p.write_bytes(bytes(raw))
        CALLS["either"] += 1
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = oism.sweep(ctrl, checkpoint=ck, **kw)
        said = [w for w in caught if issubclass(w.category, oism.CheckpointWarning)]
        assert len(said) == 1 and p.name in str(said[0].message)
        assert res.computed == 2
        for k in ref.columns:
            np.testing.assert_array_equal(res.columns[k], ref.columns[k], err_msg=k)


# --- extreme scales (issue 13) --------------------------------------------------------------------


def extreme(f: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """A call at an extreme scale: a finite result, or a named oism error that is not a caught
    panic ("internal error ... please report it")."""
    CALLS["either"] += 1
    try:
        out = f(*args, **kwargs)
    except oism.OismError as e:
        assert "internal error" not in str(e), str(e)
        if isinstance(e, (oism.InvalidValueError, oism.ShapeError)):
            assert e.name, str(e)
        return None
    _finite(out, getattr(f, "__name__", "result"))
    return out


@fast(40)
@given(
    sysdata=small_system(),
    x0exp=st.integers(-300, 300),
    dexp=st.one_of(st.none(), st.integers(-300, 300)),
    Texp=st.one_of(st.integers(-300, 0), st.sampled_from([1, 2, 3])),
    amp=st.integers(-300, 308),
)
def test_extreme_scales(
    sysdata: tuple[list[dict[str, Any]], np.ndarray], x0exp: int, dexp: Optional[int], Texp: int, amp: int
) -> None:
    """x0, d, T and γ amplitudes over the whole float range: designs are certified and
    finite, or a named error; bounds are finite or a named error; never a panic."""
    RAN.add("extremes")
    plants_data, R = sysdata
    if dexp is not None:
        plants_data = [_with(d, d=np.full(np.asarray(d["A"]).shape[0], 10.0**dexp)) for d in plants_data]
    plants = [good(oism.Plant, **d) for d in plants_data]
    system = either(oism.MultiPlant, plants, R)
    if system is not None:
        x0 = np.linspace(-1.0, 1.0, system.n) * 10.0**x0exp
        des = extreme(oism.minmax_lq, system, x0, 10.0**Texp, max_iterations=60)
        if des is not None:
            assert abs(des.weights.sum() - 1.0) < 1e-9 and (des.weights >= 0).all()
            assert 0.0 <= des.gap <= 1e-6 * max(1.0, des.value)
    a = 10.0**amp if amp < 308 else 1.5e308
    gammas = [(oism.Constant(a), 1), (oism.Constant(a), 2), (oism.Sine([a, -a]), 2), (oism.TanhState(a), 3),
              (oism.Sines([oism.Sine(a)] * 3), 1)]
    for g, m in gammas:
        try:
            b = g.bound(m)
        except oism.InvalidValueError as e:
            assert e.name == "amplitude"
            continue
        assert math.isfinite(b) and b >= abs(a) * 0.999


# --- the count -------------------------------------------------------------------------------------


def test_zz_at_least_ten_thousand_calls() -> None:
    """Runs last (file order): a full run of this file made >= 10 000 checked calls."""
    expected = {"plants", "designs", "lq", "gamma", "loop", "controllers", "json", "sweeps", "extremes"}
    if RAN != expected:
        pytest.skip(f"only part of the file ran ({sorted(RAN)}); the count is checked on a full run")
    total = sum(CALLS.values())
    print(f"\nproperty calls: {total} ({CALLS})")
    assert total >= MIN_CALLS, CALLS
    assert CALLS["good"] > 1000 and CALLS["bad"] > 1000
