"""The summary keys and the keyword renamed for clarity (issue 12): `settle_time` (the start of
the window of settled_error) is `error_window_start`, `settling_time` (when the estimate settles)
is `estimate_settling_time`; the old names stay for one release, deprecated."""

from __future__ import annotations

import warnings

import pytest

import oism


@pytest.fixture(scope="module")
def ctrl() -> oism.Controller:
    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    return oism.Controller(des, dt=1e-3, q=1.0, mu=2.0)


def test_new_keyword_and_keys(ctrl: oism.Controller) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new name warns about nothing
        s = oism.simulate(ctrl, None, T=1.0, error_window_start=0.4).summary()
    assert s["error_window_start"] == 0.4
    assert s["estimate_settling_time"] is not None and 0.0 <= s["estimate_settling_time"] < 0.4
    # Deprecated aliases: the same values under the old names.
    assert s["settle_time"] == s["error_window_start"]
    assert s["settling_time"] == s["estimate_settling_time"]


def test_old_keyword_warns_and_still_works(ctrl: oism.Controller) -> None:
    with pytest.warns(DeprecationWarning, match="`settle_time` is deprecated.*`error_window_start`"):
        s = oism.simulate(ctrl, None, T=1.0, settle_time=0.3).summary()
    assert s["error_window_start"] == 0.3


def test_both_names_at_once_is_refused(ctrl: oism.Controller) -> None:
    with pytest.raises(oism.InvalidValueError, match="error_window_start") as e:
        oism.simulate(ctrl, None, T=1.0, settle_time=0.3, error_window_start=0.2)
    assert e.value.name == "error_window_start"
    with pytest.raises(oism.InvalidValueError, match="error_window_start"):
        oism.simulate(ctrl, None, T=1.0, error_window_start=-1.0)


def test_studies_keyword(ctrl: oism.Controller) -> None:
    des = ctrl.design if hasattr(ctrl, "design") else None
    kw = dict(design=des) if isinstance(des, oism.MinMaxDesign) else {}
    with pytest.warns(DeprecationWarning, match="settle_time"):
        old = oism.studies.accuracy_vs_dt((1e-3,), T=1.0, settle_time=0.5, **kw)
    new = oism.studies.accuracy_vs_dt((1e-3,), T=1.0, error_window_start=0.5, **kw)
    assert old[0]["settled_error"] == pytest.approx(new[0]["settled_error"], rel=0.5, abs=1e-12)
