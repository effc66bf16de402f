"""Trajectories as tables: :func:`trajectory_columns` (plain numpy, no extra dependency) and
:func:`trajectory_frame` (a :class:`pandas.DataFrame`; ``pip install '.[pandas]'`` in a clone of the repository).

Column names, with plants and components numbered from 1 as in the paper (Bejarano, Poznyak &
Fridman, ACC 2007, eq. (1)):

- ``t``;
- ``x{a}_{i}``, ``x_hat{a}_{i}`` (plant a, component i of the state and of the estimate x̂);
- ``y{a}_{i}`` (plant a, output i);
- ``u_{j}``, ``u0_{j}``, ``u1_{j}``, ``s_{j}``, ``u0_true_{j}``, ``gamma_{j}`` (channel j of
  u = u0 + u1, the sliding variable s, u0 at the true state and γ).

Without plant offsets (``system=None`` and a trajectory that does not carry them), stacked
quantities are numbered as one plant: ``x1_1 … x1_n̄``.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import numpy as np

from .plots import plant_offsets

__all__ = ["trajectory_columns", "trajectory_frame"]

_STACKED_X = ("x", "x_hat")
_STACKED_Y = ("y",)
_CHANNELS = ("u", "u0", "u1", "s", "u0_true", "gamma")


def _y_offsets(traj: Any, system: Any, width: int) -> List[int]:
    for src in (system, traj, getattr(traj, "system", None)):
        offs = getattr(src, "y_offsets", None) if src is not None else None
        if offs is not None:
            return [int(o) for o in offs]
    if system is not None and hasattr(system, "plants"):
        out = [0]
        for p in system.plants:
            rows: Any = getattr(p, "p", None)
            out.append(out[-1] + int(rows if rows is not None else np.asarray(p.C).shape[0]))
        return out
    return [0, width]


def _split(name: str, a: np.ndarray, offs: List[int], out: Dict[str, np.ndarray]) -> None:
    if offs[-1] != a.shape[1]:
        offs = [0, a.shape[1]]
    for p in range(len(offs) - 1):
        for i in range(offs[p + 1] - offs[p]):
            out[f"{name}{p + 1}_{i + 1}"] = a[:, offs[p] + i]


def trajectory_columns(traj: Any, system: Any = None) -> Dict[str, np.ndarray]:
    """The recorded series of a trajectory as named 1-D columns (see the module docstring).

    Parameters
    ----------
    traj
        A trajectory of :func:`oism.simulate` (rows are recorded samples).
    system
        Optional: anything with ``x_offsets`` / ``y_offsets`` (a :class:`oism.MultiPlant`, a
        :class:`oism.config.RunConfig`) to number the stacked state and output by plant.

    Returns
    -------
    dict of str to numpy.ndarray
        Insertion-ordered; every column has one entry per recorded sample.

    Raises
    ------
    AttributeError
        If traj is not a trajectory. (A system whose offsets do not match the trajectory is
        not detected.)

    Examples
    --------
    >>> import oism.frames
    >>> ex = oism.examples.paper()
    >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-3)
    >>> traj = oism.simulate(ctrl, ex.x0, gamma=oism.Sine(1.0), T=0.1)
    >>> cols = oism.frames.trajectory_columns(traj, ex.system)
    >>> list(cols)[:4], cols["t"].shape
    (['t', 'x1_1', 'x1_2', 'x1_3'], (101,))
    """
    out: Dict[str, np.ndarray] = {"t": np.asarray(traj.t, dtype=float).ravel()}
    xoffs = plant_offsets(traj, system)
    for name in _STACKED_X:
        a = getattr(traj, name, None)
        if a is not None:
            _split(name, np.asarray(a, dtype=float).reshape(len(out["t"]), -1), xoffs, out)
    y = getattr(traj, "y", None)
    if y is not None:
        y = np.asarray(y, dtype=float).reshape(len(out["t"]), -1)
        _split("y", y, _y_offsets(traj, system, y.shape[1]), out)
    for name in _CHANNELS:
        a = getattr(traj, name, None)
        if a is None:
            continue
        a = np.asarray(a, dtype=float).reshape(len(out["t"]), -1)
        for j in range(a.shape[1]):
            out[f"{name}_{j + 1}"] = a[:, j]
    return out


def trajectory_frame(traj: Any, system: Any = None, *, index: Optional[str] = "t") -> Any:
    """The trajectory as a :class:`pandas.DataFrame`, one row per recorded sample.

    Parameters
    ----------
    traj, system
        As in :func:`trajectory_columns`.
    index
        The column to use as the index (default ``"t"``); None keeps a RangeIndex and ``t`` as a
        column.

    Returns
    -------
    pandas.DataFrame

    Examples
    --------
    >>> import oism.frames
    >>> ex = oism.examples.paper()
    >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-3)
    >>> traj = oism.simulate(ctrl, ex.x0, gamma=oism.Sine(1.0), T=0.1)
    >>> oism.frames.trajectory_frame(traj, ex.system).shape
    (101, 30)

    Raises
    ------
    ImportError
        pandas is not installed (``pip install '.[pandas]'`` in a clone of the repository).
    """
    try:
        import pandas as pd  # type: ignore[import-untyped,unused-ignore]
    except ImportError as e:  # pragma: no cover - pandas is in the test extras
        raise ImportError("trajectory_frame needs pandas: pip install '.[pandas]' in a clone of the repository") from e
    df = pd.DataFrame(trajectory_columns(traj, system))
    if index is not None:
        df = df.set_index(index)
    return df
