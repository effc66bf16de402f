"""A seeded Monte-Carlo robustness sweep on a Dask cluster, and a replay of its worst run.

    pip install '.[dask]'
    python examples/dask_sweep.py [--runs N] [--workers W] [--T T] [--dt DT]

Starts a local Dask cluster (replace it by ``Client("tcp://scheduler:8786")`` for a real one),
runs N closed-loop simulations of the paper's example from x(0) drawn in the A3 ball
|x_a(0)| <= mu and gamma drawn as random sums of sines with |gamma| <= q (A2), prints the
quantiles, and replays the worst run locally: a sweep row depends only on (seed, run_id), so
the replay gives the same numbers whatever the backend.
"""

from __future__ import annotations

import argparse

from dask.distributed import Client, LocalCluster

import oism


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--T", type=float, default=None, help="simulated horizon (default: the design's)")
    ap.add_argument("--dt", type=float, default=1e-4)
    args = ap.parse_args()

    ex = oism.examples.paper()
    ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=args.dt, q=ex.q, mu=ex.mu)
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        res = oism.sweep(ctrl, n=args.runs, seed=7, x0=oism.Ball(ex.mu), gamma=oism.RandomSines(ex.q),
                         T=args.T, backend="dask", client=client, progress=False)
    summary = res.summary()
    print(summary)
    worst = summary.worst["worst_cost"][0]
    traj = oism.replay(ctrl, res, worst.run_id)
    again = traj.summary()["worst_cost"]
    print(f"replayed run {worst.run_id}: worst cost {again:.6f} (sweep: {worst.value:.6f})")
    same = again == worst.value
    print("replay identical" if same else "replay DIFFERS")
    return 0 if same and summary.n_diverged == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
