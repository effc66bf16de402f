"""u1 and its effort, the schedule's interpolation, a callable d (docs/sliding.md,
docs/schedule.md)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import oism


@pytest.fixture(scope="module")
def paper():
    ex = oism.examples.paper()
    return ex, oism.minmax_lq(ex.system, ex.x0, ex.T)


def _run(des, ex, gains="auto", dt=1e-4):
    ctrl = oism.Controller(des, dt=dt, q=1.0, mu=1.5, gains=gains)
    return ctrl, oism.simulate(ctrl, ex.x0, gamma=ex.gamma).summary()


def test_summary_reports_both_costs_and_the_chattering(paper) -> None:
    ex, des = paper
    _, s = _run(des, ex, gains={"sliding": {"switching": {"law": "unit"}}})
    e0, e = s["effort_u0"], s["effort_u"]
    # P1, γ = sin t, the paper's u1: the switching term costs ≈ 10× the design's energy.
    assert 0.1 < e0 < e / 5
    np.testing.assert_allclose(s["applied_costs"], s["costs"] - e0 + e, rtol=1e-12)
    assert s["worst_applied_cost"] == pytest.approx(max(s["applied_costs"]))
    assert s["worst_applied_cost"] > s["worst_cost"]
    assert s["u1_variation_rate"] > 1e3


def test_boundary_layer_is_the_default_and_keeps_sliding(paper) -> None:
    ex, des = paper
    ctrl, layer = _run(des, ex)
    assert ctrl.gains["sliding"]["switching"] == {"law": "boundary_layer", "width": 1.0}
    _, unit = _run(des, ex, gains={"sliding": {"switching": {"law": "unit"}}})
    assert layer["max_abs_s"] <= layer["max_beta_dt"]
    assert layer["u1_variation_rate"] * 100 <= unit["u1_variation_rate"]
    assert layer["effort_u"] < 0.75 * unit["effort_u"]
    assert abs(layer["worst_cost_rel_error"]) <= 0.02
    assert all(c["passed"] is not False for c in layer["checks"])
    assert oism.Controller(des, dt=1e-4, gains="paper").gains["sliding"]["switching"] == {"law": "unit"}
    wide = oism.Controller(des, dt=1e-4, q=1.0, mu=1.5,
                           gains={"sliding": {"switching": {"law": "boundary_layer", "width": 2.0}}}).gains
    assert wide["sliding"]["switching"] == {"law": "boundary_layer", "width": 2.0}


@pytest.mark.parametrize(
    "switching, name, says",
    [
        ({"law": "bang"}, "gains.sliding.switching.law", "bang"),
        ({"law": "boundary_layer", "width": 0.2}, "gains.sliding.switching.width", "0.5"),
        ({"law": "unit", "width": 2.0}, "gains.sliding.switching.width", "width"),
    ],
)
def test_bad_u1_options_are_named(paper, switching, name, says) -> None:
    _, des = paper
    with pytest.raises(oism.InvalidValueError) as info:
        oism.Controller(des, dt=1e-4, q=1.0, mu=1.5, gains={"sliding": {"switching": switching}})
    assert info.value.name == name and says in str(info.value), str(info.value)


def test_schedule_is_cubic_between_nodes(paper) -> None:
    """des.gain(t) between nodes against a design on twice the grid (nodes exact): ≤ 1e-8
    relative (linear interpolation: 1.3e-5, docs/schedule.md)."""
    ex, des = paper
    t, K, k = des.schedule()
    n = len(t) - 1
    ref = oism.minmax_lq(ex.system, ex.x0, ex.T, grid=2 * n)
    tr, Kr, kr = ref.schedule()
    scale = np.abs(K).max()
    err = 0.0
    for i in range(0, n, max(1, n // 50)):
        Km, _ = des.gain(0.5 * (t[i] + t[i + 1]))
        err = max(err, float(np.abs(Km - Kr[2 * i + 1]).max()))
    assert err / scale <= 1e-8


def test_a_callable_d_is_sampled_for_its_time_scale(paper) -> None:
    ex, des = paper
    assert des.d_error == 0.0  # constant d
    plants = [
        oism.Plant(p.A, p.B, p.C, d=lambda t: [0.0, 0.0, 0.2 * math.sin(3 * t)])
        for p in ex.system.plants
    ]
    sys = oism.MultiPlant(plants)
    fine = oism.minmax_lq(sys, ex.x0, ex.T)
    n = len(des.schedule()[0]) - 1
    given = oism.minmax_lq(sys, ex.x0, ex.T, grid=n)
    assert len(given.schedule()[0]) - 1 == n
    assert len(fine.schedule()[0]) - 1 > n
    assert fine.d_error <= 1e-6 * 0.2
    assert given.d_error >= 10 * fine.d_error
