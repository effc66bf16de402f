"""Figures of a design and of closed-loop runs, mirroring Bejarano, Poznyak & Fridman (ACC 2007).

Every function returns a :class:`matplotlib.figure.Figure` and never changes global matplotlib
state: without :mod:`matplotlib.pyplot` imported the figure is a bare ``Figure`` on the Agg
canvas (files, servers, CI); when pyplot is already imported (a notebook or script that uses
``plt``), the figure is made by ``plt.figure`` so that ``plt.show()`` and inline display work.
Pass ``pyplot=True``/``False`` to choose explicitly.

The paper's figures (docs/method.md §6):

- :func:`fig_states` — one plant's x against the estimate x̂ (Figs. 1–3);
- :func:`fig_error` — a component of x − x̂ for every plant (Fig. 4: the third one);
- :func:`fig_u0` — u0(x) with the full state against u0(x̂) from outputs only (Fig. 5);
- :func:`fig_s` — |s(t)| on a log scale (s(0) = 0 and max|s| = O(β dt): no reaching phase,
  docs/method.md §2, eqs. (11)–(15));
- :func:`fig_design` — λ*, h(λ*) against V* and the certified bracket ``D(λ_k) ≤ V* ≤ J(λ_k)``
  per iteration (docs/method.md §4).

Notebook helpers: :func:`plot_trajectory` (an overview of one run) and :func:`plot_design`.
Figures are :data:`FIGSIZE` inches at :data:`DPI` (``FIGSIZE_PX`` pixels) when saved by
:func:`save`.

Every axis is labelled (time in seconds, :data:`TIME_LABEL`; the quantity's symbol on the
other axis), every figure has a title naming the paper's figure it mirrors, the legends are
figure legends outside the axes (constrained layout), and the state, error and control figures
have a zoom column on t ≤ :data:`ZOOM_TC` · t_c, where the estimate's transient is.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = [
    "DPI",
    "FIGSIZE",
    "FIGSIZE_PX",
    "TIME_LABEL",
    "ZOOM_TC",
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
#: Label of every time axis (the loop's time is in seconds).
TIME_LABEL = "time t [s]"
#: The zoom panels cover t ∈ [0, ZOOM_TC · t_c], t_c the observer's designed convergence time
#: (``traj.summary()["t_c"]``, ``ctrl.gains["observer"]["estimator"]["t_c"]``): the estimate's transient.
ZOOM_TC = 4.0


def _figure(pyplot: Optional[bool] = None, figsize: Tuple[float, float] = FIGSIZE) -> Any:
    # Constrained layout keeps the figure legends (placed "outside") clear of the axes.
    use_plt = ("matplotlib.pyplot" in sys.modules) if pyplot is None else pyplot
    if use_plt:
        import matplotlib.pyplot as plt

        return plt.figure(figsize=figsize, dpi=DPI, layout="constrained")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _legend(fig: Any, handles: Sequence[Any], where: str = "lower", ncol: Optional[int] = None) -> None:
    """One legend for the whole figure, outside every axes (under the title or under the
    x labels), so that it never covers data."""
    handles = [h for h in handles if not str(h.get_label()).startswith("_")]
    if handles:
        fig.legend(handles, [h.get_label() for h in handles], loc=f"outside {where} center",
                   ncol=ncol or min(len(handles), 4), fontsize="small", frameon=False)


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


def _summary(traj: Any) -> dict:
    s = getattr(traj, "summary", None)
    if callable(s):
        s = s()
    return dict(s) if isinstance(s, dict) else {}


def _t_c(traj: Any) -> Optional[float]:
    v = _summary(traj).get("t_c")
    return float(v) if isinstance(v, (int, float)) and np.isfinite(v) and v > 0 else None


def _zoom_end(traj: Any, t: np.ndarray) -> float:
    """The end of the zoom on the transient: ZOOM_TC · t_c (5 % of the run without t_c), at
    least a few recorded samples."""
    tc = _t_c(traj)
    end = ZOOM_TC * tc if tc is not None else 0.05 * float(t[-1])
    if t.size > 8:
        end = max(end, float(t[min(8, t.size - 1)]))
    return min(end, float(t[-1]))


def _positive(v: np.ndarray) -> np.ndarray:
    """``v`` with zeros as NaN: a log axis cannot show them (s(0) = 0, x̂ = x in a full-state run)."""
    return np.where(v > 0, v, np.nan)


def _t_c_designed(traj: Any) -> bool:
    return _summary(traj).get("t_c_designed") is not False


def _mark_t_c(ax: Any, traj: Any) -> Any:
    tc = _t_c(traj)
    if tc is None:
        return None
    label = (r"$t_c$ (designed convergence of $\hat x$)" if _t_c_designed(traj)
             else r"$t_c$ = 0.05 T (no designed convergence time)")
    return ax.axvline(tc, color="0.4", ls=":", lw=0.9, label=label)


def _state_panels(fig: Any, rows: int) -> Tuple[List[Any], List[Any]]:
    """``rows`` × 2 axes: the whole run on the left, the zoom on the transient on the right,
    each column sharing its time axis."""
    gs = fig.add_gridspec(rows, 2, width_ratios=(3.0, 1.4))
    left: List[Any] = []
    right: List[Any] = []
    for i in range(rows):
        left.append(fig.add_subplot(gs[i, 0], sharex=left[0] if left else None))
        right.append(fig.add_subplot(gs[i, 1], sharex=right[0] if right else None))
    for col in (left, right):
        for ax in col[:-1]:
            ax.tick_params(labelbottom=False)
        col[-1].set_xlabel(TIME_LABEL)
    for ax in left + right:
        ax.grid(alpha=0.3, which="both")
    return left, right


def _zoom_titles(left: Sequence[Any], right: Sequence[Any], t_z: float) -> None:
    left[0].set_title("whole run", fontsize="medium")
    right[0].set_title(f"zoom: t ≤ {t_z:.3g} s", fontsize="medium")


def _paper_fig(k: int) -> str:
    return f"paper Fig. {k}"


def fig_states(traj: Any, plant: int = 0, *, system: Any = None, pyplot: Optional[bool] = None) -> Any:
    """Plant ``plant``'s (0-based) state x_a(t) against the estimate x̂_a(t): the paper's
    Figs. 1–3 (one per plant). x̂ = x̃ + H⁺ V is the hierarchical observer's output (docs/method.md §3,
    eq. (47)); in a full-state run it equals x.

    One row per state component and a last row with ‖x_a − x̂_a‖ on a log scale; the left
    column is the whole run, the right one zooms on t ≤ :data:`ZOOM_TC` · t_c, where the
    estimate converges (a transient of a few hundredths of a second in the paper's example).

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
    >>> len(fig.axes)  # 3 states and the log-scale error, each whole run and zoomed
    8
    """
    offs = plant_offsets(traj, system)
    lo, hi = offs[plant], offs[plant + 1]
    t, x, xh = _arrays(traj, "t", "x", "x_hat")
    t_z = _zoom_end(traj, t)
    z = t <= t_z
    fig = _figure(pyplot)
    left, right = _state_panels(fig, hi - lo + 1)
    handles: List[Any] = []
    for i in range(hi - lo):
        sym = f"{plant + 1},{i + 1}"
        for ax, m in ((left[i], slice(None)), (right[i], z)):
            h1 = ax.plot(t[m], x[m, lo + i], color="C0", lw=1.4, label=r"state $x$")[0]
            h2 = ax.plot(t[m], xh[m, lo + i], color="C3", lw=1.0, ls="--", label=r"estimate $\hat x$")[0]
            ax.set_ylabel(f"$x_{{{sym}}}$, $\\hat x_{{{sym}}}$")
        if i == 0:
            handles = [h1, h2]
    err = np.linalg.norm(x[:, lo:hi] - xh[:, lo:hi], axis=1)
    ylab = f"$\\|x_{{{plant + 1}}} - \\hat x_{{{plant + 1}}}\\|$"
    for ax, m in ((left[-1], slice(None)), (right[-1], z)):
        ax.semilogy(t[m], _positive(err[m]), color="C2", lw=0.9, label=r"$\|x - \hat x\|$ (log scale)")
        ax.set_ylabel(ylab)
        if not np.any(err[m] > 0):
            ax.text(0.5, 0.5, r"$\hat x = x$", ha="center", va="center", transform=ax.transAxes)
    handles.append(left[-1].get_lines()[0])
    for ax in right:
        tc = _mark_t_c(ax, traj)
    if tc is not None:
        handles.append(tc)
    _zoom_titles(left, right, t_z)
    fig.suptitle(f"{_paper_fig(plant + 1) if plant < 3 else 'as paper Figs. 1–3'}: plant {plant + 1}, "
                 f"state $x_{{{plant + 1}}}$ and estimate $\\hat x_{{{plant + 1}}}$ from outputs only")
    _legend(fig, handles)
    return fig


def fig_error(
    traj: Any, component: int = 2, *, system: Any = None, pyplot: Optional[bool] = None
) -> Any:
    """Component ``component`` (0-based; the paper's Fig. 4 shows the third, 2) of the
    estimation error x_a − x̂_a for every plant (one row each; the right column zooms on
    t ≤ :data:`ZOOM_TC` · t_c). A plant with fewer states shows its last one.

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
    t_z = _zoom_end(traj, t)
    z = t <= t_z
    e = x - xh
    N = len(offs) - 1
    fig = _figure(pyplot)
    left, right = _state_panels(fig, N)
    handles: List[Any] = []
    for a in range(N):
        n_a = offs[a + 1] - offs[a]
        c = min(component, n_a - 1)
        for ax, m in ((left[a], slice(None)), (right[a], z)):
            h = ax.plot(t[m], e[m, offs[a] + c], color=f"C{a}", lw=1.0, label=f"plant {a + 1}")[0]
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(f"$e_{{{a + 1},{c + 1}}} = x_{{{a + 1},{c + 1}}} - \\hat x_{{{a + 1},{c + 1}}}$",
                          fontsize="small")
        handles.append(h)
    tc = None
    for ax in right:
        tc = _mark_t_c(ax, traj)
    if tc is not None:
        handles.append(tc)
    _zoom_titles(left, right, t_z)
    last = " (or its last)" if any(offs[a + 1] - offs[a] <= component for a in range(N)) else ""
    fig.suptitle(f"{_paper_fig(4)}: estimation error $e = x - \\hat x$, component {component + 1} "
                 f"of each plant{last}")
    _legend(fig, handles)
    return fig


def fig_u0(traj: Any, full_state: Any = None, *, pyplot: Optional[bool] = None) -> Any:
    """The min-max LQ control u0 (docs/method.md §4, eqs. (50), (54)): ``u0(x)`` with the full state against
    ``u0(x̂)`` from outputs only (the paper's Fig. 5); the right column zooms on
    t ≤ :data:`ZOOM_TC` · t_c, where u0(x̂) differs while x̂ converges.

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
    t_z = _zoom_end(traj, t)
    z, zf = t <= t_z, tf <= t_z
    fig = _figure(pyplot)
    left, right = _state_panels(fig, u0.shape[1])
    handles: List[Any] = []
    for j in range(u0.shape[1]):
        sub = f"{{0,{j + 1}}}" if u0.shape[1] > 1 else "0"
        for ax, m, mf in ((left[j], slice(None), slice(None)), (right[j], z, zf)):
            h1 = ax.plot(tf[mf], uf[mf, j], color="C0", lw=1.4, label=f"$u_0(x)$, {ref_label}")[0]
            h2 = ax.plot(t[m], u0[m, j], color="C3", lw=1.0, ls="--", label=r"$u_0(\hat x)$, outputs only")[0]
            ax.set_ylabel(f"$u_{sub}$")
        if j == 0:
            handles = [h1, h2]
    tc = None
    for ax in right:
        tc = _mark_t_c(ax, traj)
    if tc is not None:
        handles.append(tc)
    _zoom_titles(left, right, t_z)
    fig.suptitle(f"{_paper_fig(5)}: min-max LQ control $u_0$, full state against output feedback")
    _legend(fig, handles)
    return fig


def _beta(ctrl: Any) -> Any:
    """β(t) of a controller's report (``ctrl.gains["sliding"]["beta"]``; None if unknown)."""
    gains = getattr(ctrl, "gains", None) or {}
    return (gains.get("sliding") or {}).get("beta") if isinstance(gains, dict) else None


def _profile_at(prof: Any, t: np.ndarray) -> Optional[np.ndarray]:
    """A gain profile of ``ctrl.gains`` (``{"constant": c}``, ``{"exp": {c0, c1, rate}}``,
    ``{"table": {t0, h, width, values}}``, linear between nodes) at the times ``t``; the
    largest component when it has several. None if ``prof`` is not one."""
    if isinstance(prof, (int, float)):
        return np.full(t.shape, float(prof))
    if not isinstance(prof, Mapping):
        return None
    if "constant" in prof:
        return np.full(t.shape, float(np.max(prof["constant"])))
    if "exp" in prof:
        e = prof["exp"]
        return float(np.max(e["c0"])) + float(np.max(e["c1"])) * np.exp(-float(e["rate"]) * t)
    if "table" in prof:
        tab = prof["table"]
        vals = np.asarray(tab["values"], dtype=float)
        width = max(int(tab.get("width", 1) or 1), 1)
        vals = vals.reshape(-1, width).max(axis=1)
        nodes = float(tab.get("t0", 0.0)) + float(tab["h"]) * np.arange(vals.size)
        return np.interp(t, nodes, vals)
    return None


def fig_s(traj: Any, *, pyplot: Optional[bool] = None, beta_dt: Optional[float] = None,
          ctrl: Any = None) -> Any:
    """|s_j(t)| of the output integral sliding variable ``s = G y + σ`` (docs/method.md §2, eqs. (11), (13)) on a
    log scale; zeros (s(0) = 0 exactly) are not drawn.

    The reference is β(t)·dt, the width of a sampled sliding mode, from ``ctrl.gains["sliding"]["beta"]``
    when ``ctrl`` (the :class:`oism.Controller` of the run) is given, else the constant
    ``beta_dt`` (default: ``max β·dt`` of ``traj.summary()``). Within one sample s also drifts
    by the matched disturbance, so |s| stays within about (β(t) + |γ(t)|)·dt and crosses
    β(t)·dt where |γ| is large (on the demo: by up to 76 %, where γ = sin t ≈ ±1). At t ≈ 0,
    |s| ≈ β(0)·dt: β(t) starts high to cover the estimation error before x̂ has converged (on
    the demo β = 9.8 until the first window estimates, 1.3 from t = 0.02 s on; t_c = 0.025 s);
    the figure says so when it happens.

    Parameters
    ----------
    traj : Trajectory
        A run of :func:`oism.simulate`.
    beta_dt : float, optional
        The constant reference line when ``ctrl`` is not given (default: ``max_beta_dt`` of
        the summary).
    ctrl : Controller, optional
        The run's controller: the reference is then its β(t)·dt (and (β(t) + |γ(t)|)·dt).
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
    t, s, g = _arrays(traj, "t", "s", "gamma")
    s = np.abs(_as2d(s))
    g = np.abs(_as2d(g)).max(axis=1)
    beta_t: Optional[np.ndarray] = None
    if ctrl is not None:
        b = _profile_at(_beta(ctrl), t)
        if b is not None:
            beta_t = b * float(ctrl.dt)
    if beta_t is None and beta_dt is None:
        v: Any = _summary(traj).get("max_beta_dt")
        beta_dt = float(v) if isinstance(v, (int, float)) else None
    fig = _figure(pyplot)
    ax = fig.subplots()
    handles: List[Any] = []
    for j in range(s.shape[1]):
        handles.append(ax.semilogy(t, _positive(s[:, j]), lw=0.8, color=f"C{j}", label=f"$|s_{{{j + 1}}}(t)|$")[0])
    top = float(np.nanmax(s)) if np.any(s > 0) else 1.0
    if beta_t is not None:
        handles.append(ax.semilogy(t, beta_t, color="k", ls="--", lw=1.0, label=r"$\beta(t)\,dt$")[0])
        if np.any(g > 0):
            handles.append(ax.semilogy(t, beta_t + g * float(ctrl.dt), color="0.5", ls=":", lw=1.0,
                                       label=r"$(\beta(t) + |\gamma(t)|)\,dt$ (+ the drift of $GCA(x - \hat x)$)")[0])
    elif beta_dt and np.isfinite(beta_dt) and beta_dt > 0:
        handles.append(ax.axhline(beta_dt, color="k", ls=":", lw=1.0, label=r"max $\beta\,dt$"))
    tc = _t_c(traj)
    if tc is not None and t.size > 2:
        handles.append(ax.axvspan(0.0, min(tc, float(t[-1])), color="0.85", alpha=0.6, lw=0,
                                  label=r"$t < t_c$: $\hat x$ converging" if _t_c_designed(traj)
                                  else r"$t < t_c$ = 0.05 T"))
    # The first samples: |s| ≈ β(0) dt, far above the later level when β is raised at the start.
    high = _high_start(t, s, beta_t, tc)
    if high is not None:
        early, later = high
        k0 = int(np.nanargmax(np.where(t <= tc, s.max(axis=1), np.nan)))
        ax.annotate(f"t ≈ 0: |s| ≈ β(0)·dt = {early:.1e}: β(0) is {early / later:.1f}× its later level,\n"
                    f"covering the estimation error before $\\hat x$ has converged ($t_c$ = {tc:.3g} s)",
                    xy=(float(t[k0]), float(s[k0].max())), xytext=(0.12, 0.97),
                    textcoords="axes fraction", va="top", fontsize="small",
                    arrowprops=dict(arrowstyle="->", lw=0.8))
    ax.set_ylim(top=top * 30.0)  # room above the data for the annotation
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel(r"$|s_j(t)|$ (log scale)")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(r"sampled sliding mode: $s(0) = 0$, $|s| = O(\beta\,dt)$", fontsize="medium")
    fig.suptitle("Sliding variable s = G y + σ: no reaching phase (not a figure of the paper)")
    _legend(fig, handles, where="lower", ncol=2)
    return fig


def fig_design(des: Any, *, pyplot: Optional[bool] = None) -> Any:
    """The min-max LQ design (docs/method.md §4): the weights λ* on the simplex, the plant costs h_a(λ*)
    against the value V* (the active plants, λ*_a > 0, are equalised at V*), and per iteration
    the certified bracket ``D(λ_k) ≤ V* ≤ J(λ_k)`` (dual and upper bound) with the gap ``J − D``
    on a log scale, floored at ε·V* (ε the machine epsilon) so that a gap of 0 stays visible.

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
    from matplotlib.patches import Patch

    w = np.asarray(des.weights, dtype=float)
    h = np.asarray(des.costs, dtype=float)
    value = float(des.value)
    N = w.shape[0]
    idx = np.arange(1, N + 1)
    active = w > 1e-9
    colors = ["C1" if a else "C7" for a in active]
    fig = _figure(pyplot)
    gs = fig.add_gridspec(2, 2)
    ax_w = fig.add_subplot(gs[0, 0])
    ax_h = fig.add_subplot(gs[0, 1])
    ax_it = fig.add_subplot(gs[1, :])
    ax_w.bar(idx, w, color=colors)
    ax_w.set_xticks(idx)
    ax_w.set_xlabel("plant a")
    ax_w.set_ylabel(r"$\lambda^*_a$")
    ax_w.set_title(r"weights $\lambda^*$ on the simplex", fontsize="medium")
    ax_w.set_ylim(0, 1)
    ax_h.bar(idx, h, color=colors)
    v_line = ax_h.axhline(value, color="k", ls="--", lw=1.0, label=f"V* = {value:.4f}")
    ax_h.set_xticks(idx)
    ax_h.set_xlabel("plant a")
    ax_h.set_ylabel(r"$h_a(\lambda^*)$")
    ax_h.set_ylim(0, max(float(np.max(h)) if h.size else 0.0, value) * 1.1 or 1.0)
    ax_h.set_title(r"costs $h_a(\lambda^*)$", fontsize="medium")
    handles: List[Any] = [Patch(color="C1", label=r"active plant ($\lambda^*_a > 0$)"),
                          Patch(color="C7", label=r"inactive plant ($\lambda^*_a = 0$)"), v_line]
    hist = list(getattr(des, "history", []) or [])
    if hist:
        k = np.arange(1, len(hist) + 1)
        upper = np.array([float(e.get("upper", np.nan)) for e in hist])
        dual = np.array([float(e.get("dual", np.nan)) for e in hist])
        best_up = np.minimum.accumulate(np.where(np.isfinite(upper), upper, np.inf))
        best_lo = np.maximum.accumulate(np.where(np.isfinite(dual), dual, -np.inf))
        handles.append(ax_it.plot(k, best_up, "o-", color="C3", ms=3, label=r"best $J(\lambda_k)$ (upper)")[0])
        handles.append(ax_it.plot(k, best_lo, "s-", color="C0", ms=3, label=r"best $D(\lambda_k)$ (lower)")[0])
        ax_it.set_xlabel("Riccati solve k")
        ax_it.set_ylabel("cost bound")
        ax_it.grid(alpha=0.3)
        floor = np.finfo(float).eps * max(abs(value), np.finfo(float).tiny)
        gap = np.where(np.isfinite(best_up - best_lo), np.maximum(best_up - best_lo, floor), np.nan)
        ax2 = ax_it.twinx()
        handles.append(ax2.semilogy(k, gap, color="C2", lw=0.9, ls=":", marker=".", ms=4,
                                    label=f"gap J − D (log, floored at ε·V* = {floor:.1e})")[0])
        ax2.set_ylabel("gap J − D")
    else:
        ax_it.text(0.5, 0.5, "no iteration history", ha="center", va="center", transform=ax_it.transAxes)
        ax_it.set_xlabel("Riccati solve k")
        ax_it.set_ylabel("cost bound")
    ax_it.set_title(f"certified bracket: gap {float(des.gap):.2e} after {int(des.iterations)} solves",
                    fontsize="medium")
    fig.suptitle("Min-max LQ design (the paper's eqs. (50)–(53); not a figure of the paper)")
    _legend(fig, handles, where="lower", ncol=3)
    return fig


def plot_trajectory(
    traj: Any, *, system: Any = None, pyplot: Optional[bool] = None, title: Optional[str] = None
) -> Any:
    """An overview of one closed-loop run (for notebooks): per plant ‖x_a‖ and ‖x_a − x̂_a‖
    (log), the control u = u0 + u1 (docs/method.md §2) with −γ, and |s(t)| (log).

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
    handles: List[Any] = []
    for a in range(len(offs) - 1):
        blk = slice(offs[a], offs[a + 1])
        handles.append(ax_x.plot(t, np.linalg.norm(x[:, blk], axis=1), color=f"C{a}", lw=1.0, label=f"plant {a + 1}")[0])
        err = np.linalg.norm(x[:, blk] - xh[:, blk], axis=1)
        ax_e.semilogy(t, _positive(err), color=f"C{a}", lw=0.8)
    ax_x.set_title(r"state norm per plant", fontsize="medium")
    ax_x.set_ylabel(r"$\|x_a(t)\|$")
    ax_e.set_title(r"estimation error (log scale)", fontsize="medium")
    ax_e.set_ylabel(r"$\|x_a - \hat x_a\|$")
    for j in range(u.shape[1]):
        hu = ax_u.plot(t, u[:, j], color="0.7", lw=0.4, label=r"$u = u_0 + u_1$")[0]
        h0 = ax_u.plot(t, u0[:, j], color=f"C{j}", lw=1.2, label=r"$u_0$")[0]
        hg = ax_u.plot(t, -g[:, j], color=f"C{j}", lw=0.8, ls=":", label=r"$-\gamma$")[0]
        if j == 0:
            handles += [hu, h0, hg]
    ax_u.set_title("control (one colour per input)", fontsize="medium")
    ax_u.set_ylabel(r"$u_j$, $u_{0,j}$, $-\gamma_j$")
    for j in range(s.shape[1]):
        ax_s.semilogy(t, _positive(np.abs(s[:, j])), color=f"C{j}", lw=0.8)
    ax_s.set_title("sliding variable (log scale)", fontsize="medium")
    ax_s.set_ylabel(r"$|s_j(t)|$")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel(TIME_LABEL)
    fig.suptitle(title or "Closed loop (output integral sliding mode + min-max LQ)")
    _legend(fig, handles, where="lower", ncol=min(len(handles), 6))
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


def _high_start(t: np.ndarray, s: np.ndarray, beta_dt: Optional[np.ndarray], tc: Optional[float]) -> Optional[Tuple[float, float]]:
    """``(β(0)·dt, later median β·dt)`` when β starts more than twice its later level and |s|
    reaches about β(0)·dt before t_c (the unit law: |s| ≈ β dt; a boundary layer keeps |s|
    well inside, and then there is nothing to explain); else None."""
    if beta_dt is None or tc is None or not np.any(t > 2 * tc) or not np.any(t <= tc):
        return None
    early, later = float(np.max(beta_dt[t <= tc])), float(np.median(beta_dt[t > 2 * tc]))
    if early > 2 * later and float(np.max(s[t <= tc])) >= 0.5 * early:
        return early, later
    return None


def s_caption(traj: Any, ctrl: Any = None) -> str:
    """The caption of :func:`fig_s`: why |s| can exceed β·dt, from the run's own β(t)."""
    text = "|s(t)| on a log scale: s(0) = 0 (no reaching phase) and |s| = O(β dt)"
    t = np.asarray(traj.t, dtype=float)
    b = _profile_at(_beta(ctrl), t) if ctrl is not None else None
    tc = _t_c(traj)
    s = np.abs(_as2d(np.asarray(traj.s, dtype=float)))
    if _high_start(t, s, None if b is None else b * float(ctrl.dt), tc) is not None:
        text += (". At t ≈ 0 |s| ≈ β(0)·dt, higher than later because β(t) starts high to cover the "
                 "estimation error before the estimate has converged")
    return text + ("; within one sample s also drifts by (|γ| + |GCA(x − x̂)|)·dt, so |s| may cross β(t)·dt")


def paper_figures(
    traj: Any,
    full_state: Any = None,
    design: Any = None,
    *,
    system: Any = None,
    which: Sequence[str] = ("states", "error", "u0", "s", "design"),
    ctrl: Any = None,
) -> List[Tuple[str, str, Any]]:
    """The figures of an end-to-end run as ``(stem, caption, Figure)``, in the paper's order;
    ``ctrl`` (the run's controller) gives β(t) to the |s| figure."""
    out: List[Tuple[str, str, Any]] = []
    offs = plant_offsets(traj, system)
    if "states" in which:
        for a in range(len(offs) - 1):
            out.append(
                (
                    f"fig{a + 1}_plant{a + 1}_states",
                    f"Plant {a + 1}: x against the estimate x̂, with ‖x − x̂‖ (log) and a zoom on the transient (paper Figs. 1–3)",
                    fig_states(traj, a, system=system, pyplot=False),
                )
            )
    if "error" in which:
        out.append(("fig4_error", "Third component of x − x̂ for each plant, with a zoom on the transient (paper Fig. 4)", fig_error(traj, system=system, pyplot=False)))
    if "u0" in which:
        out.append(("fig5_u0", "u0(x) with the full state against u0(x̂) from outputs (paper Fig. 5)", fig_u0(traj, full_state, pyplot=False)))
    if "s" in which:
        out.append(("s_log", s_caption(traj, ctrl), fig_s(traj, pyplot=False, ctrl=ctrl)))
    if "design" in which and design is not None:
        out.append(("design", "Min-max design: λ* (active/inactive plants), h(λ*) against V*, certified bracket and gap per iteration", fig_design(design, pyplot=False)))
    return out
