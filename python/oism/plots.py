"""Figures of a design and of closed-loop runs, mirroring Bejarano, Poznyak & Fridman (ACC 2007).

Every function returns a :class:`matplotlib.figure.Figure` and never changes global matplotlib
state: without :mod:`matplotlib.pyplot` imported the figure is a bare ``Figure`` on the Agg
canvas (files, servers, CI); when pyplot is already imported (a notebook or script that uses
``plt``), the figure is made by ``plt.figure`` so that ``plt.show()`` and inline display work.
Pass ``pyplot=True``/``False`` to choose explicitly.

The paper's figures (spec §6):

- :func:`fig_states` — one plant's x against the estimate x̂ (Figs. 1–3);
- :func:`fig_error` — a component of x − x̂ for every plant (Fig. 4: the third one);
- :func:`fig_u0` — u0(x) with the full state against u0(x̂) from outputs only (Fig. 5);
- :func:`fig_s` — |s(t)| on a log scale (s(0) = 0 and max|s| = O(β dt): no reaching phase,
  spec §2, eqs. (11)–(15));
- :func:`fig_design` — λ*, h(λ*) against V* and the certified bracket ``D(λ_k) ≤ V* ≤ J(λ_k)``
  per iteration (spec §4).

Notebook helpers: :func:`plot_trajectory` (an overview of one run) and :func:`plot_design`.
Figures are :data:`FIGSIZE` inches at :data:`DPI` (``FIGSIZE_PX`` pixels) when saved by
:func:`save`.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = [
    "DPI",
    "FIGSIZE",
    "FIGSIZE_PX",
    "fig_states",
    "fig_error",
    "fig_u0",
    "fig_s",
    "fig_design",
    "plot_trajectory",
    "plot_design",
    "save",
    "plant_offsets",
]

#: Figure size in inches (width, height) of every figure.
FIGSIZE: Tuple[float, float] = (8.0, 6.0)
#: Resolution of saved figures (dots per inch).
DPI: int = 100
#: Pixel size (width, height) of a saved figure: ``FIGSIZE · DPI``.
FIGSIZE_PX: Tuple[int, int] = (int(FIGSIZE[0] * DPI), int(FIGSIZE[1] * DPI))


def _figure(pyplot: Optional[bool] = None, figsize: Tuple[float, float] = FIGSIZE) -> Any:
    use_plt = ("matplotlib.pyplot" in sys.modules) if pyplot is None else pyplot
    if use_plt:
        import matplotlib.pyplot as plt

        return plt.figure(figsize=figsize, dpi=DPI)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def save(fig: Any, path: Union[str, Path]) -> Path:
    """Saves a figure as PNG at :data:`DPI` (exactly :data:`FIGSIZE_PX` pixels for the
    figures of this module) and closes it if pyplot manages it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path

    Returns
    -------
    Path

    Raises
    ------
    OSError
        If the file cannot be written.
    AttributeError
        If fig is not a Figure.

    Examples
    --------
    >>> import oism.plots
    >>> ex = oism.examples.paper()
    >>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    >>> traj = oism.simulate(oism.Controller(des, dt=1e-3), ex.x0, gamma=oism.Sine(1.0), T=0.2)
    >>> oism.plots.save(oism.plots.fig_s(traj), "s.png").name
    's.png'
    """
    path = Path(path)
    fig.savefig(path, dpi=DPI, format="png")
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt

        if plt.fignum_exists(getattr(fig, "number", -1)):
            plt.close(fig)
    return path


def plant_offsets(traj: Any = None, system: Any = None) -> List[int]:
    """The stacked-state offsets ``[0, n_1, n_1 + n_2, ..., n̄]`` of the plants.

    Taken from ``system.x_offsets`` (a :class:`oism.MultiPlant` or a
    :class:`oism.config.RunConfig`), else from the trajectory (``traj.x_offsets`` or
    ``traj.system.x_offsets``, if the bindings provide them), else one block of all of x.

    Parameters
    ----------
    traj : Trajectory, optional
    system : MultiPlant or RunConfig, optional

    Returns
    -------
    list of int
        N + 1 offsets.

    Raises
    ------
    AttributeError
        If neither gives offsets and traj has no ``x``.

    Examples
    --------
    >>> import oism.plots
    >>> oism.plots.plant_offsets(system=oism.examples.paper().system)
    [0, 3, 6, 9]
    """
    for src in (system, traj, getattr(traj, "system", None), getattr(traj, "controller", None)):
        offs = getattr(src, "x_offsets", None) if src is not None else None
        if offs is not None:
            return [int(o) for o in offs]
    x = np.asarray(traj.x)
    return [0, x.shape[1]]


def _arrays(traj: Any, *names: str) -> List[np.ndarray]:
    return [np.asarray(getattr(traj, n), dtype=float) for n in names]


def _as2d(a: np.ndarray) -> np.ndarray:
    return a.reshape(a.shape[0], -1)


def fig_states(traj: Any, plant: int = 0, *, system: Any = None, pyplot: Optional[bool] = None) -> Any:
    """Plant ``plant``'s (0-based) state x_a(t) against the estimate x̂_a(t): the paper's
    Figs. 1–3 (one per plant). x̂ = x̃ + H⁺ V is the hierarchical observer's output (spec §3,
    eq. (47)); in a full-state run it equals x.

    Parameters
    ----------
    traj : Trajectory
        A run of :func:`oism.simulate`.
    plant : int, default 0
        0-based plant index.
    system : MultiPlant, optional
        Splits x by plant (default: the trajectory's offsets, else one block).
    pyplot : bool, optional
        Make the figure with pyplot (default: if pyplot is imported already) or as a bare
        Agg figure.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    IndexError
        If plant is not a plant index.
    AttributeError
        If traj is not a trajectory.

    Examples
    --------
    >>> import oism.plots
    >>> ex = oism.examples.paper()
    >>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    >>> traj = oism.simulate(oism.Controller(des, dt=1e-3), ex.x0, gamma=oism.Sine(1.0), T=0.2)
    >>> fig = oism.plots.fig_states(traj, 1, system=ex.system)
    >>> len(fig.axes)
    3
    """
    offs = plant_offsets(traj, system)
    lo, hi = offs[plant], offs[plant + 1]
    t, x, xh = _arrays(traj, "t", "x", "x_hat")
    fig = _figure(pyplot)
    axes = fig.subplots(hi - lo, 1, sharex=True, squeeze=False)[:, 0]
    for i, ax in enumerate(axes):
        ax.plot(t, x[:, lo + i], color="C0", lw=1.4, label=f"$x_{{{plant + 1},{i + 1}}}$")
        ax.plot(t, xh[:, lo + i], color="C3", lw=1.0, ls="--", label=f"$\\hat x_{{{plant + 1},{i + 1}}}$")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("t")
    fig.suptitle(f"Plant {plant + 1}: state x and estimate $\\hat x$ (output feedback)")
    return fig


def fig_error(
    traj: Any, component: int = 2, *, system: Any = None, pyplot: Optional[bool] = None
) -> Any:
    """Component ``component`` (0-based; the paper's Fig. 4 shows the third, 2) of the
    estimation error x_a − x̂_a for every plant. A plant with fewer states shows its last one.

    Parameters
    ----------
    traj : Trajectory
        A run of :func:`oism.simulate`.
    component : int, default 2
        0-based state component.
    system : MultiPlant, optional
    pyplot : bool, optional
        Make the figure with pyplot (default: if pyplot is imported already) or as a bare
        Agg figure.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    AttributeError
        If traj is not a trajectory.

    Examples
    --------
    >>> import oism.plots
    >>> ex = oism.examples.paper()
    >>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    >>> traj = oism.simulate(oism.Controller(des, dt=1e-3), ex.x0, gamma=oism.Sine(1.0), T=0.2)
    >>> fig = oism.plots.fig_error(traj, system=ex.system)
    """
    offs = plant_offsets(traj, system)
    t, x, xh = _arrays(traj, "t", "x", "x_hat")
    e = x - xh
    N = len(offs) - 1
    fig = _figure(pyplot)
    axes = fig.subplots(N, 1, sharex=True, squeeze=False)[:, 0]
    for a, ax in enumerate(axes):
        n_a = offs[a + 1] - offs[a]
        c = min(component, n_a - 1)
        ax.plot(t, e[:, offs[a] + c], color=f"C{a}", lw=1.0)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"$x_{{{a + 1},{c + 1}}} - \\hat x_{{{a + 1},{c + 1}}}$")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t")
    fig.suptitle(f"Estimation error x − $\\hat x$, component {component + 1} of each plant"
                 + (" (or its last)" if any(offs[a + 1] - offs[a] <= component for a in range(N)) else ""))
    return fig


def fig_u0(traj: Any, full_state: Any = None, *, pyplot: Optional[bool] = None) -> Any:
    """The min-max LQ control u0 (spec §4, eqs. (50), (54)): ``u0(x)`` with the full state against
    ``u0(x̂)`` from outputs only (the paper's Fig. 5).

    Parameters
    ----------
    traj
        The output-feedback run (its ``u0`` is u0(x̂)).
    full_state
        The full-state run (its ``u0`` is u0(x)); if None, ``traj.u0_true`` (u0 evaluated at the
        true state along the output-feedback run) is used instead.
    pyplot : bool, optional
        As :func:`fig_states`.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    AttributeError
        If traj is not a trajectory.

    Examples
    --------
    >>> import oism.plots
    >>> ex = oism.examples.paper()
    >>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    >>> traj = oism.simulate(oism.Controller(des, dt=1e-3), ex.x0, gamma=oism.Sine(1.0), T=0.2)
    >>> fig = oism.plots.fig_u0(traj)
    """
    t, u0 = _arrays(traj, "t", "u0")
    u0 = _as2d(u0)
    if full_state is not None:
        tf, uf = _arrays(full_state, "t", "u0")
        ref_label = "full state"
    else:
        tf, uf = _arrays(traj, "t", "u0_true")
        ref_label = "along the same run"
    uf = _as2d(uf)
    fig = _figure(pyplot)
    axes = fig.subplots(u0.shape[1], 1, sharex=True, squeeze=False)[:, 0]
    for j, ax in enumerate(axes):
        sub = f"{{0,{j + 1}}}" if u0.shape[1] > 1 else "0"
        ax.plot(tf, uf[:, j], color="C0", lw=1.4, label=f"$u_{sub}(x)$, {ref_label}")
        ax.plot(t, u0[:, j], color="C3", lw=1.0, ls="--", label=f"$u_{sub}(\\hat x)$, outputs only")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t")
    fig.suptitle("Min-max LQ control $u_0$: full state against output feedback")
    return fig


def fig_s(traj: Any, *, pyplot: Optional[bool] = None, beta_dt: Optional[float] = None) -> Any:
    """|s_j(t)| of the output integral sliding variable ``s = G y + σ`` (spec §2, eqs. (11), (13)) on a
    log scale; zeros (s(0) = 0 exactly) are not drawn. ``beta_dt`` (default: ``max β·dt`` from
    ``traj.summary()`` when available) is drawn as the O(β dt) reference of a sampled sliding
    mode.

    Parameters
    ----------
    traj : Trajectory
        A run of :func:`oism.simulate`.
    beta_dt : float, optional
        The reference line (default: ``max_beta_dt`` of the summary).
    pyplot : bool, optional
        Make the figure with pyplot (default: if pyplot is imported already) or as a bare
        Agg figure.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    AttributeError
        If traj is not a trajectory.
    TypeError
        If beta_dt is not a number.

    Examples
    --------
    >>> import oism.plots
    >>> ex = oism.examples.paper()
    >>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    >>> traj = oism.simulate(oism.Controller(des, dt=1e-3), ex.x0, gamma=oism.Sine(1.0), T=0.2)
    >>> fig = oism.plots.fig_s(traj)
    """
    t, s = _arrays(traj, "t", "s")
    s = np.abs(_as2d(s))
    if beta_dt is None:
        v: Any = _summary(traj).get("max_beta_dt")
        beta_dt = float(v) if isinstance(v, (int, float)) else None
    fig = _figure(pyplot)
    ax = fig.subplots()
    for j in range(s.shape[1]):
        v = np.where(s[:, j] > 0, s[:, j], np.nan)
        ax.semilogy(t, v, lw=0.8, color=f"C{j}", label=f"$|s_{{{j + 1}}}(t)|$")
    if beta_dt and np.isfinite(beta_dt) and beta_dt > 0:
        ax.axhline(beta_dt, color="k", ls=":", lw=1.0, label=r"max $\beta\,dt$")
    ax.set_xlabel("t")
    ax.set_ylabel("|s|")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize="small")
    fig.suptitle("Sliding variable s(t): no reaching phase, |s| = O(β dt)")
    return fig


def _summary(traj: Any) -> dict:
    s = getattr(traj, "summary", None)
    if callable(s):
        s = s()
    return dict(s) if isinstance(s, dict) else {}


def fig_design(des: Any, *, pyplot: Optional[bool] = None) -> Any:
    """The min-max LQ design (spec §4): the weights λ* on the simplex, the plant costs h_a(λ*)
    against the value V* (plants with λ*_a > 0 are equalised at V*), and per iteration the
    certified bracket ``D(λ_k) ≤ V* ≤ J(λ_k)`` (dual and upper bound) with the gap ``J − D``.

    Parameters
    ----------
    des : MinMaxDesign
    pyplot : bool, optional
        Make the figure with pyplot (default: if pyplot is imported already) or as a bare
        Agg figure.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    AttributeError
        If des is not a design.

    Examples
    --------
    >>> import oism.plots
    >>> ex = oism.examples.paper()
    >>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    >>> traj = oism.simulate(oism.Controller(des, dt=1e-3), ex.x0, gamma=oism.Sine(1.0), T=0.2)
    >>> fig = oism.plots.fig_design(des)
    """
    w = np.asarray(des.weights, dtype=float)
    h = np.asarray(des.costs, dtype=float)
    N = w.shape[0]
    idx = np.arange(1, N + 1)
    fig = _figure(pyplot)
    gs = fig.add_gridspec(2, 2)
    ax_w = fig.add_subplot(gs[0, 0])
    ax_h = fig.add_subplot(gs[0, 1])
    ax_it = fig.add_subplot(gs[1, :])
    ax_w.bar(idx, w, color="C0")
    ax_w.set_xticks(idx)
    ax_w.set_xlabel("plant a")
    ax_w.set_title(r"weights $\lambda^*_a$")
    ax_w.set_ylim(0, 1)
    ax_h.bar(idx, h, color=["C1" if wa > 1e-9 else "C7" for wa in w])
    ax_h.axhline(float(des.value), color="k", ls="--", lw=1.0, label=f"V* = {float(des.value):.4f}")
    ax_h.set_xticks(idx)
    ax_h.set_xlabel("plant a")
    ax_h.set_title(r"costs $h_a(\lambda^*)$")
    ax_h.legend(loc="lower right", fontsize="small")
    hist = list(getattr(des, "history", []) or [])
    if hist:
        k = np.arange(1, len(hist) + 1)
        upper = np.array([float(e.get("upper", np.nan)) for e in hist])
        dual = np.array([float(e.get("dual", np.nan)) for e in hist])
        best_up = np.minimum.accumulate(np.where(np.isfinite(upper), upper, np.inf))
        best_lo = np.maximum.accumulate(np.where(np.isfinite(dual), dual, -np.inf))
        ax_it.plot(k, best_up, "o-", color="C3", ms=3, label=r"best $J(\lambda_k)$ (upper)")
        ax_it.plot(k, best_lo, "s-", color="C0", ms=3, label=r"best $D(\lambda_k)$ (lower)")
        ax_it.set_xlabel("Riccati solve k")
        ax_it.set_ylabel("value")
        ax_it.grid(alpha=0.3)
        gap = best_up - best_lo
        ax2 = ax_it.twinx()
        ax2.semilogy(k, np.where(gap > 0, gap, np.nan), color="C2", lw=0.8, ls=":", label="gap J − D")
        ax2.set_ylabel("gap")
        lines = ax_it.get_lines() + ax2.get_lines()
        ax_it.legend(lines, [ln.get_label() for ln in lines], loc="upper right", fontsize="small")
    else:
        ax_it.text(0.5, 0.5, "no iteration history", ha="center", va="center", transform=ax_it.transAxes)
    ax_it.set_title(f"certified gap {float(des.gap):.2e} after {int(des.iterations)} solves")
    fig.suptitle("Min-max LQ design")
    fig.tight_layout()
    return fig


def plot_trajectory(
    traj: Any, *, system: Any = None, pyplot: Optional[bool] = None, title: Optional[str] = None
) -> Any:
    """An overview of one closed-loop run (for notebooks): per plant |x_a| and |x_a − x̂_a|
    (log), the control u = u0 + u1 (spec §2), |s(t)| (log) and γ(t).

    Parameters
    ----------
    traj
        A trajectory of :func:`oism.simulate`.
    system
        Anything with ``x_offsets`` (a :class:`oism.MultiPlant`) to split x by plant; without
        it the trajectory's own offsets are used if it has them, else x is one block.
    pyplot : bool, optional
        As :func:`fig_states`.
    title : str, optional
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    AttributeError
        If traj is not a trajectory.

    Examples
    --------
    >>> import oism.plots
    >>> ex = oism.examples.paper()
    >>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    >>> traj = oism.simulate(oism.Controller(des, dt=1e-3), ex.x0, gamma=oism.Sine(1.0), T=0.2)
    >>> fig = oism.plots.plot_trajectory(traj, system=ex.system)
    """
    offs = plant_offsets(traj, system)
    t, x, xh, u, u0, s, g = _arrays(traj, "t", "x", "x_hat", "u", "u0", "s", "gamma")
    u, u0, s, g = (_as2d(a) for a in (u, u0, s, g))
    fig = _figure(pyplot)
    axes = fig.subplots(2, 2, sharex=True)
    ax_x, ax_e, ax_u, ax_s = axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]
    for a in range(len(offs) - 1):
        blk = slice(offs[a], offs[a + 1])
        ax_x.plot(t, np.linalg.norm(x[:, blk], axis=1), color=f"C{a}", lw=1.0, label=f"plant {a + 1}")
        err = np.linalg.norm(x[:, blk] - xh[:, blk], axis=1)
        ax_e.semilogy(t, np.where(err > 0, err, np.nan), color=f"C{a}", lw=0.8, label=f"plant {a + 1}")
    ax_x.set_title(r"$|x_a(t)|$")
    ax_x.legend(fontsize="small")
    ax_e.set_title(r"$|x_a - \hat x_a|$")
    for j in range(u.shape[1]):
        ax_u.plot(t, u[:, j], color="0.7", lw=0.4, label="u" if j == 0 else None)
        ax_u.plot(t, u0[:, j], color=f"C{j}", lw=1.2, label=f"$u_{{0,{j + 1}}}$")
        ax_u.plot(t, -g[:, j], color=f"C{j}", lw=0.8, ls=":", label=f"$-\\gamma_{{{j + 1}}}$")
    ax_u.set_title(r"control $u = u_0 + u_1$")
    ax_u.legend(fontsize="small")
    for j in range(s.shape[1]):
        v = np.abs(s[:, j])
        ax_s.semilogy(t, np.where(v > 0, v, np.nan), color=f"C{j}", lw=0.8)
    ax_s.set_title(r"$|s(t)|$")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t")
    fig.suptitle(title or "Closed loop (output integral sliding mode + min-max LQ)")
    fig.tight_layout()
    return fig


def plot_design(des: Any, *, pyplot: Optional[bool] = None) -> Any:
    """The design figure of :func:`fig_design` (for notebooks: ``oism.plots.plot_design(des)``).

    Parameters
    ----------
    des : MinMaxDesign
    pyplot : bool, optional
        Make the figure with pyplot (default: if pyplot is imported already) or as a bare
        Agg figure.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    AttributeError
        If des is not a design.

    Examples
    --------
    >>> import oism.plots
    >>> ex = oism.examples.paper()
    >>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    >>> traj = oism.simulate(oism.Controller(des, dt=1e-3), ex.x0, gamma=oism.Sine(1.0), T=0.2)
    >>> fig = oism.plots.plot_design(des)
    """
    return fig_design(des, pyplot=pyplot)


def paper_figures(
    traj: Any,
    full_state: Any = None,
    design: Any = None,
    *,
    system: Any = None,
    which: Sequence[str] = ("states", "error", "u0", "s", "design"),
) -> List[Tuple[str, str, Any]]:
    """The figures of an end-to-end run as ``(stem, caption, Figure)``, in the paper's order."""
    out: List[Tuple[str, str, Any]] = []
    offs = plant_offsets(traj, system)
    if "states" in which:
        for a in range(len(offs) - 1):
            out.append(
                (
                    f"fig{a + 1}_plant{a + 1}_states",
                    f"Plant {a + 1}: x against the estimate x̂ (paper Figs. 1–3)",
                    fig_states(traj, a, system=system, pyplot=False),
                )
            )
    if "error" in which:
        out.append(("fig4_error", "Third component of x − x̂ for each plant (paper Fig. 4)", fig_error(traj, system=system, pyplot=False)))
    if "u0" in which:
        out.append(("fig5_u0", "u0(x) with the full state against u0(x̂) from outputs (paper Fig. 5)", fig_u0(traj, full_state, pyplot=False)))
    if "s" in which:
        out.append(("s_log", "|s(t)| on a log scale: s(0) = 0, |s| = O(β dt)", fig_s(traj, pyplot=False)))
    if "design" in which and design is not None:
        out.append(("design", "Min-max design: λ*, h(λ*) against V*, certified bracket per iteration", fig_design(design, pyplot=False)))
    return out
