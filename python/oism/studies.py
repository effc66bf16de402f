"""Numerical studies of the closed loop, run through :func:`oism.simulate`.

:func:`accuracy_vs_dt` reproduces the paper's claim that the estimation error vanishes as the
sample time shrinks with the filter's τ tied to dt (τ = √dt by default, the paper's τ = dt^η
with η = ½): table 1 of ``docs/observer.md``, min-max schedule, default variant.

Print the table with ``python -c "import oism.studies as s; print(s.format_table(s.accuracy_vs_dt()))"``
(about a second in release).
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

from . import _oism, examples
from ._errors import InvalidValueError

__all__ = ["accuracy_vs_dt", "format_table"]


#: The paper's γ = sin t (a frozen signal object, so one instance serves as the default).
_PAPER_GAMMA = _oism.Sine(1.0, 1.0)


def accuracy_vs_dt(
    dts: Sequence[float] = (1e-3, 1e-4, 1e-5),
    *,
    design: Optional[_oism.MinMaxDesign] = None,
    x0: Optional[npt.ArrayLike] = None,
    offset: float = 0.3,
    q: float = 1.0,
    mu: float = 1.5,
    gains: Union[str, dict[str, Any]] = "auto",
    gamma: Any = _PAPER_GAMMA,
    T: Optional[float] = None,
    error_window_start: float = 2.5,
    record_every: int = 1000,
    settle_time: Optional[float] = None,
) -> list[dict[str, float]]:
    """The settled estimation error ``max ‖x − x̂‖`` over ``t ≥ error_window_start`` for each sample time.

    For each ``dt`` a controller ``oism.Controller(design, dt=dt, q=q, mu=mu, gains=gains)`` is
    tuned (τ follows from dt unless ``gains`` fixes it) and the loop is run to ``T`` (default:
    the design horizon) from the plant's true initial state. The controller's observer starts at
    x̃(0) = 0 and never sees the true state.

    Defaults (``docs/observer.md``, table 1): the docs/method.md §6 example and its min-max design, the true
    x(0) is the design's ± ``offset`` per component (+ on even indices, − on odd), γ = sin t
    (the paper's; ``gamma=None`` runs without uncertainty), q = 1, μ = 1.5, window t ∈ [2.5, 5]
    (``error_window_start``; ``settle_time`` is its deprecated name, accepted with a
    ``DeprecationWarning``).

    Parameters
    ----------
    dts : sequence of float, default (1e-3, 1e-4, 1e-5)
        Sample times.
    design : MinMaxDesign, optional
        Default: the min-max design of :func:`oism.examples.paper`.
    x0 : array_like, shape (n̄,), optional
        The true x(0) (default: the design's x0 ± offset).
    offset : float, default 0.3
    q, mu : float, default 1.0, 1.5
        The controller's A2 and A3 bounds (μ = 1.5 as in docs/observer.md, table 1).
    gains : "auto", "paper" or dict, default "auto"
    gamma : optional
        As :func:`oism.simulate` (default: the paper's γ = sin t).
    T : float, optional
    error_window_start : float, default 2.5
        Start of the window of ``settled_error`` (``settle_time``: its deprecated name).
    record_every : int, default 1000

    Returns
    -------
    list of dict
        One per dt, in the order given: ``dt``, ``tau`` (the filter time constant used),
        ``settled_error`` and ``ratio`` = the previous row's settled_error divided by this
        one's (how much the error fell; NaN on the first row).

    Raises
    ------
    TypeError
        If ``design`` is not an :class:`oism.MinMaxDesign` or ``dts`` is not a sequence.
    InvalidValueError
        If ``offset`` is not a finite real, or (with ShapeError and the other oism errors of
        :class:`oism.Controller` / :func:`oism.simulate`) a value is bad (naming ``dt``,
        ``x0``, ``q``, ...).

    Examples
    --------
    >>> rows = oism.studies.accuracy_vs_dt((1e-3,), T=0.5, error_window_start=0.25)
    >>> [sorted(r) for r in rows]
    [['dt', 'ratio', 'settled_error', 'tau']]
    """
    if settle_time is not None:  # the deprecated name (one release)
        warnings.warn("`settle_time` is deprecated and will be removed in the next release; use "
                      "`error_window_start`", DeprecationWarning, stacklevel=2)
        error_window_start = settle_time
    if design is None:
        ex = examples.paper()
        design = _oism.minmax_lq(ex.system, ex.x0, ex.T)
    elif not isinstance(design, _oism.MinMaxDesign):
        raise TypeError(f"design must be an oism.MinMaxDesign (from oism.minmax_lq) or None, got {type(design).__name__}")
    if isinstance(dts, (str, bytes)) or not hasattr(dts, "__iter__"):
        raise TypeError(f"dts must be a sequence of sample times, got {type(dts).__name__}")
    try:
        dt_list = list(dts)
    except Exception as e:  # an iterable that fails part way: a bad value, named
        raise InvalidValueError(f"`dts`: iterating over it raised {e!r}", name="dts") from e
    if x0 is None:
        if isinstance(offset, (bool, np.bool_)) or not isinstance(offset, (int, float, np.integer, np.floating)):
            raise InvalidValueError(f"`offset`: must be a finite real, got {offset!r}", name="offset")
        try:
            off = float(offset)
        except OverflowError:
            off = math.inf
        if not math.isfinite(off):
            raise InvalidValueError(f"`offset`: must be a finite real, got {offset!r}", name="offset")
        nominal = np.asarray(design.x0, dtype=float)
        signs = np.where(np.arange(nominal.size) % 2 == 0, 1.0, -1.0)
        x_true: Any = nominal + off * signs
    else:
        x_true = x0  # checked by oism.simulate (shape, finiteness), named `x0`
    rows: list[dict[str, float]] = []
    previous = math.nan
    for dt in dt_list:
        ctrl = _oism.Controller(design, dt=dt, q=q, mu=mu, gains=gains)
        traj = _oism.simulate(ctrl, x_true, gamma, T=T, record_every=record_every,
                              error_window_start=error_window_start)
        err = float(traj.summary()["settled_error"])
        rows.append(
            {
                "dt": float(ctrl.dt),
                "tau": float(ctrl.gains["observer"]["tau"]),
                "settled_error": err,
                "ratio": previous / err if err > 0 else math.nan,
            }
        )
        previous = err
    return rows


def format_table(rows: Sequence[dict[str, float]]) -> str:
    """A Markdown table of :func:`accuracy_vs_dt` rows.

    Parameters
    ----------
    rows : sequence of dict
        With ``dt``, ``tau``, ``settled_error`` and ``ratio``.

    Returns
    -------
    str

    Raises
    ------
    KeyError
        If a row lacks one of the keys.

    Examples
    --------
    >>> print(oism.studies.format_table([{"dt": 1e-3, "tau": 0.03, "settled_error": 1e-4, "ratio": float("nan")}]))
    | dt | tau | settled error | ratio |
    |---|---|---|---|
    | 1e-03 | 3.000e-02 | 1.000e-04 | – |
    """
    lines = ["| dt | tau | settled error | ratio |", "|---|---|---|---|"]
    for r in rows:
        ratio = "–" if math.isnan(r["ratio"]) else f"{r['ratio']:.2f}"
        lines.append(f"| {r['dt']:.0e} | {r['tau']:.3e} | {r['settled_error']:.3e} | {ratio} |")
    return "\n".join(lines)
