"""`oism export` / `Controller.export` (docs/embedded.md): the C export run through the oism-ffi
C ABI against `oism.simulate`, the Rust export (the firmware example's copy is current), the
header comment and the byte counts, the flash budget, and bad inputs."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Dict, List

import numpy as np
import pytest

import oism
from _systems import random_system

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "examples" / "firmware" / "src" / "controller.rs"
# Only the tests that build examples/c need the C toolchain (CI has it).
needs_cc = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                              reason="needs a C compiler and make")


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "oism", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


@pytest.fixture(scope="module")
def paper() -> oism.Controller:
    ex = oism.examples.paper()
    return oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=ex.dt, q=ex.q, mu=ex.mu)


@pytest.fixture(scope="module")
def two_plants() -> oism.Controller:
    for seed in range(50):
        try:
            system, x0 = random_system(seed, ns=[2, 3], ps=[2, 2], m=2)
            des = oism.minmax_lq(system, x0, 2.0)
            return oism.Controller(des, dt=1e-3, q=0.5, mu=float(np.abs(x0).max() * 2 + 1))
        except (oism.AssumptionError, oism.DesignError):
            continue
    raise AssertionError("no well-posed random 2-plant system in 50 seeds")


@pytest.fixture(scope="module")
def varying_d() -> oism.Controller:
    """The paper's plants with a time-varying known input (d(t) tabulated in the controller)."""
    ex = oism.examples.paper()

    def d_of(a: int):
        return lambda t: np.array([0.0, 0.05 * np.cos(t + a), 0.2 + 0.1 * np.sin(2.0 * t + a)])

    plants = [oism.Plant(p.A, p.B, p.C, Q=p.Q, G=p.G, d=d_of(a)) for a, p in enumerate(ex.system.plants)]
    des = oism.minmax_lq(oism.MultiPlant(plants, ex.system.R), ex.x0, 2.0)
    return oism.Controller(des, dt=1e-3, q=1.0, mu=2.0)


def _build_and_run(cdir: Path, tmp: Path, T: float) -> np.ndarray:
    exe = tmp / "run"
    r = subprocess.run(["make", "-s", "-C", str(ROOT / "examples" / "c"), f"CONTROLLER_DIR={cdir}", f"OUT={exe}"],
                       capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, f"make failed\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    r = subprocess.run([str(exe), repr(T)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return np.loadtxt(r.stdout.splitlines(), ndmin=2)


def _c_header(ctrl: oism.Controller, tmp: Path) -> str:
    ctrl.export(c=tmp / "probe")
    return (tmp / "probe" / "oism_controller.h").read_text()


def _compare(ctrl: oism.Controller, out: np.ndarray, T: float) -> float:
    tr = oism.simulate(ctrl, ctrl.x0, gamma=oism.Constant(0.0), T=T)
    assert out.shape == (tr.t.size, 1 + ctrl.m)
    np.testing.assert_array_equal(out[:, 0], tr.t)
    scale = np.maximum(np.abs(tr.u), np.abs(tr.u).max() * 1e-6)
    return float((np.abs(out[:, 1:] - tr.u) / scale).max())


@needs_cc
@pytest.mark.parametrize("which", ["paper", "two_plants", "varying_d"])
def test_c_run_is_oism_simulate(which: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    """`examples/c/run T` (the exported tables through the C ABI, the plants sampled exactly in C)
    prints the u of `oism.simulate(..., gamma=0)` to 1e-9 relative."""
    ctrl = request.getfixturevalue(which)
    ctrl.save(tmp_path / "ctrl.json")
    if which == "varying_d":
        assert ctrl.to_json().count('"d"') and "OISM_PLANT_D_CONSTANT 0" in _c_header(ctrl, tmp_path)
    r = _cli("export", "ctrl.json", "--c", "out_c", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "total" in r.stdout and "wrote" in r.stdout
    T = ctrl.horizon
    rel = _compare(ctrl, _build_and_run(tmp_path / "out_c", tmp_path, T), T)
    print(f"{which}: max relative |u_C - u_simulate| = {rel:.3e} over T = {T}")
    assert rel <= 1e-9


@needs_cc
def test_c_f32_export_runs_close_to_f64(paper: oism.Controller, tmp_path: Path) -> None:
    rep = paper.export(c=tmp_path / "f32", f32=True)
    assert rep["precision"] == "f32"
    src = (tmp_path / "f32" / "oism_controller.c").read_text()
    assert "const OismTablesF32 OISM_CONTROLLER" in src
    out = _build_and_run(tmp_path / "f32", tmp_path, 1.0)
    tr = oism.simulate(paper, paper.x0, gamma=oism.Constant(0.0), T=1.0)
    err = np.abs(out[:, 1:] - tr.u).max() / np.abs(tr.u).max()
    print(f"f32 C loop against the f64 simulation: max |du| / max |u| = {err:.3e}")
    assert np.isfinite(out).all() and err < 1e-2


def _header(text: str, mark: str) -> List[str]:
    lines = []
    for line in text.splitlines():
        if not line.startswith(mark):
            break
        lines.append(line[len(mark):].strip())
    return lines


def _sizes(header: List[str]) -> Dict[str, tuple]:
    out = {}
    for line in header:
        m = re.match(r"^([\w.]+)\s+(\d+) entries\s+(\d+) bytes", line)
        if m:
            out[m.group(1)] = (int(m.group(2)), int(m.group(3)))
        m = re.match(r"^total\s+(\d+) bytes", line)
        if m:
            out["total"] = (0, int(m.group(1)))
    return out


def test_header_states_the_design_and_the_sizes(paper: oism.Controller, tmp_path: Path) -> None:
    rep = paper.export(rust=tmp_path / "c.rs", c=tmp_path / "c")
    rs = (tmp_path / "c.rs").read_text()
    head = _header(rs, "//")
    design = next(line for line in head if line.startswith("design:"))
    lam = paper.design.weights
    assert f"lambda* = [{lam[0]:.6e}" in design
    assert f"V* = {paper.designed_value}" in design
    assert f"dt = {paper.dt}" in design and "T = 5" in design and "q = 1" in design and "mu = 2" in design
    sizes = _sizes(head)
    n, m = paper.n, paper.m
    K, k = paper.gain(0.0)
    rows = sizes["schedule.values"][0] // (m * (n + 1))
    assert sizes["schedule.values"] == (rows * m * (n + 1), 8 * rows * m * (n + 1))
    assert all(b == 8 * e for name, (e, b) in sizes.items() if name not in ("total", "observer.windows")
               and not name.endswith("offsets"))
    assert sizes["total"][1] == rep["total_bytes"] == sum(rep["sizes"].values())
    assert sum(b for name, (_, b) in sizes.items() if name != "total") == rep["total_bytes"]
    # Every file carries the same header: the report.
    report = rep["report"].strip().splitlines()
    assert head[:len(report)] == [x.strip() for x in report]
    for name in ("oism_controller.c", "oism_controller.h", "oism_plant.c"):
        c_head = [line.lstrip("* ").strip() for line in (tmp_path / "c" / name).read_text().splitlines()[1:]]
        assert c_head[:len(report)] == [x.strip() for x in report], name
    # The numbers read back bit for bit: the schedule's first row is K(0), k(0).
    first = re.search(r"static SCHEDULE_VALUES: \[f64; \d+\] = \[(.*?)\];", rs, re.S).group(1)
    vals = [float(x) for x in first.replace("\n", " ").split(",") if x.strip()][: m * (n + 1)]
    assert vals == K.ravel().tolist() + k.tolist()
    csrc = (tmp_path / "c" / "oism_controller.c").read_text()
    hexes = re.search(r"OISM_T_SCHEDULE_VALUES\[\d+\] = \{(.*?)\};", csrc, re.S).group(1)
    cvals = [float.fromhex(x) for x in hexes.replace("\n", " ").split(",") if x.strip()][: m * (n + 1)]
    assert cvals == vals


def test_loaded_file_says_what_it_does_not_record(paper: oism.Controller, tmp_path: Path) -> None:
    paper.save(tmp_path / "ctrl.json")
    r = _cli("export", "ctrl.json", "--rust", "c.rs", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "lambda* = not recorded" in r.stdout  # a controller file has no λ*
    assert f"V* = {paper.designed_value}" in r.stdout and "mu = 2" in r.stdout


def test_firmware_example_controller_is_current(paper: oism.Controller, tmp_path: Path) -> None:
    """examples/firmware includes the paper's f32 export; it must be what the exporter writes now."""
    fresh = tmp_path / "controller.rs"
    paper.export(rust=fresh, f32=True)
    if os.environ.get("OISM_REGENERATE"):
        shutil.copy(fresh, FIRMWARE)
    assert FIRMWARE.read_text() == fresh.read_text(), (
        "examples/firmware/src/controller.rs is out of date: run "
        "`OISM_REGENERATE=1 python -m pytest tests/test_export.py -k firmware` to regenerate it")


@needs_cc
def test_budget_coarsens_and_reports_the_cost(paper: oism.Controller, tmp_path: Path) -> None:
    full = paper.export()
    budget = (full["total_bytes"] * 7) // 10
    paper.save(tmp_path / "ctrl.json")
    r = _cli("export", "ctrl.json", "--c", "small", "--max-bytes", str(budget), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    acc = next(line for line in r.stdout.splitlines() if line.startswith("accuracy of the coarse tables"))
    figures = [float(x) for x in re.findall(r"[-+]?\d+\.\d+e[-+]?\d+", acc)]
    assert len(figures) >= 5 and all(np.isfinite(figures)), acc
    rep = paper.export(max_bytes=budget)
    co = rep["coarsening"]
    assert rep["total_bytes"] <= budget < full["total_bytes"] == co["full_bytes"]
    assert co["rows"]["schedule"][1] < co["rows"]["schedule"][0]
    a = co["accuracy"]
    assert not a["diverged"]
    for key in ("full_worst_cost", "coarse_worst_cost", "full_error", "coarse_error", "max_du"):
        assert np.isfinite(a[key]), key
    print("budget", budget, "of", full["total_bytes"], co["rows"], a)
    # The coarse tables still build and run through the C ABI.
    out = _build_and_run(tmp_path / "small", tmp_path, 0.1)
    assert np.isfinite(out).all()
    # A budget above the full size changes nothing.
    assert paper.export(max_bytes=full["total_bytes"])["coarsening"] is None


def test_bad_inputs_are_named(paper: oism.Controller, tmp_path: Path) -> None:
    with pytest.raises(oism.InvalidValueError) as e:
        paper.export(max_bytes=1000)
    assert e.value.name == "max_bytes"
    with pytest.raises(oism.InvalidValueError) as e:
        paper.export(max_bytes=0)
    assert e.value.name == "max_bytes"
    (tmp_path / "afile").write_text("x")
    with pytest.raises(oism.InvalidValueError) as e:
        paper.export(c=tmp_path / "afile")
    assert e.value.name == "path"
    with pytest.raises(TypeError):
        paper.export(rust=3.5)
    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    hier = oism.Controller(des, dt=1e-3, q=1.0, mu=2.0, gains={"observer": {"estimator": {"kind": "unit_vector"}}})
    with pytest.raises(oism.InvalidValueError) as e:
        hier.export(rust=tmp_path / "h.rs")
    assert e.value.name == "observer.injection"
    assert not (tmp_path / "h.rs").exists()
    hier.save(tmp_path / "hier.json")
    paper.save(tmp_path / "ctrl.json")
    for args in (["hier.json", "--rust", "h.rs"], ["missing.json", "--c", "d"], ["ctrl.json", "--c", "d",
                 "--max-bytes", "1000"], ["ctrl.json", "--rust", "afile/x.rs"], ["ctrl.json"],
                 ["ctrl.json", "--c", "d", "--max-bytes", "-5"]):
        r = _cli("export", *args, cwd=tmp_path)
        assert r.returncode == 2, (args, r.returncode, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 or "usage:" in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr


def test_docs_figures_are_the_exporters(paper: oism.Controller) -> None:
    """The memory table and the budget example of docs/embedded.md are what the exporter gives."""
    doc = (ROOT / "docs" / "embedded.md").read_text(encoding="utf-8")
    f64, f32 = paper.export(), paper.export(f32=True)
    rows = {m.group(1): (int(m.group(2)), int(m.group(3)))
            for m in re.finditer(r"^([\w.]+)\s+(\d+)\s+(\d+)\s", doc, re.M)}
    assert rows["total"] == (f64["total_bytes"], f32["total_bytes"])
    for name in ("schedule.values", "schedule.slopes", "beta.values", "observer.window_blocks"):
        assert rows[name] == (f64["sizes"][name], f32["sizes"][name]), name
    small = paper.export(f32=True, max_bytes=128 * 1024)["coarsening"]
    before, after = small["rows"]["schedule"]
    assert f"the schedule goes from {before} to {after} rows" in doc
    a = small["accuracy"]
    assert f"by {a['coarse_worst_cost'] / a['full_worst_cost'] - 1:.1e} relative" in doc
    assert re.search(r"\(%d\s+for the example" % f64["state_len"], doc)


def test_f32_export_measures_single_precision(paper: oism.Controller, tmp_path: Path) -> None:
    """An f32 export runs the f32 and f64 loops from x(0): on the paper's example f32 keeps the
    design (no warning); a f64 export does not measure."""
    rep = paper.export(rust=tmp_path / "p.rs", f32=True)
    chk = rep["precision_check"]
    assert chk is not None and rep["warnings"] == []
    assert chk["fallback_f32"] is None and not chk["diverged_f32"]
    assert chk["error_f32"] < 1e-3 and abs(chk["worst_cost_f32"] / chk["worst_cost_f64"] - 1) < 1e-2
    assert "f32 against f64" in rep["report"]
    assert paper.export(rust=tmp_path / "q.rs")["precision_check"] is None


def test_f32_export_that_falls_back_says_so(tmp_path: Path) -> None:
    """A system whose windows are designed for f64 rounding only: in f32 the estimator falls back
    to its prior. The export warns (OismWarning), reports it, and the CLI exits 1."""
    system, x0 = random_system(0, ns=[2, 4], ps=[1, 2], m=1)
    ctrl = oism.Controller(oism.minmax_lq(system, x0, 2.0), dt=1e-4, q=0.5,
                           mu=float(np.abs(x0).max() * 2 + 1))
    with pytest.warns(oism.OismWarning, match="falls back to its prior"):
        rep = ctrl.export(rust=tmp_path / "s.rs", f32=True)
    assert rep["precision_check"]["fallback_f32"] is not None
    assert rep["precision_check"]["fallback_f64"] is None
    assert any("WARNING" in line for line in rep["report"].splitlines())
    ctrl.save(tmp_path / "ctrl.json")
    r = _cli("export", "ctrl.json", "--rust", "s2.rs", "--f32", cwd=tmp_path)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "warning: in f32 the finite-time estimator falls back" in r.stderr
    assert (tmp_path / "s2.rs").exists()
    r = _cli("export", "ctrl.json", "--rust", "s3.rs", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
