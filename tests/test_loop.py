"""The closed loop from Python (GitHub issue 3): oism.Controller, oism.simulate, the γ signals,
save/load/pickling, divergence, and the sweep bindings. The example of docs/method.md §6 at dt = 1e-4; short horizons
except for one full T = 5 run. Bounds, never pointwise values (docs/method.md §5)."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import oism
from oism import _oism

SERIES = ("t", "x", "x_hat", "y", "u", "u0", "u1", "s", "u0_true", "gamma")


@pytest.fixture(scope="module")
def ex() -> oism.examples.Example:
    return oism.examples.paper()


@pytest.fixture(scope="module")
def des(ex: oism.examples.Example) -> oism.MinMaxDesign:
    return oism.minmax_lq(ex.system, ex.x0, ex.T)


@pytest.fixture(scope="module")
def ctrl(des: oism.MinMaxDesign) -> oism.Controller:
    # docs/observer.md: q = 1, μ = 1.5.
    return oism.Controller(des, dt=1e-4, q=1.0, mu=1.5)


@pytest.fixture(scope="module")
def x0_off(ex: oism.examples.Example) -> np.ndarray:
    """The plant's true x(0): the design's ± 0.3 per component (docs/observer.md)."""
    return ex.x0 + np.where(np.arange(9) % 2 == 0, 0.3, -0.3)


@pytest.fixture(scope="module")
def full_run(ctrl: oism.Controller, ex: oism.examples.Example) -> oism.Trajectory:
    """The one full-horizon run (T = 5), from the design's x(0), γ = sin t."""
    return oism.simulate(ctrl, ex.x0, oism.Sine(1.0, 1.0), error_window_start=2.5)


def _same(a: oism.Trajectory, b: oism.Trajectory) -> None:
    for name in SERIES:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# --- the controller -----------------------------------------------------------------------


def test_controller_attributes_and_gains(ctrl: oism.Controller, des: oism.MinMaxDesign) -> None:
    assert (ctrl.dt, ctrl.horizon) == (1e-4, 5.0)
    assert (ctrl.N, ctrl.n, ctrl.m, ctrl.p, ctrl.observability_index) == (3, 9, 1, 6, 1)
    assert ctrl.x_offsets == [0, 3, 6, 9] and ctrl.y_offsets == [0, 2, 4, 6]
    assert ctrl.q == 1.0 and ctrl.mu == 1.5 and ctrl.x_tilde0 is None
    np.testing.assert_array_equal(ctrl.x0, des.x0)
    np.testing.assert_array_equal(ctrl.designed_costs, des.costs)
    assert ctrl.designed_value == des.value
    assert ctrl.design is des
    g = ctrl.gains
    # Every field of tuning::Gains, in the shape of gains= (docs/gains.md) plus the diagnostics.
    assert set(g) == {"observer", "sliding", "bound", "divergence_limit", "diagnostics"}
    obs, est, diag = g["observer"], g["observer"]["estimator"], g["diagnostics"]
    for part, keys in (
        (obs, ("L", "tau", "filter_order", "coordinates", "estimator")),
        (g["sliding"], ("beta", "switching")),
        (g["bound"], ("kind", "kappa", "eta")),
        (diag, ("observer_poles_re", "r0", "m", "tau_rule", "overridden", "h_pinv_norm")),
    ):
        for key in keys:
            assert key in part, key
    assert isinstance(obs["L"], np.ndarray) and obs["L"].shape == (9, 6)
    np.testing.assert_array_equal(obs["L"], ctrl.L)
    assert isinstance(diag["observer_poles_re"], np.ndarray) and (diag["observer_poles_re"] < 0).all()
    # docs/observer.md defaults: the finite-time observer for every l, t_c ≤ 0.05 T, with the
    # a-priori bound b(t) it projects onto, and its windows (the last one ends at t_c).
    assert est["kind"] == "finite_time" and obs["filter_order"] == 2
    assert 0 < est["t_c"] <= 0.05 * 5.0 and diag["t_c_meets_target"]
    assert diag["windows"][-1]["t"] == pytest.approx(est["t_c"])
    assert set(diag["b"]) == {"table"}
    assert all(w["rank"] <= 9 for w in diag["windows"]) and diag["windows"][-1]["rank"] == 9
    assert obs["tau"] == pytest.approx(1e-2) and g["bound"]["kind"] == "envelope"
    assert obs["coordinates"] == "sliding_compensated"
    assert diag["r0"] == pytest.approx(np.sqrt(3) * 1.5)
    beta = g["sliding"]["beta"]
    assert set(beta) == {"table"} and isinstance(beta["table"]["values"], np.ndarray)
    assert diag["overridden"] == []
    K, k = ctrl.gain(1.0)
    K2, k2 = des.gain(1.0)
    np.testing.assert_array_equal(K, K2)
    np.testing.assert_array_equal(k, k2)
    assert "Controller(N=3" in repr(ctrl)


def test_paper_preset_and_overrides(des: oism.MinMaxDesign, x0_off: np.ndarray) -> None:
    p = oism.Controller(des, dt=1e-4, gains="paper").gains
    po = p["observer"]
    assert (po["estimator"]["kind"], po["filter_order"], po["coordinates"]) == ("unit_vector", 1, "paper")
    assert "constant" in p["sliding"]["beta"]  # constant gains
    c = oism.Controller(
        des,
        dt=1e-4,
        gains={
            "observer": {"tau": 0.01, "filter_order": 1, "coordinates": "paper",
                         "estimator": {"kind": "unit_vector", "M": [5.0]}},
            "sliding": {"beta": 4.0},
            "bound": {"kind": "lyapunov"},
        },
    )
    g = c.gains
    assert g["sliding"]["beta"] == {"constant": 4.0} and g["observer"]["estimator"]["M"] == [{"constant": 5.0}]
    assert g["observer"]["tau"] == 0.01 and g["observer"]["filter_order"] == 1 and g["bound"]["kind"] == "lyapunov"
    assert g["observer"]["coordinates"] == "paper"
    assert {"beta", "m_gains", "tau"} <= set(g["diagnostics"]["overridden"])
    tr = oism.simulate(c, x0_off, T=0.2)
    s = tr.summary()
    assert tr.s[0, 0] == 0.0
    assert s["max_beta_dt"] == pytest.approx(4.0 * 1e-4)
    assert s["max_abs_s"] <= 5 * s["max_beta_dt"]
    # Profile forms: exponential, table, and a profile fed back from ctrl.gains.
    e = oism.Controller(des, dt=1e-3, gains={"sliding": {"beta": dict(c0=1.5, c1=2.0, rate=0.5)}})
    assert e.gains["sliding"]["beta"] == {"exp": {"c0": 1.5, "c1": 2.0, "rate": 0.5}}
    t = oism.Controller(des, dt=1e-3, gains={"sliding": {"beta": dict(h=1.0, values=[3.0, 2.0, 1.5])}})
    assert t.gains["sliding"]["beta"]["table"]["values"].tolist() == [3.0, 2.0, 1.5]
    back = oism.Controller(des, dt=1e-3, gains={"sliding": {"beta": t.gains["sliding"]["beta"]},
                                                "observer": {"L": t.gains["observer"]["L"]}})
    assert back.gains["sliding"]["beta"]["table"]["values"].tolist() == [3.0, 2.0, 1.5]
    np.testing.assert_array_equal(back.L, t.L)
    # Other injections.
    st = oism.Controller(des, dt=1e-3, gains={"observer": {"estimator": {"kind": "super_twisting"}, "filter_order": 0}})
    assert st.gains["observer"]["estimator"]["kind"] == "super_twisting"
    df = oism.Controller(des, dt=1e-3, gains={"observer": {"estimator": {"kind": "differentiator"}}})
    assert df.gains["observer"]["estimator"]["kind"] == "differentiator"
    # x_tilde0 enters r0 = √N μ + |x̃(0)|.
    xt = oism.Controller(des, dt=1e-3, mu=1.0, x_tilde0=np.ones(9))
    assert xt.gains["diagnostics"]["r0"] == pytest.approx(np.sqrt(3) + 3.0)
    np.testing.assert_array_equal(xt.x_tilde0, np.ones(9))


def test_q_as_a_table_and_gains_none(des: oism.MinMaxDesign) -> None:
    c = oism.Controller(des, dt=1e-3, q=dict(h=1.0, values=[1.0, 0.5, 0.5, 0.5, 0.5, 0.5]), gains=None)
    assert c.q == 1.0 and c.gains["diagnostics"]["q0"] == 1.0 and c.gains["diagnostics"]["q_max"] == 1.0
    auto = oism.Controller(des, dt=1e-3, q=1.0)
    beta_t, beta_c = c.gains["sliding"]["beta"]["table"]["values"], auto.gains["sliding"]["beta"]["table"]["values"]
    assert beta_t[0] == pytest.approx(beta_c[0]) and beta_t[-1] < beta_c[-1]  # β follows q(t)
    with pytest.raises(oism.InvalidValueError) as info:
        oism.Controller(des, q=dict(c1=1.0, rate=1.0))
    assert info.value.name == "q"


@pytest.mark.parametrize(
    "kwargs, cls, name, says",
    [
        (dict(dt=0.0), oism.InvalidValueError, "dt", "dt"),
        (dict(dt=np.nan), oism.InvalidValueError, "dt", "dt"),
        (dict(q=-1.0), oism.InvalidValueError, "q", "q"),
        (dict(mu=-1.0), oism.InvalidValueError, "mu", "mu"),
        (dict(tau=0.0), oism.InvalidValueError, "tau", "tau"),
        (dict(x_tilde0=np.zeros(4)), oism.ShapeError, "x_tilde0", "x_tilde0"),
        (dict(gains="nope"), oism.InvalidValueError, "gains", "nope"),
        (dict(gains=dict(betta=1.0)), oism.InvalidValueError, "gains", "betta"),
        # A value the options' types refuse is named by its field's path and says what it got.
        (dict(gains={"observer": {"estimator": {"kind": "magic"}}}), oism.InvalidValueError, "gains.observer.estimator.kind", "magic"),
        (dict(gains={"observer": {"coordinates": "polar"}}), oism.InvalidValueError, "gains.observer.coordinates", "polar"),
        (dict(gains={"bound": {"kind": "tight"}}), oism.InvalidValueError, "gains.bound.kind", "tight"),
        (dict(gains={"sliding": {"beta": -1.0}}), oism.InvalidValueError, "gains.sliding.beta", "-1"),
        (dict(gains={"sliding": {"beta": "big"}}), oism.InvalidValueError, "gains.sliding.beta", "must be a number"),
        (dict(gains={"observer": {"tau": "x"}}), oism.InvalidValueError, "gains.observer.tau", "invalid type: string"),
        (dict(gains={"observer": {"estimator": {"kind": "unit_vector", "M": []}}}), oism.InvalidValueError,
         "gains.observer.estimator.M", "empty"),
        (dict(gains={"observer": {"L": np.zeros((9, 5))}}), oism.ShapeError, "gains.observer.L", "(9, 6)"),
        (dict(gains={"observer": {"L": np.zeros((9, 6))}}), oism.InvalidValueError, "gains.observer.L", "Hurwitz"),
        (dict(gains={"observer": {"filter_order": -1}}), oism.InvalidValueError, "gains.observer.filter_order", "-1"),
        (dict(tau=0.01, gains={"observer": {"tau": 0.02}}), oism.InvalidValueError, "tau", "given twice"),
    ],
)
def test_controller_refuses_bad_input(des: oism.MinMaxDesign, kwargs: dict, cls: type, name: str, says: str) -> None:
    with pytest.raises(cls) as info:
        oism.Controller(des, **kwargs)
    assert info.value.name == name and says in str(info.value), (kwargs, str(info.value))


def test_controller_needs_a_design() -> None:
    with pytest.raises(TypeError, match="MinMaxDesign"):
        oism.Controller("not a design")  # type: ignore[arg-type]


# --- the loop on docs/method.md §6 --------------------------------------------------------------------


def test_starts_on_the_surface_and_slides(ctrl: oism.Controller, x0_off: np.ndarray) -> None:
    tr = oism.simulate(ctrl, x0_off, gamma=oism.Sine(1.0, 1.0), T=0.5)
    s = tr.summary()
    assert tr.s[0, 0] == 0.0  # s(0) = 0 exactly: no reaching phase
    assert np.abs(tr.s).max() == s["max_abs_s"]
    # max |s| = O(β dt) (measured 1.46 max β dt, docs/observer.md)
    assert s["max_abs_s"] <= 5 * s["max_beta_dt"]
    assert s["max_beta_dt"] == pytest.approx(np.max(ctrl.gains["sliding"]["beta"]["table"]["values"]) * 1e-4, rel=0.05)
    assert tr.t.shape == (5001,) and tr.x.shape == (5001, 9) and tr.y.shape == (5001, 6)
    for name in ("u", "u0", "u1", "s", "u0_true", "gamma"):
        assert getattr(tr, name).shape == (5001, 1), name
    np.testing.assert_allclose(tr.t, np.arange(5001) * 1e-4, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(tr.u, tr.u0 + tr.u1)
    np.testing.assert_allclose(tr.gamma[:, 0], np.sin(tr.t), atol=1e-15)
    C = np.asarray(ctrl.design.system.C)  # type: ignore[union-attr]
    np.testing.assert_allclose(tr.y, tr.x @ C.T, atol=1e-12)
    assert not tr.diverged and tr.divergence is None and len(tr) == 5001 and tr.dt == 1e-4
    assert repr(tr) == "Trajectory(samples=5001, t_end=0.5, dt=0.0001, diverged=False)"
    # summary() is a new dict each call; the arrays are the trajectory's own.
    s["max_abs_s"] = -1.0
    assert tr.summary()["max_abs_s"] > 0
    assert tr.x is tr.x


def test_estimate_settles_under_the_documented_bound(ctrl: oism.Controller, x0_off: np.ndarray) -> None:
    # docs/observer.md: settled error ≤ 0.01 for t ≥ 2.5 at dt = 1e-4 (measured ≈ 1e-3).
    tr = oism.simulate(ctrl, x0_off, T=3.0, error_window_start=2.5, record_every=10)
    s = tr.summary()
    assert s["error_window_start"] == 2.5
    assert s["settled_error"] <= 0.01, s["settled_error"]
    late = tr.t >= 2.5
    err = np.linalg.norm(tr.x - tr.x_hat, axis=1)
    assert err[late].max() <= s["settled_error"]
    assert s["settled_error_per_plant"].shape == (3,)
    assert s["estimate_settling_time"] is not None and s["estimate_settling_time"] < 1.0
    assert s["settled_u0_gap"] <= 0.01
    # x̂ started at x̃(0) = 0, far from the true state.
    assert err[0] > 0.5


def test_full_horizon_costs_match_the_design(full_run: oism.Trajectory, des: oism.MinMaxDesign) -> None:
    tr = full_run
    s = tr.summary()
    assert s["steps"] == 50000 and tr.t[-1] == pytest.approx(5.0)
    assert tr.costs is not None and tr.costs.shape == (3,)
    np.testing.assert_array_equal(tr.costs, s["costs"])
    # Worst achieved cost within 2 % of the min-max value, each within 5 % of h_a(λ*)
    # (docs/observer.md table 2: +0.40 %; +0.35 %, +0.40 %, −0.70 %).
    assert abs(tr.costs.max() / des.value - 1) <= 0.02
    np.testing.assert_allclose(tr.costs, des.costs, rtol=0.05)
    assert s["worst_cost"] == tr.costs.max()
    assert s["worst_cost_rel_error"] == pytest.approx(tr.costs.max() / des.value - 1)
    np.testing.assert_allclose(s["cost_rel_error"], tr.costs / des.costs - 1)
    np.testing.assert_array_equal(s["designed_costs"], des.costs)
    assert s["designed_value"] == des.value
    # u0(x̂) tracks u0(x) once the estimate has settled (Fig. 5).
    late = tr.t >= 2.5
    assert np.abs(tr.u0[late] - tr.u0_true[late]).max() <= 0.01
    assert s["settled_error"] <= 0.01
    assert s["max_abs_s"] <= 5 * s["max_beta_dt"]


def test_full_state_baseline(ctrl: oism.Controller, ex: oism.examples.Example, full_run: oism.Trajectory,
                             des: oism.MinMaxDesign) -> None:
    tr = oism.simulate(ctrl, ex.x0, T=None, full_state=True, record_every=100)
    np.testing.assert_array_equal(tr.x, tr.x_hat)
    np.testing.assert_array_equal(tr.u0, tr.u0_true)
    assert tr.costs is not None
    assert abs(tr.costs.max() / des.value - 1) <= 0.005  # measured +0.014 %
    # Output feedback is close to the full-state baseline.
    assert full_run.costs is not None
    np.testing.assert_allclose(full_run.costs, tr.costs, rtol=0.02)


def test_record_every_decimates_only_the_record(ctrl: oism.Controller, x0_off: np.ndarray) -> None:
    a = oism.simulate(ctrl, x0_off, T=0.1)
    b = oism.simulate(ctrl, x0_off, T=0.1, record_every=7)
    idx = np.r_[np.arange(0, 1001, 7), 1000]
    assert len(b) == len(idx)
    for name in SERIES:
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name)[idx], err_msg=name)
    sa, sb = a.summary(), b.summary()
    for key in ("steps", "max_abs_s", "max_state", "settled_error", "settled_u0_gap", "worst_cost"):
        assert sa[key] == sb[key], key
    np.testing.assert_array_equal(a.costs, b.costs)  # type: ignore[arg-type]


def test_x0_none_is_the_nominal_state(ctrl: oism.Controller, ex: oism.examples.Example) -> None:
    _same(oism.simulate(ctrl, None, T=0.05), oism.simulate(ctrl, ex.x0, T=0.05))


@pytest.mark.parametrize(
    "kwargs, cls, name",
    [
        (dict(x0=np.zeros(8)), oism.ShapeError, "x0"),
        (dict(x0=np.full(9, np.nan)), oism.InvalidValueError, "x0"),
        (dict(T=-1.0), oism.InvalidValueError, "T"),
        (dict(record_every=0), oism.InvalidValueError, "record_every"),
        (dict(error_window_start=np.inf), oism.InvalidValueError, "error_window_start"),
        (dict(settle_tol=0.0), oism.InvalidValueError, "settle_tol"),
        (dict(gamma=oism.Sine([1.0, 2.0])), oism.ShapeError, "gamma.amplitude"),
        (dict(gamma=oism.TanhState(1.0, index=9)), oism.InvalidValueError, "gamma.index"),
    ],
)
def test_simulate_refuses_bad_input(ctrl: oism.Controller, ex: oism.examples.Example, kwargs: dict,
                                    cls: type, name: str) -> None:
    args = dict(x0=ex.x0, T=0.01)
    args.update(kwargs)
    with pytest.raises(cls) as info:
        oism.simulate(ctrl, **args)
    assert info.value.name == name


def test_gamma_must_be_a_signal_callable_number_or_none(ctrl: oism.Controller, ex: oism.examples.Example) -> None:
    for bad in ("sin", True, {"a": 1}):
        with pytest.raises(TypeError, match="gamma must be"):
            oism.simulate(ctrl, ex.x0, bad, T=0.01)  # type: ignore[arg-type]
    with pytest.raises(oism.ShapeError):
        oism.simulate(ctrl, ex.x0, [1.0, 2.0], T=0.01)  # m = 1
    with pytest.raises(oism.InvalidValueError):
        oism.simulate(ctrl, ex.x0, float("nan"), T=0.01)


def test_gamma_none_is_no_uncertainty_and_numbers_are_constants(
    ctrl: oism.Controller, ex: oism.examples.Example
) -> None:
    # γ = None means no uncertainty, as a config without [gamma]; numbers and arrays are constants.
    assert np.all(oism.simulate(ctrl, ex.x0, T=0.05).gamma == 0.0)
    assert np.all(oism.simulate(ctrl, ex.x0, None, T=0.05).gamma == 0.0)
    for g in (0.3, [0.3], np.array([0.3]), np.float64(0.3), 3 * 0.1):
        tr = oism.simulate(ctrl, ex.x0, g, T=0.05)
        np.testing.assert_array_equal(tr.gamma, np.full_like(tr.gamma, float(np.asarray(g).item())))
        ref = oism.simulate(ctrl, ex.x0, oism.Constant(float(np.asarray(g).item())), T=0.05)
        np.testing.assert_array_equal(tr.x, ref.x)


# --- γ ----------------------------------------------------------------------------------------


def test_gamma_signals(ctrl: oism.Controller, ex: oism.examples.Example) -> None:
    T = 0.3
    tr = oism.simulate(ctrl, ex.x0, oism.Constant(0.5), T=T)
    np.testing.assert_array_equal(tr.gamma, 0.5)
    tr = oism.simulate(ctrl, ex.x0, oism.Sine(0.7, omega=3.0, phase=0.2), T=T)
    np.testing.assert_allclose(tr.gamma[:, 0], 0.7 * np.sin(3.0 * tr.t + 0.2), atol=1e-15)
    sines = oism.Sines([oism.Sine(0.5, 2.0), oism.Sine([0.25], 5.0, 1.0)])
    assert oism.SumOfSines is oism.Sines and len(sines) == 2 and sines.bound() == 0.75
    tr = oism.simulate(ctrl, ex.x0, sines, T=T)
    np.testing.assert_allclose(tr.gamma[:, 0], 0.5 * np.sin(2 * tr.t) + 0.25 * np.sin(5 * tr.t + 1), atol=1e-14)
    rb = oism.RandomBounded(0.8, seed=5, interval=0.05)
    a = oism.simulate(ctrl, ex.x0, rb, T=T)
    b = oism.simulate(ctrl, ex.x0, oism.RandomBounded(0.8, seed=5, interval=0.05), T=T)
    np.testing.assert_array_equal(a.gamma, b.gamma)  # reproducible from the seed
    assert np.abs(a.gamma).max() <= 0.8 and np.abs(a.gamma).max() > 0.3
    c = oism.simulate(ctrl, ex.x0, oism.RandomBounded(0.8, seed=6, interval=0.05), T=T)
    assert not np.array_equal(a.gamma, c.gamma)
    step = oism.simulate(ctrl, ex.x0, oism.RandomBounded(0.8, seed=5, interval=0.05, smooth=False), T=T)
    assert len(np.unique(step.gamma)) <= int(T / 0.05) + 2  # piecewise constant
    th = oism.simulate(ctrl, ex.x0, oism.TanhState(0.9, c=2.0, index=3), T=T)
    np.testing.assert_allclose(th.gamma[:, 0], 0.9 * np.tanh(2.0 * th.x[:, 3]), atol=1e-15)


def test_gamma_classes_are_values() -> None:
    for g in (oism.Constant(1.5), oism.Constant([1.0, 2.0]), oism.Sine(1.0, 2.0, 0.5),
              oism.Sines([oism.Sine(1.0), oism.Sine([0.5, 0.5], 3.0)]),
              oism.RandomBounded([0.1, 0.2], seed=2**63 + 5, interval=0.2, smooth=False),
              oism.TanhState(2.0, c=0.5, index=4)):
        back = pickle.loads(pickle.dumps(g))
        assert back == g and repr(back) == repr(g) and type(back) is type(g)
    assert oism.Sine(1.0) != oism.Sine(1.0, 2.0)
    s = oism.Sine([3.0, 4.0], omega=2.0)
    assert isinstance(s.amplitude, np.ndarray) and s.bound(2) == 5.0 and s.omega == 2.0
    assert oism.Constant(2.0).amplitude == 2.0 and oism.Constant(2.0).bound(4) == 4.0
    r = oism.RandomBounded(1.0)
    assert (r.seed, r.interval, r.smooth) == (0, 0.1, True)
    t = oism.TanhState(1.0)
    assert (t.c, t.index) == (1.0, 0)
    for bad, name in [(lambda: oism.Sine(np.nan), "amplitude"), (lambda: oism.Sine(1.0, np.inf), "omega"),
                      (lambda: oism.Constant([]), "amplitude"), (lambda: oism.Constant(1j), "amplitude"),
                      (lambda: oism.RandomBounded(1.0, interval=0.0), "interval"),
                      (lambda: oism.RandomBounded(1.0, seed=-1), "seed"),
                      (lambda: oism.TanhState(1.0, index=-1), "index")]:
        with pytest.raises(oism.InvalidValueError) as info:
            bad()
        assert info.value.name == name
    with pytest.raises(TypeError, match=r"terms\[1\] must be an oism.Sine"):
        oism.Sines([oism.Sine(1.0), 2.0])  # type: ignore[list-item]


def test_callable_gamma(ctrl: oism.Controller, ex: oism.examples.Example) -> None:
    seen: list[tuple[float, np.ndarray]] = []

    def gamma(t: float, x: np.ndarray) -> np.ndarray:
        seen.append((t, x.copy()))
        return np.array([np.sin(t)])

    tr = oism.simulate(ctrl, ex.x0, gamma, T=0.1)
    assert len(seen) == 1001
    assert all(isinstance(x, np.ndarray) and x.dtype == np.float64 and x.shape == (9,) for _, x in seen)
    np.testing.assert_array_equal([t for t, _ in seen], tr.t)
    np.testing.assert_array_equal(np.array([x for _, x in seen]), tr.x)  # γ sees the true state
    ref = oism.simulate(ctrl, ex.x0, oism.Sine(1.0), T=0.1)
    np.testing.assert_allclose(tr.gamma, ref.gamma, atol=1e-15)
    np.testing.assert_allclose(tr.x, ref.x, atol=1e-9)
    # Lists and scalars are fine for m = 1.
    oism.simulate(ctrl, ex.x0, lambda t, x: [0.1], T=0.01)
    oism.simulate(ctrl, ex.x0, lambda t, x: 0.1, T=0.01)


class Boom(RuntimeError):
    pass


def test_a_failing_gamma_callable_is_a_clear_error(ctrl: oism.Controller, ex: oism.examples.Example) -> None:
    def raising(t: float, x: np.ndarray) -> list[float]:
        if t > 0.05:
            raise Boom("no gamma after t = 0.05")
        return [0.0]

    with pytest.raises(oism.InvalidValueError) as info:
        oism.simulate(ctrl, ex.x0, raising, T=0.1)
    assert info.value.name == "gamma"
    assert "the gamma callable raised: Boom('no gamma after t = 0.05')" in str(info.value)
    assert isinstance(info.value.__cause__, Boom)
    with pytest.raises(oism.ShapeError) as shape:
        oism.simulate(ctrl, ex.x0, lambda t, x: np.ones(2), T=0.1)
    assert shape.value.name == "gamma(t, x)" and "(2,)" in str(shape.value)
    with pytest.raises(oism.ShapeError):
        oism.simulate(ctrl, ex.x0, lambda t, x: np.ones((1, 1)), T=0.1)
    with pytest.raises(oism.InvalidValueError, match="gamma callable returned"):
        oism.simulate(ctrl, ex.x0, lambda t, x: "nope", T=0.1)
    with pytest.raises(oism.InvalidValueError) as nan:
        oism.simulate(ctrl, ex.x0, lambda t, x: [np.nan], T=0.1)
    assert nan.value.name == "gamma(t, x)"
    # The loop runs again afterwards.
    tr = oism.simulate(ctrl, ex.x0, T=0.1)
    assert not tr.diverged and tr.s[0, 0] == 0.0


def test_the_gil_is_released(ctrl: oism.Controller, ex: oism.examples.Example, des: oism.MinMaxDesign) -> None:
    fine = oism.Controller(des, dt=1e-5, q=1.0, mu=1.5)
    out: list[oism.Trajectory] = []
    th = threading.Thread(target=lambda: out.append(oism.simulate(fine, ex.x0, T=2.0, record_every=1000)))
    ticks = 0
    th.start()
    while th.is_alive():
        ticks += 1
    th.join()
    assert out and len(out[0]) == 201
    assert ticks > 1000, ticks  # Python kept running while the loop ran


# --- divergence -------------------------------------------------------------------------------


def test_divergence_raises_with_the_partial_trajectory(des: oism.MinMaxDesign, ex: oism.examples.Example) -> None:
    c = oism.Controller(des, dt=1e-3, gains=dict(divergence_limit=50.0))
    with pytest.raises(oism.DivergenceError) as info:
        oism.simulate(c, ex.x0, oism.Constant(1000.0))
    e = info.value
    assert 0.01 < e.t < 5.0 and e.step == round(e.t / 1e-3) and e.value > 50.0 / np.sqrt(3)
    assert e.quantity in ("x", "x_hat", "u", "sigma")
    tr = e.trajectory
    assert isinstance(tr, oism.Trajectory) and tr.diverged and "diverged" in (tr.divergence or "")
    assert 0 < len(tr) <= e.step + 1 and tr.t[-1] <= e.t
    assert tr.summary()["diverged"] is True and tr.costs is None
    assert np.isfinite(tr.x).all()
    # The error pickles with its trajectory (e.g. from a Dask worker).
    back = pickle.loads(pickle.dumps(e))
    assert isinstance(back, oism.DivergenceError) and back.step == e.step
    np.testing.assert_array_equal(back.trajectory.x, tr.x)
    # A huge γ with the default limit (1e12) diverges too.
    with pytest.raises(oism.DivergenceError) as huge:
        oism.simulate(c, ex.x0, oism.Constant(1e15), T=1.0)
    assert huge.value.trajectory is not None


# --- save / load / pickle -------------------------------------------------------------------


def test_save_load_round_trip(ctrl: oism.Controller, x0_off: np.ndarray, tmp_path: Path) -> None:
    path = tmp_path / "ctrl.json"
    ctrl.save(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == "oism-controller" and doc["version"] == 2 and doc["checksum"].startswith("fnv1a64:")
    assert doc["q_bound"] == 1.0 and doc["mu"] == 1.5 and doc["x_tilde0"] is None
    assert doc["costs"]["designed_value"] == ctrl.designed_value
    back = oism.Controller.load(str(path))
    assert back.design is None and back.dt == ctrl.dt and back.mu == 1.5
    assert back.to_json() == ctrl.to_json()
    assert json.dumps(_plain(back.gains)) == json.dumps(_plain(ctrl.gains))
    a = oism.simulate(ctrl, x0_off, T=0.3)
    b = oism.simulate(back, x0_off, T=0.3)
    _same(a, b)
    assert a.summary()["costs"].tolist() == b.summary()["costs"].tolist()
    # from_json / to_json, and x_tilde0 survives.
    xt = oism.Controller(ctrl.design, dt=1e-4, x_tilde0=np.full(9, 0.1))  # type: ignore[arg-type]
    xt2 = oism.Controller.from_json(xt.to_json())
    np.testing.assert_array_equal(xt2.x_tilde0, np.full(9, 0.1))
    _same(oism.simulate(xt, x0_off, T=0.05), oism.simulate(xt2, x0_off, T=0.05))
    # Bad documents.
    with pytest.raises(oism.InvalidValueError) as fmt:
        oism.Controller.from_json(ctrl.to_json().replace("oism-controller", "other"))
    assert fmt.value.name == "format"
    with pytest.raises(oism.InvalidValueError):
        oism.Controller.from_json("{not json")
    with pytest.raises(oism.InvalidValueError) as missing:
        oism.Controller.load(tmp_path / "missing.json")
    assert missing.value.name == "path"


def _plain(v: object) -> object:
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def test_pickling_round_trip(ctrl: oism.Controller, x0_off: np.ndarray) -> None:
    back = pickle.loads(pickle.dumps(ctrl))
    assert isinstance(back, oism.Controller)
    _same(oism.simulate(ctrl, x0_off, T=0.2), oism.simulate(back, x0_off, T=0.2))
    tr = oism.simulate(ctrl, x0_off, T=0.05, record_every=3)
    tb = pickle.loads(pickle.dumps(tr))
    _same(tr, tb)
    assert len(tb) == len(tr) and tb.dt == tr.dt
    assert tb.summary()["max_abs_s"] == tr.summary()["max_abs_s"]
    np.testing.assert_array_equal(tb.costs, tr.costs)  # type: ignore[arg-type]


def test_design_save_is_a_default_controller_file(des: oism.MinMaxDesign, tmp_path: Path) -> None:
    path = tmp_path / "design.json"
    des.save(path, dt=1e-3, q=0.5, mu=1.0)
    loaded = oism.Controller.load(path)
    ref = oism.Controller(des, dt=1e-3, q=0.5, mu=1.0)
    assert loaded.to_json() == ref.to_json()
    assert loaded.q == 0.5 and loaded.dt == 1e-3


# --- sweeps ----------------------------------------------------------------------------------

SWEEP = dict(seed=11, mu=1.5, q=1.0, k=3, T=1.0)


@pytest.fixture(scope="module")
def coarse(des: oism.MinMaxDesign) -> oism.Controller:
    return oism.Controller(des, dt=1e-3, q=1.0, mu=1.5)


def test_sweep_runs_columns(coarse: oism.Controller) -> None:
    r = _oism.sweep_runs(coarse, range(6), **SWEEP)
    assert list(r) == ["run_id", "seed", "max_abs_s", "settled_error", "worst_cost", "diverged",
                       "cost_0", "cost_1", "cost_2"]
    assert r["run_id"].dtype == np.int64 and r["seed"].dtype == np.uint64 and r["diverged"].dtype == bool
    np.testing.assert_array_equal(r["run_id"], np.arange(6))
    assert all(v.shape == (6,) for v in r.values())
    assert not r["diverged"].any() and len(set(r["seed"].tolist())) == 6
    costs = np.column_stack([r[f"cost_{a}"] for a in range(3)])
    np.testing.assert_array_equal(r["worst_cost"], costs.max(axis=1))
    # Batching does not matter: a subset gives the same rows; numpy ids are fine.
    tail = _oism.sweep_runs(coarse, np.array([4, 2], dtype=np.int64), **SWEEP)
    for key in r:
        np.testing.assert_array_equal(tail[key], r[key][[4, 2]], err_msg=key)
    empty = _oism.sweep_runs(coarse, [], **SWEEP)
    assert empty["cost_2"].shape == (0,)


def test_replay_run_is_the_sweep_row(coarse: oism.Controller) -> None:
    r = _oism.sweep_runs(coarse, [0, 5, 9], **SWEEP)
    for i, rid in enumerate([0, 5, 9]):
        tr = _oism.replay_run(coarse, rid, **SWEEP, record_every=5)
        s = tr.summary()
        assert s["max_abs_s"] == r["max_abs_s"][i]
        assert s["settled_error"] == r["settled_error"][i]
        assert s["worst_cost"] == r["worst_cost"][i]
        assert tr.costs is not None
        assert tr.costs.tolist() == [r[f"cost_{a}"][i] for a in range(3)]
        assert tr.t[-1] == pytest.approx(1.0)
        # x(0) inside the A3 ball, γ inside the A2 bound.
        for a in range(3):
            assert np.linalg.norm(tr.x[0, 3 * a:3 * a + 3]) <= 1.5 + 1e-12
        assert np.abs(tr.gamma).max() <= 1.0 + 1e-12
    full = _oism.replay_run(coarse, 5, **SWEEP)
    five = _oism.replay_run(coarse, 5, **SWEEP, record_every=5)
    np.testing.assert_array_equal(full.x[::5], five.x[: len(full.x[::5])])


_SUBPROCESS = """
import json, sys, numpy as np, oism
from oism import _oism
ctrl = oism.Controller.from_json(open(sys.argv[1]).read())
r = _oism.sweep_runs(ctrl, list(range(8)), seed=11, mu=1.5, q=1.0, k=3, T=1.0)
print(json.dumps({k: v.tolist() for k, v in r.items()}))
"""


def test_sweep_is_deterministic_across_thread_counts(coarse: oism.Controller, tmp_path: Path) -> None:
    path = tmp_path / "coarse.json"
    coarse.save(path)
    here = _oism.sweep_runs(coarse, list(range(8)), **SWEEP)
    for threads in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        out = subprocess.run([sys.executable, "-c", _SUBPROCESS, str(path)], capture_output=True,
                             text=True, env=env, timeout=300)
        assert out.returncode == 0, out.stderr
        there = json.loads(out.stdout)
        for key, v in here.items():
            assert there[key] == v.tolist(), (threads, key)


def test_sweep_diverged_rows_are_nan(des: oism.MinMaxDesign) -> None:
    c = oism.Controller(des, dt=1e-3, gains=dict(divergence_limit=50.0))
    r = _oism.sweep_runs(c, range(4), seed=1, mu=2.0, q=1000.0, k=1, omega_max=0.5, T=1.0)
    assert r["diverged"].all()
    assert np.isnan(r["worst_cost"]).all() and np.isnan(r["cost_0"]).all()
    assert (r["max_abs_s"] > 0).all()
    tr = _oism.replay_run(c, 2, seed=1, mu=2.0, q=1000.0, k=1, omega_max=0.5, T=1.0)
    assert tr.diverged and tr.costs is None  # returned, not raised
    assert tr.summary()["max_abs_s"] == r["max_abs_s"][2] and len(tr) > 1


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(seed=-1), "seed"),
        (dict(seed=1.5), "seed"),
        (dict(mu=0.0), "mu"),
        (dict(q=-1.0), "q"),
        (dict(k=0), "k"),
        (dict(omega_min=-1.0), "omega_min"),
        (dict(omega_max=0.1), "omega_max"),
        (dict(T=0.0), "T"),
        (dict(settle_time=-1.0), "settle_time"),
    ],
)
def test_sweep_refuses_bad_input(coarse: oism.Controller, kwargs: dict, name: str) -> None:
    args: dict = dict(SWEEP)
    args.update(kwargs)
    with pytest.raises(oism.InvalidValueError) as info:
        _oism.sweep_runs(coarse, [0], **args)
    assert info.value.name == name
    with pytest.raises(oism.InvalidValueError) as info:
        _oism.replay_run(coarse, 0, **args)
    assert info.value.name == name


def test_sweep_refuses_bad_ids_and_controllers(coarse: oism.Controller, des: oism.MinMaxDesign) -> None:
    with pytest.raises(oism.InvalidValueError) as info:
        _oism.sweep_runs(coarse, [0, -3], **SWEEP)
    assert info.value.name == "run_ids[1]"
    with pytest.raises(oism.InvalidValueError):
        _oism.sweep_runs(coarse, [0.5], **SWEEP)
    with pytest.raises(oism.InvalidValueError) as rid:
        _oism.replay_run(coarse, -1, **SWEEP)
    assert rid.value.name == "run_id"
    with pytest.raises(oism.InvalidValueError) as rec:
        _oism.replay_run(coarse, 0, **SWEEP, record_every=0)
    assert rec.value.name == "record_every"
    xt = oism.Controller(des, dt=1e-3, x_tilde0=np.ones(9))
    with pytest.raises(oism.InvalidValueError, match="x_tilde0") as e:
        _oism.sweep_runs(xt, [0], **SWEEP)
    assert e.value.name == "ctrl"
