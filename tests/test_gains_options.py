"""`Controller(gains=...)`: the nested options (docs/gains.md), the report in the same shape,
and the flat keys of earlier releases as a deprecated alias."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import oism


@pytest.fixture(scope="module")
def des() -> oism.MinMaxDesign:
    ex = oism.examples.paper()
    return oism.minmax_lq(ex.system, ex.x0, ex.T)


def test_nested_options_are_taken_and_reported_with_the_same_names(des: oism.MinMaxDesign) -> None:
    gains = {
        "observer": {"tau": 0.01, "estimator": {"kind": "unit_vector", "M": 5.0, "margin": 0.3}},
        "sliding": {"beta": {"c0": 2.0, "c1": 3.0, "rate": 1.0}, "switching": {"law": "unit"}},
        "bound": {"kind": "lyapunov"},
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        ctrl = oism.Controller(des, dt=1e-3, gains=gains)
    g = ctrl.gains
    assert set(g) == {"observer", "sliding", "bound", "divergence_limit", "diagnostics"}
    assert g["observer"]["tau"] == 0.01
    est = g["observer"]["estimator"]
    assert est["kind"] == "unit_vector" and est["margin"] == 0.3
    assert set(est) == {"kind", "M", "delta_term", "margin", "floor"}  # only its own parameters
    assert g["sliding"]["beta"] == {"exp": {"c0": 2.0, "c1": 3.0, "rate": 1.0}}
    assert g["sliding"]["switching"] == {"law": "unit"}
    assert g["bound"]["kind"] == "lyapunov"
    np.testing.assert_array_equal(g["observer"]["L"], ctrl.L)
    # The report's parts are valid options: they tune the same gains again.
    again = oism.Controller(des, dt=1e-3, gains={k: g[k] for k in ("observer", "sliding", "bound")})
    assert again.gains["observer"]["tau"] == 0.01
    assert again.gains["sliding"]["beta"] == g["sliding"]["beta"]
    # And the file keeps the report.
    back = oism.Controller.from_json(ctrl.to_json())
    assert back.gains["observer"]["estimator"]["kind"] == "unit_vector"
    assert back.mu == ctrl.mu


@pytest.mark.parametrize("gains, name", [
    ({"observer": {"tauu": 1.0}}, "gains.observer.tauu"),
    ({"observer": {"estimator": {"kind": "finite_time", "M": 1.0}}}, "gains.observer.estimator.M"),
    ({"observer": {"tau": "x"}}, "gains.observer.tau"),
    ({"observer": {"estimator": {"kind": "super_twisting", "alpha": [1.0, "x"]}}}, "gains.observer.estimator.alpha"),
    ({"sliding": {"switching": {"law": "bang"}}}, "gains.sliding.switching.law"),
    ({"bound": {"eta": [1.0]}}, "gains.bound.eta"),
    ({"sliding": {"switching": {"law": "boundary_layer", "width": 0.1}}}, "gains.sliding.switching.width"),
    ({"observer": {"tau": 1e-6}}, "gains.observer.tau"),
    ({"nope": 1}, "gains"),
])
def test_unknown_keys_and_bad_values_are_named_by_their_path(des: oism.MinMaxDesign, gains: dict, name: str) -> None:
    with pytest.raises(oism.InvalidValueError) as info:
        oism.Controller(des, dt=1e-3, gains=gains)
    assert info.value.name == name


def test_flat_keys_warn_and_name_the_new_path(des: oism.MinMaxDesign) -> None:
    # One warning per flat key, each naming its new path.
    with pytest.warns(DeprecationWarning, match=r'gains\["sliding"\]\["switching"\]'):
        with pytest.warns(DeprecationWarning, match=r'gains\["observer"\]\["tau"\]'):
            ctrl = oism.Controller(des, dt=1e-3, gains={"tau": 0.01, "u1": "unit"})
    g = ctrl.gains
    assert g["observer"]["tau"] == 0.01 and g["sliding"]["switching"] == {"law": "unit"}
    with pytest.warns(DeprecationWarning, match=r"ctrl.gains\['observer'\]\['tau'\]"):
        assert g["tau"] == 0.01
    with pytest.warns(DeprecationWarning, match="diagnostics"):
        assert g["warnings"] == g["diagnostics"]["warnings"]
    flat = g.flat()
    assert flat["tau"] == 0.01 and flat["u1"] == "unit" and flat["injection"] == g["observer"]["estimator"]["kind"]


@pytest.mark.parametrize("gains, cls, name", [
    ({"injection": "magic"}, oism.InvalidValueError, "gains.injection"),
    ({"coordinates": "polar"}, oism.InvalidValueError, "gains.coordinates"),
    ({"bound": "tight"}, oism.InvalidValueError, "gains.bound"),
    ({"beta": -1.0}, oism.InvalidValueError, "gains.beta"),
    ({"beta": "big"}, oism.InvalidValueError, "gains.beta"),
    ({"M": []}, oism.InvalidValueError, "gains.M"),
    ({"L": np.zeros((9, 5))}, oism.ShapeError, "gains.L"),
    ({"filter_order": -1}, oism.InvalidValueError, "gains.filter_order"),
    ({"u1": "bang"}, oism.InvalidValueError, "gains.u1"),
    ({"u1_width": 0.2}, oism.InvalidValueError, "gains.u1_width"),
    ({"u1": "unit", "u1_width": 2.0}, oism.InvalidValueError, "gains.u1_width"),
    ({"t_c": -1.0}, oism.InvalidValueError, "gains.t_c"),
    ({"noise": -1e-3}, oism.InvalidValueError, "gains.noise"),
])
def test_a_refused_flat_key_keeps_its_flat_name(des: oism.MinMaxDesign, gains: dict, cls: type, name: str) -> None:
    # Refused while the options are read, before the deprecation is issued: no warning.
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        with pytest.raises(cls) as info:
            oism.Controller(des, dt=1e-4, q=1.0, mu=1.5, gains=gains)
    assert info.value.name == name, str(info.value)


def test_a_flat_key_refused_by_the_tuning_warns_first(des: oism.MinMaxDesign) -> None:
    # L is checked (Ã − L C Hurwitz) after the options are read: the warning, then the error.
    with pytest.warns(DeprecationWarning, match=r'gains\["observer"\]\["L"\]'):
        with pytest.raises(oism.InvalidValueError) as info:
            oism.Controller(des, dt=1e-4, q=1.0, mu=1.5, gains={"L": np.zeros((9, 6))})
    assert info.value.name == "gains.L"


def test_the_extension_does_not_import_the_package_for_its_methods() -> None:
    # plot / to_dataframe are Python functions attached at import (python/oism/_methods.py).
    assert oism.Trajectory.plot.__module__ == "oism._methods"
    assert oism.MinMaxDesign.plot.__module__ == "oism._methods"
    with pytest.raises(TypeError):
        oism.Trajectory.to_dataframe(None)
