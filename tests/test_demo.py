"""End to end: `oism demo --out DIR` and `oism run CONFIG.toml --out DIR`, in a subprocess, and
every artefact they write (PNG sizes from the header, summary.json against the API, report.md);
the notebook helpers (oism.plots, oism.frames) on a short run."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, Tuple

import numpy as np
import pytest

import oism
from oism import config, demo, frames, plots, report

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))

needs_loop = pytest.mark.skipif(not hasattr(oism, "simulate"), reason="the loop's Python API is not built in")


def run_cli(args: list[str], cwd: Path) -> Tuple[subprocess.CompletedProcess[str], float]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "oism", *args], capture_output=True, text=True, timeout=600, cwd=cwd)
    return r, time.perf_counter() - t0


def png_header(path: Path) -> Tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert head[12:16] == b"IHDR"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def check_artefacts(out: Path, des: Any, n_plants: int, stdout: str) -> Dict[str, Any]:
    """Every artefact of a run, checked against the design `des` from the API."""
    summary_path = out / "summary.json"
    assert summary_path.is_file()
    data = json.loads(summary_path.read_text(encoding="utf-8"))  # strict JSON (no NaN)

    # Figures: the paper's Figs. 1-5, |s| on a log scale and the design, all PNG of FIGSIZE_PX.
    expected = {f"fig{a}_plant{a}_states" for a in range(1, n_plants + 1)} | {"fig4_error", "fig5_u0", "s_log", "design"}
    assert set(data["figures"]) == expected
    for f in data["figures"].values():
        path = out / f["file"]
        assert path.is_file() and path.stat().st_size > 5000, path
        assert png_header(path) == plots.FIGSIZE_PX == (f["width"], f["height"]), path
        assert str(path) in stdout  # "prints where everything went"

    # Design figures agree with the API.
    d = data["design"]
    np.testing.assert_allclose(d["weights"], des.weights, atol=1e-9)
    np.testing.assert_allclose(d["costs"], des.costs, rtol=1e-9)
    assert d["value"] == pytest.approx(des.value, rel=1e-10)
    assert d["lower_bound"] == pytest.approx(des.lower_bound, rel=1e-10)
    assert d["gap"] == pytest.approx(des.gap, abs=1e-9 * max(1.0, des.value))
    assert d["lower_bound"] <= d["value"] + 1e-12
    assert sum(d["weights"]) == pytest.approx(1.0)

    # Controller gains (chosen automatically) and both runs.
    assert data["controller"]["gains"], "no gains recorded"
    runs = data["simulation"]["runs"]
    assert set(runs) == {"output_feedback", "full_state"}
    for name, s in runs.items():
        assert s, name
        if "steps" in s:
            assert s["steps"] == round(data["simulation"]["T"] / data["controller"]["dt"])
    assert data["simulation"]["rows"] <= 2 * 5000 + 2  # record_every keeps arrays small

    # The gain tables are in gains.json; every key of both files has a line in report.md's glossary.
    gains = json.loads((out / "gains.json").read_text(encoding="utf-8"))
    assert set(data["controller"]["gains"]) | set(data["controller"]["gains_in_file"]) == set(gains)
    assert report.missing_glossary(data) == [] and report.missing_glossary({"controller": {"gains": gains}}) == []

    # report.md embeds every figure.
    md = (out / "report.md").read_text(encoding="utf-8")
    for f in data["figures"].values():
        assert f"]({f['file']})" in md
    assert f"{des.value:.8f}" in md
    return data


@needs_loop
def test_demo_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "demo out"
    r, wall = run_cli(["demo", "--out", str(out), "--dt", "1e-4"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    text = r.stdout
    for words in ("lambda*", "h(lambda*)", "V*", "certified gap", "gains", "output feedback", "full state", "wrote"):
        assert words in text, words
    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    data = check_artefacts(out, des, 3, text)
    assert data["config"] is None
    assert data["controller"]["dt"] == 1e-4
    assert data["simulation"]["T"] == pytest.approx(5.0)
    # The §6 figures (spec): λ* ≈ (0, 0.431, 0.569), V* ≈ 2.5815.
    np.testing.assert_allclose(data["design"]["weights"], [0.0, 0.431, 0.569], atol=1e-3)
    assert data["design"]["value"] == pytest.approx(2.5815, abs=1e-4)
    assert not list(tmp_path.glob("oism-demo"))  # --out honoured, nothing in the cwd
    print(f"oism demo wall time: {wall:.2f} s")  # pytest -s shows it


@needs_loop
@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_run_example_config(tmp_path: Path, path: Path) -> None:
    out = tmp_path / "out"
    r, wall = run_cli(["run", str(path), "--out", str(out)], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    cfg = config.load(path)
    des = oism.minmax_lq(cfg.system(), cfg.x0, cfg.T, cfg.tol)
    data = check_artefacts(out, des, cfg.N, r.stdout)
    assert data["config"] == str(path)
    assert data["system"]["N"] == cfg.N and data["system"]["m"] == cfg.m
    print(f"oism run {path.name}: {wall:.2f} s")


@needs_loop
def test_run_default_out_dir_is_relative_to_the_config(tmp_path: Path) -> None:
    text = (ROOT / "examples" / "paper.toml").read_text(encoding="utf-8")
    assert 'figures = "all"' in text and "full_state = true" in text
    text = text.replace('figures = "all"', 'dir = "results"\nfigures = ["s"]')
    text = text.replace("full_state = true", "full_state = false\nT = 0.5")
    cfg_dir = tmp_path / "cfgs"
    cfg_dir.mkdir()
    p = cfg_dir / "short.toml"
    p.write_text(text, encoding="utf-8")
    r, _ = run_cli(["run", str(p)], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = cfg_dir / "results"
    data = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert set(data["figures"]) == {"s_log"}
    assert set(data["simulation"]["runs"]) == {"output_feedback"}
    assert (out / "s_log.png").is_file() and (out / "report.md").is_file()


# ---------------------------------------------------------------------------------------------
# Notebook helpers on a short run.


@pytest.fixture(scope="module")
def short_run() -> Tuple[Any, Any, Any]:
    if not hasattr(oism, "simulate"):
        pytest.skip("the loop's Python API is not built in")
    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    ctrl = oism.Controller(des, dt=1e-3, q=1.0, mu=2.0)
    traj = oism.simulate(ctrl, ex.x0, gamma=oism.Sine(1.0, 1.0), T=0.5, record_every=5)
    return ex, des, traj


def test_trajectory_columns_and_frame(short_run: Tuple[Any, Any, Any]) -> None:
    ex, _, traj = short_run
    cols = frames.trajectory_columns(traj, ex.system)
    rows = len(traj.t)
    assert all(v.shape == (rows,) for v in cols.values())
    assert list(cols)[:2] == ["t", "x1_1"]
    assert {"x3_3", "x_hat2_1", "y3_2", "u_1", "u0_1", "u1_1", "s_1", "u0_true_1", "gamma_1"} <= set(cols)
    np.testing.assert_array_equal(cols["x2_1"], np.asarray(traj.x)[:, 3])
    np.testing.assert_array_equal(cols["y2_2"], np.asarray(traj.y)[:, 3])
    pd = pytest.importorskip("pandas")
    df = frames.trajectory_frame(traj, ex.system)
    assert isinstance(df, pd.DataFrame) and df.index.name == "t" and len(df) == rows
    np.testing.assert_array_equal(df["x_hat1_3"].to_numpy(), np.asarray(traj.x_hat)[:, 2])
    flat = frames.trajectory_frame(traj, index=None)  # no offsets: one block
    assert "x1_9" in flat and "t" in flat


def test_plot_helpers(short_run: Tuple[Any, Any, Any], tmp_path: Path) -> None:
    ex, des, traj = short_run
    figs = {
        "traj": plots.plot_trajectory(traj, system=ex.system, pyplot=False),
        "design": plots.plot_design(des, pyplot=False),
        "states": plots.fig_states(traj, 2, system=ex.system, pyplot=False),
        "error": plots.fig_error(traj, system=ex.system, pyplot=False),
        "u0": plots.fig_u0(traj, pyplot=False),
        "s": plots.fig_s(traj, pyplot=False),
    }
    for name, fig in figs.items():
        path = plots.save(fig, tmp_path / f"{name}.png")
        assert report.png_size(path) == plots.FIGSIZE_PX, name
    # A row per state component and one for ‖x − x̂‖ (log), each with its zoom on the transient.
    assert len(figs["states"].axes) == 2 * (3 + 1) and len(figs["error"].axes) == 2 * 3
    # Plain arrays with the same attributes work too (duck typing; no pyclass needed).
    fake = type("T", (), {k: np.asarray(getattr(traj, k)) for k in ("t", "x", "x_hat", "u", "u0", "s", "gamma", "u0_true", "y")})()
    plots.plot_trajectory(fake, system=ex.system, pyplot=False)


def test_summary_json_is_strict() -> None:
    assert report.jsonable({"a": np.array([1.0, np.nan]), "b": np.float32(2.0), "c": (np.int64(3), float("inf"))}) == {
        "a": [1.0, None],
        "b": 2.0,
        "c": [3, None],
    }


# ---------------------------------------------------------------------------------------------
# Gain overrides in a config reach oism.Controller; a refused one names its key.


def _paper_with_gains(tmp_path: Path, gains: str) -> Path:
    text = (ROOT / "examples" / "paper.toml").read_text(encoding="utf-8")
    assert 'gains = "auto"\n' in text
    text = text.replace('gains = "auto"\n', "")
    text = text.replace("[gamma]", f"[controller.gains]\n{gains}\n\n[gamma]")
    text = text.replace("full_state = true", "full_state = false\nT = 0.2")
    p = tmp_path / "g.toml"
    p.write_text(text, encoding="utf-8")
    return p


@needs_loop
def test_gain_overrides(tmp_path: Path) -> None:
    p = _paper_with_gains(tmp_path, 'observer.tau = 0.005\nobserver.estimator = { kind = "unit_vector", M = 5.0 }\n'
                                    'sliding.beta = { c0 = 2.0, c1 = 3.0, rate = 1.0 }')
    cfg = config.load(p)
    assert cfg.gains == {"observer": {"tau": 0.005, "estimator": {"kind": "unit_vector", "M": 5.0}},
                         "sliding": {"beta": {"c0": 2.0, "c1": 3.0, "rate": 1.0}}}
    data = demo.execute(cfg, None, out=io.StringIO())
    g = data["controller"]["gains"]  # summary.json: the flat view (GainsReport.flat)
    assert g["tau"] == 0.005 and g["m"] == [{"constant": 5.0}]
    assert g["beta"] == {"exp": {"c0": 2.0, "c1": 3.0, "rate": 1.0}}
    assert data["controller"]["gains_mode"] == "overrides"


@needs_loop
@pytest.mark.parametrize(
    "gains, key",
    [("observer.tau = -1.0", "controller.gains.observer.tau"),
     ('observer.estimator.kind = "foo"', "controller.gains.observer"),
     ("observer.L = [[0, 0], [0, 0]]", "controller.gains.observer.L"), ("tauu = 1.0", "controller.gains")],
)
def test_refused_gain_override_names_the_key(tmp_path: Path, gains: str, key: str) -> None:
    p = _paper_with_gains(tmp_path, gains)
    r, _ = run_cli(["run", str(p), "--out", str(tmp_path / "out")], cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0
    assert f": {key}" in r.stderr
