"""The artefacts of an end-to-end run (``oism demo``, ``oism run``): PNG figures,
``summary.json`` and ``report.md``.

``summary.json`` (strict JSON: NaN and infinities are written as ``null``) holds:

- ``title``, ``oism_version``, ``config`` (the config file, or ``null`` for the demo);
- ``system``: N, n̄, m, p̄, the observability index l and the plant offsets;
- ``design``: λ* (``weights``), h(λ*) (``costs``), V* (``value``), the lower bound
  ``D(λ)``, the certified ``gap``, ``iterations``, the Riccati residual, T and x(0) (docs/method.md §4);
- ``controller``: dt, q, μ, τ and ``gains`` (what ``oism.Controller(..., gains="auto")``
  chose; docs/method.md §2–§3, eqs. (14), (24), (36)): the short ones (scalars, short lists; see
  :func:`split_gains`), with ``gains_file`` naming ``gains.json``, which holds every gain in
  full (the tables and profiles β(t), b(t), M_k(t), L, the observer's windows), and
  ``gains_in_file`` the names only there;
- ``simulation``: x(0), T, ``record_every``, γ and one ``summary()`` per run
  (``output_feedback``, ``full_state``);
- ``figures``: per figure its ``file``, ``caption``, ``width`` and ``height`` in pixels;
- ``timings``: wall seconds of each stage.

``report.md`` is a short Markdown page with the same numbers that embeds the figures by
relative path, so the output folder can be moved as a whole, and ends with a glossary: one
line (symbol [unit], meaning) per key reported, written from :data:`GLOSSARY` — the one table
to extend when a key is added (the tests check that every reported key has an entry).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = [
    "jsonable",
    "design_summary",
    "system_summary",
    "png_size",
    "write_figures",
    "write_summary",
    "write_report",
    "format_gain",
    "ordered_gains",
    "GLOSSARY",
    "reported_keys",
    "missing_glossary",
    "glossary_lines",
    "split_gains",
]


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy arrays and scalars turned into lists and Python numbers, tuples into
    lists, paths into strings and non-finite floats into None (strict JSON)."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, complex):
        return [jsonable(obj.real), jsonable(obj.imag)]
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, str):
        return obj
    return repr(obj)


def system_summary(system: Any) -> Dict[str, Any]:
    """Sizes of a :class:`oism.MultiPlant`: N, n̄, m, p̄, l and the offsets."""
    return {
        "N": int(system.N),
        "n": int(system.n),
        "m": int(system.m),
        "p": int(system.p),
        "observability_index": int(system.observability_index),
        "x_offsets": list(system.x_offsets),
        "y_offsets": list(system.y_offsets),
    }


def design_summary(des: Any) -> Dict[str, Any]:
    """The figures of a :class:`oism.MinMaxDesign` (docs/method.md §4): λ*, h(λ*), V*, the lower bound
    ``max_k D(λ_k)``, the certified gap ``J − D``, the iterations and the Riccati residual."""
    return {
        "weights": np.asarray(des.weights, dtype=float).tolist(),
        "costs": np.asarray(des.costs, dtype=float).tolist(),
        "value": float(des.value),
        "lower_bound": float(des.lower_bound),
        "gap": float(des.gap),
        "iterations": int(des.iterations),
        "riccati_residual": float(des.riccati_residual),
        "T": float(des.T),
        "x0": np.asarray(des.x0, dtype=float).tolist(),
    }


def png_size(path: Union[str, Path]) -> Tuple[int, int]:
    """(width, height) in pixels from a PNG file's IHDR chunk."""
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        raise ValueError(f"{path} is not a PNG file")
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def write_figures(out_dir: Path, figures: Sequence[Tuple[str, str, Any]]) -> Dict[str, Dict[str, Any]]:
    """Saves ``(stem, caption, Figure)`` triples as ``out_dir/stem.png``; returns per stem the
    file name (relative to ``out_dir``), the caption and the pixel size read back from the
    file."""
    from .plots import save

    out: Dict[str, Dict[str, Any]] = {}
    for stem, caption, fig in figures:
        path = save(fig, out_dir / f"{stem}.png")
        w, h = png_size(path)
        out[stem] = {"file": path.name, "caption": caption, "width": w, "height": h}
    return out


def write_summary(path: Path, data: Mapping[str, Any]) -> Path:
    """Writes ``data`` as strict, indented JSON (see :func:`jsonable`)."""
    path.write_text(json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path


def _vec(v: Any, digits: int = 4) -> str:
    a = np.asarray(v, dtype=float).ravel()
    return "(" + ", ".join(f"{x:.{digits}f}" for x in a) + ")"


def _num(v: Any, fmt: str = ".4g") -> str:
    if v is None:
        return "–"
    try:
        return format(float(v), fmt)
    except (TypeError, ValueError):
        return str(v)


def _profile(v: Mapping[str, Any]) -> Optional[str]:
    """A gain profile of ``ctrl.gains`` (``{"constant": c}``, ``{"exp": {c0, c1, rate}}``,
    ``{"table": {t0, h, width, values}}``) in a few words, or None if ``v`` is not one."""
    if set(v) == {"constant"}:
        return _num(v["constant"])
    if set(v) == {"exp"} and isinstance(v["exp"], Mapping):
        e = v["exp"]
        return f"{_num(e.get('c0'))} + {_num(e.get('c1'))}·exp(−{_num(e.get('rate'))} t)"
    if set(v) == {"table"} and isinstance(v["table"], Mapping):
        tab = v["table"]
        vals = np.asarray(tab.get("values", []), dtype=float)
        width = int(tab.get("width", 1) or 1)
        rows = vals.size // max(width, 1)
        if rows == 0:
            return "empty table"
        t0, h = float(tab.get("t0", 0.0)), float(tab.get("h", 0.0))
        first = vals.reshape(rows, width)[0]
        last = vals.reshape(rows, width)[-1]
        return (f"{_vec(first, 3) if width > 1 else _num(first[0])} at t = {t0:g} → "
                f"{_vec(last, 3) if width > 1 else _num(last[0])} at t = {t0 + h * (rows - 1):g} "
                f"(table of {rows})")
    return None


def format_gain(v: Any) -> str:
    """One gain of ``ctrl.gains`` in a few words: numbers to 4 digits, short vectors in full,
    long arrays by shape and range, gain profiles by their start and end values."""
    if v is None:
        return "–"
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v)).lower()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return _num(v)
    if isinstance(v, str):
        return v
    if isinstance(v, Mapping):
        prof = _profile(v)
        if prof is not None:
            return prof
        text = json.dumps(jsonable(v))
        return text if len(text) <= 80 else text[:77] + "..."
    if isinstance(v, (list, tuple)) and v and all(isinstance(e, Mapping) for e in v):
        if all(_profile(e) is not None for e in v):
            return "; ".join(f"[{k + 1}] {format_gain(e)}" for k, e in enumerate(v))
        return f"{len(v)} records of {', '.join(map(str, v[0]))}"
    if isinstance(v, (list, tuple)) and not v:
        return "none"
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        return repr(v)
    if arr.size <= 6:
        return _vec(arr.ravel(), 4) if arr.ndim else _num(arr)
    return f"array {arr.shape}, range [{arr.min():.3g}, {arr.max():.3g}]"


#: The gains shown first (in this order) in printed and Markdown reports; the rest follow.
MAIN_GAINS = ("injection", "t_c", "t_c_rule", "predicted_error", "t_c_meets_target", "noise",
              "beta", "b", "observer_poles_re", "r0", "observability_index", "tau", "filter_order",
              "m", "kappa", "eta", "bound", "overridden")


def ordered_gains(gains: Mapping[str, Any], main_only: bool = False) -> List[Tuple[str, Any]]:
    """``gains`` with :data:`MAIN_GAINS` first (and only those if ``main_only``)."""
    head = [(k, gains[k]) for k in MAIN_GAINS if k in gains]
    if main_only:
        return head
    return head + [(k, v) for k, v in gains.items() if k not in MAIN_GAINS]


#: Deprecated keys of ``Trajectory.summary()`` (kept for one release) and their new names.
DEPRECATED_KEYS = {"settle_time": "error_window_start", "settling_time": "estimate_settling_time"}


def _cell(v: Any) -> str:
    """A summary value in a Markdown table cell (after :func:`jsonable`)."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return _num(v)
    if isinstance(v, list) and all(isinstance(x, (int, float)) for x in v):
        return "(" + ", ".join(_num(x) for x in v) + ")"
    if isinstance(v, list) and all(isinstance(x, Mapping) and "name" in x for x in v):  # checks
        verdict = {True: "passed", False: "FAILED", None: "n/a"}
        return ", ".join(f"{x['name']} {verdict.get(x.get('passed'), '?')}" for x in v)
    return str(v)


def write_report(path: Path, data: Mapping[str, Any]) -> Path:
    """Writes ``report.md`` from the summary ``data`` (the dict of :func:`write_summary`)."""
    d = data["design"]
    sysd = data["system"]
    lines: List[str] = [
        f"# {data.get('title', 'oism run')}",
        "",
        "Min-max output integral sliding mode control (Bejarano, Poznyak & Fridman, ACC 2007), "
        f"oism {data.get('oism_version', '')}.",
        "",
    ]
    warnings = list(data.get("warnings") or [])
    if warnings:
        lines += ["## Warnings: the run did not do what the design promised", ""]
        lines += [f"- WARNING: {w}" for w in warnings]
        lines += [""]
    lines += [
        f"System: N = {sysd['N']} plants, n̄ = {sysd['n']}, m = {sysd['m']}, p̄ = {sysd['p']}, "
        f"observability index l = {sysd['observability_index']}.",
        "",
        "## Min-max LQ design (docs/method.md §4)",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| horizon T | {_num(d['T'], 'g')} |",
        f"| λ* | {_vec(d['weights'])} |",
        f"| h(λ*) | {_vec(d['costs'])} |",
        f"| V* (upper bound J) | {_num(d['value'], '.8f')} |",
        f"| lower bound D | {_num(d['lower_bound'], '.8f')} |",
        f"| certified gap | {_num(d['gap'], '.2e')} |",
        f"| Riccati solves | {d['iterations']} |",
        "",
    ]
    c = data.get("controller")
    if c:
        lines += [
            "## Controller (docs/method.md §2–§3, §5)",
            "",
            f"dt = {_num(c.get('dt'), 'g')}, q = {_num(c.get('q'), 'g')}, μ = {_num(c.get('mu'), 'g')}, "
            f"τ = {_num(c.get('tau'), 'g') if c.get('tau') is not None else 'auto'}; gains chosen:",
            "",
            "| gain | value |",
            "|---|---|",
        ]
        for k, v in ordered_gains(c.get("gains") or {}):
            lines.append(f"| {k} | {format_gain(v)} |")
        lines.append("")
    sim = jsonable(data.get("simulation"))
    if sim:
        runs = [(k, v) for k, v in (sim.get("runs") or {}).items() if v]
        lines += ["## Closed loop", "", f"T = {_num(sim.get('T'), 'g')}, γ = {sim.get('gamma')}, "
                  f"recorded every {sim.get('record_every')} samples.", ""]
        if runs:
            keys: List[str] = []
            for _, s in runs:
                for k in s:
                    if k not in keys:
                        keys.append(k)
            lines.append("| summary | " + " | ".join(name.replace("_", " ") for name, _ in runs) + " |")
            lines.append("|---|" + "---|" * len(runs))
            for k in keys:
                if k in DEPRECATED_KEYS:  # in summary.json for one release; the table shows the new name
                    continue
                lines.append(f"| {k} | " + " | ".join(_cell(s.get(k)) for _, s in runs) + " |")
            lines.append("")
    figs = data.get("figures") or {}
    if c and c.get("gains_file"):
        lines += [f"Every gain in full (tables and profiles): [{c['gains_file']}]({c['gains_file']}).", ""]
    if figs:
        lines += ["## Figures", ""]
        for f in figs.values():
            caption = f["caption"].replace("*", "\\*")
            lines += [f"![{caption}]({f['file']})", "", f"*{caption}*", ""]
    lines += glossary_lines(data)
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------------
# The glossary: one table, from which report.md's glossary is written and against which the
# tests check every key of summary.json, gains.json and report.md. A new reported key needs one
# line here, in its section (the test names the missing ones). Each entry is
# (symbol [unit], meaning); times are in seconds, the paper's states, outputs, controls and
# costs have no physical unit ("–").

#: Per section, per key: ``(symbol [unit], meaning)``.
GLOSSARY: Dict[str, Dict[str, Tuple[str, str]]] = {
    "summary.json": {
        "title": ("–", "title of the run (the config's `title`, or the demo's)"),
        "oism_version": ("–", "version of oism that wrote the files"),
        "config": ("–", "the config file run, or null for `oism demo`"),
        "system": ("–", "sizes of the multiplant system (section `system`)"),
        "design": ("–", "the min-max LQ design (section `design`)"),
        "warnings": ("–", "one line per failed check of a run; empty when the run did what the design promised"),
        "controller": ("–", "the controller and its gains (section `controller`)"),
        "simulation": ("–", "the closed-loop runs (section `simulation`)"),
        "timings": ("[s]", "wall time of each stage (section `timings`)"),
        "figures": ("–", "per figure stem its file, caption and size (section `figure`)"),
    },
    "system": {
        "N": ("N", "number of plants"),
        "n": ("n̄", "stacked state dimension Σ n_a"),
        "m": ("m", "number of control inputs (shared by every plant)"),
        "p": ("p̄", "stacked output dimension Σ p_a"),
        "observability_index": ("l", "observability index of the hierarchical observer (levels of output derivatives)"),
        "x_offsets": ("–", "offsets of each plant's block in the stacked state, [0, n_1, …, n̄]"),
        "y_offsets": ("–", "offsets of each plant's block in the stacked output, [0, p_1, …, p̄]"),
    },
    "design": {
        "weights": ("λ*", "min-max weights on the simplex (the paper's eq. (53)); λ*_a > 0 marks an active plant"),
        "costs": ("h_a(λ*) [–]", "each plant's LQ cost under the min-max control (the paper's eq. (52))"),
        "value": ("V* = J(λ*) [–]", "the min-max value max_a h_a(λ*), an upper bound"),
        "lower_bound": ("D [–]", "best dual bound max_k D(λ_k) ≤ V*"),
        "gap": ("J − D [–]", "certified gap between the upper and the lower bound"),
        "iterations": ("k", "Riccati solves of the min-max iteration"),
        "riccati_residual": ("[–]", "largest residual of the Riccati equation along the schedule"),
        "T": ("T [s]", "horizon of the design"),
        "x0": ("x(0)", "nominal initial state of the design (stacked)"),
    },
    "controller": {
        "dt": ("dt [s]", "sample time of the loop"),
        "q": ("q", "bound on the matched uncertainty, |γ(t)| ≤ q (assumption A2)"),
        "mu": ("μ", "bound on each plant's initial state, |x_a(0)| ≤ μ (assumption A3)"),
        "tau": ("τ [s]", "time constant of the observer's low-pass filter"),
        "gains_mode": ("–", "`auto` (every gain chosen by oism) or `overrides` (some given by the config)"),
        "overrides": ("–", "the gains the config fixed (`[controller.gains]`), or null"),
        "gains": ("–", "what the tuning chose (section `gains`); summary.json keeps the short ones"),
        "gains_file": ("–", "the file with every gain in full (tables and profiles): gains.json"),
        "gains_in_file": ("–", "names of the gains only in gains_file (too long for summary.json)"),
    },
    "gains": {
        "injection": ("–", "observer injection used: finite_time, unit_vector, super_twisting or differentiator"),
        "t_c": ("t_c [s]", "designed convergence time of the estimate x̂ (finite-time observer; 0 for the others)"),
        "t_c_rule": ("–", "how t_c was chosen"),
        "predicted_error": ("[–]", "predicted error of the estimate at t_c, √(σ² + σ_f²)·‖N‖_F (σ_f: rounding floor)"),
        "target_error": ("[–]", "the error the choice of t_c aims at (1e-3·μ)"),
        "t_c_meets_target": ("–", "whether predicted_error ≤ target_error"),
        "u1": ("–", "law of the switching term u1: `boundary_layer` (default, u1 = −β s / max(|s|, φ)) or `unit` (the paper's −β s/|s|)"),
        "u1_width": ("φ / (β·dt)", "width of the boundary layer in units of β(t)·dt"),
        "h_conditioning": ("σ_min(H)/σ_max(H)", "conditioning of the observability stack H = [C; CÃ; …; CÃ^l]; a ConditioningWarning below 1e-6"),
        "warnings": ("–", "the tuning's ConditioningWarning messages (empty when none)"),
        "noise": ("σ", "output noise standard deviation t_c is designed for"),
        "beta": ("β(t)", "gain of the unit control u1 = −β(t) s/|s| of the output integral sliding mode (the paper's eq. (14)); profile"),
        "beta_fallback": ("β(t)", "β after the finite-time observer dropped an estimate (x̂ = x̃): (1 + β_margin)(q + b_GCA(t)) + ε_s; profile"),
        "b": ("b(t)", "a-priori bound on the Luenberger error |x − x̃(t)| (|x − x̂| ≤ 2 b(t)); profile"),
        "observer_poles_re": ("Re λ(Â)", "real parts of the eigenvalues of Â = Ã − L C, largest first"),
        "r0": ("r_0", "bound on the initial observer error, √N μ + |x̃(0)|"),
        "r_bound0": ("|r(0)| bound", "bound on the observer error at t = 0 (κ r_0 or r_0 c_h)"),
        "observability_index": ("l", "observability index (levels of the hierarchical observer)"),
        "tau": ("τ [s]", "time constant of the observer's low-pass filter"),
        "tau_rule": ("–", "how τ was chosen"),
        "filter_order": ("–", "stages of the low-pass filter"),
        "m": ("M_k(t)", "gain of level k of the hierarchical observer's injection (the paper's eq. (36)); one profile per level"),
        "kappa": ("κ", "constant of the observer-error bound κ e^{−ηt} r_0 (the paper's eq. (24))"),
        "eta": ("η [1/s]", "decay rate of the observer-error bound κ e^{−ηt} r_0"),
        "bound": ("–", "how the observer-error bound is computed: envelope or lyapunov"),
        "overridden": ("–", "names of the gains given by the user instead of tuned"),
        "l_gain": ("L", "Luenberger gain (n̄×p̄) of the observer, Â = Ã − L C"),
        "q0": ("q(0)", "bound on |γ| at t = 0"),
        "q_max": ("max q", "largest bound on |γ| over the horizon"),
        "gca_norm": ("‖G C A‖", "spectral norm of G C A (how the estimation error enters ṡ)"),
        "c_atk_norms": ("‖C Ã^k‖", "norms for k = 1..l (level gains of the observer)"),
        "c_atk1_b_norms": ("‖C Ã^{k−1} B‖", "norms for k = 1..l (level gains of the observer)"),
        "c_atk_ahat_norms": ("‖C Ã^k Â‖", "norms for k = 1..l (super-twisting gains)"),
        "c_ahat_l1_norm": ("‖C Â^{l+1}‖", "norm used by the differentiator's Lipschitz bound"),
        "delta_term": ("–", "whether the δ-term is in M_k"),
        "eps_s": ("ε_s", "additive margin of β over the disturbance bound"),
        "beta_margin": ("–", "relative margin of β over the disturbance bound"),
        "m_margin": ("–", "relative margin of M_k over its bound"),
        "m_floor": ("–", "smallest value allowed for M_k"),
        "st_alpha": ("α_k(t)", "super-twisting gain α of level k; profiles"),
        "st_lambda": ("λ_k(t)", "super-twisting gain λ of level k; profiles"),
        "lipschitz": ("L(t)", "Lipschitz bound of the differentiator; profile"),
        "h_pinv_norm": ("‖H⁺‖", "norm of the pseudo-inverse of the observer's output map H (x̂ = x̃ + H⁺V)"),
        "lag_compensation": ("–", "whether the filter's lag is compensated"),
        "coordinates": ("–", "coordinates of the observer: sliding_compensated or paper"),
        "divergence_limit": ("[–]", "|x| beyond which a run is stopped as diverged"),
        "window": ("K_w", "samples of the finite-time observer's window, t_c/dt"),
        "window_spacing": ("Δ", "samples between the window's points"),
        "window_points": ("S", "points of the window"),
        "window_noise_gain": ("‖N‖_F", "RMS error of the estimate at t_c per unit output noise"),
        "window_conditioning": ("σ_min/σ_max", "conditioning of the window's output map"),
        "windows": ("–", "every window of the finite-time observer, shortest first (the last ends at t_c)"),
        "taylor_order": ("–", "Taylor order of the observer's exact update"),
        # Keys of the `gains=` overrides (`[controller.gains]`) that ctrl.gains reports under another name.
        "preset": ("–", "override: the base of the overrides, auto or paper"),
        "M": ("M_k(t)", "override: the observer level gains (one profile, or one per level); reported as `m`"),
        "L": ("L", "override: the Luenberger gain (n̄×p̄); reported as `l_gain`"),
        "time_varying": ("–", "override: whether the gains follow the decaying bounds (profiles) or stay constant"),
    },
    "simulation": {
        "x0": ("x(0)", "true initial state of the runs (the controller never sees it)"),
        "T": ("T [s]", "simulated horizon"),
        "record_every": ("–", "one recorded sample every record_every loop samples"),
        "gamma": ("γ(t)", "the matched uncertainty of the runs"),
        "rows": ("–", "recorded samples of the output-feedback run"),
        "runs": ("–", "one Trajectory.summary() per run (section `run`)"),
    },
    "runs": {
        "output_feedback": ("–", "the run from outputs only: observer + output integral sliding mode + u0(x̂)"),
        "full_state": ("–", "the baseline fed the true state: u0(x)"),
    },
    "run": {
        "steps": ("–", "loop samples stepped"),
        "effort_u0": ("½∫u0'Ru0 [–]", "control energy of u0 alone: the design's functional (the paper's costs charge u0 only)"),
        "effort_u": ("½∫u'Ru [–]", "control energy of the applied u = u0 + u1 (the switching term included)"),
        "applied_costs": ("h_a(u) [–]", "each plant's cost with the applied u = u0 + u1 in place of u0"),
        "worst_applied_cost": ("max_a h_a(u) [–]", "the worst plant's cost with the applied u"),
        "u1_variation_rate": ("TV(u1)/T [1/s]", "chattering: total variation of u1 per second of the run"),
        "max_abs_s": ("max|s|", "largest |s| of the sliding variable s = G y + σ over every sample"),
        "max_beta_dt": ("max β·dt", "largest β(t)·dt, the width of a sampled sliding mode (compare with max|s|)"),
        "max_state": ("max|x|", "largest |x| over every sample"),
        "error_window_start": ("[s]", "start of the window of settled_error and settled_u0_gap (default T/2)"),
        "settled_error": ("max|x − x̂|", "largest estimation error for t ≥ error_window_start"),
        "settled_error_per_plant": ("max|x_a − x̂_a|", "settled_error per plant"),
        "settled_u0_gap": ("max|u0(x̂) − u0(x)|", "largest gap of the LQ control for t ≥ error_window_start"),
        "settle_tol": ("[–]", "tolerance of estimate_settling_time (default 5 % of max|x|)"),
        "estimate_settling_time": ("[s]", "first time from which |x − x̂| ≤ settle_tol at every later sample (null: never)"),
        "settle_time": ("[s]", "deprecated alias of error_window_start (removed in the next release)"),
        "settling_time": ("[s]", "deprecated alias of estimate_settling_time (removed in the next release)"),
        "costs": ("h_a [–]", "achieved cost per plant, ½ x_a(T)'G_a x_a(T) + ½∫ x_a'Q_a x_a + u0'R u0 (u0 only, as the design)"),
        "worst_cost": ("max_a h_a [–]", "largest achieved cost"),
        "designed_costs": ("h_a(λ*) [–]", "designed cost per plant"),
        "designed_value": ("V* [–]", "designed min-max value"),
        "cost_rel_error": ("–", "achieved / designed cost − 1, per plant"),
        "worst_cost_rel_error": ("–", "worst achieved cost / V* − 1"),
        "diverged": ("–", "whether the run diverged"),
        "t_c": ("t_c [s]", "time from which the estimate is checked: the designed t_c, or 0.05 T when none is designed"),
        "t_c_designed": ("–", "whether t_c was designed (false: the 0.05 T stand-in)"),
        "converged_error": ("max|x − x̂|", "largest estimation error for t ≥ t_c"),
        "initial_error": ("|x(0) − x̂(0)|", "estimation error at t = 0"),
        "prior_error": ("|x(0) − x̃(0)|", "error of the observer's prior at t = 0"),
        "max_error_over_bound": ("max |x − x̂|/(2b)", "estimation error over its a-priori bound 2 b(t) (finite-time observer only)"),
        "min_sliding_margin": ("min(β − |γ| − |GCA(x − x̂)|)", "margin of the sliding condition (> 0: sliding kept)"),
        "max_gamma": ("max|γ|", "largest matched uncertainty"),
        "fallback_time": ("[s]", "when the finite-time observer fell back to its prior x̃ (null: never)"),
        "checks": ("–", "the run against the design's promise: a list of checks (section `check`)"),
    },
    "check": {
        "name": ("–", "the check: estimate_converged, sliding_kept, cost, gamma_within_q, x0_within_mu, horizon_within_design, diverged, estimate_consistent"),
        "passed": ("–", "true, false, or null when it does not apply to the run"),
        "value": ("–", "the measured figure"),
        "threshold": ("–", "the threshold it is held against"),
        "detail": ("–", "what was measured, against what"),
    },
    "timings": {
        "design": ("[s]", "wall time of the min-max design"),
        "controller": ("[s]", "wall time of the gain tuning"),
        "simulate_output_feedback": ("[s]", "wall time of the output-feedback run"),
        "simulate_full_state": ("[s]", "wall time of the full-state run"),
        "figures": ("[s]", "wall time of drawing and saving the figures"),
    },
    "figure": {
        "file": ("–", "PNG file, relative to the output folder"),
        "caption": ("–", "caption of the figure"),
        "width": ("[px]", "width of the PNG"),
        "height": ("[px]", "height of the PNG"),
    },
}


def reported_keys(data: Mapping[str, Any]) -> List[Tuple[str, str]]:
    """Every ``(section, key)`` of a summary ``data`` (the dict of :func:`write_summary`, with or
    without the gains moved to gains.json), in order: the keys a glossary must explain. Figure
    stems and the values of the gains (profiles, windows) are names and structure, not keys."""
    out: List[Tuple[str, str]] = []

    def add(section: str, d: Any) -> None:
        if isinstance(d, Mapping):
            out.extend((section, str(k)) for k in d)

    add("summary.json", data)
    for sec in ("system", "design", "timings"):
        add(sec, data.get(sec))
    c = data.get("controller") or {}
    add("controller", c)
    add("gains", c.get("gains"))
    add("gains", c.get("overrides") if isinstance(c.get("overrides"), Mapping) else None)
    sim = data.get("simulation") or {}
    add("simulation", sim)
    runs = sim.get("runs") or {}
    add("runs", runs)
    for s in runs.values():
        add("run", s)
        for chk in (s or {}).get("checks") or []:
            add("check", chk)
    for f in (data.get("figures") or {}).values():
        add("figure", f)
    return list(dict.fromkeys(out))  # first occurrence of each, in order


def missing_glossary(data: Mapping[str, Any]) -> List[str]:
    """The reported keys of ``data`` without a :data:`GLOSSARY` entry, as ``section.key``."""
    return [f"{s}.{k}" for s, k in reported_keys(data) if k not in GLOSSARY.get(s, {})]


def glossary_lines(data: Mapping[str, Any]) -> List[str]:
    """report.md's glossary: one line per key reported in ``data``, by section."""
    lines = ["## Glossary", "",
             "Every key of summary.json, gains.json and the tables above, one line each: "
             "symbol [unit], meaning. Times are in seconds; the example's states, controls and "
             "costs carry no physical unit (–).", ""]
    current = None
    for sec, key in reported_keys(data):
        if sec != current:
            lines += ([""] if current is not None else []) + [f"**{sec}**", ""]
            current = sec
        sym, meaning = GLOSSARY.get(sec, {}).get(key, ("?", "(no glossary entry)"))
        lines.append(f"- `{key}`: {meaning}" if sym == "–" else f"- `{key}` — {sym}: {meaning}")
    lines.append("")
    return lines


#: Gains longer than this in JSON (tables, profiles, matrices) go to gains.json only.
SHORT_GAIN_CHARS = 200


def split_gains(data: Mapping[str, Any], gains_file: str = "gains.json") -> Tuple[Dict[str, Any], Dict[str, Any]]:
    """``(summary, gains)``: ``data`` with only the short gains (scalars, short lists; at most
    :data:`SHORT_GAIN_CHARS` characters of JSON each) under ``controller.gains`` plus
    ``gains_file`` and ``gains_in_file`` (the names left out), and every gain in full."""
    summary = dict(data)
    c = dict(summary.get("controller") or {})
    gains = jsonable(c.get("gains") or {})
    short = {k: v for k, v in gains.items() if len(json.dumps(v)) <= SHORT_GAIN_CHARS}
    c["gains"] = short
    c["gains_file"] = gains_file
    c["gains_in_file"] = [k for k in gains if k not in short]
    summary["controller"] = c
    return summary, gains
