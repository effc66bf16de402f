"""The oism command line."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

import oism
from oism import cli, demo


def test_demo_report(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["demo", "--design-only"]) == 0
    out = capsys.readouterr().out
    assert "lambda*" in out and "0.4311" in out and "0.5688" in out
    assert "V*          : 2.5814" in out
    assert "certified gap" in out


def test_design_report_is_reusable() -> None:
    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    text = demo.design_report(ex, des)
    assert "N = 3 plants" in text


def test_no_command_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main([]) == 2
    assert "demo" in capsys.readouterr().out


def test_oism_errors_exit_1(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["demo", "--max-iterations", "1"]) == 1
    assert "DesignError" in capsys.readouterr().err


@pytest.mark.parametrize("module", ["oism", "oism.cli"])
def test_module_entry_point(module: str) -> None:
    r = subprocess.run([sys.executable, "-m", module, "demo", "--design-only"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "lambda*" in r.stdout


def test_console_script() -> None:
    exe = shutil.which("oism")
    if exe is None:
        pytest.skip("the `oism` console script is not on PATH")
    r = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "oism" in r.stdout


@pytest.mark.parametrize("kind", ["file", "under_file", "proc", "read_only"])
def test_bad_out_fails_at_once_with_one_line(
    kind: str, tmp_path: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The output directory is checked before any work: one line, exit 2, nothing designed.
    import os
    from pathlib import Path

    base = Path(str(tmp_path))
    f = base / "a_file"
    f.write_text("x")
    ro = base / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    out = {"file": f, "under_file": f / "sub", "proc": Path("/proc/nope"), "read_only": ro / "sub"}[kind]
    if kind == "read_only" and os.access(ro, os.W_OK):
        pytest.skip("running as a user that can write to a 0o500 directory (root)")
    called = []
    monkeypatch.setattr(demo, "execute", lambda *a, **k: called.append(1))
    assert cli.main(["demo", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and str(out.parent if kind != "file" else out) in err[0], err
    assert not called
    cfg = base / "c.toml"
    shutil.copy(Path(__file__).parent.parent / "examples" / "paper.toml", cfg)
    assert cli.main(["run", str(cfg), "--out", str(out)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1 and not called
