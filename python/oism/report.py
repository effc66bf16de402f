"""The artefacts of an end-to-end run (``oism demo``, ``oism run``): PNG figures,
``summary.json`` and ``report.md``.

``summary.json`` (strict JSON: NaN and infinities are written as ``null``) holds:

- ``title``, ``oism_version``, ``config`` (the config file, or ``null`` for the demo);
- ``system``: N, n̄, m, p̄, the observability index l and the plant offsets;
- ``design``: λ* (``weights``), h(λ*) (``costs``), V* (``value``), the lower bound
  ``D(λ)``, the certified ``gap``, ``iterations``, the Riccati residual, T and x(0) (spec §4);
- ``controller``: dt, q, μ, τ and ``gains`` (what ``oism.Controller(..., gains="auto")``
  chose; spec §2–§3, eqs. (14), (24), (36));
- ``simulation``: x(0), T, ``record_every``, γ and one ``summary()`` per run
  (``output_feedback``, ``full_state``);
- ``figures``: per figure its ``file``, ``caption``, ``width`` and ``height`` in pixels;
- ``timings``: wall seconds of each stage.

``report.md`` is a short Markdown page with the same numbers that embeds the figures by
relative path, so the output folder can be moved as a whole.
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
    """The figures of a :class:`oism.MinMaxDesign` (spec §4): λ*, h(λ*), V*, the lower bound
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
        return "; ".join(f"[{k + 1}] {format_gain(e)}" for k, e in enumerate(v))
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
        "## Min-max LQ design (spec §4)",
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
            "## Controller (spec §2–§3, §5)",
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
                lines.append(f"| {k} | " + " | ".join(_cell(s.get(k)) for _, s in runs) + " |")
            lines.append("")
    figs = data.get("figures") or {}
    if figs:
        lines += ["## Figures", ""]
        for stem, f in figs.items():
            caption = f["caption"].replace("*", "\\*")
            lines += [f"![{caption}]({f['file']})", "", f"*{caption}*", ""]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
