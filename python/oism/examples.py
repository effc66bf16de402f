"""Ready-made examples.

:func:`paper` is the example of docs/method.md §6, in the form of Bejarano, Poznyak & Fridman (ACC 2007)
with our own numbers (the paper's digits are lost): N = 3 plants, n = 3, m = 1, p = 2, T = 5,
R = 1, Q_a = G_a = I_3, γ(t) = sin t, d_a = [0, 0, 0.2].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import numpy.typing as npt

from . import _oism

__all__ = ["Example", "paper", "sin_t"]


def sin_t(t: float) -> float:
    """The matched uncertainty γ(t) = sin t of the paper's example (m = 1).

    Parameters
    ----------
    t : float
        Time.

    Returns
    -------
    float

    Raises
    ------
    TypeError
        If t is not a real number.

    Examples
    --------
    >>> oism.examples.sin_t(0.0)
    0.0
    """
    return math.sin(t)


@dataclass(frozen=True)
class Example:
    """A worked example: the stacked system, its nominal x(0), the horizon T, the matched
    uncertainty γ, the known input d (stacked, n̄) and the controller's bounds.

    Attributes
    ----------
    system : MultiPlant
        The plants, checked for A1, A4, A5.
    x0 : ndarray, shape (n̄,)
        The nominal initial state (stacked).
    T : float
        Horizon.
    gamma : Sine or callable
        The matched uncertainty of the simulations.
    d : ndarray, shape (n̄,)
        The known input d(0), stacked.
    description : str
    q : float
        A2 bound, q ≥ sup |γ(t)|.
    mu : float
        A3 bound, μ ≥ |x_a(0)| for every plant (max_a |x_a(0)| of ``x0`` is ≈ 1.118).
    dt : float
        Sample time.

    Examples
    --------
    >>> ex = oism.examples.paper()
    >>> ex.system.N, ex.T, ex.q, ex.mu, ex.dt
    (3, 5.0, 1.0, 2.0, 0.0001)
    """

    system: _oism.MultiPlant
    x0: npt.NDArray[np.float64]
    T: float
    gamma: Any
    d: npt.NDArray[np.float64]
    description: str
    q: float = 1.0
    mu: float = 2.0
    dt: float = 1e-4


def _gamma_sine() -> Any:
    # The loop helper may add a Rust-side `Sine(amplitude, frequency)`; until then a callable.
    sine: Callable[..., Any] | None = getattr(_oism, "Sine", None)
    return sine(1.0, 1.0) if sine is not None else sin_t


def paper() -> Example:
    """The example of docs/method.md §6 (numbers from ``oism_design::examples``, so Rust and Python
    designs see the same system).

    Three third-order plants in companion form, m = 1, p = 2, T = 5, γ(t) = sin t, with the
    bounds q = 1, μ = 2 and dt = 1e-4 that ``oism demo``, the README, ``examples/paper.toml``
    and the Rust ``oism_design::examples::{PAPER_Q, PAPER_MU, PAPER_DT}`` use.

    Returns
    -------
    Example

    Examples
    --------
    >>> ex = oism.examples.paper()
    >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=ex.dt, q=ex.q, mu=ex.mu)
    >>> ctrl.mu
    2.0
    """
    system, x0, T = _oism._paper_example()
    return Example(
        system=system,
        x0=x0,
        T=T,
        gamma=_gamma_sine(),
        d=system.d(0.0),
        description=(
            "The paper's example (docs/method.md §6): three third-order plants in companion form with B_a = [0, 0, b_a]' "
            "(b = 1, 1.5, 0.8), C_a = [[1, 0, 0], [0, 1, 0.2]], R = 1, Q_a = G_a = I, "
            "d_a = [0, 0, 0.2], gamma(t) = sin t, T = 5"
        ),
    )
