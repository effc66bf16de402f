"""End to end: ``oism demo`` (the paper's example, docs/method.md §6) and ``oism run CONFIG.toml``.

Both go through :func:`execute`, in the order of Bejarano, Poznyak & Fridman (ACC 2007):

1. the min-max LQ design (docs/method.md §4; the paper's eqs. (5), (50)–(53)): λ*, h(λ*), V* and the
   certified gap ``J − D``;
2. the controller with automatic gains (:class:`oism.Controller`, ``gains="auto"``): L and the
   bound κ e^{−ηt} r_0 on the observer error (eq. (24)), β(t) (eq. (14)), M_k(t) (eq. (36)), τ;
3. an output-feedback closed-loop run (observer + output integral sliding mode + u0(x̂)) and a
   full-state one (u0(x), the baseline of the paper's Fig. 5);
4. the artefacts of :mod:`oism.report`: PNG figures (:mod:`oism.plots`), ``summary.json`` and
   ``report.md``.

:func:`design_report` (plain text of a design) is reused by both commands.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, TextIO

import numpy as np

from . import _oism
from ._errors import ConfigError, InvalidValueError, ShapeError
from .examples import paper

__all__ = [
    "add_arguments",
    "add_run_arguments",
    "design_report",
    "gains_report",
    "execute",
    "run",
    "run_config",
    "DEFAULT_OUT",
    "TARGET_ROWS",
]

#: Default output folder of ``oism demo`` (relative to the working directory).
DEFAULT_OUT = "oism-demo"
#: ``record_every`` is chosen to keep about this many recorded samples per run.
TARGET_ROWS = 5000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``oism demo``."""
    parser.add_argument("--out", type=Path, default=Path(DEFAULT_OUT), metavar="DIR",
                        help=f"folder for the figures, summary.json and report.md (default ./{DEFAULT_OUT})")
    parser.add_argument("--dt", type=float, default=1e-4, help="sample time of the loop (default 1e-4)")
    parser.add_argument("--T", type=float, default=None, dest="T_sim", metavar="T",
                        help="simulated horizon (default: the design horizon, 5)")
    parser.add_argument("--record-every", type=int, default=None, metavar="K",
                        help=f"record every K-th sample (default: about {TARGET_ROWS} rows per run)")
    parser.add_argument("--design-only", action="store_true", help="only the design: no loop, no files")
    parser.add_argument("--tol", type=float, default=1e-9, help="relative gap target of the min-max (default 1e-9)")
    parser.add_argument("--grid", type=int, default=None, help="grid steps of the gain schedule (default: chosen from the dynamics)")
    parser.add_argument("--max-iterations", type=int, default=100, help="most Riccati solves (default 100)")


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``oism run``."""
    parser.add_argument("config", type=Path, metavar="CONFIG.toml", help="run configuration (format: docs/config.md)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output folder (default: output.dir of the config, else a folder named after it)")


def _fmt(v: np.ndarray, digits: int = 6) -> str:
    return "[" + ", ".join(f"{x:.{digits}f}" for x in np.asarray(v, dtype=float).ravel()) + "]"


def design_report(example: Any, design: _oism.MinMaxDesign, title: Optional[str] = None) -> str:
    """A plain-text summary of a min-max design (docs/method.md §4): λ*, h(λ*), V*, the lower bound and
    the certified gap.

    Parameters
    ----------
    example
        Anything with ``.system`` (a :class:`oism.MultiPlant`) and ``.T`` — an
        :class:`oism.examples.Example` or a :class:`oism.config.RunConfig`-like object.
    design
        The result of :func:`oism.minmax_lq`.
    title
        The first line (default: the demo's).
    """
    s = example.system() if callable(getattr(example, "system", None)) else example.system
    lines = [
        title or "oism demo: min-max LQ design (Bejarano, Poznyak & Fridman, ACC 2007; example of docs/method.md §6)",
        f"  system      : N = {s.N} plants, n = {s.n}, m = {s.m}, p = {s.p}, observability index l = {s.observability_index}",
        f"  horizon     : T = {example.T:g}",
        f"  lambda*     : {_fmt(design.weights)}",
        f"  h(lambda*)  : {_fmt(design.costs)}",
        f"  V*          : {design.value:.10f}   (= max_a h_a(lambda*), an upper bound)",
        f"  lower bound : {design.lower_bound:.10f}   (max of the dual D(lambda) over the iterates)",
        f"  certified gap: {design.gap:.3e}  (after {design.iterations} Riccati solves)",
        f"  Riccati residual: {design.riccati_residual:.3e}",
    ]
    return "\n".join(lines)


def gains_report(gains: Dict[str, Any], main_only: bool = True) -> str:
    """The gains a controller chose (``ctrl.gains``), one ``name : value`` per line: β(t)
    (eq. (14)), M_k(t) (eq. (36)), τ (eq. (49)), the observer poles (Â = Ã − LC, eq. (23)),
    κ, η and r_0 of the bound (24), ...; with ``main_only`` only those (the rest is in
    ``summary.json``)."""
    from .report import format_gain, ordered_gains

    items = ordered_gains(gains, main_only=main_only)
    if not items:
        return "  (no gains reported)"
    width = max(len(k) for k, _ in items)
    return "\n".join(f"  {k:<{width}} : {format_gain(v)}" for k, v in items)


def _record_every(T: float, dt: float) -> int:
    steps = max(1, int(round(T / dt)))
    return max(1, math.ceil(steps / TARGET_ROWS))


def execute(cfg: Any, out_dir: Optional[Path], *, out: Optional[TextIO] = None,
            design_only: bool = False, source: Optional[str] = None) -> Dict[str, Any]:
    """Runs a configuration end to end and writes its artefacts; returns the summary dict.

    Parameters
    ----------
    cfg : oism.config.RunConfig
        What to run (:func:`oism.config.load` or :func:`oism.config.from_example`).
    out_dir : Path or None
        Where the figures, ``summary.json`` and ``report.md`` go (created if missing); None
        writes nothing.
    out : text stream
        Where progress is printed (default stdout).
    design_only : bool
        Stop after the design (no controller, no simulation, no files).
    source : str, optional
        Recorded as ``config`` in the summary.

    Raises
    ------
    ConfigError
        The configuration is refused by the bindings (the key is named).
    OismError
        The design or the loop failed (:class:`oism.DesignError`, :class:`oism.DivergenceError`).
    """
    import oism

    from . import config as _config
    from . import plots, report

    out = out or sys.stdout
    timings: Dict[str, float] = {}
    t0 = time.perf_counter()
    system = cfg.system()
    des = _oism.minmax_lq(system, cfg.x0, cfg.T, cfg.tol, grid=cfg.grid, max_iterations=cfg.max_iterations)
    timings["design"] = time.perf_counter() - t0
    title = cfg.title
    header = (None if source is None else f"oism run: {title} ({source})")
    view = type("View", (), {"system": system, "T": cfg.T})()
    print(design_report(view, des, title=header), file=out)
    data: Dict[str, Any] = {
        "title": title,
        "oism_version": oism.__version__,
        "config": source,
        "system": report.system_summary(system),
        "design": report.design_summary(des),
    }
    if design_only:
        return data

    t1 = time.perf_counter()
    try:
        ctrl = oism.Controller(  # type: ignore[attr-defined]
            des, dt=cfg.dt, q=cfg.q, mu=cfg.mu, tau=cfg.tau, gains=cfg.gains, x_tilde0=cfg.x_tilde0
        )
    except (ShapeError, InvalidValueError) as e:
        raise _config._reraise_controller_error(cfg, e) from e
    except (TypeError, KeyError) as e:
        if isinstance(cfg.gains, dict) and cfg.gains:
            raise cfg._error("controller.gains", f"refused by oism.Controller: {e}") from e
        raise
    timings["controller"] = time.perf_counter() - t1
    # The flat view (summary.json and the printed report keep their format).
    gains = ctrl.gains.flat()
    print(f"controller: dt = {cfg.dt:g}, q = {cfg.q:g}, mu = {cfg.mu:g}; gains "
          f"({'automatic' if cfg.gains == 'auto' else 'automatic with overrides'}):", file=out)
    print(gains_report(gains), file=out)

    T_sim = cfg.T_sim if cfg.T_sim is not None else cfg.T
    rec = cfg.record_every or _record_every(T_sim, cfg.dt)
    gamma = cfg.gamma()
    runs: Dict[str, Any] = {}
    trajs: Dict[str, Any] = {}
    for name, full in (("output_feedback", False), ("full_state", True)):
        if full and not cfg.full_state:
            continue
        t2 = time.perf_counter()
        traj = oism.simulate(ctrl, cfg.x0_sim, gamma=gamma, T=T_sim, full_state=full, record_every=rec)  # type: ignore[attr-defined]
        timings[f"simulate_{name}"] = time.perf_counter() - t2
        trajs[name] = traj
        runs[name] = dict(traj.summary())
        s = runs[name]
        steps = s.get("steps", round(T_sim / cfg.dt))
        line = f"simulation ({name.replace('_', ' ')}): {steps} steps in {timings[f'simulate_{name}']:.2f} s"
        for key, label, fmt in (("max_abs_s", "max|s|", "{:.2e}"), ("max_beta_dt", "max beta*dt", "{:.2e}"),
                                ("settled_error", "settled |x - x_hat|", "{:.2e}"),
                                ("worst_cost", "worst cost", "{:.5f}"), ("worst_cost_rel_error", "vs designed V*", "{:+.2%}")):
            v = s.get(key)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                line += f", {label} = " + fmt.format(v)
        print(line, file=out)

    # Every run checks itself against the design's promise (Trajectory.summary()["checks"]).
    warnings = failed_checks(runs)
    for w in warnings:
        print(f"WARNING: {w}", file=sys.stderr)
    data["warnings"] = warnings
    data["controller"] = {
        "dt": cfg.dt, "q": cfg.q, "mu": cfg.mu, "tau": gains.get("tau", cfg.tau),
        "gains_mode": "auto" if cfg.gains == "auto" else "overrides",
        "overrides": None if cfg.gains == "auto" else cfg.gains,
        "gains": gains,
    }
    data["simulation"] = {
        "x0": cfg.x0_sim, "T": T_sim, "record_every": rec, "gamma": repr(gamma),
        "rows": len(np.asarray(trajs["output_feedback"].t)), "runs": runs,
    }
    data["timings"] = timings
    if out_dir is None:
        return data

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t3 = time.perf_counter()
    figs = plots.paper_figures(trajs["output_feedback"], trajs.get("full_state"), des,
                               system=system, which=cfg.figures, ctrl=ctrl)
    data["figures"] = report.write_figures(out_dir, figs)
    timings["figures"] = time.perf_counter() - t3
    written = [out_dir / f["file"] for f in data["figures"].values()]
    report_data: Mapping[str, Any] = data
    if cfg.summary:
        # summary.json stays small: the gain tables and profiles go to gains.json.
        small, full_gains = report.split_gains(data, "gains.json")
        written.append(report.write_summary(out_dir / "summary.json", small))
        written.append(report.write_summary(out_dir / "gains.json", full_gains))
        report_data = dict(small, controller=dict(small["controller"], gains=data["controller"]["gains"]))
    if cfg.report:
        written.append(report.write_report(out_dir / "report.md", report_data))
    print(f"wrote {len(written)} files to {out_dir}:", file=out)
    for p in written:
        print(f"  {p}", file=out)
    return data


#: Exit status of ``oism demo`` / ``oism run`` when a run failed one of its checks.
EXIT_CHECK_FAILED = 3


def failed_checks(runs: Mapping[str, Mapping[str, Any]]) -> List[str]:
    """One line per failed check of each run's ``summary()["checks"]``."""
    lines: List[str] = []
    for name, s in runs.items():
        for c in s.get("checks") or []:
            if c.get("passed") is False:
                v, th = c.get("value"), c.get("threshold")
                figure = "" if v is None else f": {v:.4g}" + ("" if th is None else f" against {th:.4g}")
                lines.append(f"{name.replace('_', ' ')}: {c['name']} failed: {c['detail']}{figure}")
    return lines


def _finish(command: str, data: Mapping[str, Any], t0: float, out: TextIO) -> int:
    warnings = data.get("warnings") or []
    if warnings:
        print(f"oism {command}: finished in {time.perf_counter() - t0:.1f} s with "
              f"{len(warnings)} failed check(s) (exit {EXIT_CHECK_FAILED})", file=out)
        return EXIT_CHECK_FAILED
    print(f"oism {command}: done in {time.perf_counter() - t0:.1f} s, every check passed", file=out)
    return 0


def checked_out_dir(path: Optional[Path], key: str = "--out") -> Optional[Path]:
    """``path`` made a writable directory before any work, or a :class:`ConfigError` naming ``key``.

    Creates the directory (and its parents) and writes and removes a probe file, so a path that is
    a file, sits under a read-only or virtual file system (``/proc``) or is not writable fails in
    one line at once, not with a traceback after the design and the simulations.
    """
    if path is None:
        return None
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(key=key, problem=f"{path} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".oism-probe-"):
            pass
    except OSError as e:
        raise ConfigError(key=key, problem=f"cannot write to {path}: {e.strerror or e}") from None
    return path


def run(args: argparse.Namespace, out: Optional[TextIO] = None) -> int:
    """``oism demo``: the example of docs/method.md §6 end to end. Returns the exit code."""
    from . import config as _config

    out = out or sys.stdout
    t0 = time.perf_counter()
    ex = paper()
    cfg = _config.from_example(ex, dt=getattr(args, "dt", 1e-4))
    cfg.tol = args.tol
    cfg.grid = args.grid
    cfg.max_iterations = args.max_iterations
    cfg.T_sim = getattr(args, "T_sim", None)
    cfg.record_every = getattr(args, "record_every", None)
    design_only = getattr(args, "design_only", False)
    out_dir = None if design_only else checked_out_dir(getattr(args, "out", Path(DEFAULT_OUT)))
    if design_only:
        des = _oism.minmax_lq(ex.system, ex.x0, ex.T, args.tol, grid=args.grid, max_iterations=args.max_iterations)
        print(design_report(ex, des), file=out)
        return 0
    data = execute(cfg, out_dir, out=out)
    return _finish("demo", data, t0, out)


def run_config(args: argparse.Namespace, out: Optional[TextIO] = None) -> int:
    """``oism run CONFIG.toml``: a configuration end to end. Returns the exit code."""
    from . import config as _config

    out = out or sys.stdout
    t0 = time.perf_counter()
    cfg = _config.load(args.config)
    out_dir = args.out if args.out is not None else (cfg.out_dir or Path(f"oism-{Path(args.config).stem}"))
    out_dir = checked_out_dir(out_dir, key="output.dir" if args.out is None and cfg.out_dir is not None else "--out")
    data = execute(cfg, out_dir, out=out, source=str(args.config))
    return _finish("run", data, t0, out)
