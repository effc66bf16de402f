"""Save a tuned controller from Python and run it from Rust, without Python.

    python examples/save_for_rust.py [--out ctrl.json] [--dt DT]
    cargo run --release -p oism-design --example run_saved -- ctrl.json

Designs and tunes the paper's example (q = 1, mu = 2, the same as the Rust example's
``--write-example``), saves it as JSON (format ``oism-controller`` v1: the gain schedule, the
observer and OISM gains, the LQ weights and the designed costs, the nominal x(0)), and checks
that the file loads back to a controller that runs the same closed loop.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import oism


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("ctrl.json"))
    ap.add_argument("--dt", type=float, default=1e-4)
    ap.add_argument("--T", type=float, default=None, help="horizon of the check run (default: the design's)")
    args = ap.parse_args()

    ex = oism.examples.paper()
    ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=args.dt, q=ex.q, mu=ex.mu)
    ctrl.save(args.out)
    doc = json.loads(args.out.read_text(encoding="utf-8"))
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e3:.0f} kB, format {doc['format']} v{doc['version']})")

    back = oism.Controller.load(args.out)
    a = oism.simulate(ctrl, ex.x0, gamma=ex.gamma, T=args.T, record_every=100)
    b = oism.simulate(back, ex.x0, gamma=ex.gamma, T=args.T, record_every=100)
    same = bool(np.array_equal(a.x, b.x))
    print(f"reloaded controller: same closed loop {same}; worst cost {b.summary()['worst_cost']:.6f}")
    print(f"run it from Rust: cargo run --release -p oism-design --example run_saved -- {args.out}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
