"""Independent references for the tests: scipy's ODE integrators on the Riccati equations of
docs/method.md §4 and on the closed loop, written straight from the formulas (no oism code)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence, Union

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import block_diag, solve

DInput = Union[None, np.ndarray, Callable[[float], np.ndarray]]


def _d_function(d: DInput, n: int) -> Callable[[float], np.ndarray]:
    if d is None:
        zero = np.zeros(n)
        return lambda t: zero
    if callable(d):
        return lambda t: np.asarray(d(t), dtype=float)
    const = np.asarray(d, dtype=float)
    return lambda t: const


@dataclass
class Reference:
    P0: np.ndarray
    p0: np.ndarray
    costs: np.ndarray  # one per block
    xT: np.ndarray


def lq_reference(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    G: np.ndarray,
    T: float,
    x0: Optional[np.ndarray] = None,
    d: DInput = None,
    blocks: Optional[Sequence[tuple[int, np.ndarray, np.ndarray]]] = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> Reference:
    """Integrates -P' = PA + A'P - PSP + Q, P(T) = G and -p' = (A - SP)'p + Pd, p(T) = 0
    backward (DOP853, dense output), then x' = Ax + Bu + d with u = -R^-1 B'(Px + p) forward
    with the running costs as extra states. ``blocks`` lists (offset, Q_a, G_a) for the
    per-plant costs ½x_a(T)'G_a x_a(T) + ½∫x_a'Q_a x_a + u'Ru; default: one block (Q, G)."""
    A, B, Q, R, G = (np.asarray(M, dtype=float) for M in (A, B, Q, R, G))
    n = A.shape[0]
    S = B @ solve(R, B.T, assume_a="pos")
    dfun = _d_function(d, n)

    def back(tau: float, y: np.ndarray) -> np.ndarray:
        P = y[: n * n].reshape(n, n)
        p = y[n * n :]
        dP = P @ A + A.T @ P - P @ S @ P + Q
        dp = (A - S @ P).T @ p + P @ dfun(T - tau)
        return np.concatenate([dP.ravel(), dp])

    y0 = np.concatenate([G.ravel(), np.zeros(n)])
    bsol = solve_ivp(back, (0.0, T), y0, method="DOP853", rtol=rtol, atol=atol, dense_output=True)
    assert bsol.success, bsol.message
    yT = bsol.y[:, -1]
    P0 = yT[: n * n].reshape(n, n)
    p0 = yT[n * n :]
    if x0 is None:
        return Reference(P0=P0, p0=p0, costs=np.array([]), xT=np.array([]))
    if blocks is None:
        blocks = [(0, Q, G)]
    nb = len(blocks)
    RinvBt = solve(R, B.T, assume_a="pos")

    def fwd(t: float, z: np.ndarray) -> np.ndarray:
        x = z[:n]
        y = bsol.sol(T - t)
        P = y[: n * n].reshape(n, n)
        p = y[n * n :]
        u = -RinvBt @ (P @ x + p)
        dx = A @ x + B @ u + dfun(t)
        uru = u @ R @ u
        dc = [0.5 * (x[o : o + Qa.shape[0]] @ Qa @ x[o : o + Qa.shape[0]] + uru) for o, Qa, _ in blocks]
        return np.concatenate([dx, dc])

    z0 = np.concatenate([np.asarray(x0, dtype=float), np.zeros(nb)])
    fsol = solve_ivp(fwd, (0.0, T), z0, method="DOP853", rtol=rtol, atol=atol)
    assert fsol.success, fsol.message
    xT = fsol.y[:n, -1]
    run = fsol.y[n:, -1]
    costs = np.array(
        [run[i] + 0.5 * xT[o : o + Ga.shape[0]] @ Ga @ xT[o : o + Ga.shape[0]] for i, (o, _, Ga) in enumerate(blocks)]
    )
    return Reference(P0=P0, p0=p0, costs=costs, xT=xT)


def minmax_costs_reference(system, weights: np.ndarray, x0: np.ndarray, T: float) -> np.ndarray:
    """h_a(u_λ) for the stacked system at the weights λ, from :func:`lq_reference`."""
    plants = system.plants
    offs = system.x_offsets
    Qbar = block_diag(*[w * p.Q for w, p in zip(weights, plants)])
    Gbar = block_diag(*[w * p.G for w, p in zip(weights, plants)])
    blocks = [(offs[i], p.Q, p.G) for i, p in enumerate(plants)]
    d = system.d(0.0) if all(not callable(p.d) for p in plants) else system.d
    ref = lq_reference(system.A, system.B, Qbar, system.R, Gbar, T, x0=x0, d=d, blocks=blocks)
    return ref.costs
