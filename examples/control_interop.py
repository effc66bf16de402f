"""python-control interop: plants from ``control.StateSpace``, checked against ``control.lqr``.

    pip install '.[control]'
    python examples/control_interop.py [--T T] [--dt DT]

Builds the paper's three plants as python-control state-space systems, reads them with
``oism.Plant.from_statespace``, and

1. checks that for one plant and a long horizon the finite-horizon LQ gain K(0) of oism is
   the infinite-horizon gain of ``control.lqr`` (same Q, R);
2. prints, through python-control, the frozen-time poles of each plant under its block of the
   min-max gain at t = 0, ``A_a - B_a K_a(0)``. They need not be stable: the min-max design
   weighs the plants by lambda* (plant 1 has lambda*_1 = 0 and keeps its open-loop poles) and
   promises a cost over [0, T], not a stable frozen loop (plant 3's are unstable at t = 0);
3. checks that promise on the output-feedback run: the worst achieved cost is within 2 % of
   V*.
"""

from __future__ import annotations

import argparse

import control
import numpy as np

import oism

C = [[1, 0, 0], [0, 1, 0.2]]
PLANTS = [([-1, -2, -2], 1.0), ([0.4, -0.3, -1], 1.5), ([-0.5, 0.2, -0.6], 0.8)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=float, default=5.0, help="horizon of the min-max design")
    ap.add_argument("--dt", type=float, default=1e-4)
    args = ap.parse_args()

    systems = [control.ss([[0, 1, 0], [0, 0, 1], last], [[0], [0], [b]], C, 0) for last, b in PLANTS]
    plants = [oism.Plant.from_statespace(s, d=[0, 0, 0.2]) for s in systems]
    system = oism.MultiPlant(plants, R=1.0)  # A1, A4, A5 checked
    print(system)

    # 1. one plant, long horizon: oism's K(0) against control.lqr
    s0 = systems[0]
    K_lqr, _, _ = control.lqr(s0.A, s0.B, np.eye(3), np.eye(1))
    lq = oism.finite_horizon_lq(s0.A, s0.B, np.eye(3), np.eye(1), T=30.0)
    K0, _ = lq.gain(0.0)
    rel = float(np.linalg.norm(K0 - K_lqr) / np.linalg.norm(K_lqr))
    print(f"K(0) = {K0.round(5)}, control.lqr K = {np.asarray(K_lqr).round(5)}, relative difference {rel:.1e}")
    ok = rel < 1e-6

    # 2. the min-max design; each plant's frozen loop at t = 0, through python-control
    x0 = np.array([1, 0, 0, 0.5, 0.5, 0, -1, 0.5, 0])
    des = oism.minmax_lq(system, x0, T=args.T)
    K, _ = des.gain(0.0)
    offs = system.x_offsets
    for a, s in enumerate(systems):
        Ka = K[:, offs[a]:offs[a + 1]]
        poles = control.poles(control.ss(s.A - s.B @ Ka, s.B, s.C, 0))
        print(f"plant {a + 1}: lambda*_a = {des.weights[a]:.3f}, poles of A - B K_a(0): {np.round(poles, 3)}")

    # 3. the design's promise, from outputs only
    ctrl = oism.Controller(des, dt=args.dt, q=1.0, mu=2.0)
    traj = oism.simulate(ctrl, x0, gamma=oism.Sine(1.0, 1.0), record_every=100)
    summary = traj.summary()
    print(f"output feedback: worst cost {summary['worst_cost']:.5f} against V* = {des.value:.5f}")
    ok = ok and abs(summary["worst_cost_rel_error"]) < 0.02
    print("OK" if ok else "MISMATCH")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
