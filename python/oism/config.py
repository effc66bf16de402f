"""Run configurations: the TOML files of ``oism run CONFIG.toml`` (format: ``docs/config.md``).

A configuration holds everything one end-to-end run needs (Bejarano, Poznyak & Fridman,
ACC 2007; docs/method.md §1–§6):

- ``[[plants]]``: the N plants ``x_a' = A_a x_a + B_a (u + γ) + d_a``, ``y_a = C_a x_a`` (eq. (1)
  of the paper; docs/method.md §1) with their LQ weights ``Q_a``, ``G_a`` (the cost h_a of eq. (5));
- ``[design]``: R, the horizon T and the nominal x(0) of the min-max LQ design (docs/method.md §4);
- ``[controller]``: the sample time dt, the bounds q (A2, ``|γ(t)| ≤ q``) and μ (A3,
  ``|x_a(0)| ≤ μ``), τ, x̃(0) and gain overrides (docs/method.md §2–§3, §5);
- ``[gamma]``: the matched uncertainty γ(t) of the simulation, one of the built-in signals;
- ``[simulation]`` and ``[output]``: the true x(0), the horizon, the recording step and which
  artefacts to write.

Parsing uses :mod:`tomllib` (Python ≥ 3.11, else ``tomli``); nothing is evaluated. Every
problem is a :class:`oism.ConfigError` that names the dotted key (``plants[1].B``,
``controller.q``, ...) and says what is wrong. Relative paths are relative to the config file.

>>> import oism.config
>>> cfg = oism.config.loads('''
... [[plants]]
... A = [[0, 1], [-2, -3]]
... B = [[0], [1]]
... C = [[1, 0], [0, 1]]
... [design]
... T = 2.0
... x0 = [1, 0]
... [controller]
... q = 0.5
... mu = 2.0
... ''')  # doctest: +SKIP
"""

from __future__ import annotations

import difflib
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from . import _files
from ._errors import AssumptionError, ConfigError, InvalidValueError, OismError, ShapeError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.9/3.10 only
    import tomli as tomllib

__all__ = [
    "FIGURES",
    "GAMMA_KINDS",
    "PlantSpec",
    "RunConfig",
    "load",
    "loads",
    "from_dict",
    "from_example",
    "gamma_bound",
    "make_gamma",
    "GAIN_PRESETS",
]

F64 = npt.NDArray[np.float64]

#: The figures an ``[output]`` table may ask for (``figures = [...]`` or ``"all"``):
#: ``states`` (per plant x against x̂, the paper's Figs. 1–3), ``error`` (a component of
#: x − x̂ for each plant, Fig. 4), ``u0`` (u0(x) against u0(x̂), Fig. 5), ``s`` (|s(t)| on a log
#: scale) and ``design`` (λ*, h(λ*) against V*, and the certified bracket per iteration).
FIGURES: Tuple[str, ...] = ("states", "error", "u0", "s", "design")

#: Built-in γ signals and their parameters (name -> (required, optional-with-defaults)).
GAMMA_KINDS: Dict[str, Tuple[Tuple[str, ...], Dict[str, Any]]] = {
    "zero": ((), {}),
    "constant": (("value",), {}),
    "sine": (("amplitude",), {"omega": 1.0, "phase": 0.0}),
    "sines": (("terms",), {}),
    "random": (("amplitude",), {"seed": 0, "interval": 0.1, "smooth": True}),
    "tanh": (("amplitude",), {"c": 1.0, "index": 0}),
}

_TOP_KEYS = ("title", "plants", "design", "controller", "gamma", "simulation", "output")
_PLANT_KEYS = ("name", "A", "B", "C", "Q", "G", "d")
_DESIGN_KEYS = ("R", "T", "x0", "tol", "grid", "max_iterations")
_CONTROLLER_KEYS = ("dt", "q", "mu", "tau", "x_tilde0", "gains")
_SIMULATION_KEYS = ("x0", "T", "record_every", "full_state")
_OUTPUT_KEYS = ("dir", "figures", "summary", "report")


# ---------------------------------------------------------------------------------------------
# The parsed configuration.


@dataclass
class PlantSpec:
    """One plant of a configuration: ``x' = A x + B (u + γ) + d``, ``y = C x`` with LQ weights
    Q (running) and G (terminal) of the cost h_a (docs/method.md §4). Q and G default to the identity,
    d to zero (``None``).

    Parameters
    ----------
    A, B, C : ndarray
        n×n, n×m and p×n (as read and shape-checked from ``[[plants]]``).
    Q, G : ndarray, optional
        n×n weights (None: the identity).
    d : ndarray, optional
        The constant known input (None: zero).
    name : str, optional
        A label.

    Examples
    --------
    >>> import oism.config
    >>> ps = oism.config.PlantSpec(A=np.eye(2), B=np.ones((2, 1)), C=np.eye(2))
    >>> ps.n, ps.m, ps.p
    (2, 1, 2)
    """

    A: F64
    B: F64
    C: F64
    Q: Optional[F64] = None
    G: Optional[F64] = None
    d: Optional[F64] = None
    name: Optional[str] = None

    @property
    def n(self) -> int:
        """State dimension n_a."""
        return int(self.A.shape[0])

    @property
    def m(self) -> int:
        """Input dimension m."""
        return int(self.B.shape[1])

    @property
    def p(self) -> int:
        """Output dimension p_a."""
        return int(self.C.shape[0])


@dataclass
class RunConfig:
    """A parsed, checked run configuration (see ``docs/config.md``).

    Attributes mirror the TOML keys; arrays are float64 numpy arrays. :meth:`system` builds the
    :class:`oism.MultiPlant` (which checks A1, A4 and A5), :meth:`gamma` the γ signal object of
    the simulation.

    Attributes
    ----------
    plants : list of PlantSpec
        ``[[plants]]``.
    R, T, x0, tol, grid, max_iterations
        ``[design]``: control weight (m×m), horizon, nominal x(0), gap target, schedule grid,
        most Riccati solves.
    q, mu, dt, tau, x_tilde0, gains
        ``[controller]``: the A2 and A3 bounds, sample time, filter constant, x̃(0), gains.
    gamma_spec : dict
        ``[gamma]`` with its defaults filled in (``{"kind": "zero"}`` when absent).
    x0_true, T_sim, record_every, full_state
        ``[simulation]`` (None: the defaults of docs/config.md).
    out_dir, figures, summary, report
        ``[output]``.
    title : str
        ``title`` (default the file name).
    path : Path or None
        The file it was read from.

    Examples
    --------
    >>> import oism.config
    >>> toml = "\\n".join([
    ...     "[[plants]]", "A = [[0, 1], [-2, -3]]", "B = [[0], [1]]", "C = [[1, 0], [0, 1]]",
    ...     "[design]", "T = 5.0", "x0 = [1, 0]",
    ...     "[controller]", "q = 1.0", "mu = 2.0",
    ... ])
    >>> cfg = oism.config.loads(toml)
    >>> cfg.N, cfg.n, cfg.m, cfg.x_offsets, cfg.gamma_spec["kind"]
    (1, 2, 1, [0, 2], 'zero')
    """

    plants: List[PlantSpec]
    R: F64
    T: float
    x0: F64
    q: float
    mu: float
    dt: float = 1e-4
    tol: float = 1e-9
    grid: Optional[int] = None
    max_iterations: int = 100
    tau: Optional[float] = None
    x_tilde0: Optional[F64] = None
    gains: Union[str, Dict[str, Any]] = "auto"
    gamma_spec: Dict[str, Any] = field(default_factory=lambda: {"kind": "zero"})
    x0_true: Optional[F64] = None
    T_sim: Optional[float] = None
    record_every: Optional[int] = None
    full_state: bool = True
    out_dir: Optional[Path] = None
    figures: Tuple[str, ...] = FIGURES
    summary: bool = True
    report: bool = True
    title: str = "oism run"
    path: Optional[Path] = None

    @property
    def N(self) -> int:
        """Number of plants."""
        return len(self.plants)

    @property
    def n(self) -> int:
        """n̄ = Σ n_a."""
        return sum(p.n for p in self.plants)

    @property
    def m(self) -> int:
        """m, common to the plants."""
        return self.plants[0].m

    @property
    def x_offsets(self) -> List[int]:
        """Offsets of the plants in the stacked state (N + 1 entries)."""
        out = [0]
        for p in self.plants:
            out.append(out[-1] + p.n)
        return out

    @property
    def x0_sim(self) -> F64:
        """The true initial state of the simulations (``simulation.x0``, default ``design.x0``)."""
        return self.x0 if self.x0_true is None else self.x0_true

    def system(self) -> Any:
        """The :class:`oism.MultiPlant` of the plants and R.

        Returns
        -------
        MultiPlant

        Raises
        ------
        ConfigError
            A plant is refused by the bindings (key ``plants[i].<argument>``), or an assumption
            of the method fails (key ``plants``; the :class:`oism.AssumptionError` is the
            ``__cause__``): A1 (each ``(A_a, B_a)`` controllable and ``(A_a, C_a)`` observable),
            A4 (``rank CB = m``), A5 (no invariant zeros, Lemma 1 of the paper).
        """
        from . import _oism

        built = []
        for i, p in enumerate(self.plants):
            try:
                built.append(_oism.Plant(p.A, p.B, p.C, Q=p.Q, G=p.G, d=p.d))
            except (ShapeError, InvalidValueError) as e:
                name = getattr(e, "name", None) or "A"
                raise self._error(f"plants[{i}].{name}", str(e)) from e
        try:
            return _oism.MultiPlant(built, R=self.R)
        except AssumptionError as e:
            which = getattr(e, "assumption", None)
            msg = str(e)
            if which and which not in msg:
                msg = f"assumption {which} fails: {msg}"
            raise self._error("plants", msg) from e
        except (ShapeError, InvalidValueError) as e:
            name = getattr(e, "name", None)
            key = "design.R" if name == "R" else "plants"
            raise self._error(key, str(e)) from e

    def gamma(self) -> Any:
        """The γ signal object (``oism.Sine``, ...) of ``[gamma]``.

        Returns
        -------
        Constant, Sine, Sines, RandomBounded or TanhState
        """
        return make_gamma(self.gamma_spec, self.m)

    def _error(self, key: Optional[str], problem: str) -> ConfigError:
        return ConfigError(key=key, path=str(self.path) if self.path else None, problem=problem)


# ---------------------------------------------------------------------------------------------
# Loading.


def load(path: Union[str, Path]) -> RunConfig:
    """Reads and checks a TOML run configuration.

    Parameters
    ----------
    path : str or Path
        The ``.toml`` file. Relative paths inside it (``output.dir``) are relative to its
        folder.

    Returns
    -------
    RunConfig

    Raises
    ------
    ConfigError
        The file cannot be read, is not valid TOML, or a key is missing, of the wrong type or
        of the wrong shape (``.key`` names it).
    TypeError
        If path is not a str or os.PathLike.

    Examples
    --------
    >>> import oism.config
    >>> toml = "\\n".join([
    ...     "[[plants]]", "A = [[0, 1], [-2, -3]]", "B = [[0], [1]]", "C = [[1, 0], [0, 1]]",
    ...     "[design]", "T = 5.0", "x0 = [1, 0]",
    ...     "[controller]", "q = 1.0", "mu = 2.0",
    ... ])
    >>> _ = open("run.toml", "w").write(toml)
    >>> cfg = oism.config.load("run.toml")
    >>> cfg.title, cfg.T, cfg.q, cfg.mu
    ('run', 5.0, 1.0, 2.0)
    """
    try:
        path = Path(path)
    except TypeError:
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}") from None
    except Exception as e:  # an os.PathLike whose __fspath__ raises
        raise ConfigError(path=None, problem=f"the path cannot be read: {e!r}") from e
    try:
        text = _files.read_bytes(path).decode("utf-8")
    except OSError as e:
        raise ConfigError(path=str(path), problem=f"cannot read the file ({e.strerror or e})") from None
    except _files.FileRefused as e:
        raise ConfigError(path=str(path), problem=f"cannot read the file: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(path=str(path), problem=f"not a UTF-8 text file ({e.reason})") from None
    return loads(text, path=path)


def loads(text: str, path: Optional[Union[str, Path]] = None) -> RunConfig:
    """Parses a TOML run configuration from a string (see :func:`load`).

    Parameters
    ----------
    text : str
        The TOML document.
    path : str or Path, optional
        Where it came from (for the messages and relative ``output.dir``).

    Returns
    -------
    RunConfig

    Raises
    ------
    ConfigError
        If the text is not valid TOML or a key is bad (``.key`` names it).
    TypeError
        If text is not a str.

    Examples
    --------
    >>> import oism.config
    >>> toml = "\\n".join([
    ...     "[[plants]]", "A = [[0, 1], [-2, -3]]", "B = [[0], [1]]", "C = [[1, 0], [0, 1]]",
    ...     "[design]", "T = 5.0", "x0 = [1, 0]",
    ...     "[controller]", "q = 1.0", "mu = 2.0",
    ... ])
    >>> oism.config.loads(toml).plants[0].n
    2
    """
    if not isinstance(text, str):
        raise TypeError(f"text must be a str (the TOML document), got {type(text).__name__}")
    p = Path(path) if path is not None else None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(path=str(p) if p else None, problem=f"invalid TOML: {e}") from None
    except ValueError as e:  # e.g. an integer literal of more than 4300 digits (int's own limit)
        raise ConfigError(path=str(p) if p else None, problem=f"invalid TOML: {e}") from None
    return from_dict(data, path=p)


class _Checker:
    """Typed access to a TOML table with errors that name the dotted key."""

    def __init__(self, path: Optional[Path]) -> None:
        self.path = path

    def fail(self, key: Optional[str], problem: str) -> ConfigError:
        return ConfigError(key=key, path=str(self.path) if self.path else None, problem=problem)

    # -- structure ------------------------------------------------------------------------

    def table(self, data: Mapping[str, Any], key: str, prefix: str, required: bool) -> Optional[Dict[str, Any]]:
        full = prefix + key
        if key not in data:
            if required:
                raise self.fail(full, "required table is missing")
            return None
        value = data[key]
        if not isinstance(value, dict):
            raise self.fail(full, f"expected a table ([{full}]), got {_describe(value)}")
        return value

    def known(self, data: Mapping[str, Any], allowed: Sequence[str], prefix: str) -> None:
        for k in data:
            if k not in allowed:
                close = difflib.get_close_matches(k, allowed, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else f"; allowed: {', '.join(allowed)}"
                raise self.fail(prefix + k, "unknown key" + hint)

    def require(self, data: Mapping[str, Any], key: str, prefix: str) -> Any:
        if key not in data:
            raise self.fail(prefix + key, "required key is missing")
        return data[key]

    # -- scalars --------------------------------------------------------------------------

    def number(self, value: Any, key: str, *, positive: bool = False, nonnegative: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"expected a number, got {_describe(value)}")
        try:
            v = float(value)
        except OverflowError:  # an integer literal beyond the float range
            raise self.fail(key, f"must be finite, got {_describe(value)}") from None
        if not math.isfinite(v):
            raise self.fail(key, f"must be finite, got {v}")
        if positive and not v > 0:
            raise self.fail(key, f"must be > 0, got {v:g}")
        if nonnegative and not v >= 0:
            raise self.fail(key, f"must be >= 0, got {v:g}")
        return v

    def integer(self, value: Any, key: str, *, minimum: Optional[int] = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"expected an integer, got {_describe(value)}")
        if abs(value) >= 2**64:  # would not fit the Rust side's 64-bit integers
            raise self.fail(key, f"must be < 2**64, got {_describe(value)}")
        if minimum is not None and value < minimum:
            raise self.fail(key, f"must be >= {minimum}, got {value}")
        return int(value)

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {_describe(value)}")
        return value

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, got {_describe(value)}")
        return value

    # -- arrays ---------------------------------------------------------------------------

    def vector(self, value: Any, key: str, length: Optional[int] = None) -> F64:
        if not isinstance(value, list):
            raise self.fail(key, f"expected an array of numbers, got {_describe(value)}")
        out = np.empty(len(value))
        for i, v in enumerate(value):
            if isinstance(v, list):
                raise self.fail(key, f"expected a flat array of numbers (a vector), got a nested array at [{i}]")
            out[i] = self.number(v, f"{key}[{i}]")
        if length is not None and out.shape[0] != length:
            raise self.fail(key, f"wrong shape: expected ({length},), got ({out.shape[0]},)")
        return out

    def matrix(self, value: Any, key: str, rows: Optional[int] = None, cols: Optional[int] = None) -> F64:
        if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
            raise self.fail(
                key, f"expected a matrix (an array of rows, e.g. [[1, 0], [0, 1]]), got {_describe(value)}"
            )
        width = len(value[0])
        if width == 0:
            raise self.fail(key, "wrong shape: the rows are empty")
        out = np.empty((len(value), width))
        for i, row in enumerate(value):
            if len(row) != width:
                raise self.fail(key, f"wrong shape: row {i} has {len(row)} entries, row 0 has {width}")
            for j, v in enumerate(row):
                out[i, j] = self.number(v, f"{key}[{i}][{j}]")
        exp_r = "*" if rows is None else str(rows)
        exp_c = "*" if cols is None else str(cols)
        if (rows is not None and out.shape[0] != rows) or (cols is not None and out.shape[1] != cols):
            raise self.fail(key, f"wrong shape: expected ({exp_r}, {exp_c}), got {out.shape}")
        return out

    def amplitude(self, value: Any, key: str, m: int) -> Union[float, List[float]]:
        if isinstance(value, list):
            return [float(v) for v in self.vector(value, key, m)]
        return self.number(value, key)


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, int) and abs(value) >= 10**20:
        # (repr of a huge int is long, and raises beyond 4300 digits)
        return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    if isinstance(value, (int, float)):
        return f"a number ({value!r})"
    if isinstance(value, list):
        return f"an array of length {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _plant(ck: _Checker, raw: Any, i: int) -> PlantSpec:
    prefix = f"plants[{i}]."
    if not isinstance(raw, dict):
        raise ck.fail(f"plants[{i}]", f"expected a table ([[plants]]), got {_describe(raw)}")
    ck.known(raw, _PLANT_KEYS, prefix)
    A = ck.matrix(ck.require(raw, "A", prefix), prefix + "A")
    n = A.shape[0]
    if A.shape[1] != n:
        raise ck.fail(prefix + "A", f"wrong shape: A must be square, got {A.shape}")
    B = ck.matrix(ck.require(raw, "B", prefix), prefix + "B", rows=n)
    C = ck.matrix(ck.require(raw, "C", prefix), prefix + "C", cols=n)
    Q = ck.matrix(raw["Q"], prefix + "Q", n, n) if "Q" in raw else None
    G = ck.matrix(raw["G"], prefix + "G", n, n) if "G" in raw else None
    d = ck.vector(raw["d"], prefix + "d", n) if "d" in raw else None
    name = ck.string(raw["name"], prefix + "name") if "name" in raw else None
    return PlantSpec(A=A, B=B, C=C, Q=Q, G=G, d=d, name=name)


def _gamma_spec(ck: _Checker, raw: Optional[Dict[str, Any]], m: int, n: int) -> Dict[str, Any]:
    if raw is None:
        return {"kind": "zero"}
    kind = ck.string(ck.require(raw, "kind", "gamma."), "gamma.kind")
    if kind not in GAMMA_KINDS:
        close = difflib.get_close_matches(kind, list(GAMMA_KINDS), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ck.fail("gamma.kind", f"unknown signal {kind!r} (one of {', '.join(GAMMA_KINDS)}){hint}")
    required, optional = GAMMA_KINDS[kind]
    ck.known(raw, ("kind",) + required + tuple(optional), "gamma.")
    spec: Dict[str, Any] = {"kind": kind}
    for k in required:
        ck.require(raw, k, "gamma.")
    if kind == "constant":
        spec["value"] = ck.amplitude(raw["value"], "gamma.value", m)
    elif kind == "sines":
        terms = raw["terms"]
        if not isinstance(terms, list) or not terms:
            raise ck.fail("gamma.terms", f"expected a non-empty array of tables, got {_describe(terms)}")
        out = []
        for j, term in enumerate(terms):
            key = f"gamma.terms[{j}]"
            if not isinstance(term, dict):
                raise ck.fail(key, f"expected a table {{amplitude, omega, phase}}, got {_describe(term)}")
            ck.known(term, ("amplitude", "omega", "phase"), key + ".")
            out.append(
                {
                    "amplitude": ck.amplitude(ck.require(term, "amplitude", key + "."), key + ".amplitude", m),
                    "omega": ck.number(term.get("omega", 1.0), key + ".omega"),
                    "phase": ck.number(term.get("phase", 0.0), key + ".phase"),
                }
            )
        spec["terms"] = out
    elif kind in ("sine", "random", "tanh"):
        spec["amplitude"] = ck.amplitude(raw["amplitude"], "gamma.amplitude", m)
        if kind == "sine":
            spec["omega"] = ck.number(raw.get("omega", 1.0), "gamma.omega")
            spec["phase"] = ck.number(raw.get("phase", 0.0), "gamma.phase")
        elif kind == "random":
            spec["seed"] = ck.integer(raw.get("seed", 0), "gamma.seed", minimum=0)
            spec["interval"] = ck.number(raw.get("interval", 0.1), "gamma.interval", positive=True)
            spec["smooth"] = ck.boolean(raw.get("smooth", True), "gamma.smooth")
        else:
            spec["c"] = ck.number(raw.get("c", 1.0), "gamma.c")
            index = ck.integer(raw.get("index", 0), "gamma.index", minimum=0)
            if index >= n:
                raise ck.fail("gamma.index", f"must index the stacked state (0 <= index < {n}), got {index}")
            spec["index"] = index
    return spec


def _norm_amp(a: Union[float, Sequence[float]], m: int) -> float:
    if isinstance(a, (int, float)):
        return abs(float(a)) * math.sqrt(m)
    return _norm(a)


def _norm(a: Any) -> float:
    """The 2-norm, scaled so that entries near the float range give inf (then refused) without
    numpy's overflow warning."""
    v = np.abs(np.asarray(a, dtype=float))
    top = float(v.max()) if v.size else 0.0
    return 0.0 if top == 0.0 else top * float(np.linalg.norm(v / top))


def gamma_bound(spec: Mapping[str, Any], m: int) -> float:
    """The bound ``sup_t |γ(t)|`` of a γ spec (the table of ``oism_design::simulate::Gamma``):
    ``|a|`` for a constant, a sine, a random or a tanh signal, ``Σ_j |a_j|`` for a sum of sines;
    a scalar amplitude a on m channels has ``|a| = |a|·√m``.

    Parameters
    ----------
    spec : mapping
        A parsed ``[gamma]`` (``RunConfig.gamma_spec``).
    m : int
        Number of channels.

    Returns
    -------
    float

    Raises
    ------
    KeyError
        If spec lacks a key of its kind (specs from :func:`loads` have them all).

    Examples
    --------
    >>> import oism.config
    >>> oism.config.gamma_bound({"kind": "sine", "amplitude": 0.5}, m=4)
    1.0
    """
    kind = spec["kind"]
    if kind == "zero":
        return 0.0
    if kind == "constant":
        return _norm_amp(spec["value"], m)
    if kind == "sines":
        return sum(_norm_amp(t["amplitude"], m) for t in spec["terms"])
    return _norm_amp(spec["amplitude"], m)


def make_gamma(spec: Mapping[str, Any], m: int) -> Any:
    """The γ object of the simulation (``oism.Sine`` and friends) for a parsed ``[gamma]``.

    Parameters
    ----------
    spec : mapping
        A parsed ``[gamma]`` with its defaults (``RunConfig.gamma_spec``).
    m : int
        Number of channels.

    Returns
    -------
    Constant, Sine, Sines, RandomBounded or TanhState

    Raises
    ------
    ValueError
        If the kind is unknown.
    KeyError
        If spec lacks a key of its kind.

    Examples
    --------
    >>> import oism.config
    >>> oism.config.make_gamma({"kind": "sine", "amplitude": 1.0, "omega": 2.0, "phase": 0.0}, m=1)
    Sine(1.0, omega=2.0, phase=0.0)
    """
    import oism

    kind = spec["kind"]
    if kind == "zero":
        return oism.Constant([0.0] * m if m > 1 else 0.0)  # type: ignore[attr-defined]
    if kind == "constant":
        return oism.Constant(spec["value"])  # type: ignore[attr-defined]
    if kind == "sine":
        return oism.Sine(spec["amplitude"], spec["omega"], spec["phase"])  # type: ignore[attr-defined]
    if kind == "sines":
        Sine = oism.Sine  # type: ignore[attr-defined]
        return oism.Sines([Sine(t["amplitude"], t["omega"], t["phase"]) for t in spec["terms"]])  # type: ignore[attr-defined]
    if kind == "random":
        return oism.RandomBounded(  # type: ignore[attr-defined]
            spec["amplitude"], seed=spec["seed"], interval=spec["interval"], smooth=spec["smooth"]
        )
    if kind == "tanh":
        return oism.TanhState(spec["amplitude"], c=spec["c"], index=spec["index"])  # type: ignore[attr-defined]
    raise ValueError(f"unknown gamma kind {kind!r}")


#: Presets of ``controller.gains`` (``oism.Controller(gains=...)``).
GAIN_PRESETS: Tuple[str, ...] = ("auto", "paper")


def _gain_value(ck: _Checker, v: Any, key: str) -> Any:
    """A gain override, TOML to Python: numbers, strings and booleans as they are; a table
    (a gain profile such as ``{c0, c1, rate}``) key by key; an array of numbers as a vector, of
    rows as a matrix, of anything else element by element (e.g. one M_k profile per level)."""
    if isinstance(v, dict):
        return {k: _gain_value(ck, x, f"{key}.{k}") for k, x in v.items()}
    if isinstance(v, list):
        if v and all(isinstance(r, list) for r in v):
            return ck.matrix(v, key)
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return ck.vector(v, key)
        return [_gain_value(ck, x, f"{key}[{i}]") for i, x in enumerate(v)]
    return v


def _gains(ck: _Checker, raw: Any) -> Union[str, Dict[str, Any]]:
    expected = " or ".join(f'"{p}"' for p in GAIN_PRESETS) + " or a table of overrides"
    if raw is None:
        return "auto"
    if isinstance(raw, str):
        if raw not in GAIN_PRESETS:
            raise ck.fail("controller.gains", f"expected {expected}, got {raw!r}")
        return raw
    if not isinstance(raw, dict):
        raise ck.fail("controller.gains", f"expected {expected}, got {_describe(raw)}")
    return {k: _gain_value(ck, v, f"controller.gains.{k}") for k, v in raw.items()}


def from_dict(data: Mapping[str, Any], path: Optional[Union[str, Path]] = None) -> RunConfig:
    """Checks a parsed TOML document (a dict) and returns the :class:`RunConfig`.

    Parameters
    ----------
    data : mapping
        The document, as ``tomllib.loads`` returns it.
    path : str or Path, optional
        Where it came from (for the messages and relative ``output.dir``).

    Returns
    -------
    RunConfig

    Raises
    ------
    ConfigError
        A key is missing, unknown, of the wrong type, of the wrong shape or out of range;
        ``.key`` names it (``plants[0].A``, ``design.x0``, ``controller.q``, ...).

    Examples
    --------
    >>> import oism.config
    >>> data = {"plants": [{"A": [[0, 1], [-2, -3]], "B": [[0], [1]], "C": [[1, 0], [0, 1]]}],
    ...         "design": {"T": 5.0, "x0": [1, 0]}, "controller": {"q": 1.0, "mu": 2.0}}
    >>> oism.config.from_dict(data).system()
    MultiPlant(N=1, n=2, m=1, p=2, observability_index=1)
    """
    p = Path(path) if path is not None else None
    ck = _Checker(p)
    ck.known(data, _TOP_KEYS, "")
    title = ck.string(data["title"], "title") if "title" in data else (p.stem if p else "oism run")

    raw_plants = ck.require(data, "plants", "")
    if not isinstance(raw_plants, list) or not raw_plants:
        raise ck.fail("plants", f"expected one or more [[plants]] tables, got {_describe(raw_plants)}")
    plants = [_plant(ck, raw, i) for i, raw in enumerate(raw_plants)]
    m = plants[0].m
    for i, pl in enumerate(plants[1:], start=1):
        if pl.m != m:
            raise ck.fail(
                f"plants[{i}].B",
                f"wrong shape: every plant shares the control u in R^m, so B needs {m} columns "
                f"(as plants[0].B), got {pl.m}",
            )
    n = sum(pl.n for pl in plants)

    design = ck.table(data, "design", "", required=True)
    assert design is not None
    ck.known(design, _DESIGN_KEYS, "design.")
    if "R" in design:
        r = design["R"]
        if isinstance(r, list):
            R = ck.matrix(r, "design.R", m, m)
        else:
            R = np.eye(m) * ck.number(r, "design.R", positive=True)
    else:
        R = np.eye(m)
    T = ck.number(ck.require(design, "T", "design."), "design.T", positive=True)
    x0 = ck.vector(ck.require(design, "x0", "design."), "design.x0", n)
    tol = ck.number(design.get("tol", 1e-9), "design.tol", positive=True)
    grid = ck.integer(design["grid"], "design.grid", minimum=1) if "grid" in design else None
    max_iterations = ck.integer(design.get("max_iterations", 100), "design.max_iterations", minimum=1)

    ctl = ck.table(data, "controller", "", required=True)
    assert ctl is not None
    ck.known(ctl, _CONTROLLER_KEYS, "controller.")
    dt = ck.number(ctl.get("dt", 1e-4), "controller.dt", positive=True)
    if dt >= T:  # the rule of oism_design's ControllerSpec, checked here to name the key
        raise ck.fail("controller.dt", f"must be < the horizon design.T = {T:g}, got {dt:g}")
    q = ck.number(ck.require(ctl, "q", "controller."), "controller.q", nonnegative=True)
    mu = ck.number(ck.require(ctl, "mu", "controller."), "controller.mu", positive=True)
    tau = ck.number(ctl["tau"], "controller.tau", positive=True) if "tau" in ctl else None
    x_tilde0 = ck.vector(ctl["x_tilde0"], "controller.x_tilde0", n) if "x_tilde0" in ctl else None
    gains = _gains(ck, ctl.get("gains"))

    gamma_spec = _gamma_spec(ck, ck.table(data, "gamma", "", required=False), m, n)
    bound = gamma_bound(gamma_spec, m)
    if bound > q * (1 + 1e-12):
        raise ck.fail(
            "controller.q",
            f"{q:g} is below the bound sup|gamma(t)| = {bound:.6g} of [gamma] (assumption A2: |gamma(t)| <= q)",
        )

    sim = ck.table(data, "simulation", "", required=False) or {}
    ck.known(sim, _SIMULATION_KEYS, "simulation.")
    x0_true = ck.vector(sim["x0"], "simulation.x0", n) if "x0" in sim else None
    T_sim = ck.number(sim["T"], "simulation.T", positive=True) if "T" in sim else None
    record_every = ck.integer(sim["record_every"], "simulation.record_every", minimum=1) if "record_every" in sim else None
    full_state = ck.boolean(sim.get("full_state", True), "simulation.full_state")

    offsets = [0]
    for pl in plants:
        offsets.append(offsets[-1] + pl.n)
    xs = x0 if x0_true is None else x0_true
    worst = max(_norm(xs[offsets[a] : offsets[a + 1]]) for a in range(len(plants)))
    if worst > mu * (1 + 1e-12):
        which = "simulation.x0" if x0_true is not None else "design.x0"
        raise ck.fail(
            "controller.mu",
            f"{mu:g} is below max_a |x_a(0)| = {worst:.6g} of {which} (assumption A3: |x_a(0)| <= mu)",
        )

    out = ck.table(data, "output", "", required=False) or {}
    ck.known(out, _OUTPUT_KEYS, "output.")
    out_dir: Optional[Path] = None
    if "dir" in out:
        d = Path(ck.string(out["dir"], "output.dir"))
        out_dir = d if d.is_absolute() or p is None else (p.parent / d)
    figures: Tuple[str, ...] = FIGURES
    if "figures" in out:
        f = out["figures"]
        if f == "all":
            figures = FIGURES
        elif isinstance(f, list):
            for j, name in enumerate(f):
                ck.string(name, f"output.figures[{j}]")
                if name not in FIGURES:
                    raise ck.fail(f"output.figures[{j}]", f"unknown figure {name!r} (one of {', '.join(FIGURES)})")
            figures = tuple(f)
        else:
            raise ck.fail("output.figures", f'expected "all" or an array of figure names, got {_describe(f)}')
    summary = ck.boolean(out.get("summary", True), "output.summary")
    report = ck.boolean(out.get("report", True), "output.report")

    return RunConfig(
        plants=plants,
        R=R,
        T=T,
        x0=x0,
        q=q,
        mu=mu,
        dt=dt,
        tol=tol,
        grid=grid,
        max_iterations=max_iterations,
        tau=tau,
        x_tilde0=x_tilde0,
        gains=gains,
        gamma_spec=gamma_spec,
        x0_true=x0_true,
        T_sim=T_sim,
        record_every=record_every,
        full_state=full_state,
        out_dir=out_dir,
        figures=figures,
        summary=summary,
        report=report,
        title=title,
        path=p,
    )


def from_example(
    example: Any, *, dt: Optional[float] = None, q: Optional[float] = None, mu: Optional[float] = None
) -> RunConfig:
    """The :class:`RunConfig` of a worked example (:func:`oism.examples.paper`): its plants,
    R, T and x(0), γ = sin t (the paper's), the bounds q and μ and the sample time dt.

    Parameters
    ----------
    example : oism.examples.Example
    dt, q, mu : float, optional
        Override the example's ``dt``, ``q`` and ``mu``.

    Returns
    -------
    RunConfig

    Raises
    ------
    AttributeError
        If example is not an :class:`oism.examples.Example`.

    Examples
    --------
    >>> import oism.config
    >>> cfg = oism.config.from_example(oism.examples.paper())
    >>> cfg.N, cfg.q, cfg.mu, cfg.dt
    (3, 1.0, 2.0, 0.0001)
    """
    dt = float(getattr(example, "dt", 1e-4)) if dt is None else dt
    q = float(getattr(example, "q", 1.0)) if q is None else q
    mu = float(getattr(example, "mu", 2.0)) if mu is None else mu
    system = example.system
    plants = []
    for pl in system.plants:
        d = pl.d_at(0.0)
        plants.append(PlantSpec(A=pl.A, B=pl.B, C=pl.C, Q=pl.Q, G=pl.G, d=None if not np.any(d) else d))
    return RunConfig(
        plants=plants,
        R=np.asarray(system.R, dtype=float),
        T=float(example.T),
        x0=np.asarray(example.x0, dtype=float),
        q=q,
        mu=mu,
        dt=dt,
        gamma_spec={"kind": "sine", "amplitude": 1.0, "omega": 1.0, "phase": 0.0},
        title="Bejarano, Poznyak & Fridman (ACC 2007), example of docs/method.md §6",
    )


def _reraise_controller_error(cfg: RunConfig, e: OismError) -> ConfigError:
    """Maps an argument error of ``oism.Controller`` (``.name`` is ``"dt"``, ``"gains.tau"``,
    ...) to the config key it came from (``controller.dt``, ``controller.gains.tau``, ...)."""
    name = getattr(e, "name", None)
    if name and (name in ("dt", "q", "mu", "tau", "x_tilde0", "gains") or name.startswith("gains.")):
        key = f"controller.{name}"
    elif isinstance(cfg.gains, dict) and name in cfg.gains:
        key = f"controller.gains.{name}"
    else:
        key = "controller" + (f".{name}" if name else "")
    problem = str(e)
    for prefix in (f"{name} `{name}`: ", f"`{name}`: ", f"{name}: "):
        if name and problem.startswith(prefix):
            problem = problem[len(prefix):]
            break
    return cfg._error(key, problem)
