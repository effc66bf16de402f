"""The closed loop of docs/method.md §5 in plain numpy, as a reference for benches/bench_python.py.

It reads a controller's own configuration (``oism.Controller.to_json()``: plants, dt, gain
schedule, d table, β(t), the observer's L, τ, filter stages, M_k(t) and coordinates) and runs
the same loop as ``oism.simulate`` — output integral sliding mode, hierarchical observer with
unit-vector injections and first-order filter stages, in the paper's or the
sliding-compensated coordinates, min-max LQ control from the interpolated schedule — against
the same exact zero-order-hold plant, one sample at a time with numpy arrays.

Supported: the unit-vector injection (the default for l = 1, e.g. docs/method.md §6), any l, both
coordinates, lag compensation. Not: super-twisting, the differentiator (l ≥ 2 by default).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

RANK_TOL = 1e-9


def _rank(m: np.ndarray) -> int:
    s = np.linalg.svd(m, compute_uv=False)
    if s.size == 0 or s[0] == 0.0:
        return 0
    return int(np.sum(s > RANK_TOL * max(m.shape) * s[0]))


def _pinv(m: np.ndarray) -> np.ndarray:
    # The core's tolerance: singular values below RANK_TOL · max(rows, cols) · σ_max are dropped.
    return np.linalg.pinv(m, rcond=RANK_TOL * max(m.shape))


def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential: scaling and squaring with a 20-term Taylor series."""
    nrm = np.linalg.norm(a, 1)
    s = max(0, int(np.ceil(np.log2(nrm))) + 1) if nrm > 0.5 else 0
    b = a / 2.0**s
    e = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 21):
        term = term @ b / k
        e = e + term
    for _ in range(s):
        e = e @ e
    return e


class _Profile:
    """β(t), M_k(t): constant, c0 + c1 exp(−rate t), or a one-column table (clamped)."""

    def __init__(self, spec: dict[str, Any]):
        (kind, v), = spec.items()
        self.kind = kind
        if kind == "constant":
            self.c = float(v)
        elif kind == "exp":
            self.c0, self.c1, self.rate = v["c0"], v["c1"], v["rate"]
        elif kind == "table":
            self.t0, self.h = v["t0"], v["h"]
            self.values = np.asarray(v["values"], dtype=float)
        else:
            raise ValueError(f"unknown profile {kind}")

    def __call__(self, t: float) -> float:
        if self.kind == "constant":
            return self.c
        if self.kind == "exp":
            return self.c0 + self.c1 * np.exp(-self.rate * t)
        vals = self.values
        if vals.size == 1:
            return float(vals[0])
        s = min(max((t - self.t0) / self.h, 0.0), vals.size - 1.0)
        i = min(int(s), vals.size - 2)
        w = s - i
        return float(vals[i] + w * (vals[i + 1] - vals[i]))


class _Table:
    """Rows on a uniform grid, interpolated linearly and clamped (the schedule, d)."""

    def __init__(self, spec: dict[str, Any]):
        self.t0, self.h, self.width = spec["t0"], spec["h"], spec["width"]
        self.rows = np.asarray(spec["values"], dtype=float).reshape(-1, self.width)

    def __call__(self, t: float) -> np.ndarray:
        r = self.rows
        if r.shape[0] == 1:
            return r[0]
        s = min(max((t - self.t0) / self.h, 0.0), r.shape[0] - 1.0)
        i = min(int(s), r.shape[0] - 2)
        w = s - i
        return r[i] + w * (r[i + 1] - r[i])


def _unit(v: np.ndarray, scale: float) -> np.ndarray:
    n = np.linalg.norm(v)
    return v * (scale / n) if n > 0 else np.zeros_like(v)


def simulate_numpy(
    config: dict[str, Any] | str,
    x0: np.ndarray,
    gamma: tuple[float, float, float] = (1.0, 1.0, 0.0),
    T: float | None = None,
    record_every: int = 1,
) -> dict[str, np.ndarray]:
    """Runs the loop; ``config`` is ``json.loads(ctrl.to_json())`` (or the string), γ is
    ``a sin(ω t + φ)`` on every channel. Returns t, x, x_hat, u, s (recorded rows)."""
    cfg: dict[str, Any] = json.loads(config) if isinstance(config, str) else config
    c: dict[str, Any] = cfg["controller"] if "controller" in cfg else cfg
    plants = [
        (np.asarray(p["a"], float), np.asarray(p["b"], float), np.asarray(p["c"], float))
        for p in c["plants"]
    ]
    dt, horizon = float(c["dt"]), float(c["horizon"])
    T = horizon if T is None else float(T)
    n = sum(a.shape[0] for a, _, _ in plants)
    p = sum(cc.shape[0] for _, _, cc in plants)
    m = plants[0][1].shape[1]
    A = np.zeros((n, n))
    C = np.zeros((p, n))
    B = np.vstack([b for _, b, _ in plants])
    xo = yo = 0
    for a, _, cc in plants:
        na, pa = a.shape[0], cc.shape[0]
        A[xo : xo + na, xo : xo + na] = a
        C[yo : yo + pa, xo : xo + na] = cc
        xo, yo = xo + na, yo + pa
    CB = C @ B
    G = _pinv(CB)
    GC = G @ C
    GCA = GC @ A
    At = A - B @ GCA
    AtB = At @ B
    # Observability index and H⁺ of (Ã, C).
    rows = [C]
    for l in range(1, n + 1):  # noqa: B007, E741 -- l (the index) is used after the loop
        rows.append(rows[-1] @ At)
        H = np.vstack(rows)
        if _rank(H) == n:
            break
    else:
        raise ValueError("(Ã, C) is not observable")
    Hp = _pinv(H)
    obs = c["observer"]
    inj = obs["injection"]
    if "unit_vector" not in inj:
        raise NotImplementedError("the numpy reference has the unit-vector injection only")
    gains = [_Profile(g) for g in inj["unit_vector"]["gains"]]
    M = [gains[k] if len(gains) > 1 else gains[0] for k in range(l)]
    L = np.asarray(obs["l_gain"], float)
    tau, q = float(obs["tau"]), int(obs["filter_order"])
    lag = bool(obs.get("lag_compensation", False))
    sc = obs["coordinates"] == "sliding_compensated"
    beta = _Profile(c["beta"])
    sched = _Table(c["schedule"])
    dtab = _Table(c["d"])
    # Exact ZOH per plant (Van Loan).
    disc = []
    for a, b, _ in plants:
        na = a.shape[0]
        big = np.zeros((2 * na + m, 2 * na + m))
        big[:na, :na] = a * dt
        big[:na, na : na + m] = b * dt
        big[:na, na + m :] = np.eye(na) * dt
        e = _expm(big)
        disc.append((e[:na, :na], e[:na, na : na + m], e[:na, na + m :]))
    Phi = np.zeros((n, n))
    Gam = np.zeros((n, m))
    Del = np.zeros((n, n))
    xo = 0
    for ph, ga, de in disc:
        na = ph.shape[0]
        Phi[xo : xo + na, xo : xo + na] = ph
        Gam[xo : xo + na] = ga
        Del[xo : xo + na, xo : xo + na] = de
        xo += na
    amp, omega, phase = gamma

    x = np.asarray(x0, float).copy()
    y = C @ x
    sigma = -(G @ y)
    x_t = np.zeros(n)
    zeta = [y.copy()]
    pw = x_t.copy()
    for _ in range(2, l + 1):
        pw = At @ pw
        zeta.append(C @ pw)
    filt = [[np.zeros(p) for _ in range(q)] for _ in range(l)]
    est = [np.zeros(p) for _ in range(l)]
    a_f = dt / (tau / q)
    steps = int(round(T / dt))
    rec: dict[str, list[Any]] = {"t": [], "x": [], "x_hat": [], "u": [], "s": []}
    for k in range(steps + 1):
        t = k * dt
        y = C @ x
        s = G @ y + sigma
        y_o = y - CB @ s if sc else y
        e_y = y_o - C @ x_t
        x_hat = x_t + Hp @ np.concatenate([e_y] + est)
        if sc:
            x_hat = x_hat + B @ s
        row = sched(t)
        K, kk = row[: m * n].reshape(m, n), row[m * n :]
        u0 = -(K @ x_hat + kk)
        u1 = _unit(s, -beta(t))
        u = u0 + u1
        if k % record_every == 0 or k == steps:
            rec["t"].append(t)
            rec["x"].append(x.copy())
            rec["x_hat"].append(x_hat)
            rec["u"].append(u)
            rec["s"].append(s)
        if k == steps:
            break
        d = dtab(t)
        gcax = GCA @ x_hat
        F = d + B @ (gcax + u0)
        sigma = sigma + dt * (-(GC @ d + gcax) - u0)
        f = F + AtB @ s if sc else F
        # Observer: hierarchy, filters, Luenberger part (explicit Euler).
        pow_x = [x_t, At @ x_t]
        for _ in range(2, l + 1):
            pow_x.append(At @ pow_x[-1])
        pow_f = [f]
        for _ in range(2, l + 1):
            pow_f.append(At @ pow_f[-1])
        v = []
        for j in range(l):
            sk = y_o - zeta[0] if j == 0 else est[j - 1] + C @ pow_x[j] - zeta[j]
            v.append(_unit(sk, M[j](t)))
        for j in range(l):
            zeta[j] = zeta[j] + dt * (C @ (pow_x[j + 1] + pow_f[j]) + v[j])
        for j in range(l):
            for stg in range(q - 1, -1, -1):
                inp = filt[j][stg - 1] if stg > 0 else v[j]
                filt[j][stg] = filt[j][stg] + a_f * (inp - filt[j][stg])
            if lag and q >= 2:
                est[j] = q * filt[j][q - 2] - (q - 1) * filt[j][q - 1]
            else:
                est[j] = filt[j][q - 1]
        x_t = x_t + dt * (pow_x[1] + f + L @ e_y)
        # The plant, exactly over the sample.
        g = amp * np.sin(omega * t + phase) * np.ones(m)
        x = Phi @ x + Gam @ (u + g) + Del @ d
    return {key: np.asarray(val) for key, val in rec.items()}
