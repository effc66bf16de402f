"""Error mapping: one Python class per oism_core::Error variant, attributes, argument names."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import oism
from oism import _oism, config

# The test hooks `_raise_error` / `_panic` exist only in a build with `--features test-hooks`
# (.ci/run builds so; the wheel does not ship them). The mapping itself is also checked by the
# oism-py unit tests (crates/oism-py/src/errors.rs) and by the API-level tests below.
hooks = pytest.mark.skipif(
    not hasattr(_oism, "_raise_error"),
    reason="built without the test-hooks feature (maturin develop --features test-hooks)",
)

KINDS = {
    "ShapeError": oism.ShapeError,
    "ValueError": oism.InvalidValueError,
    "AssumptionError": oism.AssumptionError,
    "DesignError": oism.DesignError,
    "DivergenceError": oism.DivergenceError,
}


@hooks
@pytest.mark.parametrize("kind, cls", KINDS.items())
def test_each_variant_maps_to_its_class(kind: str, cls: type) -> None:
    with pytest.raises(cls) as info:
        _oism._raise_error(kind)
    assert type(info.value) is cls
    assert isinstance(info.value, oism.OismError)
    assert str(info.value)


@hooks
def test_value_kinds_are_also_builtin_value_errors() -> None:
    for kind in ("ShapeError", "ValueError"):
        with pytest.raises(ValueError):
            _oism._raise_error(kind)
    for kind in ("AssumptionError", "DesignError", "DivergenceError"):
        with pytest.raises(oism.OismError) as info:
            _oism._raise_error(kind)
        assert not isinstance(info.value, ValueError)
    assert oism.OismValueError is oism.InvalidValueError


@hooks
def test_unknown_kind_is_an_invalid_value_error_named_kind() -> None:
    with pytest.raises(oism.InvalidValueError, match="unknown error kind") as info:
        _oism._raise_error("NoSuchError")
    assert info.value.name == "kind"


@hooks
def test_attributes() -> None:
    with pytest.raises(oism.ShapeError) as s:
        _oism._raise_error("ShapeError")
    assert (s.value.name, s.value.expected, s.value.got) == ("A", "3x3", "3x2")
    with pytest.raises(oism.InvalidValueError) as v:
        _oism._raise_error("ValueError")
    assert v.value.name == "R"
    with pytest.raises(oism.AssumptionError) as a:
        _oism._raise_error("AssumptionError")
    assert a.value.assumption == "A4"
    with pytest.raises(oism.DivergenceError) as d:
        _oism._raise_error("DivergenceError")
    e = d.value
    assert (e.t, e.step, e.plant, e.quantity) == (1.5, 15, 2, "x")
    assert e.value == np.inf and e.trajectory is None


@hooks
def test_errors_pickle_with_their_attributes() -> None:
    for kind in KINDS:
        with pytest.raises(oism.OismError) as info:
            _oism._raise_error(kind)
        back = pickle.loads(pickle.dumps(info.value))
        assert type(back) is type(info.value)
        assert str(back) == str(info.value)
        assert back.__dict__ == info.value.__dict__


@hooks
def test_a_rust_panic_becomes_a_design_error() -> None:
    with pytest.raises(oism.DesignError, match="internal error"):
        _oism._panic()


# --- argument validation: every failure names its argument -------------------------------

A3 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -3.0]])
B3 = np.array([[0.0], [0.0], [1.0]])
C3 = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.2]])


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(A=np.zeros((3, 2))), "A"),
        (dict(A=np.zeros(3)), "A"),
        (dict(B=np.zeros((2, 1))), "B"),
        (dict(C=np.zeros((2, 4))), "C"),
        (dict(Q=np.eye(2)), "Q"),
        (dict(G=np.eye(4)), "G"),
        (dict(d=np.zeros(2)), "d"),
        (dict(d=np.zeros((3, 1))), "d"),
    ],
)
def test_plant_shape_errors_name_the_argument(kwargs: dict, name: str) -> None:
    args = dict(A=A3, B=B3, C=C3)
    args.update(kwargs)
    with pytest.raises(oism.ShapeError) as info:
        oism.Plant(**args)
    assert info.value.name == name
    assert f"`{name}`" in str(info.value)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(A=np.where(np.eye(3) > 0, np.nan, A3)), "A"),
        (dict(B=[[0.0], [np.inf], [1.0]]), "B"),
        (dict(Q=-np.eye(3)), "Q"),
        (dict(G=np.array([[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])), "G"),
        (dict(A="not a matrix"), "A"),
        (dict(C=np.array([[1j, 0, 0], [0, 1, 0]])), "C"),
        (dict(d=[0.0, np.nan, 0.0]), "d"),
    ],
)
def test_plant_value_errors_name_the_argument(kwargs: dict, name: str) -> None:
    args = dict(A=A3, B=B3, C=C3)
    args.update(kwargs)
    with pytest.raises(oism.InvalidValueError) as info:
        oism.Plant(**args)
    assert info.value.name == name


def test_system_and_design_errors_name_the_argument() -> None:
    p = oism.Plant(A3, B3, C3)
    with pytest.raises(oism.ShapeError) as s:
        oism.MultiPlant([p], np.eye(2))
    assert s.value.name == "R"
    with pytest.raises(oism.InvalidValueError) as v:
        oism.MultiPlant([p], -1.0)
    assert v.value.name == "R"
    p2 = oism.Plant(A3, np.ones((3, 2)), C3)
    with pytest.raises(oism.ShapeError) as s:
        oism.MultiPlant([p, p2])
    assert s.value.name == "plants[1].B"
    with pytest.raises(TypeError, match=r"plants\[1\]"):
        oism.MultiPlant([p, "plant"])  # type: ignore[list-item]
    with pytest.raises(oism.InvalidValueError) as v:
        oism.MultiPlant([])
    assert v.value.name == "plants"

    sys_ = oism.MultiPlant([p], 1.0)
    x0 = np.ones(3)
    for kwargs, cls, name in [
        (dict(x0=np.ones(4)), oism.ShapeError, "x0"),
        (dict(x0=np.ones((3, 1))), oism.ShapeError, "x0"),
        (dict(x0=[1.0, np.nan, 0.0]), oism.InvalidValueError, "x0"),
        (dict(T=0.0), oism.InvalidValueError, "T"),
        (dict(T=np.inf), oism.InvalidValueError, "T"),
        (dict(tol=0.0), oism.InvalidValueError, "tol"),
        (dict(max_iterations=0), oism.InvalidValueError, "max_iterations"),
        (dict(max_iterations=-3), oism.InvalidValueError, "max_iterations"),
        (dict(grid=-1), oism.InvalidValueError, "grid"),
        (dict(grid=2), oism.InvalidValueError, "grid"),
    ]:
        args = dict(system=sys_, x0=x0, T=2.0)
        args.update(kwargs)
        with pytest.raises(cls) as info:
            oism.minmax_lq(**args)
        assert info.value.name == name, kwargs


def test_lq_errors_name_the_argument() -> None:
    good = dict(A=A3, B=B3, Q=np.eye(3), R=np.eye(1), T=1.0)
    for kwargs, cls, name in [
        (dict(R=np.eye(2)), oism.ShapeError, "R"),
        (dict(R=0.0), oism.InvalidValueError, "R"),
        (dict(Q=np.ones((3, 3)) - 2 * np.eye(3)), oism.InvalidValueError, "Q"),
        (dict(G=np.eye(2)), oism.ShapeError, "G"),
        (dict(d=np.ones(2)), oism.ShapeError, "d"),
        (dict(d=lambda t: np.ones(2)), oism.ShapeError, "d"),
        (dict(T=-1.0), oism.InvalidValueError, "T"),
        (dict(grid=3), oism.InvalidValueError, "grid"),
    ]:
        args = dict(good)
        args.update(kwargs)
        with pytest.raises(cls) as info:
            oism.finite_horizon_lq(**args)
        assert info.value.name == name, kwargs
    sched = oism.finite_horizon_lq(**good)
    with pytest.raises(oism.InvalidValueError) as v:
        sched.P(np.nan)
    assert v.value.name == "t"
    with pytest.raises(oism.ShapeError) as s:
        sched.cost(np.ones(2))
    assert s.value.name == "x0"


class Boom(RuntimeError):
    pass


def _raising(t: float) -> np.ndarray:
    if t > 0.5:
        raise Boom("no d after t = 0.5")
    return np.zeros(3)


def test_a_raising_d_callable_becomes_a_value_error_named_d() -> None:
    p = oism.Plant(A3, B3, C3, d=_raising)
    sys_ = oism.MultiPlant([p], 1.0)
    with pytest.raises(oism.InvalidValueError) as info:
        oism.minmax_lq(sys_, np.ones(3), 2.0)
    assert info.value.name == "d"
    assert "the d callable raised: Boom('no d after t = 0.5')" in str(info.value)
    with pytest.raises(oism.InvalidValueError, match="callable raised"):
        oism.finite_horizon_lq(A3, B3, np.eye(3), 1.0, 2.0, d=_raising)
    with pytest.raises(oism.InvalidValueError, match="callable raised"):
        p.d_at(1.0)


def test_a_d_callable_with_a_bad_value() -> None:
    p = oism.Plant(A3, B3, C3, d=lambda t: "nope")
    with pytest.raises(oism.InvalidValueError) as info:
        p.d_at(0.0)
    assert info.value.name == "d"
    p = oism.Plant(A3, B3, C3, d=lambda t: np.ones(4))
    with pytest.raises(oism.ShapeError) as s:
        oism.minmax_lq(oism.MultiPlant([p]), np.ones(3), 1.0)
    assert s.value.name == "plants[0].d"


def test_unreached_gap_is_a_design_error() -> None:
    ex = oism.examples.paper()
    with pytest.raises(oism.DesignError, match="gap"):
        oism.minmax_lq(ex.system, ex.x0, ex.T, max_iterations=1)


# --- one real error of each class, through the API: class, message, attributes ------------------
# (_raise_error above checks the Rust → Python mapping; these check that the API raises them.)

A2 = np.array([[0.0, 1.0], [-1.0, -1.0]])
B2 = np.array([[0.0], [1.0]])


@pytest.fixture(scope="module")
def small() -> dict:
    system = oism.MultiPlant([oism.Plant(A2, B2, np.eye(2)), oism.Plant(1.1 * A2, 1.2 * B2, np.eye(2))])
    des = oism.minmax_lq(system, np.full(4, 0.5), 0.5)
    return dict(system=system, des=des, ctrl=oism.Controller(des, dt=1e-3))


def test_oism_error_is_the_base_of_every_class() -> None:
    for cls in (oism.ShapeError, oism.InvalidValueError, oism.AssumptionError, oism.DesignError,
                oism.DivergenceError, oism.ConfigError):
        assert issubclass(cls, oism.OismError) and issubclass(oism.OismError, Exception)
    e = oism.OismError("plain", extra=1)
    assert e.message == "plain" and str(e) == "plain" and e.extra == 1  # type: ignore[attr-defined]
    assert oism.OismError().message == ""


def test_shape_error_from_the_api() -> None:
    with pytest.raises(oism.ShapeError) as info:
        oism.Plant(np.zeros((3, 2)), B3, C3)
    e = info.value
    assert type(e) is oism.ShapeError and isinstance(e, ValueError)
    assert (e.name, e.expected, e.got) == ("A", "3x3", "3x2")
    assert str(e) == "`A` has shape 3x2, expected 3x3" == e.message


def test_invalid_value_error_from_the_api(small: dict) -> None:
    with pytest.raises(oism.InvalidValueError) as info:
        oism.minmax_lq(small["system"], np.full(4, 0.5), np.nan)
    e = info.value
    assert type(e) is oism.InvalidValueError and isinstance(e, ValueError)
    assert e.name == "T" and str(e).startswith("`T`: ") and "NaN" in str(e)
    assert oism.OismValueError is oism.InvalidValueError


def test_assumption_error_from_the_api() -> None:
    # p̄ = m: A4 and A5 cannot both hold.
    p = oism.Plant(A2, B2, np.array([[0.0, 1.0]]))
    with pytest.raises(oism.AssumptionError) as info:
        oism.MultiPlant([p])
    e = info.value
    assert type(e) is oism.AssumptionError and not isinstance(e, ValueError)
    assert e.assumption == "A5" and str(e).startswith("assumption A5 fails: ")


def test_design_error_from_the_api() -> None:
    ex = oism.examples.paper()
    with pytest.raises(oism.DesignError) as info:
        oism.minmax_lq(ex.system, ex.x0, ex.T, max_iterations=1)
    e = info.value
    assert type(e) is oism.DesignError and not isinstance(e, ValueError)
    assert str(e).startswith("design failed: ") and "gap" in str(e)
    assert set(vars(e)) == set()  # a message only


def test_divergence_error_from_the_api(small: dict) -> None:
    with pytest.raises(oism.DivergenceError) as info:
        oism.simulate(small["ctrl"], np.full(4, 0.5), oism.Constant(1e300), T=0.05)
    e = info.value
    assert type(e) is oism.DivergenceError and not isinstance(e, ValueError)
    assert e.step >= 0 and e.t == pytest.approx(e.step * 1e-3) and e.quantity == "x"
    assert e.plant in (0, 1) and not np.isfinite(e.value) or e.value > 0
    assert str(e).startswith("the loop diverged at t = ") and f"(step {e.step})" in str(e)
    assert isinstance(e.trajectory, oism.Trajectory) and e.trajectory.diverged


def test_config_error_from_the_api(tmp_path) -> None:
    with pytest.raises(oism.ConfigError) as info:
        config.loads("[controller]\ndt = -1.0\n", path=tmp_path / "run.toml")
    e = info.value
    assert type(e) is oism.ConfigError and isinstance(e, ValueError)
    assert e.path == str(tmp_path / "run.toml") and e.key and e.problem
    assert str(e) == f"{e.path}: {e.key}: {e.problem}" and "\n" not in str(e)


# --- how arguments are read (crates/oism-py/src/args.rs) -----------------------------------------


class _Refuses:
    def __float__(self) -> float:
        raise ZeroDivisionError("no float here")

    def __index__(self) -> int:
        raise ZeroDivisionError("no int here")


def test_wrong_python_types_are_type_errors_naming_the_argument(small: dict) -> None:
    for call, name in [
        (lambda: oism.Controller(small["des"], dt="fast"), "dt"),
        (lambda: oism.minmax_lq(small["system"], np.ones(4), None), "T"),
        (lambda: oism.minmax_lq(small["system"], np.ones(4), 1.0, grid=2.5), "grid"),
        (lambda: oism.simulate(small["ctrl"], None, record_every="often"), "record_every"),
        (lambda: oism.Sine(1.0, omega=np.complex128(1 + 1j)), "omega"),
        (lambda: small["ctrl"].save(3.5), "path"),
    ]:
        with pytest.raises(TypeError) as info:
            call()
        assert not isinstance(info.value, oism.OismError)
        assert f"`{name}`" in str(info.value), str(info.value)


def test_numbers_that_do_not_fit_are_invalid_value_errors(small: dict) -> None:
    for call, name in [
        (lambda: oism.Controller(small["des"], dt=10**400), "dt"),
        (lambda: oism.minmax_lq(small["system"], np.ones(4), 1.0, grid=10**30), "grid"),
        (lambda: oism.Constant(1.0).bound(-1), "m"),
        (lambda: oism.Constant(1.0).bound(10**30), "m"),
        (lambda: oism.TanhState(1.0, index=-(10**30)), "index"),
    ]:
        with pytest.raises(oism.InvalidValueError) as info:
            call()
        assert info.value.name == name, str(info.value)


def test_a_conversion_that_raises_is_chained(small: dict) -> None:
    with pytest.raises(oism.InvalidValueError) as info:
        oism.Controller(small["des"], dt=_Refuses())
    e = info.value
    assert e.name == "dt" and "ZeroDivisionError('no float here')" in str(e)
    assert isinstance(e.__cause__, ZeroDivisionError)
    with pytest.raises(oism.InvalidValueError) as it:
        oism.simulate(small["ctrl"], None, T=0.01, record_every=_Refuses())
    assert it.value.name == "record_every" and isinstance(it.value.__cause__, ZeroDivisionError)


def test_iterables_that_raise_are_named(small: dict) -> None:
    def plants():
        yield small["system"].plants[0]
        raise KeyError("no more plants")

    with pytest.raises(oism.InvalidValueError) as info:
        oism.MultiPlant(plants())
    assert info.value.name == "plants" and "KeyError" in str(info.value)
    assert isinstance(info.value.__cause__, KeyError)
    with pytest.raises(TypeError, match="iterable"):
        oism.Sines(3)  # type: ignore[arg-type]


def test_a_raising_d_callable_is_chained_and_leaves_nothing_broken() -> None:
    calls = {"fail": True}

    def d(t: float) -> np.ndarray:
        if calls["fail"] and t > 0.25:
            raise Boom("d fails after t = 0.25")
        return np.array([0.0, 0.1])

    p = oism.Plant(A2, B2, np.eye(2), d=d)
    system = oism.MultiPlant([p, oism.Plant(1.1 * A2, 1.2 * B2, np.eye(2))])
    with pytest.raises(oism.InvalidValueError) as info:
        oism.minmax_lq(system, np.full(4, 0.5), 0.5)
    e = info.value
    assert e.name == "d" and "Boom('d fails after t = 0.25')" in str(e) and "at t = " in str(e)
    assert isinstance(e.__cause__, Boom)
    with pytest.raises(oism.InvalidValueError) as lq:
        oism.finite_horizon_lq(A2, B2, np.eye(2), 1.0, 0.5, d=d)
    assert isinstance(lq.value.__cause__, Boom)
    with pytest.raises(oism.InvalidValueError) as at:
        p.d_at(1.0)
    assert isinstance(at.value.__cause__, Boom)
    # Once the callable works, the same plant and system design (nothing cached or left broken),
    # and a later, unrelated error does not carry the old cause.
    calls["fail"] = False
    des = oism.minmax_lq(system, np.full(4, 0.5), 0.5)
    assert np.isfinite(des.value)
    with pytest.raises(oism.InvalidValueError) as later:
        oism.minmax_lq(system, np.full(4, 0.5), -1.0)
    assert later.value.__cause__ is None


def test_a_d_callable_with_the_wrong_length_is_a_shape_error() -> None:
    p = oism.Plant(A2, B2, np.eye(2), d=lambda t: np.ones(5))
    with pytest.raises(oism.ShapeError) as info:
        oism.finite_horizon_lq(A2, B2, np.eye(2), 1.0, 0.5, d=lambda t: np.ones(5))
    assert info.value.name == "d"
    with pytest.raises(oism.ShapeError) as s:
        p.d_at(0.0)
    assert s.value.name == "d" and (s.value.expected, s.value.got) == ("(2,)", "(5,)")
