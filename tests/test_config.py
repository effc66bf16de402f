"""Run configurations (oism.config, docs/config.md): parsing, checks, ConfigError naming the key."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any, Callable, Dict

import numpy as np
import pytest

import oism
from oism import cli, config
from oism.config import tomllib

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
PAPER = EXAMPLES / "paper.toml"


def base() -> Dict[str, Any]:
    return tomllib.loads(PAPER.read_text(encoding="utf-8"))


def _del(path: str) -> Callable[[Dict[str, Any]], None]:
    def f(d: Dict[str, Any]) -> None:
        *head, last = path.split(".")
        for k in head:
            d = d[int(k)] if k.isdigit() else d[k]  # type: ignore[index]
        del d[last]

    return f


def _set(path: str, value: Any) -> Callable[[Dict[str, Any]], None]:
    def f(d: Dict[str, Any]) -> None:
        *head, last = path.split(".")
        for k in head:
            d = d[int(k)] if k.isdigit() else d[k]  # type: ignore[index]
        d[last] = value

    return f


def check(mutate: Callable[[Dict[str, Any]], None], key: str) -> oism.ConfigError:
    d = base()
    mutate(d)
    with pytest.raises(oism.ConfigError) as info:
        config.from_dict(d, path="cfg.toml").system()
    e = info.value
    assert e.key == key, (e.key, str(e))
    assert key in str(e) and "cfg.toml" in str(e)
    assert "\n" not in str(e)
    return e


def test_error_class() -> None:
    assert issubclass(oism.ConfigError, oism.OismError)
    assert issubclass(oism.ConfigError, ValueError)
    assert "ConfigError" in oism.__all__


def test_examples_parse_and_are_well_posed() -> None:
    for path in sorted(EXAMPLES.glob("*.toml")):
        cfg = config.load(path)
        system = cfg.system()  # A1, A4, A5
        assert system.N == cfg.N and system.n == cfg.n and system.m == cfg.m
        assert cfg.path == path


def test_paper_toml_is_the_paper_example() -> None:
    cfg = config.load(PAPER)
    ex = oism.examples.paper()
    demo = config.from_example(ex)
    assert cfg.T == ex.T and np.array_equal(cfg.x0, ex.x0)
    assert (cfg.q, cfg.mu, cfg.dt) == (demo.q, demo.mu, demo.dt)
    assert cfg.gamma_spec == demo.gamma_spec
    for a, (p, q) in enumerate(zip(cfg.plants, ex.system.plants)):
        for name in ("A", "B", "C", "Q", "G"):
            mine = getattr(p, name)
            mine = np.eye(p.n) if mine is None else mine  # Q, G default to I
            np.testing.assert_allclose(mine, getattr(q, name), err_msg=f"plant {a} {name}")
        np.testing.assert_allclose(p.d, q.d_at(0.0))
    des = oism.minmax_lq(cfg.system(), cfg.x0, cfg.T)
    ref = oism.minmax_lq(ex.system, ex.x0, ex.T)
    np.testing.assert_allclose(des.weights, ref.weights, atol=1e-9)
    assert des.value == pytest.approx(ref.value, rel=1e-12)


def test_mixed_m2_is_well_posed_and_converges() -> None:
    cfg = config.load(EXAMPLES / "mixed_m2.toml")
    system = cfg.system()
    assert system.m == 2 and len({p.n for p in cfg.plants}) > 1
    assert system.p > system.m  # A4 + A5 need p > m
    assert system.invariant_zeros().size == 0  # A5
    des = oism.minmax_lq(system, cfg.x0, cfg.T, cfg.tol)
    assert des.gap <= 1e-6 * max(1.0, des.value)
    active = des.weights > 1e-6
    np.testing.assert_allclose(des.costs[active], des.value, rtol=1e-6)  # equalised worst cases
    assert np.all(des.costs[~active] <= des.value + 1e-9)


def test_relative_output_dir(tmp_path: Path) -> None:
    text = PAPER.read_text(encoding="utf-8").replace('figures = "all"', 'figures = "all"\ndir = "out/here"')
    p = tmp_path / "sub" / "c.toml"
    p.parent.mkdir()
    p.write_text(text, encoding="utf-8")
    cfg = config.load(p)
    assert cfg.out_dir == p.parent / "out" / "here"


def test_defaults() -> None:
    d = base()
    for k in ("Q", "G", "d", "name"):
        d["plants"][0].pop(k, None)
    for k in ("simulation", "output", "gamma"):
        d.pop(k)
    d["design"] = {"T": 5.0, "x0": d["design"]["x0"]}
    d["controller"] = {"q": 1.0, "mu": 2.0}
    cfg = config.from_dict(d)
    assert cfg.plants[0].Q is None and cfg.plants[0].d is None
    np.testing.assert_array_equal(cfg.R, np.eye(1))
    assert cfg.dt == 1e-4 and cfg.gains == "auto" and cfg.gamma_spec == {"kind": "zero"}
    assert cfg.figures == config.FIGURES and cfg.full_state and cfg.x0_true is None
    cfg.system()


# ---------------------------------------------------------------------------------------------
# Every required key: missing.

REQUIRED = [
    ("plants", "plants"),
    ("plants.0.A", "plants[0].A"),
    ("plants.1.B", "plants[1].B"),
    ("plants.2.C", "plants[2].C"),
    ("design", "design"),
    ("design.T", "design.T"),
    ("design.x0", "design.x0"),
    ("controller", "controller"),
    ("controller.q", "controller.q"),
    ("controller.mu", "controller.mu"),
    ("gamma.kind", "gamma.kind"),
    ("gamma.amplitude", "gamma.amplitude"),
]


@pytest.mark.parametrize("path, key", REQUIRED)
def test_missing_required_key(path: str, key: str) -> None:
    e = check(_del(path), key)
    assert "missing" in e.problem


# Every key: wrong type.

WRONG_TYPE = [
    ("plants", "abc", "plants"),
    ("plants.0.A", "not a matrix", "plants[0].A"),
    ("plants.0.A", [[0, 1, 0], [0, "x", 1], [-1, -2, -2]], "plants[0].A[1][1]"),
    ("plants.1.B", 1.5, "plants[1].B"),
    ("plants.2.C", [1, 0, 0], "plants[2].C"),
    ("plants.0.Q", True, "plants[0].Q"),
    ("plants.0.d", "0.2", "plants[0].d"),
    ("design", 5, "design"),
    ("design.R", "one", "design.R"),
    ("design.T", "5", "design.T"),
    ("design.T", True, "design.T"),
    ("design.x0", 1.0, "design.x0"),
    ("design.max_iterations", 2.5, "design.max_iterations"),
    ("controller.dt", "1e-4", "controller.dt"),
    ("controller.q", [1.0], "controller.q"),
    ("controller.mu", "2", "controller.mu"),
    ("controller.gains", 3, "controller.gains"),
    ("controller.gains", "manual", "controller.gains"),
    ("gamma.kind", 1, "gamma.kind"),
    ("gamma.amplitude", "big", "gamma.amplitude"),
    ("simulation.full_state", "yes", "simulation.full_state"),
    ("output.figures", 3, "output.figures"),
    ("output.summary", 1, "output.summary"),
    ("title", 3, "title"),
]


@pytest.mark.parametrize("path, value, key", WRONG_TYPE)
def test_wrong_type(path: str, value: Any, key: str) -> None:
    e = check(_set(path, value), key)
    assert "expected" in e.problem


# Every array: wrong shape.

WRONG_SHAPE = [
    ("plants.0.A", [[0, 1], [0, 0], [-1, -2]], "plants[0].A"),  # not square
    ("plants.0.A", [[0, 1, 0], [0, 0], [-1, -2, -2]], "plants[0].A"),  # ragged
    ("plants.1.B", [[0], [1.5]], "plants[1].B"),  # n rows
    ("plants.1.B", [[0, 0], [0, 0], [1.5, 1]], "plants[1].B"),  # m differs from plants[0]
    ("plants.2.C", [[1, 0], [0, 1]], "plants[2].C"),  # n columns
    ("plants.0.Q", [[1, 0], [0, 1]], "plants[0].Q"),
    ("plants.0.G", [[1, 0, 0]], "plants[0].G"),
    ("plants.0.d", [0, 0.2], "plants[0].d"),
    ("plants.0.d", [[0], [0], [0.2]], "plants[0].d"),
    ("design.R", [[1, 0], [0, 1]], "design.R"),
    ("design.x0", [1, 0, 0], "design.x0"),
    ("controller.x_tilde0", [0, 0], "controller.x_tilde0"),
    ("simulation.x0", [0.0] * 8, "simulation.x0"),
    ("gamma.amplitude", [1.0, 1.0], "gamma.amplitude"),
]


@pytest.mark.parametrize("path, value, key", WRONG_SHAPE)
def test_wrong_shape(path: str, value: Any, key: str) -> None:
    e = check(_set(path, value), key)
    assert "shape" in e.problem or "flat" in e.problem


# Values.

BAD_VALUE = [
    ("design.T", -1.0, "design.T", "> 0"),
    ("design.R", 0.0, "design.R", "> 0"),
    ("controller.dt", 0.0, "controller.dt", "> 0"),
    ("controller.dt", 10.0, "controller.dt", "horizon"),
    ("controller.dt", 5.0, "controller.dt", "horizon"),  # dt = T: the ControllerSpec rule, dt < T
    ("controller.mu", 0.5, "controller.mu", "A3"),  # |x_3(0)| ~ 1.118 > 0.5
    ("controller.q", 0.5, "controller.q", "A2"),  # sup|sin t| = 1 > 0.5
    ("gamma.kind", "sinus", "gamma.kind", "did you mean"),
    ("output.figures", ["states", "phase"], "output.figures[1]", "unknown figure"),
    ("design.tol", -1e-9, "design.tol", "> 0"),
]


@pytest.mark.parametrize("path, value, key, words", BAD_VALUE)
def test_bad_value(path: str, value: Any, key: str, words: str) -> None:
    e = check(_set(path, value), key)
    assert words in e.problem


def test_unknown_keys_are_refused_with_a_hint() -> None:
    e = check(_set("controller.muu", 2.0), "controller.muu")
    assert "did you mean 'mu'" in e.problem
    check(_set("plants.0.D", [0, 0, 0]), "plants[0].D")
    check(_set("colour", "blue"), "colour")


def test_assumption_failure_names_the_plants() -> None:
    # C = [0 0 1] only: rank CB = 1 (A4 holds) but p = m = 1 forces invariant zeros (A5).
    def f(d: Dict[str, Any]) -> None:
        for p in d["plants"]:
            p["C"] = [[0, 0, 1]]

    e = check(f, "plants")
    assert "A5" in e.problem
    assert isinstance(e.__cause__, oism.AssumptionError)


def test_invalid_toml() -> None:
    with pytest.raises(oism.ConfigError) as info:
        config.loads("[design\nT = 5", path="x.toml")
    assert info.value.key is None and "invalid TOML" in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(oism.ConfigError) as info:
        config.load(tmp_path / "nope.toml")
    assert "cannot read" in str(info.value)


def test_gamma_kinds_and_bounds() -> None:
    m = 2
    specs = {
        "zero": ({"kind": "zero"}, 0.0),
        "constant": ({"kind": "constant", "value": [0.3, 0.4]}, 0.5),
        "sine": ({"kind": "sine", "amplitude": 1.0, "omega": 2.0, "phase": 0.0}, np.sqrt(2)),
        "sines": ({"kind": "sines", "terms": [{"amplitude": [0.3, 0.4], "omega": 1.0, "phase": 0.0},
                                              {"amplitude": 0.1, "omega": 3.0, "phase": 1.0}]}, 0.5 + 0.1 * np.sqrt(2)),
        "random": ({"kind": "random", "amplitude": 0.5, "seed": 3, "interval": 0.2, "smooth": False}, 0.5 * np.sqrt(2)),
        "tanh": ({"kind": "tanh", "amplitude": [1.0, 0.0], "c": 2.0, "index": 1}, 1.0),
    }
    assert set(specs) == set(config.GAMMA_KINDS)
    for name, (spec, bound) in specs.items():
        assert config.gamma_bound(spec, m) == pytest.approx(bound), name
        if not hasattr(oism, "Sine"):
            continue
        g = config.make_gamma(spec, m)
        if hasattr(g, "bound"):
            assert g.bound(m) == pytest.approx(bound), name


# ---------------------------------------------------------------------------------------------
# The command line: one line on stderr, exit 2, no traceback.


@pytest.mark.parametrize(
    "text, key",
    [
        (PAPER.read_text(encoding="utf-8").replace("mu = 2.0", "mu = \"two\""), "controller.mu"),
        (PAPER.read_text(encoding="utf-8").replace("T = 5.0", "T = [5]"), "design.T"),
        ("[design\n", None),
    ],
)
def test_cli_config_error_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, key: Any) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    assert cli.main(["run", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(p) in err
    if key:
        assert key in err
    assert not (tmp_path / "out").exists()


def test_cli_config_error_subprocess(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(PAPER.read_text(encoding="utf-8").replace("C = [[1, 0, 0], [0, 1, 0.2]]\nd", "C = [[1, 0], [0, 1]]\nd", 1),
                 encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "oism", "run", str(p)], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert "plants[1].C" in r.stderr and "(*, 3)" in r.stderr
