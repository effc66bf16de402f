"""Output feedback that delivers the design (docs/observer.md): the run's own checks, output
noise, the t_c and noise options, and the CLI's WARNING lines with exit status 3.

The suite of 32 random systems (l = 1..4) is asserted in Rust
(crates/oism-design/tests/output_feedback.rs); here the same promises through the Python API.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import oism


@pytest.fixture(scope="module")
def des() -> oism.MinMaxDesign:
    ex = oism.examples.paper()
    return oism.minmax_lq(ex.system, ex.x0, ex.T)


@pytest.fixture(scope="module")
def ctrl(des: oism.MinMaxDesign) -> oism.Controller:
    return oism.Controller(des, dt=1e-4, q=1.0, mu=1.5)


def _checks(traj: oism.Trajectory) -> dict:
    return {c["name"]: c for c in traj.summary()["checks"]}


def test_p1_meets_every_promise_over_the_whole_run(ctrl: oism.Controller, des: oism.MinMaxDesign) -> None:
    traj = oism.simulate(ctrl, des.x0, gamma=oism.Sine(1.0, 1.0))
    s = traj.summary()
    checks = _checks(traj)
    assert set(checks) >= {"estimate_converged", "sliding_kept", "cost", "gamma_within_q", "x0_within_mu",
                           "horizon_within_design"}
    assert all(c["passed"] is True for c in checks.values()), checks
    t_c = ctrl.gains["observer"]["estimator"]["t_c"]
    # 1. never worse than the prior, at t = 0 and against 2 b(t) throughout.
    assert s["initial_error"] <= s["prior_error"]
    assert s["max_error_over_bound"] <= 1.0
    # 2. converged by the designed t_c ≤ 0.05 T.
    assert s["t_c"] == pytest.approx(t_c) and s["t_c_designed"] and t_c <= 0.05 * 5.0
    assert s["converged_error"] <= 0.01 * s["max_state"]
    e = np.linalg.norm(np.asarray(traj.x) - np.asarray(traj.x_hat), axis=1)
    t = np.asarray(traj.t)
    assert e[t >= t_c - 1e-12].max() <= 0.01 * np.linalg.norm(traj.x, axis=1).max()
    # 3. slides from t = 0.
    assert np.asarray(traj.s)[0, 0] == 0.0
    assert s["min_sliding_margin"] > 0 and s["max_abs_s"] <= 5 * s["max_beta_dt"]
    # 4. delivers the design, and matches the full-state run.
    fs = oism.simulate(ctrl, des.x0, gamma=oism.Sine(1.0, 1.0), full_state=True).summary()
    assert s["worst_cost"] <= 1.02 * des.value and s["worst_cost"] <= 1.02 * fs["worst_cost"]
    assert _checks_dict(fs)["estimate_converged"]["passed"] is None  # no estimate in a full-state run


def _checks_dict(summary: dict) -> dict:
    return {c["name"]: c for c in summary["checks"]}


def test_a_broken_assumption_fails_its_check(ctrl: oism.Controller, des: oism.MinMaxDesign) -> None:
    # |γ| = 3 > q = 1 (A2 broken) and x(0) far outside μ (A3 broken), from another x(0).
    x0 = np.asarray(des.x0) * 3.0
    traj = oism.simulate(ctrl, x0, gamma=oism.Constant(3.0), T=1.0)
    checks = _checks(traj)
    assert checks["gamma_within_q"]["passed"] is False and checks["gamma_within_q"]["value"] == pytest.approx(3.0)
    assert checks["x0_within_mu"]["passed"] is False
    assert checks["cost"]["passed"] is None  # not the design's x(0) nor its horizon
    assert checks["horizon_within_design"]["passed"] is True


def test_output_noise_is_seeded_and_checked(ctrl: oism.Controller, des: oism.MinMaxDesign) -> None:
    a = oism.simulate(ctrl, des.x0, T=0.2, noise=1e-6, noise_seed=1)
    b = oism.simulate(ctrl, des.x0, T=0.2, noise=1e-6, noise_seed=1)
    c = oism.simulate(ctrl, des.x0, T=0.2, noise=1e-6, noise_seed=2)
    clean = oism.simulate(ctrl, des.x0, T=0.2)
    np.testing.assert_array_equal(a.u, b.u)
    assert not np.array_equal(a.u, c.u)
    # The controller saw the noise (the recorded y is what it saw).
    assert not np.array_equal(a.u, clean.u)
    sa = a.summary()
    assert sa["max_error_over_bound"] <= 1.0 and sa["min_sliding_margin"] > 0
    with pytest.raises(oism.InvalidValueError):
        oism.simulate(ctrl, des.x0, T=0.2, noise=-1.0)
    with pytest.raises(oism.InvalidValueError):
        oism.simulate(ctrl, des.x0, T=0.2, noise=float("nan"))


def test_t_c_and_noise_are_designed_and_overridable(des: oism.MinMaxDesign) -> None:
    def finite_time(**params: float) -> dict:
        return {"observer": {"estimator": {"kind": "finite_time", **params}}}

    quiet = oism.Controller(des, dt=1e-4, q=1.0, mu=1.5).gains
    with pytest.warns(oism.ConditioningWarning, match="miss its target"):
        noisy = oism.Controller(des, dt=1e-4, q=1.0, mu=1.5, gains=finite_time(noise=1e-3)).gains
    (qe, qd), (ne, nd) = ((g["observer"]["estimator"], g["diagnostics"]) for g in (quiet, noisy))
    assert ne["noise"] == 1e-3 and nd["predicted_error"] > qd["predicted_error"]
    assert nd["t_c_meets_target"] is False and nd["warnings"]
    assert ne["t_c"] >= qe["t_c"]
    assert qd["t_c_meets_target"] and "shortest" in qd["t_c_rule"]
    given = oism.Controller(des, dt=1e-4, q=1.0, mu=1.5, gains=finite_time(t_c=0.03)).gains
    assert given["observer"]["estimator"]["t_c"] == pytest.approx(0.03) and "t_c" in given["diagnostics"]["overridden"]
    assert given["diagnostics"]["windows"][-1]["t"] == pytest.approx(0.03)
    for bad in (finite_time(t_c=-1.0), finite_time(t_c=10.0), finite_time(noise=-1e-3)):
        with pytest.raises(oism.InvalidValueError):
            oism.Controller(des, dt=1e-4, q=1.0, mu=1.5, gains=bad)
    # The paper's scheme stays available and designs no t_c.
    paper = oism.Controller(des, dt=1e-4, gains="paper").gains
    assert paper["observer"]["estimator"]["kind"] == "unit_vector" and paper["diagnostics"]["t_c"] == 0.0


def test_cli_warns_and_exits_3_when_a_check_fails(tmp_path: Path) -> None:
    cfg = tmp_path / "broken.toml"
    paper = (Path(__file__).resolve().parents[1] / "examples" / "paper.toml").read_text()
    # The paper's own scheme (first-order filter, constant gains): its estimate does not settle
    # to 1 % within 0.05 T on §6, which the run must say.
    assert 'gains = "auto"' in paper
    cfg.write_text(paper.replace('gains = "auto"', 'gains = "paper"', 1))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "oism", "run", str(cfg), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 3, (r.stdout, r.stderr)
    warnings = [line for line in r.stderr.splitlines() if line.startswith("WARNING:")]
    assert any("estimate_converged failed" in w for w in warnings), r.stderr
    assert "finished" in r.stdout and "failed check" in r.stdout and "done" not in r.stdout.splitlines()[-1]
    report = (out / "report.md").read_text()
    head = report.split("System:")[0]
    assert "## Warnings" in head and "estimate_converged" in head
    help_text = subprocess.run([sys.executable, "-m", "oism", "--help"], capture_output=True, text=True).stdout
    assert "3 a run finished but failed a check" in " ".join(help_text.split())


def _find_windows(node):  # type: ignore[no-untyped-def]
    if isinstance(node, dict):
        if "windows" in node and isinstance(node["windows"], list):
            return node["windows"]
        for v in node.values():
            found = _find_windows(v)
            if found is not None:
                return found
    elif isinstance(node, list):
        for v in node:
            found = _find_windows(v)
            if found is not None:
                return found
    return None


def test_hostile_windows_in_a_saved_controller_are_named_errors(ctrl: oism.Controller) -> None:
    import json

    def unsealed() -> Any:
        # Without its checksum (a version-1 document), so that the field checks are reached.
        doc = json.loads(ctrl.to_json())
        del doc["checksum"]
        doc["version"] = 1
        return doc

    doc = unsealed()
    assert _find_windows(doc), "the saved controller carries its windows"
    for change in (
        {"window": 10**12, "spacing": 1},       # would allocate 1e12 points
        {"window": 7, "spacing": 2},            # not a multiple
        {"window": 0, "spacing": 0},
        {"residual_tol": -1.0},
        {"floor": float("nan")},
    ):
        bad = unsealed()
        wins = _find_windows(bad)
        wins[-1].update(change)
        with pytest.raises(oism.InvalidValueError):
            oism.Controller.from_json(json.dumps(bad))
    bad = unsealed()
    wins = _find_windows(bad)
    wins.reverse()  # not lengthening
    with pytest.raises(oism.InvalidValueError):
        oism.Controller.from_json(json.dumps(bad))
    # ∞ tolerances are written as null and read back.
    again = oism.Controller.from_json(ctrl.to_json())
    assert again.gains["observer"]["estimator"]["t_c"] == ctrl.gains["observer"]["estimator"]["t_c"]
