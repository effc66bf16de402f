"""What recording costs in ``oism.simulate`` (issue 14: ≤ 10 % of the run at ``record_every=1``).

    python benches/bench_recording.py            # 15 alternating pairs
    python benches/bench_recording.py --runs 25

P1 (docs/method.md §6), dt = 1e-4, T = 5, in one process: runs with ``record_every=1`` and
``record_every=10**9`` alternate, each timed by wall clock and ``getrusage`` (CPU, minor page
faults). The share is (best recorded − best unrecorded) / best recorded, by wall and by CPU;
best-of because the machine is shared and the noise only ever adds time. The first recorded
run of the process is printed on its own: it faults in fresh pages for the recording.
Not a test: run it by hand and copy the figures to BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import resource
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15, help="alternating pairs (default 15)")
    args = ap.parse_args()

    import oism

    ex = oism.examples.paper()
    ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-4, q=1.0, mu=1.5)
    gamma = oism.Sine(1.0, 1.0)
    every = {"record_every=1": 1, "record_every=10**9": 10**9}
    runs: dict[str, list[tuple[float, float, int]]] = {k: [] for k in every}
    for _ in range(args.runs):
        for name, k in every.items():
            r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
            tr = oism.simulate(ctrl, ex.x0, gamma=gamma, T=5.0, record_every=k)
            t1, r1 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            runs[name].append((t1 - t0, cpu, r1.ru_minflt - r0.ru_minflt))
            del tr
    print("| run | best wall (ms) | median wall (ms) | best CPU (ms) | minor faults a run |")
    print("|---|---:|---:|---:|---|")
    for name, v in runs.items():
        walls = sorted(x[0] for x in v)
        faults = [x[2] for x in v]
        print(
            f"| {name} | {walls[0] * 1e3:.2f} | {walls[len(walls) // 2] * 1e3:.2f} | "
            f"{min(x[1] for x in v) * 1e3:.1f} | {min(faults)}–{max(faults)} |"
        )
    rec, bare = runs["record_every=1"], runs["record_every=10**9"]
    w1, w9 = min(x[0] for x in rec), min(x[0] for x in bare)
    c1, c9 = min(x[1] for x in rec), min(x[1] for x in bare)
    print(f"recording share: {(w1 - w9) / w1 * 100:.1f} % (best wall), {(c1 - c9) / c1 * 100:.1f} % (best CPU)")
    # The process's first recorded run maps fresh pages (later runs reuse the freed buffer).
    print(f"first record_every=1 run: {rec[0][0] * 1e3:.2f} ms wall, {rec[0][2]} minor faults")


if __name__ == "__main__":
    main()
