"""Ctrl-C inside Rust work (GitHub issue 13, items 1 and 2).

The long loops of oism-design poll an interrupt check (``oism_design::interrupt``); the bindings'
check runs Python's signal handlers, so SIGINT raises ``KeyboardInterrupt`` from inside
``simulate``, ``minmax_lq`` and sweeps within ~0.02 s (polls every 20 ms) instead of at the end.

Each work item below takes ≥ 20 s uninterrupted on this machine (so without the polling the
test fails by its bound); the bound on the latency from the signal to the exception is a
generous 1.5 s (the requirement is 1 s; measured 0.001–0.1 s).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from typing import Any, Callable

import numpy as np
import pytest

import oism
from oism import _oism

LATENCY_BOUND = 1.5


@pytest.fixture(scope="module")
def paper() -> dict[str, Any]:
    ex = oism.examples.paper()
    des = oism.minmax_lq(ex.system, ex.x0, ex.T)
    return {"ex": ex, "des": des}


def _interrupted_after(work: Callable[[], Any], delay: float = 0.5) -> float:
    """Runs ``work`` in this (the main) thread, SIGINT from a timer after ``delay`` s; returns
    the time from the signal to the KeyboardInterrupt."""
    assert threading.current_thread() is threading.main_thread()
    sent: dict[str, float] = {}

    def fire() -> None:
        sent["t"] = time.monotonic()
        os.kill(os.getpid(), signal.SIGINT)

    timer = threading.Timer(delay, fire)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            work()
        return time.monotonic() - sent["t"]
    finally:
        timer.cancel()
        timer.join()


def test_simulate_is_interrupted_promptly(paper: dict[str, Any]) -> None:
    ex = paper["ex"]
    # dt = 1e-6 over T = 50: 5e7 samples, ~25 s uninterrupted.
    ctrl = oism.Controller(paper["des"], q=1.0, mu=2.0, dt=1e-6)
    latency = _interrupted_after(lambda: oism.simulate(ctrl, ex.x0, T=50.0, record_every=10**6))
    assert latency < LATENCY_BOUND
    # Nothing half-done: the interrupted controller runs as a fresh one does.
    a = oism.simulate(ctrl, ex.x0, T=0.01)
    b = oism.simulate(oism.Controller(paper["des"], q=1.0, mu=2.0, dt=1e-6), ex.x0, T=0.01)
    np.testing.assert_array_equal(a.x, b.x)


def test_minmax_lq_is_interrupted_promptly(paper: dict[str, Any]) -> None:
    ex = paper["ex"]
    # A fine schedule grid: ~37 s uninterrupted (2.5e6 steps took 93 s).
    latency = _interrupted_after(lambda: oism.minmax_lq(ex.system, ex.x0, ex.T, grid=1_000_000))
    assert latency < LATENCY_BOUND
    again = oism.minmax_lq(ex.system, ex.x0, ex.T)
    assert again.value == pytest.approx(paper["des"].value, rel=1e-12)


def test_a_sweep_is_interrupted_promptly(paper: dict[str, Any]) -> None:
    ctrl = oism.Controller(paper["des"], q=1.0, mu=2.0, dt=1e-4)
    # 2000 runs of 5e4 samples on rayon's pool: ~25 s uninterrupted on 2 cores.
    latency = _interrupted_after(lambda: _oism.sweep_runs(ctrl, list(range(2000)), seed=1, mu=2.0, q=1.0))
    assert latency < LATENCY_BOUND


def _raising_at(exc: BaseException, t_raise: float = 0.05) -> Callable[..., Any]:
    def gamma(t: float, x: np.ndarray) -> np.ndarray:
        if t > t_raise:
            raise exc
        return np.array([np.sin(t)])

    return gamma


@pytest.mark.parametrize("exc", [KeyboardInterrupt("from gamma"), SystemExit(3)])
def test_base_exceptions_in_a_gamma_callable_propagate_as_themselves(paper: dict[str, Any], exc: BaseException) -> None:
    ex = paper["ex"]
    ctrl = oism.Controller(paper["des"], q=1.0, mu=2.0, dt=1e-3)
    with pytest.raises(type(exc)) as info:
        oism.simulate(ctrl, ex.x0, _raising_at(exc), T=0.5)
    assert info.value is exc
    assert not isinstance(info.value, oism.OismError)


def test_an_exception_in_a_gamma_callable_is_still_wrapped(paper: dict[str, Any]) -> None:
    ex = paper["ex"]
    ctrl = oism.Controller(paper["des"], q=1.0, mu=2.0, dt=1e-3)
    err = RuntimeError("refuses")
    with pytest.raises(oism.InvalidValueError) as info:
        oism.simulate(ctrl, ex.x0, _raising_at(err), T=0.5)
    assert info.value.name == "gamma"
    assert info.value.__cause__ is err


@pytest.mark.parametrize("exc", [KeyboardInterrupt("from d"), SystemExit(4)])
def test_base_exceptions_in_a_d_callable_propagate_as_themselves(exc: BaseException) -> None:
    def d(t: float) -> np.ndarray:
        if t > 0.5:
            raise exc
        return np.zeros(2)

    plant = oism.Plant([[0.0, 1.0], [-1.0, -1.0]], [[0.0], [1.0]], np.eye(2), d=d)
    with pytest.raises(type(exc)) as info:
        oism.minmax_lq(oism.MultiPlant([plant]), np.ones(2), 1.0)
    assert info.value is exc
