"""oism.studies: the estimation error vanishes as dt → 0 (the paper's claim, docs/observer.md
"The example of docs/method.md §6"). The default finite-time observer: settled error 3.2e-8, 3.1e-10,
6.8e-11 for dt = 1e-3, 1e-4, 1e-5; the paper's preset scheme (τ = √dt): 0.91, 0.30, 0.095 —
both falling ≥ 3× per decade. The bounds below (4.08e-3, 9.67e-4, 2.83e-4) are the previous
default's, which the current one stays far under."""

from __future__ import annotations

import math

import numpy as np
import pytest

import oism
from oism import studies


@pytest.fixture(scope="module")
def des() -> oism.MinMaxDesign:
    ex = oism.examples.paper()
    return oism.minmax_lq(ex.system, ex.x0, ex.T)


def test_accuracy_vs_dt(des: oism.MinMaxDesign) -> None:
    rows = studies.accuracy_vs_dt((1e-3, 1e-4), design=des)
    assert [r["dt"] for r in rows] == [1e-3, 1e-4]
    assert set(rows[0]) == {"dt", "tau", "settled_error", "ratio"}
    for r in rows:
        assert r["tau"] == pytest.approx(math.sqrt(r["dt"]))  # τ = √dt
    assert math.isnan(rows[0]["ratio"])
    assert rows[1]["ratio"] == pytest.approx(rows[0]["settled_error"] / rows[1]["settled_error"])
    # Within a factor 2 of the measured table, and falling ≥ 3× per decade.
    assert rows[0]["settled_error"] <= 2 * 4.08e-3
    assert rows[1]["settled_error"] <= 2 * 9.67e-4
    assert rows[1]["ratio"] >= 3.0
    text = studies.format_table(rows)
    assert text.count("\n") == 3 and "1e-04" in text


def test_accuracy_at_1e5(des: oism.MinMaxDesign) -> None:
    # 5·10^5 steps: well under a second in release.
    rows = studies.accuracy_vs_dt((1e-4, 1e-5), design=des)
    assert rows[1]["settled_error"] <= 2 * 2.83e-4
    assert rows[1]["ratio"] >= 3.0


def test_accuracy_vs_dt_of_the_papers_scheme(des: oism.MinMaxDesign) -> None:
    # τ = √dt: the filter ripple M·dt/τ = M·√dt predicts √10 ≈ 3.2× per decade. One decade's
    # ratio of a max over a chattering window moves by ±10 % with 1e-12 changes of the design
    # or x(0) (2.8–3.3 measured, docs/observer.md), so the claim is checked over two decades.
    rows = studies.accuracy_vs_dt((1e-3, 1e-4, 1e-5), design=des, gains="paper")
    assert rows[1]["settled_error"] <= 2 * 0.30
    assert rows[0]["settled_error"] / rows[2]["settled_error"] >= 8.0
    assert min(rows[1]["ratio"], rows[2]["ratio"]) >= 2.5


def test_accuracy_vs_dt_options(des: oism.MinMaxDesign) -> None:
    x0 = np.asarray(des.x0) + 0.1
    rows = studies.accuracy_vs_dt((1e-3,), design=des, x0=x0, gains={"observer": {"tau": 0.05}}, T=3.0,
                                  error_window_start=2.0)
    assert rows[0]["tau"] == 0.05 and np.isfinite(rows[0]["settled_error"])
