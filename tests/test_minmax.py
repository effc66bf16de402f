"""minmax_lq: the certificate lower_bound <= V* <= value, the simplex, equalised active costs,
the costs against an independent solve_ivp reference, and the example of docs/method.md §6."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import oism
from _reference import minmax_costs_reference
from _systems import random_system

TOL = 1e-9


def check_certificate(des: oism.MinMaxDesign, tol: float = TOL) -> None:
    V = des.value
    scale = max(1.0, abs(V))
    # The costs are sums over ~10^4 quadrature points, rounded to ~1e-12 relative; the bracket
    # D <= V* <= J is exact in exact arithmetic, so it is checked to that rounding.
    rnd = 1e-11 * scale
    assert des.lower_bound <= V + rnd
    # gap = max(value − lower_bound, 0): a lower bound above the value by rounding (allowed just
    # above) is reported as a zero gap.
    assert des.gap == pytest.approx(max(V - des.lower_bound, 0.0), abs=1e-12 * scale)
    assert 0.0 <= des.gap <= tol * scale
    w = des.weights
    assert w.shape == (des.system.N,) and des.costs.shape == (des.system.N,)
    assert np.all(w >= 0.0)
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    # value = max_a h_a; the plants that carry weight are the worst ones (equalised).
    assert V == pytest.approx(des.costs.max(), rel=1e-14)
    active = w >= 1e-3
    assert np.all(np.abs(des.costs[active] - V) <= 1e-6 * scale), (w, des.costs, V)
    # The history brackets V* at every iterate: D(λ_k) <= lower_bound, J(λ_k) >= value.
    assert len(des.history) == des.iterations >= 1
    for it in des.history:
        assert it["dual"] <= des.lower_bound + rnd
        assert it["upper"] >= V - rnd
        assert it["dual"] == pytest.approx(float(it["lambda"] @ it["costs"]), rel=1e-12, abs=1e-14)
        assert it["upper"] == pytest.approx(float(it["costs"].max()), rel=1e-14)


@pytest.fixture(scope="module")
def paper_design() -> tuple[oism.examples.Example, oism.MinMaxDesign]:
    ex = oism.examples.paper()
    return ex, oism.minmax_lq(ex.system, ex.x0, ex.T, tol=TOL)


def test_paper_example(paper_design) -> None:
    ex, des = paper_design
    np.testing.assert_allclose(des.weights, [0.0, 0.431, 0.569], atol=1e-3)
    assert des.value == pytest.approx(2.5815, abs=1e-4)
    assert des.costs[0] == pytest.approx(2.11, abs=5e-3)
    np.testing.assert_allclose(des.costs[1:], des.value, rtol=1e-8)
    check_certificate(des)
    assert des.riccati_residual <= 1e-8
    assert des.T == ex.T
    np.testing.assert_array_equal(des.x0, ex.x0)
    assert des.system is ex.system


def test_paper_costs_match_solve_ivp(paper_design) -> None:
    ex, des = paper_design
    ref = minmax_costs_reference(ex.system, des.weights, ex.x0, ex.T)
    np.testing.assert_allclose(des.costs, ref, rtol=1e-7)


def test_gain_schedule(paper_design) -> None:
    ex, des = paper_design
    K, k = des.gain(0.0)
    assert K.shape == (1, 9) and k.shape == (1,)
    t, Ks, ks = des.schedule()
    assert t[0] == 0.0 and t[-1] == pytest.approx(ex.T)
    assert Ks.shape == (t.size, 1, 9) and ks.shape == (t.size, 1)
    np.testing.assert_allclose(des.gain(t[3])[0], Ks[3], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(des.gain(ex.T + 1.0)[0], Ks[-1])  # clamped
    # The schedule is the LQ gain at λ*: compare with finite_horizon_lq on the stacked weights.
    s = ex.system
    Qbar = np.zeros((s.n, s.n))
    Gbar = np.zeros((s.n, s.n))
    for w, p, o in zip(des.weights, s.plants, s.x_offsets):
        Qbar[o : o + p.n, o : o + p.n] = w * p.Q
        Gbar[o : o + p.n, o : o + p.n] = w * p.G
    lq = oism.finite_horizon_lq(s.A, s.B, Qbar, s.R, ex.T, G=Gbar, d=s.d(0.0))
    # At the schedule's nodes (between them the design interpolates linearly, O(h^2)).
    for i in (0, t.size // 3, t.size - 2):
        Kl, kl = lq.gain(t[i])
        np.testing.assert_allclose(Ks[i], Kl, rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(ks[i], kl, rtol=1e-7, atol=1e-10)


def test_mixed_sizes_match_solve_ivp() -> None:
    system, x0 = random_system(11, ns=[2, 3, 4], ps=[1, 2, 3], m=2)
    assert (system.N, system.n, system.m, system.p) == (3, 9, 2, 6)
    des = oism.minmax_lq(system, x0, 2.5)
    check_certificate(des)
    assert des.riccati_residual <= 1e-8
    ref = minmax_costs_reference(system, des.weights, x0, 2.5)
    np.testing.assert_allclose(des.costs, ref, rtol=1e-7)


def test_time_varying_d_matches_solve_ivp() -> None:
    rng = np.random.default_rng(5)
    base, x0 = random_system(12, ns=[3, 2], ps=[2, 2], m=1)
    slopes = [rng.normal(size=p.n) for p in base.plants]
    # d_a(t) = d_a + s_a t is linear, which the design's node sampling represents exactly.
    plants = [
        oism.Plant(p.A, p.B, p.C, Q=p.Q, G=p.G, d=(lambda t, d0=p.d, s=s: d0 + s * t)) for p, s in zip(base.plants, slopes)
    ]
    system = oism.MultiPlant(plants, base.R)
    des = oism.minmax_lq(system, x0, 2.0)
    check_certificate(des)
    ref = minmax_costs_reference(system, des.weights, x0, 2.0)
    np.testing.assert_allclose(des.costs, ref, rtol=1e-7)


def test_design_with_a_callable_from_another_thread() -> None:
    """The GIL is released during the design and re-taken for each d call: no deadlock, and
    two threads can design at once."""
    ex = oism.examples.paper()
    d_const = ex.system.plants[0].d
    plants = [oism.Plant(p.A, p.B, p.C, d=lambda t, v=d_const: v) for p in ex.system.plants]
    system = oism.MultiPlant(plants, 1.0)
    results: dict[int, oism.MinMaxDesign] = {}
    errors: list[BaseException] = []

    def work(i: int) -> None:
        try:
            results[i] = oism.minmax_lq(system, ex.x0, ex.T)
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    assert len(results) == 2
    for des in results.values():
        assert des.value == pytest.approx(2.5815, abs=1e-4)


def test_single_plant_is_plain_lq() -> None:
    system, x0 = random_system(3, ns=[3], ps=[2], m=1)
    des = oism.minmax_lq(system, x0, 2.0)
    assert des.weights.tolist() == [1.0]
    assert des.gap == 0.0
    p = system.plants[0]
    lq = oism.finite_horizon_lq(p.A, p.B, p.Q, system.R, 2.0, G=p.G, d=p.d)
    assert des.value == pytest.approx(lq.cost(x0), rel=1e-9)


@given(
    seed=st.integers(0, 2**32 - 1),
    sizes=st.lists(st.tuples(st.integers(2, 4), st.integers(1, 3)), min_size=1, max_size=3),
    m=st.sampled_from([1, 2]),
    T=st.sampled_from([1.0, 2.5, 4.0]),
)
def test_certificate_on_random_systems(seed: int, sizes: list[tuple[int, int]], m: int, T: float) -> None:
    ns = [n for n, _ in sizes]
    ps = [p for _, p in sizes]
    assume(sum(ps) > m)  # p̄ = m always violates A5 (tested in test_assumptions.py)
    try:
        system, x0 = random_system(seed, ns, ps, m)
    except oism.AssumptionError:
        assume(False)
        raise  # unreachable
    des = oism.minmax_lq(system, x0, T, tol=TOL)
    check_certificate(des)
