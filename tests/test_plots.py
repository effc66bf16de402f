"""Every figure oism draws, checked as a reader of a paper would: each axes has an x and a y
label (a column of stacked panels may share the bottom one's time label), each figure a title,
time axes say their unit, no legend sits on the data, the zoom panels cover the estimate's
transient, and the design's gap stays visible when it reaches 0 on its log axis."""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path
from typing import Any, Dict, List, Tuple

import numpy as np
import pytest

import oism
from oism import demo, plots, report

matplotlib = pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parents[1]

#: A legend may cover at most this fraction of the plotted points of any axes.
MAX_COVERED = 0.01


@pytest.fixture(scope="module")
def run() -> Dict[str, Any]:
    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    ctrl = oism.Controller(des, dt=1e-3, q=1.0, mu=2.0)
    traj = oism.simulate(ctrl, ex.x0, gamma=oism.Sine(1.0, 1.0), T=1.0)
    full = oism.simulate(ctrl, ex.x0, gamma=oism.Sine(1.0, 1.0), T=1.0, full_state=True)
    # The paper's realisation: constant gains, no designed t_c (the 0.05 T stand-in).
    paper_ctrl = oism.Controller(des, dt=1e-3, q=1.0, mu=2.0, gains="paper")
    paper_traj = oism.simulate(paper_ctrl, ex.x0, gamma=oism.Sine(1.0, 1.0), T=1.0)
    # The automatic gains with the paper's discontinuous u1 (the default is a boundary layer).
    unit_ctrl = oism.Controller(des, dt=1e-3, q=1.0, mu=2.0, gains={"sliding": {"switching": {"law": "unit"}}})
    unit_traj = oism.simulate(unit_ctrl, ex.x0, gamma=oism.Sine(1.0, 1.0), T=1.0)
    return dict(ex=ex, des=des, ctrl=ctrl, traj=traj, full=full, paper_ctrl=paper_ctrl, paper_traj=paper_traj,
                unit_ctrl=unit_ctrl, unit_traj=unit_traj)


def all_figures(r: Dict[str, Any]) -> List[Tuple[str, Any]]:
    ex, des, ctrl, traj, full = r["ex"], r["des"], r["ctrl"], r["traj"], r["full"]
    figs: List[Tuple[str, Any]] = [
        ("plot_trajectory", plots.plot_trajectory(traj, system=ex.system, pyplot=False)),
        ("plot_design", plots.plot_design(des, pyplot=False)),
        ("fig_design", plots.fig_design(des, pyplot=False)),
        ("fig_error", plots.fig_error(traj, system=ex.system, pyplot=False)),
        ("fig_u0 (same run)", plots.fig_u0(traj, pyplot=False)),
        ("fig_u0 (full state)", plots.fig_u0(traj, full, pyplot=False)),
        ("fig_s (no ctrl)", plots.fig_s(traj, pyplot=False)),
        ("fig_s (ctrl)", plots.fig_s(traj, pyplot=False, ctrl=ctrl)),
        ("fig_states (full-state run)", plots.fig_states(full, 1, system=ex.system, pyplot=False)),
        ("traj.plot()", traj.plot(ex.system)),
        ("fig_s (paper preset)", plots.fig_s(r["paper_traj"], pyplot=False, ctrl=r["paper_ctrl"])),
        ("fig_states (paper preset)", plots.fig_states(r["paper_traj"], 2, system=ex.system, pyplot=False)),
        ("des.plot()", des.plot()),
    ]
    figs += [(f"fig_states({a})", plots.fig_states(traj, a, system=ex.system, pyplot=False)) for a in range(3)]
    # The demo's PNGs are these Figure objects (oism.demo.execute saves paper_figures).
    figs += [(f"demo {stem}", fig) for stem, _, fig in
             plots.paper_figures(traj, full, des, system=ex.system, ctrl=ctrl)]
    return figs


def _shares_labelled_x(ax: Any) -> bool:
    return any(o.get_xlabel() for o in ax.get_shared_x_axes().get_siblings(ax))


def _points(ax: Any) -> np.ndarray:
    """Display coordinates of everything plotted in ``ax``: line vertices and bar centres."""
    pts = []
    for ln in ax.get_lines():
        xy = np.asarray(ln.get_xydata(), dtype=float)
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if xy.size:
            pts.append(ax.transData.transform(xy))
    for p in ax.patches:
        bb = p.get_window_extent()
        if bb.width > 0 and bb.height > 0:
            pts.append(np.array([[bb.x0 + bb.width / 2, bb.y0 + bb.height / 2]]))
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def check_figure(name: str, fig: Any) -> None:
    fig.canvas.draw()  # lay out (constrained layout places the figure legends)
    title = fig._suptitle.get_text() if fig._suptitle is not None else ""
    for ax in fig.axes:
        where = f"{name}: axes {ax.get_title()!r} / {ax.get_ylabel()!r}"
        assert ax.get_ylabel(), f"{where} has no y label"
        assert ax.get_xlabel() or _shares_labelled_x(ax), f"{where} has no x label"
        assert ax.get_title() or title, f"{where} has no title and the figure no suptitle"
        xl = ax.get_xlabel() or next(o.get_xlabel() for o in ax.get_shared_x_axes().get_siblings(ax) if o.get_xlabel())
        if "time" in xl or xl.strip() == "t":
            assert xl == plots.TIME_LABEL, f"{where}: time axis without its unit: {xl!r}"
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    renderer = fig.canvas.get_renderer()
    for leg in legends:
        bb = leg.get_window_extent(renderer)
        for ax in fig.axes:
            pts = _points(ax)
            if not len(pts):
                continue
            inside = (pts[:, 0] >= bb.x0) & (pts[:, 0] <= bb.x1) & (pts[:, 1] >= bb.y0) & (pts[:, 1] <= bb.y1)
            assert inside.mean() <= MAX_COVERED, (
                f"{name}: a legend covers {inside.mean():.1%} of the points of axes {ax.get_ylabel()!r}")


def test_every_figure_has_labels_titles_and_clear_legends(run: Dict[str, Any]) -> None:
    figs = all_figures(run)
    assert len(figs) >= 20
    for name, fig in figs:
        check_figure(name, fig)


def test_sweep_histograms_are_labelled(run: Dict[str, Any]) -> None:
    import matplotlib.pyplot as plt

    res = oism.sweep(run["ctrl"], n=6, seed=3, x0=oism.Ball(1.0), gamma=oism.RandomSines(1.0), T=0.2,
                     progress=False)
    fig = res.plot()
    try:
        for ax in fig.axes:
            assert ax.get_xlabel() and ax.get_ylabel() and (ax.get_title() or fig._suptitle is not None)
    finally:
        plt.close(fig)


def test_paper_figure_numbers_in_titles(run: Dict[str, Any]) -> None:
    r = run
    figs = {stem: fig for stem, _, fig in plots.paper_figures(r["traj"], r["full"], r["des"], system=r["ex"].system)}
    for stem, k in (("fig1_plant1_states", 1), ("fig2_plant2_states", 2), ("fig3_plant3_states", 3),
                    ("fig4_error", 4), ("fig5_u0", 5)):
        assert f"Fig. {k}" in figs[stem]._suptitle.get_text(), stem
    for stem in ("s_log", "design"):
        assert "not a figure of the paper" in figs[stem]._suptitle.get_text()


def test_the_checker_catches_what_it_should() -> None:
    """The check above fails on the figures this module used to draw: a missing y label, a
    time axis without unit, a legend on the data."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t = np.linspace(0, 1, 200)
    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot(t, np.zeros_like(t), label="flat")
    ax.set_xlabel("t")
    fig.suptitle("x")
    with pytest.raises(AssertionError, match="no y label"):
        check_figure("bad", fig)
    ax.set_ylabel("y")
    with pytest.raises(AssertionError, match="without its unit"):
        check_figure("bad", fig)
    ax.set_xlabel(plots.TIME_LABEL)
    ax.plot(t, np.full_like(t, 1.0))  # a curve along the top, under the legend
    ax.set_ylim(-0.1, 1.05)
    ax.legend(loc="upper left")
    with pytest.raises(AssertionError, match="legend covers"):
        check_figure("bad", fig)


def test_zoom_covers_the_transient(run: Dict[str, Any]) -> None:
    traj, ex = run["traj"], run["ex"]
    t_c = run["ctrl"].gains["observer"]["estimator"]["t_c"]
    fig = plots.fig_states(traj, 1, system=ex.system, pyplot=False)
    left, right = fig.axes[0::2], fig.axes[1::2]
    lo, hi = right[0].get_xlim()
    assert lo <= 0.0 < t_c < hi <= plots.ZOOM_TC * t_c * 1.1  # [0, few t_c], t_c marked inside
    assert any(abs(float(np.asarray(ln.get_xdata())[0]) - t_c) < 1e-12 for ln in right[0].get_lines()
               if len(np.atleast_1d(ln.get_xdata())) == 2)
    assert left[0].get_xlim()[1] >= 0.9 * float(np.asarray(traj.t)[-1])  # the whole run on the left
    assert right[-1].get_yscale() == "log" and left[-1].get_yscale() == "log"  # ‖x − x̂‖ panel
    # The x̂ transient has points in the zoom: more recorded samples before 2 t_c than one pixel.
    ln = right[0].get_lines()[1]
    assert np.count_nonzero(np.asarray(ln.get_xdata()) <= 2 * t_c) >= 10


def test_design_gap_is_floored_and_bars_have_a_legend(run: Dict[str, Any]) -> None:
    des = run["des"]
    assert des.gap == 0.0 or des.gap < 1e-12  # the gap reaches 0 on the paper's example
    fig = plots.fig_design(des, pyplot=False)
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert any("active" in s and "inactive" not in s for s in labels) and any("inactive" in s for s in labels)
    gap_line = next(ln for ax in fig.axes for ln in ax.get_lines() if "gap" in str(ln.get_label()))
    assert "floored" in gap_line.get_label()
    y = np.asarray(gap_line.get_ydata(), dtype=float)
    assert y.size == len(des.history) and np.all(np.isfinite(y)) and np.all(y > 0)  # every iterate drawn
    assert y[-1] == pytest.approx(np.finfo(float).eps * des.value)


def test_s_figure_explains_the_start(run: Dict[str, Any]) -> None:
    """The reference is β(t)·dt from the controller; the first samples sit at β(0)·dt, far above
    the later level, and the figure says why (β is large while x̂ converges). With the default
    boundary layer |s| stays well inside β·dt and the figure makes no such claim."""
    traj, ctrl = run["traj"], run["ctrl"]
    s = np.abs(np.asarray(traj.s)).ravel()
    fig = plots.fig_s(traj, pyplot=False, ctrl=ctrl)
    assert not any("β(0)·dt" in c.get_text() for c in fig.axes[0].texts)
    assert "β(0)·dt" not in plots.s_caption(traj, ctrl)
    assert s.max() <= ctrl.gains["sliding"]["beta"]["table"]["values"][0] * ctrl.dt
    traj, ctrl = run["unit_traj"], run["unit_ctrl"]
    s = np.abs(np.asarray(traj.s)).ravel()
    t = np.asarray(traj.t)
    t_c = ctrl.gains["observer"]["estimator"]["t_c"]
    fig = plots.fig_s(traj, pyplot=False, ctrl=ctrl)
    ax = fig.axes[0]
    ref = next(ln for ln in ax.get_lines() if ln.get_label() == r"$\beta(t)\,dt$")
    beta_dt = np.asarray(ref.get_ydata(), dtype=float)
    # The data behind the annotation: |s| before t_c at β(0)·dt, several times its later level.
    early = s[t <= t_c].max()
    assert early == pytest.approx(beta_dt[0], rel=0.05)
    assert early > 3 * np.median(s[t > 2 * t_c])
    texts = [c.get_text() for c in ax.texts]
    assert any("β(0)·dt" in x and "converged" in x for x in texts), texts
    assert "β(0)·dt" in plots.s_caption(traj, ctrl)


def test_glossary_covers_every_reported_key(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    args = argparse.Namespace(out=out, dt=1e-3, T_sim=0.5, record_every=None, design_only=False,
                              tol=1e-9, grid=None, max_iterations=100)
    r = demo.run(args, out=io.StringIO())
    assert r == 0
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    gains = json.loads((out / "gains.json").read_text(encoding="utf-8"))
    assert report.missing_glossary(summary) == []
    assert [k for k in gains if k not in report.GLOSSARY["gains"]] == []
    md = (out / "report.md").read_text(encoding="utf-8")
    glossary = md.split("## Glossary", 1)[1]
    for sec, key in report.reported_keys(summary):
        assert f"- `{key}`" in glossary, (sec, key)
    for key in gains:  # every gain name listed in report.md's table
        assert f"| {key} |" in md and f"- `{key}`" in glossary, key
    assert "(no glossary entry)" not in md
    # summary.json keeps the short gains; the tables are in gains.json, named.
    c = summary["controller"]
    assert c["gains_file"] == "gains.json" and set(c["gains"]) | set(c["gains_in_file"]) == set(gains)
    assert {"beta", "b", "l_gain", "windows"} <= set(c["gains_in_file"])
    assert all(len(json.dumps(v)) <= report.SHORT_GAIN_CHARS for v in c["gains"].values())
    assert (out / "summary.json").stat().st_size < 20_000  # 134 kB before gains.json
    assert "[gains.json](gains.json)" in md


def test_missing_glossary_names_a_new_key() -> None:
    data = {"design": {"value": 1.0, "brand_new": 2.0}, "simulation": {"runs": {"output_feedback": {"new_effort": 1.0}}}}
    assert report.missing_glossary(data) == ["design.brand_new", "run.new_effort"]


def test_no_hint_names_a_pypi_package_that_does_not_exist() -> None:
    """`pip install 'oism[pandas]'` fails (oism is not on PyPI); hints name `'.[pandas]'`."""
    files = list((ROOT / "python" / "oism").glob("*.py")) + list((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
    bad = [str(f.relative_to(ROOT)) for f in files if "oism[" in f.read_text(encoding="utf-8")]
    assert bad == []


def test_s_caption_follows_the_run(run: Dict[str, Any]) -> None:
    """The caption says β starts high only when it does and |s| shows it (auto gains with the
    discontinuous u1), not for constant gains nor inside the default boundary layer."""
    auto = plots.s_caption(run["unit_traj"], run["unit_ctrl"])
    paper = plots.s_caption(run["paper_traj"], run["paper_ctrl"])
    assert "β(0)·dt" in auto and "starts high" in auto
    assert "starts high" not in plots.s_caption(run["traj"], run["ctrl"])
    assert "starts high" not in paper and "may cross β(t)·dt" in paper
