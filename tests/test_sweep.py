"""Monte-Carlo sweeps (issue 7): the scenario distributions, the local and Dask backends,
determinism whatever the threads/chunks/backend, checkpoints with resumption after a kill,
replay, summary and plot.

Fast settings: the paper example with dt = 1e-3 and T = 0.5 (500 samples per run)."""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import oism

sweep_mod = importlib.import_module("oism.montecarlo")

T = 0.5
DT = 1e-3
Q = 1.0
MU = 2.0


@pytest.fixture(scope="module")
def ctrl() -> Any:
    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    return oism.Controller(des, dt=DT, q=Q, mu=MU)


@pytest.fixture(scope="module")
def ctrl_pickle(ctrl: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("ctrl") / "ctrl.pkl"
    path.write_bytes(pickle.dumps(ctrl))
    return path


def _run(ctrl: Any, n: int = 24, seed: int = 11, **kw: Any) -> oism.SweepResult:
    kw.setdefault("progress", False)
    return oism.sweep(ctrl, n=n, seed=seed, x0=oism.Ball(MU), gamma=oism.RandomSines(Q), T=T, **kw)


def assert_same_columns(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert list(a) == list(b)
    for k in a:
        assert a[k].dtype == b[k].dtype, k
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)  # bitwise (NaN == NaN)


# ---------------------------------------------------------------------------------------------
# Distributions and argument checks


def test_ball_and_random_sines() -> None:
    b = oism.Ball(2)
    assert b.mu == 2.0 and isinstance(b.mu, float)
    g = oism.RandomSines(1.5)
    assert (g.q, g.k, g.omega_min, g.omega_max) == (1.5, 3, 0.2, 5.0)
    assert oism.RandomSines(0.0, k=1, omega_min=1.0, omega_max=1.0).k == 1
    assert oism.RandomSines(q=1, k=np.int64(2)).k == 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.mu = 3.0  # type: ignore[misc]
    assert oism.Ball(1.0) == oism.Ball(1) and hash(oism.Ball(1.0)) == hash(oism.Ball(1))


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: oism.Ball(0.0), "mu"),
        (lambda: oism.Ball(-1.0), "mu"),
        (lambda: oism.Ball(float("nan")), "mu"),
        (lambda: oism.Ball(float("inf")), "mu"),
        (lambda: oism.Ball("2"), "mu"),
        (lambda: oism.Ball(True), "mu"),
        (lambda: oism.RandomSines(-0.1), "q"),
        (lambda: oism.RandomSines(float("nan")), "q"),
        (lambda: oism.RandomSines(1.0, k=0), "k"),
        (lambda: oism.RandomSines(1.0, k=2.5), "k"),
        (lambda: oism.RandomSines(1.0, omega_min=-1.0), "omega_min"),
        (lambda: oism.RandomSines(1.0, omega_min=6.0), "omega_max"),
        (lambda: oism.RandomSines(1.0, omega_max=float("inf")), "omega_max"),
    ],
)
def test_distribution_errors_name_the_argument(make: Any, name: str) -> None:
    with pytest.raises(oism.InvalidValueError) as e:
        make()
    assert e.value.name == name
    assert name in str(e.value)


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(n=0), "n"),
        (dict(n=2.0), "n"),
        (dict(seed=-1), "seed"),
        (dict(seed=2**64), "seed"),
        (dict(x0=2.0), "x0"),
        (dict(gamma=1.0), "gamma"),
        (dict(T=0.0), "T"),
        (dict(T=float("nan")), "T"),
        (dict(settle_time=-1.0), "settle_time"),
        (dict(backend="gpu"), "backend"),
        (dict(client=object()), "client"),
        (dict(chunk_size=0), "chunk_size"),
    ],
)
def test_sweep_argument_errors(ctrl: Any, kw: dict[str, Any], name: str) -> None:
    args: dict[str, Any] = dict(n=4, seed=0, x0=oism.Ball(MU), gamma=oism.RandomSines(Q), T=T, progress=False)
    args.update(kw)
    with pytest.raises(oism.InvalidValueError) as e:
        oism.sweep(ctrl, **args)
    assert e.value.name == name


# ---------------------------------------------------------------------------------------------
# The table and its determinism


def test_sweep_sizes_and_types_are_checked_first(ctrl: Any) -> None:
    """Issue 13: named errors before any work (no numpy "Maximum allowed size exceeded", no
    OverflowError, no ambiguous truth value, no UnpicklingError)."""
    for n in (10**20, 10**30, sweep_mod.MAX_RUNS + 1):
        with pytest.raises(oism.InvalidValueError, match="MAX_RUNS") as e:
            _run(ctrl, n=n)
        assert e.value.name == "n"
    with pytest.raises(oism.InvalidValueError, match="beyond the float range") as e:
        oism.Ball(10**400)
    assert e.value.name == "mu"
    with pytest.raises(TypeError, match="progress"):
        _run(ctrl, n=2, progress=np.array([True, False]))
    with pytest.raises(TypeError, match="ctrl"):
        _run(b"not a controller", n=2)
    with pytest.raises(oism.InvalidValueError) as e:
        sweep_mod.run_chunk(b"not a pickle", [0], {})
    assert e.value.name == "ctrl"

    with pytest.raises(oism.InvalidValueError, match="cannot be used") as e:
        _run(ctrl, n=2, checkpoint="a\0b")
    assert e.value.name == "checkpoint"

    class Index:
        def __index__(self) -> int:
            raise RuntimeError("no index")

    with pytest.raises(oism.InvalidValueError, match="__index__") as e:
        _run(ctrl, n=Index())
    assert e.value.name == "n" and isinstance(e.value.__cause__, RuntimeError)


def test_metrics_table(ctrl: Any) -> None:
    res = _run(ctrl, n=20)
    df = res.metrics
    N = 3
    cols = ["run_id", "seed", "max_abs_s", "settled_error"] + [f"cost_{i}" for i in range(N)]
    assert list(df.columns) == cols + ["worst_cost", "diverged"]
    assert len(df) == len(res) == 20 and res.N == N
    np.testing.assert_array_equal(df["run_id"].to_numpy(), np.arange(20))
    assert df["run_id"].dtype == np.int64 and df["seed"].dtype == np.uint64
    assert df["diverged"].dtype == bool and not df["diverged"].any()
    assert df["seed"].nunique() == 20
    for c in cols[2:] + ["worst_cost"]:
        assert df[c].dtype == np.float64
        assert np.all(np.isfinite(df[c])) and np.all(df[c] >= 0), c
    costs = df[[f"cost_{i}" for i in range(N)]].to_numpy()
    np.testing.assert_array_equal(df["worst_cost"].to_numpy(), costs.max(axis=1))
    # Same seed, same table; another seed, other scenarios.
    assert_same_columns(res.columns, _run(ctrl, n=20).columns)
    other = _run(ctrl, n=20, seed=12)
    assert not np.array_equal(other.columns["settled_error"], res.columns["settled_error"])
    # A longer sweep extends a shorter one (run i depends only on (seed, i)).
    longer = _run(ctrl, n=30)
    assert_same_columns({k: v[:20] for k, v in longer.columns.items()}, res.columns)
    assert "SweepResult(n=20, seed=11" in repr(res)


def test_chunking_does_not_change_the_results(ctrl: Any) -> None:
    ref = _run(ctrl, n=13)
    for size in (1, 4, 13, 100):
        assert_same_columns(_run(ctrl, n=13, chunk_size=size).columns, ref.columns)
    # The Dask task on its own, with the pickled controller, and run_ids in any order.
    part = sweep_mod.run_chunk(pickle.dumps(ctrl), [7, 2], ref.spec())
    assert part["run_id"].tolist() == [7, 2]
    for k, v in ref.columns.items():
        np.testing.assert_array_equal(part[k], v[[7, 2]], err_msg=k)


_SUBPROCESS_SWEEP = """
import pickle, sys
import numpy as np
import oism
ctrl = pickle.loads(open(sys.argv[1], "rb").read())
res = oism.sweep(ctrl, n=int(sys.argv[3]), seed=11, x0=oism.Ball({mu}), gamma=oism.RandomSines({q}),
                 T={T}, progress=False)
np.savez(sys.argv[2], **res.columns)
"""


def test_one_thread_gives_the_same_results(ctrl: Any, ctrl_pickle: Path, tmp_path: Path) -> None:
    n = 24
    script = tmp_path / "one_thread.py"
    script.write_text(_SUBPROCESS_SWEEP.format(mu=MU, q=Q, T=T))
    out = tmp_path / "one_thread.npz"
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    r = subprocess.run(
        [sys.executable, str(script), str(ctrl_pickle), str(out), str(n)],
        env=env, capture_output=True, text=True, timeout=300,
    )
    assert r.returncode == 0, r.stderr
    with np.load(out) as f:
        serial = {k: f[k] for k in f.files}
    assert_same_columns(serial, _run(ctrl, n=n).columns)


def test_metrics_without_pandas(ctrl: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas -> ImportError
    res = _run(ctrl, n=5)
    m = res.metrics
    assert isinstance(m, dict) and m is res.columns
    assert m["run_id"].tolist() == [0, 1, 2, 3, 4]


# ---------------------------------------------------------------------------------------------
# Replay, summary, plot


def test_replay_is_bit_identical(ctrl: Any) -> None:
    res = _run(ctrl, n=6)
    for run_id in (0, 4):
        traj = oism.replay(ctrl, res, run_id)
        row = {k: v[run_id] for k, v in res.columns.items()}
        summ = _summary_of(traj)
        assert summ["max_abs_s"] == row["max_abs_s"]
        assert summ["settled_error"] == row["settled_error"]
        assert summ["worst_cost"] == row["worst_cost"]
        assert list(summ["costs"]) == [row[f"cost_{i}"] for i in range(res.N)]
        t = np.asarray(traj.t)
        assert t.size == round(T / DT) + 1 and t[-1] == pytest.approx(T)
        # x(0) of every plant lies in the ball (A3).
        x0 = np.asarray(traj.x)[0]
        offs = ctrl_x_offsets()
        for a in range(len(offs) - 1):
            assert np.linalg.norm(x0[offs[a] : offs[a + 1]]) <= MU + 1e-12
        # |γ| ≤ q (A2).
        assert np.max(np.abs(np.asarray(traj.gamma))) <= Q + 1e-12
    sparse = res.replay(ctrl, 4, record_every=10)
    assert np.asarray(sparse.t).size < np.asarray(oism.replay(ctrl, res, 4).t).size
    assert _summary_of(sparse)["settled_error"] == res.columns["settled_error"][4]


def ctrl_x_offsets() -> list[int]:
    return list(oism.examples.paper().system.x_offsets)


def _summary_of(traj: Any) -> dict[str, Any]:
    s = traj.summary
    if callable(s):
        s = s()
    if isinstance(s, dict):
        return s
    return {k: getattr(s, k) for k in ("max_abs_s", "settled_error", "worst_cost", "costs")}


def test_replay_errors(ctrl: Any) -> None:
    res = _run(ctrl, n=3)
    for bad, name in ((3, "run_id"), (-1, "run_id"), (1.5, "run_id")):
        with pytest.raises(oism.InvalidValueError) as e:
            oism.replay(ctrl, res, bad)  # type: ignore[arg-type]
        assert e.value.name == name
    with pytest.raises(oism.InvalidValueError) as e:
        oism.replay(ctrl, res, 0, record_every=0)
    assert e.value.name == "record_every"
    with pytest.raises(oism.InvalidValueError) as e:
        oism.replay(ctrl, res.columns, 0)  # type: ignore[arg-type]
    assert e.value.name == "res"
    ex = oism.examples.paper()
    other = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=DT, q=Q, mu=MU + 1.0)
    with pytest.raises(oism.InvalidValueError) as e:
        oism.replay(other, res, 0)
    assert e.value.name == "ctrl"


def test_summary(ctrl: Any) -> None:
    res = _run(ctrl, n=30)
    s = res.summary()
    c = res.columns
    assert s.n == 30 and s.n_diverged == 0 and s.diverged_run_ids == []
    assert s.probabilities == (0.0, 0.5, 0.9, 0.99, 1.0)
    assert set(s.quantiles) == {"max_abs_s", "settled_error", "worst_cost", "cost_0", "cost_1", "cost_2"}
    for m, q in s.quantiles.items():
        assert q[0.0] == c[m].min() and q[1.0] == c[m].max()
        assert q[0.5] == pytest.approx(np.median(c[m]))
    for m, cases in s.worst.items():
        assert len(cases) == 5
        values = [w.value for w in cases]
        assert values == sorted(values, reverse=True) and values[0] == c[m].max()
        for w in cases:
            assert c[m][w.run_id] == w.value and c["seed"][w.run_id] == w.seed
    text = str(s)
    assert "30 runs" in text and "settled_error" in text and "oism.replay" in text
    assert f"run {s.worst['worst_cost'][0].run_id}" in text
    frame = s.to_frame()
    assert frame.loc["worst_cost", 1.0] == c["worst_cost"].max()
    s2 = res.summary(quantiles=(0.25,), worst=2)
    assert list(s2.quantiles["worst_cost"]) == [0.25] and len(s2.worst["settled_error"]) == 2
    with pytest.raises(oism.InvalidValueError) as e:
        res.summary(quantiles=(1.5,))
    assert e.value.name == "quantiles"


def test_summary_reports_diverged_runs_first(ctrl: Any) -> None:
    res = _run(ctrl, n=6)
    cols = {k: v.copy() for k, v in res.columns.items()}
    cols["diverged"][2] = True
    cols["settled_error"][2] = np.nan
    cols["worst_cost"][4] = np.inf
    fake = dataclasses.replace(res, columns=cols, _frame=None)
    s = fake.summary(worst=2)
    assert s.n_diverged == 1 and s.diverged_run_ids == [2]
    assert s.worst["settled_error"][0].run_id == 2 and s.worst["settled_error"][0].diverged
    assert s.worst["worst_cost"][0].run_id == 4
    assert s.quantiles["settled_error"][1.0] == np.nanmax(cols["settled_error"])
    assert "1 diverged (run_ids 2)" in str(s)


def test_plot(ctrl: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = _run(ctrl, n=20)
    fig = res.plot(bins=10)
    try:
        axes = fig.get_axes()
        assert len(axes) == 2
        assert "estimation error" in axes[0].get_title() and "worst-case cost" in axes[1].get_title()
        assert sum(p.get_height() for p in axes[0].patches) == 20
    finally:
        plt.close(fig)
    plt.close(res.plot(log=True))


# ---------------------------------------------------------------------------------------------
# Progress bar


def test_progress_bar(ctrl: Any, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("tqdm")
    _run(ctrl, n=8, chunk_size=2, progress=True)
    assert "oism sweep" in capsys.readouterr().err
    _run(ctrl, n=8, chunk_size=2, progress=False)
    assert "oism sweep" not in capsys.readouterr().err
    # One chunk: no bar.
    _run(ctrl, n=4, progress=True)
    assert "oism sweep" not in capsys.readouterr().err
    # tqdm missing: no bar, no error.
    monkeypatch.setitem(sys.modules, "tqdm", None)
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)
    res = _run(ctrl, n=8, chunk_size=2, progress=True)
    assert "oism sweep" not in capsys.readouterr().err and len(res) == 8


# ---------------------------------------------------------------------------------------------
# Checkpoints


@pytest.fixture
def count_runs(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts the runs computed by the local backend."""
    calls: list[int] = []
    real = sweep_mod.run_chunk

    def counting(ctrl: Any, run_ids: Any, spec: Any) -> Any:
        calls.append(len(run_ids))
        return real(ctrl, run_ids, spec)

    monkeypatch.setattr(sweep_mod, "run_chunk", counting)
    return calls


def test_checkpoint_layout_and_resume(ctrl: Any, tmp_path: Path, count_runs: list[int]) -> None:
    pytest.importorskip("pyarrow")
    ref = _run(ctrl, n=20)
    count_runs.clear()
    ck = tmp_path / "runs.parquet"
    res = _run(ctrl, n=20, checkpoint=ck, chunk_size=4)
    assert_same_columns(res.columns, ref.columns)
    assert sum(count_runs) == 20 and res.computed == 20 and res.checkpoint == str(ck)
    names = sorted(p.name for p in ck.iterdir())
    parts = [f"part-{i:010d}.{ext}" for i in range(0, 20, 4) for ext in ("json", "parquet")]
    assert names == ["_lock", "_meta.json"] + parts
    meta = json.loads((ck / "_meta.json").read_text())
    record = json.loads((ck / "part-0000000004.json").read_text())
    assert record["run_ids"] == [4, 5, 6, 7] and len(record["sha256"]) == 64
    assert {k: meta[k] for k in ("n", "seed", "mu", "q", "k", "T")} == dict(n=20, seed=11, mu=MU, q=Q, k=3, T=T)
    assert len(meta["controller_sha256"]) == 64
    # Parts read back with pandas.
    pd = pytest.importorskip("pandas")
    back = pd.read_parquet(ck / "part-0000000004.parquet")
    assert back["run_id"].tolist() == [4, 5, 6, 7]
    assert back["seed"].dtype == np.uint64
    # Complete: nothing to run.
    count_runs.clear()
    again = _run(ctrl, n=20, checkpoint=ck, chunk_size=4)
    assert count_runs == [] and again.computed == 0
    assert_same_columns(again.columns, ref.columns)
    # Lost parts (and a stale temporary file of a killed writer): only those runs again, with
    # another chunk size.
    (ck / "part-0000000004.parquet").unlink()
    (ck / "part-0000000016.parquet").unlink()
    (ck / ".part-0000000004.parquet.tmp999").write_bytes(b"garbage")
    count_runs.clear()
    resumed = _run(ctrl, n=20, checkpoint=str(ck), chunk_size=3)
    assert count_runs == [3, 3, 2] and resumed.computed == 8  # the missing runs, in chunks of 3
    assert_same_columns(resumed.columns, ref.columns)
    assert not list(ck.glob(".*tmp*"))


def test_checkpoint_refuses_other_parameters(ctrl: Any, tmp_path: Path) -> None:
    pytest.importorskip("pyarrow")
    ck = tmp_path / "runs.parquet"
    _run(ctrl, n=8, checkpoint=ck)
    for kw, field in (
        (dict(seed=12), "seed"),
        (dict(n=9), "n"),
        (dict(T=0.4), "T"),
        (dict(x0=oism.Ball(1.0)), "mu"),
        (dict(gamma=oism.RandomSines(0.5)), "q"),
        (dict(gamma=oism.RandomSines(Q, k=2)), "k"),
    ):
        args: dict[str, Any] = dict(n=8, seed=11, x0=oism.Ball(MU), gamma=oism.RandomSines(Q), T=T)
        args.update(kw)
        with pytest.raises(oism.InvalidValueError, match=f"{field}: checkpoint has") as e:
            oism.sweep(ctrl, checkpoint=ck, progress=False, **args)
        assert e.value.name == "checkpoint"
    ex = oism.examples.paper()
    other = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=2 * DT, q=Q, mu=MU)
    with pytest.raises(oism.InvalidValueError, match="controller_sha256"):
        _run(other, n=8, checkpoint=ck)
    # Not a checkpoint.
    (tmp_path / "file").write_text("x")
    with pytest.raises(oism.InvalidValueError, match="not a directory"):
        _run(ctrl, n=8, checkpoint=tmp_path / "file")
    (tmp_path / "dir").mkdir()
    (tmp_path / "dir" / "something").write_text("x")
    with pytest.raises(oism.InvalidValueError, match="non-empty directory"):
        _run(ctrl, n=8, checkpoint=tmp_path / "dir")


# Checkpoints that cannot lie (issue 13): every damaged, foreign or unrecorded part is detected,
# set aside with a CheckpointWarning and recomputed; the results equal an uninterrupted run.


def _damage_cases(ctrl: Any, tmp_path: Path) -> list[tuple[str, Any, str]]:
    """(label, damage(checkpoint dir), expected words of the warning)."""
    other = tmp_path / "other-seed"
    _run(ctrl, n=12, seed=99, checkpoint=other, chunk_size=4)
    part = "part-0000000004.parquet"
    record = "part-0000000004.json"

    def flip(ck: Path) -> None:
        data = bytearray((ck / part).read_bytes())
        data[len(data) // 2] ^= 0x01
        (ck / part).write_bytes(bytes(data))

    def truncate(ck: Path) -> None:
        data = (ck / part).read_bytes()
        (ck / part).write_bytes(data[: len(data) // 2])

    def copy_part(ck: Path) -> None:
        (ck / part).write_bytes((other / part).read_bytes())

    def copy_both(ck: Path) -> None:
        copy_part(ck)
        (ck / record).write_bytes((other / record).read_bytes())

    def set_bytes(name: str, data: bytes) -> Any:
        return lambda ck: (ck / name).write_bytes(data)

    def drop_record(ck: Path) -> None:
        (ck / record).unlink()

    def rewrite_record(ck: Path) -> None:
        # A record "fixed" to the damaged part's checksum: the parquet identity still differs.
        copy_part(ck)
        rec = json.loads((ck / record).read_text())
        data = (ck / part).read_bytes()
        import hashlib

        rec.update(bytes=len(data), sha256=hashlib.sha256(data).hexdigest())
        (ck / record).write_text(json.dumps(rec))

    return [
        ("one flipped byte", flip, "checksum does not match"),
        ("truncated", truncate, "checksum does not match"),
        ("empty", set_bytes(part, b""), "checksum does not match"),
        ("garbage", set_bytes(part, b"PAR1 not parquet at all PAR1"), "checksum does not match"),
        ("a same-named part of another seed", copy_part, "checksum does not match"),
        ("a same-named part and record of another seed", copy_both, "another sweep"),
        ("a record forged to the foreign part", rewrite_record, "another sweep"),
        ("a garbage record", set_bytes(record, b"\xff\xfe{"), "record is not valid JSON"),
        ("a truncated record", set_bytes(record, b'{"run_ids": [4, 5'), "record is not valid JSON"),
        ("no record (interrupted writer)", drop_record, "no record"),
    ]


def test_damaged_parts_are_detected_and_recomputed(ctrl: Any, tmp_path: Path, count_runs: list[int]) -> None:
    pytest.importorskip("pyarrow")
    ref = _run(ctrl, n=12, chunk_size=4)
    for i, (label, damage, words) in enumerate(_damage_cases(ctrl, tmp_path)):
        ck = tmp_path / f"ck{i}"
        _run(ctrl, n=12, checkpoint=ck, chunk_size=4)
        damage(ck)
        count_runs.clear()
        with pytest.warns(oism.CheckpointWarning, match=words) as rec:
            resumed = _run(ctrl, n=12, checkpoint=ck, chunk_size=4)
        assert len(rec) == 1 and "part-0000000004.parquet" in str(rec[0].message), label
        assert resumed.computed == 4 and count_runs == [4], label
        assert_same_columns(resumed.columns, ref.columns)
        # Set aside (kept as *.bad unless it was an unrecorded part), then whole again.
        bad = sorted(p.name for p in ck.glob("*.bad"))
        if "no record" in label:
            assert bad == [], label
        else:
            assert "part-0000000004.parquet.bad" in bad, label
        count_runs.clear()
        with warnings_as_errors():
            again = _run(ctrl, n=12, checkpoint=ck, chunk_size=4)
        assert again.computed == 0 and count_runs == []
        assert_same_columns(again.columns, ref.columns)


def warnings_as_errors() -> Any:
    import warnings

    class _Ctx:
        def __enter__(self) -> None:
            self.c = warnings.catch_warnings()
            self.c.__enter__()
            warnings.simplefilter("error", oism.CheckpointWarning)

        def __exit__(self, *a: Any) -> None:
            self.c.__exit__(*a)

    return _Ctx()


@pytest.mark.parametrize(
    "content", [b"", b'{"format": 2, "n": 1', b"\xff\xfe\x00\x01binary", b"[1, 2]", b"null"]
)
def test_a_damaged_meta_is_a_named_error(ctrl: Any, tmp_path: Path, content: bytes) -> None:
    pytest.importorskip("pyarrow")
    ck = tmp_path / "ck"
    _run(ctrl, n=4, checkpoint=ck)
    (ck / "_meta.json").write_bytes(content)
    with pytest.raises(oism.InvalidValueError, match="_meta.json") as e:
        _run(ctrl, n=4, checkpoint=ck)
    assert e.value.name == "checkpoint"


def test_a_format_1_checkpoint_is_refused(ctrl: Any, tmp_path: Path) -> None:
    pytest.importorskip("pyarrow")
    ck = tmp_path / "ck"
    _run(ctrl, n=4, checkpoint=ck)
    meta = json.loads((ck / "_meta.json").read_text())
    meta["format"] = 1
    (ck / "_meta.json").write_text(json.dumps(meta))
    with pytest.raises(oism.InvalidValueError, match="layout format 1") as e:
        _run(ctrl, n=4, checkpoint=ck)
    assert e.value.name == "checkpoint"


def test_checkpoint_paths_that_are_not_regular(ctrl: Any, tmp_path: Path) -> None:
    pytest.importorskip("pyarrow")
    ck = tmp_path / "ck"
    _run(ctrl, n=4, checkpoint=ck)
    (ck / "_meta.json").unlink()
    os.mkfifo(ck / "_meta.json")  # a FIFO would block a plain open() forever
    with pytest.raises(oism.InvalidValueError, match="not a regular file"):
        _run(ctrl, n=4, checkpoint=ck)


def test_a_second_writer_is_refused(ctrl: Any, tmp_path: Path) -> None:
    pytest.importorskip("pyarrow")
    ck = tmp_path / "ck"
    meta_args = dict(n=4, seed=11, x0=oism.Ball(MU), gamma=oism.RandomSines(Q), T=T)
    _run(ctrl, n=4, checkpoint=ck)
    # In this process: a writer holding the checkpoint (as a sweep does for its whole call).
    holder = sweep_mod._Checkpoint(ck, json.loads((ck / "_meta.json").read_text()), ctrl.N)
    try:
        with pytest.raises(oism.InvalidValueError, match=f"being written by another sweep \\(pid {os.getpid()}") as e:
            oism.sweep(ctrl, checkpoint=ck, progress=False, **meta_args)
        assert e.value.name == "checkpoint"
    finally:
        holder.close()
    # Released: the next writer gets it.
    assert oism.sweep(ctrl, checkpoint=ck, progress=False, **meta_args).computed == 0


def test_concurrent_writers_and_a_stale_lock(tmp_path: Path) -> None:
    """A second process on a checkpoint being written is refused; once the first is killed
    (its lock file left behind), the checkpoint resumes to the uninterrupted results."""
    pytest.importorskip("pyarrow")
    ex = oism.examples.paper()
    ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-4, q=Q, mu=MU)
    (tmp_path / "ctrl.json").write_text(ctrl.to_json())
    a = _KILL_ARGS
    ck = tmp_path / "runs.parquet"
    script = tmp_path / "writer.py"
    script.write_text(_SUBPROCESS_CHECKPOINT.format(mu=MU, q=Q, **a))
    cmd = [sys.executable, str(script), str(tmp_path / "ctrl.json"), str(ck)]
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 120
        while not list(ck.glob("part-*.json")):
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "no part after 120 s"
            time.sleep(0.002)
        second = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
        assert first.poll() is None, "the first writer finished before the second started"
        assert second.returncode == 1 and "InvalidValueError" in second.stderr
        assert f"being written by another sweep (pid {first.pid}" in second.stderr
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=30)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert (ck / "_lock").exists() and f"pid {first.pid}" in (ck / "_lock").read_text()
    kw = dict(n=a["n"], seed=a["seed"], x0=oism.Ball(MU), gamma=oism.RandomSines(Q), T=a["T"], progress=False)
    resumed = oism.sweep(ctrl, checkpoint=ck, chunk_size=a["chunk_size"], **kw)
    assert 0 < resumed.computed < a["n"]
    assert_same_columns(resumed.columns, oism.sweep(ctrl, **kw).columns)


# A sweep slow enough to be killed in the middle: 40 chunks of 4 runs of 10 000 samples (dt =
# 1e-4, T = 1), on one thread in the subprocess (~1 s), on all of them for the resumption.
_KILL_ARGS = dict(n=160, seed=5, T=1.0, chunk_size=4)

_SUBPROCESS_CHECKPOINT = """
import pickle, sys
import oism
ctrl = oism.Controller.from_json(open(sys.argv[1]).read())
oism.sweep(ctrl, n={n}, seed={seed}, x0=oism.Ball({mu}), gamma=oism.RandomSines({q}), T={T},
           chunk_size={chunk_size}, checkpoint=sys.argv[2], progress=False)
print("finished")
"""


def test_resume_after_kill(tmp_path: Path, count_runs: list[int]) -> None:
    pytest.importorskip("pyarrow")
    ex = oism.examples.paper()
    ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-4, q=Q, mu=MU)
    (tmp_path / "ctrl.json").write_text(ctrl.to_json())
    a = _KILL_ARGS
    ck = tmp_path / "runs.parquet"
    script = tmp_path / "killed.py"
    script.write_text(_SUBPROCESS_CHECKPOINT.format(mu=MU, q=Q, **a))
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path / "ctrl.json"), str(ck)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, RAYON_NUM_THREADS="1"),
    )
    try:
        deadline = time.monotonic() + 120
        while not list(ck.glob("part-*.json")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no part file after 120 s"
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    # A part counts once its record is written (a part without one is recomputed).
    done_before = len(list(ck.glob("part-*.json")))
    assert 1 <= done_before < a["n"] // a["chunk_size"], "the sweep was not killed in the middle"

    kw = dict(n=a["n"], seed=a["seed"], x0=oism.Ball(MU), gamma=oism.RandomSines(Q), T=a["T"], progress=False)
    count_runs.clear()
    resumed = oism.sweep(ctrl, checkpoint=ck, chunk_size=a["chunk_size"], **kw)
    assert sum(count_runs) == resumed.computed == a["n"] - a["chunk_size"] * done_before
    count_runs.clear()
    uninterrupted = oism.sweep(ctrl, **kw)
    assert_same_columns(resumed.columns, uninterrupted.columns)
    ids = resumed.metrics["run_id"].to_numpy()
    np.testing.assert_array_equal(ids, np.arange(a["n"]))  # sorted, no duplicate, none missing
    assert len(list(ck.glob("part-*.parquet"))) == a["n"] // a["chunk_size"]


# ---------------------------------------------------------------------------------------------
# Dask


def test_dask_backend_matches_local(ctrl: Any, tmp_path: Path) -> None:
    try:
        distributed = importlib.import_module("distributed")
    except ImportError:
        pytest.skip("dask.distributed is not installed (pip install '.[dask]' in a clone of the repository)")
    n = 30
    ref = _run(ctrl, n=n)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        res = _run(ctrl, n=n, backend="dask", client=client, chunk_size=4)
        assert res.backend == "dask"
        assert_same_columns(res.columns, ref.columns)
        # Default chunking, the current client, and a checkpoint.
        ck = tmp_path / "dask.parquet"
        res2 = _run(ctrl, n=n, backend="dask", checkpoint=ck)
        assert_same_columns(res2.columns, ref.columns)
        assert len(list(ck.glob("part-*.parquet"))) >= 2
        # Errors raised on the workers come back as oism errors (sweeps need x̃(0) = 0).
        ex = oism.examples.paper()
        bad = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=DT, q=Q, mu=MU, x_tilde0=np.ones(9))
        with pytest.raises(oism.InvalidValueError) as e:
            _run(bad, n=4, backend="dask", client=client)
        assert e.value.name == "ctrl"


def test_the_old_module_path_is_a_deprecated_alias() -> None:
    # The package oism.montecarlo does not shadow the function oism.sweep; the old module path
    # still resolves for one release, with a warning, and leaves the function in place.
    import oism.montecarlo

    with pytest.warns(DeprecationWarning, match="oism.montecarlo.Ball"):
        from oism.sweep import Ball
    assert Ball is oism.montecarlo.Ball is oism.Ball
    assert callable(oism.sweep) and oism.sweep is oism.montecarlo.sweep
    assert oism.Ball.__module__ == "oism.montecarlo"
