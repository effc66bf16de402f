"""Design -> simulate -> plot: the paper's example (Bejarano, Poznyak & Fridman, ACC 2007) end
to end from Python.

    python examples/design_simulate_plot.py [--out DIR] [--dt DT] [--T T]

Designs the min-max LQ control for the three plants, tunes the output integral sliding mode
controller (q = 1, mu = 2), runs the sampled closed loop from outputs only against
gamma(t) = sin t, prints the design's promises against what the run achieved, and writes the
paper's figures (PNG) to DIR (default ./oism-example).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import oism
import oism.plots


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("oism-example"))
    ap.add_argument("--dt", type=float, default=None, help="sample time (default: the example's, 1e-4)")
    ap.add_argument("--T", type=float, default=None, help="simulated horizon (default: the design's, 5)")
    args = ap.parse_args()

    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    print(f"lambda* = {des.weights.round(4)}, V* = {des.value:.6f} (certified gap {des.gap:.1e})")

    ctrl = oism.Controller(des, dt=args.dt or ex.dt, q=ex.q, mu=ex.mu)
    observer = ctrl.gains["observer"]
    print(f"gains: t_c = {observer['estimator']['t_c']:.4g} s, tau = {observer['tau']:.3g}")
    rec = max(1, round(0.001 / ctrl.dt))  # about one row per millisecond
    traj = oism.simulate(ctrl, ex.x0, gamma=ex.gamma, T=args.T, record_every=rec)
    full = oism.simulate(ctrl, ex.x0, gamma=ex.gamma, T=args.T, full_state=True, record_every=rec)
    s = traj.summary()
    print(f"|x - x_hat| after t_c: {s['converged_error']:.2e}; max|s| = {s['max_abs_s']:.2e} "
          f"(beta*dt = {s['max_beta_dt']:.2e}); worst cost {s['worst_cost']:.6f}")
    broken = [c["name"] for c in s["checks"] if c["passed"] is False]
    print("checks:", "all passed" if not broken else f"FAILED {broken}")

    args.out.mkdir(parents=True, exist_ok=True)
    P = oism.plots
    figures = {f"fig{a + 1}_states": P.fig_states(traj, a, system=ex.system) for a in range(ex.system.N)}
    figures.update(
        fig4_error=P.fig_error(traj, system=ex.system),  # the third component of x - x_hat
        fig5_u0=P.fig_u0(traj, full),  # u0(x) with the full state against u0(x_hat)
        s_log=P.fig_s(traj),
        design=P.fig_design(des),
        overview=P.plot_trajectory(traj, system=ex.system),
    )
    for stem, fig in figures.items():
        P.save(fig, args.out / f"{stem}.png")
    print(f"figures in {args.out}/")
    return 1 if broken else 0


if __name__ == "__main__":
    raise SystemExit(main())
