"""The scripts of examples/: each runs (small sizes, a temporary directory) and does what its
docstring says. A new script needs its entry in SCRIPTS."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

# script -> (arguments for a run of a few seconds, what it must print)
SCRIPTS = {
    "design_simulate_plot.py": (["--dt", "1e-3", "--T", "1", "--out", "figs"], "checks: all passed"),
    "control_interop.py": (["--dt", "1e-3"], "OK"),
    "dask_sweep.py": (["--runs", "16", "--workers", "1", "--T", "0.5", "--dt", "1e-3"], "replay identical"),
    "save_for_rust.py": (["--dt", "1e-3", "--T", "1", "--out", "ctrl.json"], "same closed loop True"),
}


def test_every_script_is_run() -> None:
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(SCRIPTS)


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_script_runs(script: str, tmp_path: Path) -> None:
    args, expect = SCRIPTS[script]
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=600)
    assert r.returncode == 0, f"{script} exited {r.returncode}\n{r.stdout}\n{r.stderr}"
    assert expect in r.stdout, r.stdout
    if script == "design_simulate_plot.py":
        pngs = {p.name for p in (tmp_path / "figs").glob("*.png")}
        assert {"fig1_states.png", "fig4_error.png", "fig5_u0.png", "s_log.png", "design.png"} <= pngs
    if script == "save_for_rust.py":
        doc = json.loads((tmp_path / "ctrl.json").read_text(encoding="utf-8"))
        assert doc["format"] == "oism-controller" and doc["mu"] == 2.0
