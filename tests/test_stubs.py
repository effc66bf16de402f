"""The type stubs of the extension module match it (mypy.stubtest), and the package
type-checks against them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mypy")


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=600)


def test_stubtest() -> None:
    # The allowlist: the test hooks, present only in a `--features test-hooks` build.
    allow = str(Path(__file__).with_name("stubtest-allowlist.txt"))
    r = _run("mypy.stubtest", "oism._oism", "--allowlist", allow, "--ignore-unused-allowlist")
    assert r.returncode == 0, r.stdout + r.stderr


def test_mypy_on_the_package() -> None:
    # By module name, so it checks the installed package (wheel or editable) with its stubs.
    r = _run("mypy", "--no-error-summary", "-p", "oism")
    assert r.returncode == 0, r.stdout + r.stderr
