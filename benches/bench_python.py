"""``oism.simulate`` against the same loop in plain numpy (benches/numpy_loop.py), same run.

    source .venv/bin/activate && python benches/bench_python.py [--T 5] [--dt 1e-4] [--repeat 5]

The example of docs/method.md §6 with the documented defaults (``oism.Controller(des, dt, q=1.0, mu=2.0)``, γ = sin t,
x(0) of §6, x̃(0) = 0). Both loops are timed in this process (best of --repeat for oism, one
numpy run — it is the slow one), and the ratio printed. The trajectories must agree: not bit
for bit (the switching makes that meaningless), but in the invariants and bounds of docs/method.md §5 —
s(0) = 0 exactly, max |s| of order β·dt, the settled estimation error — and within a tolerance
of each other. Exits non-zero if a check fails. Target (issue 5): ratio ≥ 100.

External anchor (issue 14): opensmc 2.0.0 (PyPI, ``pip install 'oism[bench]'`` or
``pip install opensmc==2.0.0``), measured in the same run on its own example — a classical
sliding-mode controller (linear surface c = 10, constant-rate reaching k = 10) on its 2-state
double integrator, its fixed-step ``Simulator`` at the same dt and T, Euler and RK4. It cannot
express the multi-plant loop (one plant, full state, no observer, no min-max gains): the rates
compare simulators of a sliding-mode loop, not the same problem. Skipped with a message when
opensmc is not installed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from numpy_loop import simulate_numpy  # noqa: E402

import oism  # noqa: E402


def opensmc_anchor(dt: float, T: float) -> dict[str, float] | None:
    """Samples/s of opensmc's own double-integrator example (Euler, RK4), or None if absent."""
    try:
        from opensmc.controllers import ClassicalSMC
        from opensmc.plants import DoubleIntegrator
        from opensmc.reaching import ConstantRate
        from opensmc.simulator import Simulator
        from opensmc.surfaces import LinearSurface
    except ImportError:
        return None
    rates = {}
    for method in ("euler", "rk4"):
        ctrl = ClassicalSMC(surface=LinearSurface(c=10.0), reaching=ConstantRate(k=10.0))
        sim = Simulator(dt=dt, T=T, method=method)
        t0 = time.perf_counter()
        res = sim.run(ctrl, DoubleIntegrator(), ref_fn=lambda t: np.array([1.0, 0.0]), x0=np.zeros(2))
        rates[method] = len(res["t"]) / (time.perf_counter() - t0)
    return rates


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=float, default=5.0, help="horizon (default 5)")
    ap.add_argument("--dt", type=float, default=1e-4, help="sample time (default 1e-4)")
    ap.add_argument("--repeat", type=int, default=5, help="oism runs (best is kept)")
    ap.add_argument(
        "--record-every", type=int, default=10, help="recording decimation of both loops (default 10)"
    )
    args = ap.parse_args()

    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, x0=ex.x0, T=ex.T, tol=1e-9)
    ctrl = oism.Controller(des, dt=args.dt, q=1.0, mu=2.0)
    cfg = json.loads(ctrl.to_json())
    x0 = np.asarray(ex.x0, float)
    steps = int(round(args.T / args.dt)) + 1

    best = float("inf")
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        tr = oism.simulate(
            ctrl, x0, gamma=oism.Sine(1.0, 1.0), T=args.T, record_every=args.record_every
        )
        best = min(best, time.perf_counter() - t0)
    print(f"samples            {steps} (recorded every {args.record_every})")
    print(f"oism.simulate      {best * 1e3:9.2f} ms  ({steps / best / 1e6:.2f} M samples/s)")
    anchor = opensmc_anchor(args.dt, args.T)
    if anchor is None:
        print("opensmc            not installed (pip install opensmc==2.0.0): external anchor skipped")
    else:
        for method, rate in anchor.items():
            print(
                f"opensmc 2.0.0 {method:5s} {rate / 1e3:9.1f} k samples/s (2-state double integrator, "
                f"its own example); oism is {steps / best / rate:.0f}x on the 9-state 3-plant loop"
            )
        print("  (opensmc cannot express the multi-plant loop: one plant, full state, no observer)")
    t0 = time.perf_counter()
    try:
        ref = simulate_numpy(cfg, x0, gamma=(1.0, 1.0, 0.0), T=args.T, record_every=args.record_every)
    except NotImplementedError as e:
        print(f"numpy loop         not run: {e}")
        return 0
    t_np = time.perf_counter() - t0
    ratio = t_np / best
    print(f"numpy loop         {t_np * 1e3:9.2f} ms  ({steps / t_np / 1e3:.1f} k samples/s)")
    print(f"ratio              {ratio:9.1f}x  (target >= 100x)")

    # Agreement: invariants and bounds, then closeness.
    x, xh, s = np.asarray(tr.x), np.asarray(tr.x_hat), np.asarray(tr.s)
    rx, rxh, rs = ref["x"], ref["x_hat"], ref["s"]
    summ = tr.summary()
    beta_dt = summ["max_beta_dt"]
    xmax = np.abs(x).max()
    settle = np.asarray(tr.t) >= 0.5 * args.T
    err_o = np.linalg.norm(x - xh, axis=1)[settle].max()
    err_n = np.linalg.norm(rx - rxh, axis=1)[settle].max()
    dev = np.abs(x - rx).max() / xmax
    checks = [
        ("same samples", x.shape == rx.shape and np.allclose(tr.t, ref["t"])),
        ("s(0) = 0 exactly (both)", s[0, 0] == 0.0 and rs[0, 0] == 0.0),
        ("max|s| <= 2 beta dt over every sample (oism)", summ["max_abs_s"] <= 2 * beta_dt),
        ("max|s| <= 2 beta dt over the recorded samples (numpy)", np.abs(rs).max() <= 2 * beta_dt),
        ("settled |x - x_hat| <= 5% max|x| (both)", max(err_o, err_n) <= 0.05 * xmax),
        ("settled errors within 2x of each other", max(err_o, err_n) <= 2 * min(err_o, err_n) + 1e-12),
        ("max|x_oism - x_numpy| <= 1e-2 max|x|", dev <= 1e-2),
        ("not diverged", not tr.diverged),
    ]
    print(
        f"max|s|: oism {summ['max_abs_s']:.3e} (all samples), {np.abs(s).max():.3e} (recorded), "
        f"numpy {np.abs(rs).max():.3e} (recorded); beta dt {beta_dt:.3e}"
    )
    print(f"settled |x - x_hat|: oism {err_o:.3e}, numpy {err_n:.3e}; max|x| {xmax:.3f}")
    print(f"max|x_oism - x_numpy| / max|x| = {dev:.2e}")
    ok = True
    for name, passed in checks:
        print(f"  [{'ok' if passed else 'FAIL'}] {name}")
        ok &= bool(passed)
    if ratio < 100:
        print("  [miss] ratio below the 100x target")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
