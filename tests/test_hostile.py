"""Hostile arguments to every binding of ``oism._oism`` and to the Python entry points
(GitHub issue 6): nothing may come out but an oism exception or a ``TypeError``.

The policy (docs/errors.md): a value of the wrong *Python type* (a string where a number is
wanted, an object that is not an ``oism.MinMaxDesign``, too many arguments) is a ``TypeError``;
every other bad input — wrong shape, NaN/Inf, out-of-range numbers, ints too large for a float,
objects whose ``__array__``/``__float__``/``__index__``/``__fspath__`` raise, callables that raise
or return junk, unreadable or corrupt files — is an ``oism.OismError`` naming the argument. Never
``pyo3_runtime.PanicException`` (a ``BaseException``), ``SystemError``, ``OverflowError``, a
``KeyError``, the object's own exception, a hang or a crash.

The bindings are enumerated with ``dir(oism._oism)`` (classes, their methods, the functions):
a binding added later without a baseline call in ``BASELINES`` fails
``test_every_binding_has_a_baseline``, and is fuzzed from its signature meanwhile.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import re
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import pytest

import oism
from oism import _oism, config, studies

# The deprecated keyword `settle_time` is fuzzed on purpose (it must fail as well as its new name).
pytestmark = pytest.mark.filterwarnings("ignore:`settle_time` is deprecated:DeprecationWarning")

ALLOWED = (oism.OismError, TypeError)

A = np.array([[0.0, 1.0], [-1.0, -1.0]])
B = np.array([[0.0], [1.0]])
C = np.eye(2)


# --- hostile values -------------------------------------------------------------------------


class RaisingArray:
    def __array__(self, *args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("__array__ refuses")


class RaisingIter:
    def __iter__(self) -> Iterator[Any]:
        raise RuntimeError("__iter__ refuses")

    def __len__(self) -> int:
        raise RuntimeError("__len__ refuses")


class FailsHalfway:
    def __iter__(self) -> Iterator[Any]:
        yield 1.0
        raise RuntimeError("stops half way")


class RaisingNumber:
    def __float__(self) -> float:
        raise RuntimeError("__float__ refuses")

    def __index__(self) -> int:
        raise RuntimeError("__index__ refuses")


class RaisingPath(os.PathLike):  # type: ignore[type-arg]
    def __fspath__(self) -> str:
        raise RuntimeError("__fspath__ refuses")


def raises(*args: Any) -> Any:
    raise RuntimeError("the callable refuses")


def returns_str(*args: Any) -> Any:
    return "junk"


def returns_3d(*args: Any) -> Any:
    return np.ones((2, 2, 2))


def returns_none(*args: Any) -> Any:
    return None


def returns_nan(*args: Any) -> Any:
    return np.full(4, np.nan)


def returns_huge(*args: Any) -> Any:
    return np.full(4, 1e308)


def returns_wrong_length(*args: Any) -> Any:
    return np.ones(7)


HOSTILE: list[Any] = [
    None,
    "str",
    b"bytes",
    np.full((2, 2), np.nan),
    np.full(2, np.inf),
    np.zeros((2, 2, 2)),
    np.zeros(0),
    np.zeros((0, 0)),
    np.array(["a", "b"]),
    np.array([1 + 2j, 3j]),
    np.array([10**30, 1], dtype=object),
    10**30,
    -(10**30),
    10**400,
    -1,
    -1.0,
    0,
    0.0,
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    5e-324,
    True,
    1j,
    np.int64(-5),
    np.float64(np.nan),
    np.complex128(1e-3 + 1j),
    [1, "a"],
    [[1.0, 2.0], [3.0]],
    [],
    (),
    {},
    {"a": 1},
    object(),
    RaisingArray(),
    RaisingIter(),
    FailsHalfway(),
    RaisingNumber(),
    RaisingPath(),
    raises,
    returns_str,
    returns_3d,
    returns_none,
    returns_nan,
    returns_huge,
    returns_wrong_length,
]


def _label(v: Any) -> str:
    r = repr(v)
    return r if len(r) <= 40 else r[:37] + "..."


class Outcome:
    """Counts the calls and collects the ones that raised something not allowed."""

    def __init__(self) -> None:
        self.calls = 0
        self.bad: list[str] = []

    def call(self, label: str, f: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        self.calls += 1
        try:
            f(*args, **kwargs)
        except ALLOWED as e:
            # Every oism error says what is wrong, and names the argument where it has a name.
            if isinstance(e, oism.OismError):
                assert str(e), label
        except BaseException as e:  # PanicException is a BaseException
            self.bad.append(f"{label}: {type(e).__module__}.{type(e).__name__}: {str(e)[:160]}")
        finally:
            _close_figures()

    def check(self) -> None:
        assert not self.bad, f"{len(self.bad)} calls raised a non-oism error:\n" + "\n".join(self.bad[:60])


def _close_figures() -> None:
    plt = sys_modules_pyplot()
    if plt is not None:
        plt.close("all")


def sys_modules_pyplot() -> Any:
    import sys

    return sys.modules.get("matplotlib.pyplot")


# --- a tiny world: 2 plants of order 2, a 0.5 s design, a 1 ms controller ---------------------


@pytest.fixture(scope="module")
def world() -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    p1 = oism.Plant(A, B, C)
    p2 = oism.Plant(1.1 * A, 1.2 * B, C, d=np.array([0.0, 0.1]))
    system = oism.MultiPlant([p1, p2])
    x0 = np.full(4, 0.5)
    des = oism.minmax_lq(system, x0, 0.5)
    ctrl = oism.Controller(des, dt=1e-3)
    traj = oism.simulate(ctrl, x0, T=0.01)
    lq = oism.finite_horizon_lq(A, B, np.eye(2), np.eye(1), 0.5)
    sine = oism.Sine(1.0)
    res = oism.sweep(ctrl, 2, 1, x0=oism.Ball(1.0), gamma=oism.RandomSines(1.0), T=0.01, progress=False)
    return dict(
        p1=p1, system=system, x0=x0, des=des, ctrl=ctrl, traj=traj, lq=lq, sine=sine, res=res,
        state=traj.__reduce__()[1][0], json=ctrl.to_json(),
    )


class StateSpace:
    """A python-control-like system."""

    A = A
    B = B
    C = C
    D = np.zeros((2, 1))
    dt = 0


# name -> world -> (callable, args, kwargs): a call that succeeds, whose arguments are then
# replaced one at a time by each hostile value.
Baseline = Callable[[dict[str, Any]], tuple[Callable[..., Any], list[Any], dict[str, Any]]]
BASELINES: dict[str, Baseline] = {
    # functions
    "minmax_lq": lambda w: (_oism.minmax_lq, [w["system"], w["x0"], 0.3], dict(tol=1e-9, grid=None, max_iterations=100)),
    "finite_horizon_lq": lambda w: (
        _oism.finite_horizon_lq, [A, B, np.eye(2), np.eye(1), 0.3], dict(G=None, d=None, grid=None)
    ),
    "simulate": lambda w: (
        _oism.simulate, [w["ctrl"], w["x0"]],
        dict(gamma=None, T=0.005, full_state=False, record_every=1, error_window_start=None, settle_tol=None,
             settle_time=None),
    ),
    "sweep_runs": lambda w: (
        _oism.sweep_runs, [w["ctrl"], [0, 1]],
        dict(seed=1, mu=1.0, q=1.0, k=3, omega_min=0.2, omega_max=5.0, T=0.005, settle_time=None),
    ),
    "replay_run": lambda w: (
        _oism.replay_run, [w["ctrl"], 0],
        dict(seed=1, mu=1.0, q=1.0, k=3, omega_min=0.2, omega_max=5.0, T=0.005, settle_time=None, record_every=1),
    ),
    "_paper_example": lambda w: (_oism._paper_example, [], {}),
    # Plant / MultiPlant
    "Plant": lambda w: (_oism.Plant, [A, B, C], dict(Q=None, G=None, d=None)),
    "Plant.from_statespace": lambda w: (_oism.Plant.from_statespace, [StateSpace()], dict(Q=None, G=None, d=None)),
    "Plant.d_at": lambda w: (w["p1"].d_at, [0.1], {}),
    "MultiPlant": lambda w: (_oism.MultiPlant, [[w["p1"], oism.Plant(1.1 * A, 1.2 * B, C)]], dict(R=None)),
    "MultiPlant.d": lambda w: (w["system"].d, [0.1], {}),
    "MultiPlant.invariant_zeros": lambda w: (w["system"].invariant_zeros, [], {}),
    # Not picklable (no __reduce__ of their own): a TypeError.
    "Plant.__reduce__": lambda w: (w["p1"].__reduce__, [], {}),
    "MultiPlant.__reduce__": lambda w: (w["system"].__reduce__, [], {}),
    "MinMaxDesign.__reduce__": lambda w: (w["des"].__reduce__, [], {}),
    "LqSchedule.__reduce__": lambda w: (w["lq"].__reduce__, [], {}),
    # Made only by oism (no constructor): a TypeError.
    "MinMaxDesign": lambda w: (_oism.MinMaxDesign, [], {}),
    "LqSchedule": lambda w: (_oism.LqSchedule, [], {}),
    "Trajectory": lambda w: (_oism.Trajectory, [], {}),
    # designs
    "MinMaxDesign.gain": lambda w: (w["des"].gain, [0.1], {}),
    "MinMaxDesign.schedule": lambda w: (w["des"].schedule, [], {}),
    "MinMaxDesign.save": lambda w: (w["des"].save, ["design.json"], dict(dt=1e-3, q=1.0, mu=2.0)),
    "MinMaxDesign.plot": lambda w: (w["des"].plot, [], {}),
    "LqSchedule.P": lambda w: (w["lq"].P, [0.1], {}),
    "LqSchedule.p": lambda w: (w["lq"].p, [0.1], {}),
    "LqSchedule.gain": lambda w: (w["lq"].gain, [0.1], {}),
    "LqSchedule.cost": lambda w: (w["lq"].cost, [np.ones(2)], {}),
    "LqSchedule.trajectory": lambda w: (w["lq"].trajectory, [np.ones(2)], {}),
    # the controller
    "Controller": lambda w: (
        _oism.Controller, [w["des"]], dict(dt=1e-3, q=1.0, mu=2.0, tau=None, gains=None, x_tilde0=None)
    ),
    "Controller.gain": lambda w: (w["ctrl"].gain, [0.1], {}),
    "Controller.to_json": lambda w: (w["ctrl"].to_json, [], {}),
    "Controller.from_json": lambda w: (_oism.Controller.from_json, [w["json"]], {}),
    "Controller.save": lambda w: (w["ctrl"].save, ["ctrl.json"], {}),
    "Controller.export": lambda w: (w["ctrl"].export, ["ctrl.rs", "ctrl_c"], dict(f32=False, max_bytes=None)),
    "Controller.load": lambda w: (_oism.Controller.load, [_saved(w)], {}),
    "Controller.__reduce__": lambda w: (w["ctrl"].__reduce__, [], {}),
    # trajectories
    "Trajectory.summary": lambda w: (w["traj"].summary, [], {}),
    "Trajectory.__reduce__": lambda w: (w["traj"].__reduce__, [], {}),
    "Trajectory._from_state": lambda w: (_oism.Trajectory._from_state, [dict(w["state"])], {}),
    "Trajectory.plot": lambda w: (w["traj"].plot, [], dict(system=None)),
    "Trajectory.to_dataframe": lambda w: (w["traj"].to_dataframe, [], dict(system=w["system"])),
    # γ signals
    "Constant": lambda w: (_oism.Constant, [1.0], {}),
    "Constant.bound": lambda w: (oism.Constant(1.0).bound, [1], {}),
    "Constant.__reduce__": lambda w: (oism.Constant(1.0).__reduce__, [], {}),
    "Sine": lambda w: (_oism.Sine, [1.0], dict(omega=1.0, phase=0.0)),
    "Sine.bound": lambda w: (w["sine"].bound, [1], {}),
    "Sine.__reduce__": lambda w: (w["sine"].__reduce__, [], {}),
    "Sines": lambda w: (_oism.Sines, [[w["sine"]]], {}),
    "Sines.bound": lambda w: (oism.Sines([w["sine"]]).bound, [1], {}),
    "Sines.__reduce__": lambda w: (oism.Sines([w["sine"]]).__reduce__, [], {}),
    "RandomBounded": lambda w: (_oism.RandomBounded, [1.0], dict(seed=0, interval=0.1, smooth=True)),
    "RandomBounded.bound": lambda w: (oism.RandomBounded(1.0).bound, [1], {}),
    "RandomBounded.__reduce__": lambda w: (oism.RandomBounded(1.0).__reduce__, [], {}),
    "TanhState": lambda w: (_oism.TanhState, [1.0], dict(c=1.0, index=0)),
    "TanhState.bound": lambda w: (oism.TanhState(1.0).bound, [1], {}),
    "TanhState.__reduce__": lambda w: (oism.TanhState(1.0).__reduce__, [], {}),
}
# The test hooks, when built in (`--features test-hooks`, as .ci/run does).
if hasattr(_oism, "_raise_error"):
    BASELINES["_raise_error"] = lambda w: (_oism._raise_error, ["ShapeError"], {})
    BASELINES["_panic"] = lambda w: (_oism._panic, [], {})

# The Python entry points of the audit (issue 6).
PYTHON_BASELINES: dict[str, Baseline] = {
    "Ball": lambda w: (oism.Ball, [1.0], {}),
    "RandomSines": lambda w: (oism.RandomSines, [1.0], dict(k=2, omega_min=0.2, omega_max=5.0)),
    "sweep": lambda w: (
        oism.sweep, [w["ctrl"], 2, 1],
        dict(x0=oism.Ball(1.0), gamma=oism.RandomSines(1.0), T=0.005, settle_time=None, progress=False, chunk_size=None,
             checkpoint=None),
    ),
    "replay": lambda w: (oism.replay, [w["ctrl"], w["res"], 1], dict(record_every=1)),
    "studies.accuracy_vs_dt": lambda w: (
        studies.accuracy_vs_dt, [(1e-2,)],
        dict(design=w["des"], x0=None, offset=0.3, q=1.0, mu=1.5, gains="auto", gamma=None, T=0.05,
             settle_time=0.02, record_every=1),
    ),
    "config.loads": lambda w: (config.loads, [Path(__file__).parent.parent.joinpath("examples", "paper.toml").read_text()], {}),
    "config.load": lambda w: (config.load, [str(Path(__file__).parent.parent / "examples" / "paper.toml")], {}),
}


def _saved(w: dict[str, Any]) -> str:
    w["ctrl"].save("saved.json")
    return "saved.json"


# Not fuzzed: arguments the call does not take, and arguments whose hostile values would make a
# good call slow for no coverage (kept listed so the choice is explicit).
SKIP_ARGS: dict[str, set[str]] = {}


def bindings() -> dict[str, Callable[..., Any]]:
    """Every callable of ``oism._oism``: its functions, classes (constructors) and their
    methods, named ``Class.method`` (aliases such as ``SumOfSines`` counted once)."""
    out: dict[str, Any] = {}
    seen: set[int] = set()
    for name in dir(_oism):
        obj = getattr(_oism, name)
        if name.startswith("__") or not callable(obj) or id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, type):
            out[obj.__name__] = obj
            for attr in dir(obj):
                if attr.startswith("__") and attr != "__reduce__":
                    continue
                member = inspect.getattr_static(obj, attr)
                if isinstance(member, (property,)) or type(member).__name__ == "getset_descriptor":
                    continue
                if callable(getattr(obj, attr)):
                    out[f"{obj.__name__}.{attr}"] = getattr(obj, attr)
        else:
            out[name] = obj
    return out


def test_every_binding_has_a_baseline() -> None:
    missing = sorted(set(bindings()) - set(BASELINES))
    assert not missing, f"bindings without a baseline call in tests/test_hostile.py BASELINES: {missing}"
    stale = sorted(set(BASELINES) - set(bindings()))
    assert not stale, f"BASELINES names that are not bindings: {stale}"


def _fuzz(name: str, baseline: Baseline, w: dict[str, Any], out: Outcome) -> None:
    f, args, kwargs = baseline(w)
    out.call(f"{name} (baseline)", f, *args, **kwargs)
    for i in range(len(args)):
        for h in HOSTILE:
            a = list(args)
            a[i] = h
            out.call(f"{name} arg {i} = {_label(h)}", f, *a, **kwargs)
    for key in kwargs:
        if key in SKIP_ARGS.get(name, set()):
            continue
        for h in HOSTILE:
            kw = dict(kwargs)
            kw[key] = h
            out.call(f"{name} {key} = {_label(h)}", f, *args, **kw)
    # Wrong arity and unknown keywords are TypeErrors.
    out.call(f"{name} with an extra argument", f, *args, None, None, None, None, None, None, None, None, None, None, None, **kwargs)
    out.call(f"{name} with an unknown keyword", f, *args, no_such_argument=1, **kwargs)


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_binding_survives_hostile_arguments(name: str, world: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # save("str") etc. write here
    out = Outcome()
    _fuzz(name, BASELINES[name], world, out)
    out.check()
    assert out.calls >= 3


@pytest.mark.parametrize(
    "name",
    sorted(PYTHON_BASELINES),
)
def test_python_entry_point_survives_hostile_arguments(
    name: str, world: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    out = Outcome()
    _fuzz(name, PYTHON_BASELINES[name], world, out)
    out.check()


def test_bindings_without_a_baseline_are_fuzzed_from_their_signature(
    world: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every binding, called with each hostile value for all of its parameters at once (the
    fallback for a binding added without a baseline, and a check of the signatures)."""
    monkeypatch.chdir(tmp_path)
    out = Outcome()
    for name, f in bindings().items():
        try:
            sig = inspect.signature(f)
        except (TypeError, ValueError):
            sig = None
        params = [] if sig is None else [p for p in sig.parameters.values() if p.name not in ("self", "cls")]
        for h in HOSTILE:
            pos = [h for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
            kw = {p.name: h for p in params if p.kind is p.KEYWORD_ONLY}
            out.call(f"{name}(all = {_label(h)})", f, *pos, **kw)
        out.call(f"{name}()", f)
    out.check()


# --- files ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "content",
    [
        "",
        "not json",
        "{",
        "[]",
        "null",
        "{}",
        '{"format": "oism-controller"}',
        '{"format": "oism-controller", "version": 1}',
        '{"format": "oism-controller", "version": "1"}',
        '{"format": "other", "version": 1}',
    ],
)
def test_a_corrupt_controller_file_is_a_named_error_with_its_path(content: str, tmp_path: Path) -> None:
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(oism.InvalidValueError) as info:
        oism.Controller.load(p)
    assert info.value.name
    assert str(p) in str(info.value)
    with pytest.raises(oism.InvalidValueError):
        oism.Controller.from_json(content)


def test_file_system_failures_are_invalid_value_errors_named_path(world: dict[str, Any], tmp_path: Path) -> None:
    # Documented: not FileNotFoundError / IsADirectoryError / UnicodeDecodeError.
    (tmp_path / "binary.json").write_bytes(b"\xff\xfe\x00junk")
    for path in (tmp_path / "missing.json", tmp_path, tmp_path / "binary.json"):
        with pytest.raises(oism.InvalidValueError) as info:
            oism.Controller.load(path)
        assert info.value.name == "path" and "cannot read" in str(info.value)
        assert not isinstance(info.value, OSError)
    for save in (world["ctrl"].save, world["des"].save):
        with pytest.raises(oism.InvalidValueError) as info:
            save(tmp_path / "no" / "such" / "dir.json")
        assert info.value.name == "path" and "cannot write" in str(info.value)
    with pytest.raises(oism.ConfigError) as cfg:
        config.load(tmp_path / "missing.toml")
    assert cfg.value.path and "cannot read" in str(cfg.value)


def _special_files(tmp_path: Path) -> list[Path]:
    """Paths that are not regular files, or too big: a device that never ends, a FIFO without
    a writer (a plain open blocks forever), a directory, a sparse file over the cap."""
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate(_oism.MAX_FILE_BYTES + 1)
    return [Path("/dev/zero"), fifo, tmp_path, big]


def test_special_and_oversized_files_are_refused_at_once(tmp_path: Path) -> None:
    """Issue 13: regular files of at most MAX_FILE_BYTES only, a named error before reading."""
    assert oism.MAX_FILE_BYTES == _oism.MAX_FILE_BYTES == 256 * 2**20
    for path in _special_files(tmp_path):
        with pytest.raises(oism.InvalidValueError) as info:
            oism.Controller.load(path)
        assert info.value.name == "path" and "cannot read" in str(info.value) and str(path) in str(info.value)
        assert "not a regular file" in str(info.value) or "MAX_FILE_BYTES" in str(info.value)
        with pytest.raises(oism.ConfigError) as cfg:
            config.load(path)
        assert cfg.value.path == str(path) and "cannot read" in str(cfg.value)


def test_a_changed_controller_document_fails_its_checksum(world: dict[str, Any], tmp_path: Path) -> None:
    text = world["json"]
    doc = json.loads(text)
    assert doc["version"] == 2 and doc["checksum"].startswith("fnv1a64:")
    # Re-formatted by another JSON tool (indent, key order): the same content, still loads.
    same = json.dumps(dict(reversed(list(doc.items()))), indent=4)
    assert oism.Controller.from_json(same).to_json() == text
    # One changed value, anywhere, is refused with the file's path.
    caught = 0
    for path, value in list(_mutations(doc))[::7]:
        if path[:1] == ("checksum",):
            continue
        changed = _set(doc, path, value)
        if changed == doc:
            continue
        p = tmp_path / "changed.json"
        p.write_text(json.dumps(changed))
        with pytest.raises(oism.InvalidValueError) as info:
            oism.Controller.load(p)
        assert info.value.name in ("checksum", "json", "format", "version"), (path, value, info.value)
        assert str(p) in str(info.value)
        caught += 1
    assert caught > 20
    # A version-2 document without a checksum is refused; an older (version-1) one loads.
    del doc["checksum"]
    with pytest.raises(oism.InvalidValueError, match="is missing") as info:
        oism.Controller.from_json(json.dumps(doc))
    assert info.value.name == "checksum"
    doc["version"] = 1
    assert oism.Controller.from_json(json.dumps(doc)).to_json() == text  # saved again as v2


@pytest.mark.parametrize(
    "field, change",
    [
        ("costs.g[0]", lambda c: c.__setitem__("g", [[[1.0]], *c["g"][1:]])),
        ("costs.q[1]", lambda c: c["q"].__setitem__(1, [[1.0, 0.0, 0.0]] * 3)),
        ("costs.q", lambda c: c.__setitem__("q", c["q"][:1])),
        ("costs.g", lambda c: c.__setitem__("g", c["g"] * 2)),
        ("costs.r", lambda c: c.__setitem__("r", [[1.0, 0.0], [0.0, 1.0]])),
        ("costs.designed", lambda c: c.__setitem__("designed", c["designed"][:1])),
    ],
)
def test_inconsistent_costs_are_refused_at_load(world: dict[str, Any], tmp_path: Path, field: str, change: Any) -> None:
    """Issue 8: costs.q / costs.g / costs.r / costs.designed checked against the plants."""
    doc = json.loads(world["json"])
    del doc["checksum"]
    doc["version"] = 1
    change(doc["costs"])
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(oism.ShapeError) as info:
        oism.Controller.load(p)
    assert info.value.name == field and str(p) in str(info.value)


@pytest.mark.parametrize(
    "line, key",
    [
        ("T = 1" + "0" * 400, "design.T"),
        ("T = -1" + "0" * 400, "design.T"),
        ("grid = 1" + "0" * 30, "design.grid"),
        ("max_iterations = " + "9" * 25, "design.max_iterations"),
    ],
)
def test_integer_literals_beyond_range_are_config_errors(line: str, key: str, tmp_path: Path) -> None:
    """Issue 13 item 5: not OverflowError; ``oism run`` exits 2 with one line."""
    text = (Path(__file__).parents[1] / "examples" / "paper.toml").read_text()
    lines = text.splitlines()
    start = lines.index(next(x for x in lines if x.startswith("[design]")))
    name = line.split(" ")[0]
    body = [x for x in lines[start + 1 :] if not x.startswith(name + " ")]
    lines = lines[: start + 1] + [line] + body
    p = tmp_path / "big.toml"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(oism.ConfigError) as info:
        config.load(p)
    assert info.value.key == key
    from oism import cli

    assert cli.main(["run", str(p), "--out", str(tmp_path / "out")]) == 2


def test_a_toml_integer_over_4300_digits_is_a_config_error() -> None:
    with pytest.raises(oism.ConfigError, match="invalid TOML"):
        config.loads("[design]\nT = 1" + "0" * 5000)


def _mutations(doc: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[tuple[Any, ...], Any]]:
    """(path, replacement) for every leaf of a JSON document, with junk replacements."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _mutations(v, path + (k,))
        if path == ():
            for k in list(doc)[:12]:
                yield path + (k,), "__delete__"
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):
            yield from _mutations(v, path + (i,))
        yield path, []
        yield path, doc[:-1] if doc else [1.0]
    else:
        for junk in (None, "x", -1.0, 1e308, [], {}):
            yield path, junk


def _set(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    doc = json.loads(json.dumps(doc))
    cur = doc
    for k in path[:-1]:
        cur = cur[k]
    if value == "__delete__":
        del cur[path[-1]]
    elif path:
        cur[path[-1]] = value
    else:
        return value
    return doc


def test_mutated_controller_documents_are_named_errors(world: dict[str, Any]) -> None:
    """Every leaf of a saved controller replaced by junk (or a key deleted): the document loads
    (a harmless change) or raises an oism error; the loaded controller then runs or raises an
    oism error."""
    doc = json.loads(world["json"])
    # Without its checksum (a version-1 document) so that the field checks are reached; with
    # it, every mutation is refused (test_a_changed_controller_document_fails_its_checksum).
    del doc["checksum"]
    doc["version"] = 1
    out = Outcome()
    loaded = 0
    for path, value in _mutations(doc):
        text = json.dumps(_set(doc, path, value))
        try:
            c = oism.Controller.from_json(text)
        except ALLOWED:
            out.calls += 1
            continue
        except BaseException as e:
            out.bad.append(f"from_json with {path} = {value!r}: {type(e).__name__}: {e}")
            continue
        loaded += 1
        out.call(f"simulate a controller with {path} = {value!r}", oism.simulate, c, None, T=0.003)
    out.check()
    assert out.calls > 100 and loaded >= 1


@pytest.mark.parametrize(
    "text",
    ["", "[[[", "plants = 3", 'plants = [{A = "x"}]', "controller = {dt = -1}", "\x00\x01", "a = 1e999"],
)
def test_bad_configs_are_config_errors(text: str) -> None:
    with pytest.raises(oism.ConfigError):
        config.loads(text)


# --- issue 13: numerical extremes, panics, non-finite results, bool arguments ---------------

P_STABLE = oism.Plant([[0.0, 1.0], [-1.0, -1.0]], [[0.0], [1.0]], np.eye(2))
P_UNSTABLE = oism.Plant([[0.0, 1.0], [0.5, -0.2]], 1.5 * np.array([[0.0], [1.0]]), np.eye(2))


def _no_internal_error(e: BaseException) -> None:
    assert "internal error" not in str(e) and "please report" not in str(e), str(e)


def _valid_design(des: Any) -> None:
    w = np.asarray(des.weights)
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0)
    for v in (des.value, des.lower_bound, des.gap, des.riccati_residual):
        assert math.isfinite(v)
    assert np.all(np.isfinite(des.costs))
    assert des.lower_bound <= des.value and des.gap <= 1e-6 * max(1.0, abs(des.value))


@pytest.mark.parametrize(
    "case",
    ["two_plants_T1e3", "paper_T1e3", "paper_x0_1e150_T50", "paper_x0_1e6", "two_plants_T1e-300"],
)
def test_minmax_extremes_give_a_certified_design(case: str, capfd: pytest.CaptureFixture[str]) -> None:
    """Issue 13 items 3, 7, 10: these panicked in the master ("tridiagonal decomposition of an
    empty matrix"), failed with Clarabel's DualInfeasible, or returned an infinite residual."""
    ex = oism.examples.paper()
    system, x0, T = {
        "two_plants_T1e3": (oism.MultiPlant([P_STABLE, P_UNSTABLE]), np.ones(4), 1e3),
        "paper_T1e3": (ex.system, ex.x0, 1e3),
        "paper_x0_1e150_T50": (ex.system, ex.x0 * 1e150, 50.0),
        "paper_x0_1e6": (ex.system, ex.x0 * 1e6, ex.T),
        "two_plants_T1e-300": (oism.MultiPlant([P_STABLE, P_UNSTABLE]), np.ones(4), 1e-300),
    }[case]
    des = oism.minmax_lq(system, x0, T)
    _valid_design(des)
    assert "panicked" not in capfd.readouterr().err


def test_minmax_scale_of_x0_does_not_change_the_weights_without_d() -> None:
    """With d = 0 the costs scale as |x0|² and λ* does not move: the search is scaled exactly.
    (Below |x0| ~ 1e-4 the gap target tol·max(1, V*) is met at the first iterate.)"""
    ex = oism.examples.paper()
    system = oism.MultiPlant([oism.Plant(p.A, p.B, p.C) for p in ex.system.plants])
    ref = oism.minmax_lq(system, ex.x0, ex.T)
    for s in (1e6, 1e100, 1e150):
        des = oism.minmax_lq(system, ex.x0 * s, ex.T)
        np.testing.assert_allclose(des.weights, ref.weights, atol=1e-7)
        assert des.value == pytest.approx(ref.value * s * s, rel=1e-8)


@pytest.mark.parametrize("what", ["d", "x0_norm"])
def test_minmax_beyond_the_float_range_is_a_named_error(what: str, capfd: pytest.CaptureFixture[str]) -> None:
    """d = 1e300 (costs ~1e600): a DesignError saying what to change; x0 whose norm overflows:
    an InvalidValueError named x0."""
    ex = oism.examples.paper()
    if what == "d":
        plants = [oism.Plant(p.A, p.B, p.C, d=np.full(p.n, 1e300)) for p in ex.system.plants]
        args: tuple[Any, ...] = (oism.MultiPlant(plants), ex.x0, ex.T)
    else:
        args = (ex.system, ex.x0 * 1e160, ex.T)
    with pytest.raises(oism.DesignError if what != "x0_norm" else oism.InvalidValueError) as info:
        oism.minmax_lq(*args)
    _no_internal_error(info.value)
    if what == "x0_norm":
        assert info.value.name == "x0"  # type: ignore[attr-defined]
    else:
        assert "scale x0 and d down" in str(info.value)
    assert "panicked" not in capfd.readouterr().err


def test_finite_horizon_lq_extremes_are_finite_or_named() -> None:
    lq = oism.finite_horizon_lq([[0.0]], [[1.0]], [[1.0]], 1, 1e-300, G=[[1.0]])
    assert math.isfinite(lq.residual) and lq.residual <= 1.0
    big = oism.finite_horizon_lq(A, B, np.eye(2), 1, 0.3, d=[1e200] * 2)
    assert math.isfinite(big.residual)
    with pytest.raises(oism.DesignError, match="scale x0 and d down"):
        big.cost(np.ones(2))


@pytest.mark.parametrize(
    "make",
    [
        lambda a: oism.Constant(a),
        lambda a: oism.Sine(a),
        lambda a: oism.TanhState(a),
        lambda a: oism.RandomBounded(a),
        lambda a: oism.Sines([oism.Sine(a), oism.Sine(a)]),
        lambda a: oism.Constant([a, -a]),
    ],
)
def test_gamma_bounds_are_finite_or_named(make: Callable[[float], Any]) -> None:
    g = make(1e200)
    m = 2
    b = g.bound(m)
    assert math.isfinite(b) and b >= 1e200
    huge = make(1.5e308)
    with pytest.raises(oism.InvalidValueError) as info:
        huge.bound(m)
    assert info.value.name == "amplitude"


def test_cost_relative_error_is_none_when_the_designed_cost_is_zero() -> None:
    system = oism.MultiPlant([P_STABLE, P_UNSTABLE])
    des = oism.minmax_lq(system, np.zeros(4), 2.0)
    assert des.value == 0.0
    tr = oism.simulate(oism.Controller(des, dt=1e-3), np.zeros(4), T=2.0)
    s = tr.summary()
    assert s["cost_rel_error"] is None and s["worst_cost_rel_error"] is None
    cost = next(c for c in s["checks"] if c["name"] == "cost")
    assert cost["passed"] is None


@pytest.mark.parametrize("arg, value", [("full_state", 1), ("full_state", "yes"), ("noise", "x")])
def test_wrong_types_of_simulate_arguments_name_them(world: dict[str, Any], arg: str, value: Any) -> None:
    with pytest.raises(TypeError, match=f"`{arg}`"):
        oism.simulate(world["ctrl"], world["x0"], T=0.005, **{arg: value})


def test_wrong_type_of_smooth_names_it() -> None:
    with pytest.raises(TypeError, match="`smooth`"):
        oism.RandomBounded(1.0, smooth=1)


def test_a_barely_observable_plant_warns_with_the_figure() -> None:
    """Issue 13 item 9: C = [[1e-8, 0, 0], [0, 0, 1]] beside a normal plant."""
    ex = oism.examples.paper()
    pl = ex.system.plants
    weak = oism.Plant([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1e-3, -2.0, -3.0]], pl[0].B, [[1e-8, 0.0, 0.0], [0.0, 0.0, 1.0]])
    system = oism.MultiPlant([weak, pl[1]])
    des = oism.minmax_lq(system, ex.x0[:6], ex.T)
    with pytest.warns(oism.ConditioningWarning) as record:
        ctrl = oism.Controller(des, q=1.0, mu=2.0, dt=1e-3)
    messages = [str(w.message) for w in record]
    assert any(re.search(r"H is poorly conditioned: σ_min/σ_max = \d\.\d+e-\d+", m) for m in messages), messages
    assert ctrl.gains["diagnostics"]["h_conditioning"] < 1e-6
    assert any("poorly conditioned" in w for w in ctrl.gains["diagnostics"]["warnings"])


def test_a_well_conditioned_design_does_not_warn(world: dict[str, Any]) -> None:
    import warnings

    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    with warnings.catch_warnings():
        warnings.simplefilter("error", oism.OismWarning)
        ctrl = oism.Controller(des, q=1.0, mu=2.0, dt=1e-3)
    assert ctrl.gains["diagnostics"]["warnings"] == [] and ctrl.gains["diagnostics"]["h_conditioning"] > 1e-3


def test_gamma_beyond_q_is_flagged_by_the_runs_own_checks() -> None:
    """Issue 13 item 9: γ of 1e8 against a controller tuned for q = 1 (simulate and a replayed
    sweep run) fails `gamma_within_q`."""
    ex = oism.examples.paper()
    ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), q=1.0, mu=2.0, dt=1e-3)
    runs = [
        oism.simulate(ctrl, ex.x0, oism.Constant(1e8), T=1.0),
        _oism.replay_run(ctrl, 3, seed=1, mu=2.0, q=1e8, T=1.0, record_every=100),
    ]
    for tr in runs:
        checks = {c["name"]: c for c in tr.summary()["checks"]}
        assert checks["gamma_within_q"]["passed"] is False
        assert checks["gamma_within_q"]["value"] > 1e7 and checks["gamma_within_q"]["threshold"] == 1.0
