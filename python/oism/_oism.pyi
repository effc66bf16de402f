# Type stubs of the Rust extension module oism._oism (crates/oism-py). Checked against the
# compiled module by tests/test_stubs.py (mypy.stubtest).
import os
from typing import Any, Callable, Iterable, Literal, Optional, Sequence, TypedDict, Union, final

import numpy as np
import numpy.typing as npt

from ._methods import GainsReport

_F64 = npt.NDArray[np.float64]
_ArrayLike = npt.ArrayLike
_KnownInput = Union[None, npt.ArrayLike, Callable[[float], npt.ArrayLike]]
_Amplitude = Union[float, Sequence[float], npt.NDArray[np.float64]]
_Path = Union[str, os.PathLike[str]]
_Profile = Union[float, dict[str, Any]]
_Profiles = Union[_Profile, Sequence[_Profile]]

# The gains options (`Controller(gains=...)`), nested along the method's parts; every key is
# optional and an unknown key is an error (oism_design::tuning::options). `ctrl.gains` reports
# the chosen values in the same shape, plus "diagnostics".
class _AutoEstimator(TypedDict):
    kind: Literal["auto"]

class _FiniteTimeEstimator(TypedDict, total=False):
    kind: Literal["finite_time"]
    t_c: float
    noise: float

class _UnitVectorEstimator(TypedDict, total=False):
    kind: Literal["unit_vector"]
    M: _Profiles
    delta_term: bool
    margin: float
    floor: float

class _SuperTwistingEstimator(TypedDict, total=False):
    kind: Literal["super_twisting"]
    alpha: _Profiles
    # `lambda` is a keyword: dict(kind="super_twisting", ...) cannot spell it; {"lambda": ...} can.
    delta_term: bool
    margin: float
    floor: float

class _DifferentiatorEstimator(TypedDict, total=False):
    kind: Literal["differentiator"]
    lipschitz: _Profile
    margin: float
    floor: float

_Estimator = Union[
    _AutoEstimator, _FiniteTimeEstimator, _UnitVectorEstimator, _SuperTwistingEstimator, _DifferentiatorEstimator
]

class _ObserverOptions(TypedDict, total=False):
    coordinates: Literal["sliding_compensated", "paper"]
    L: _ArrayLike
    tau: float
    filter_order: int
    lag_compensation: bool
    estimator: _Estimator

class _UnitSwitching(TypedDict):
    law: Literal["unit"]

class _BoundaryLayerSwitching(TypedDict, total=False):
    law: Literal["boundary_layer"]
    width: float

class _SlidingOptions(TypedDict, total=False):
    beta: _Profile
    eps_s: float
    margin: float
    switching: Union[_UnitSwitching, _BoundaryLayerSwitching]

class _BoundOptions(TypedDict, total=False):
    kind: Literal["envelope", "lyapunov"]
    kappa: float
    eta: float
    time_varying: bool

class _GainOptions(TypedDict, total=False):
    preset: Literal["auto", "paper"]
    observer: _ObserverOptions
    sliding: _SlidingOptions
    bound: _BoundOptions
    divergence_limit: float

__all__ = [
    "__version__",
    "MAX_FILE_BYTES",
    "Plant",
    "MultiPlant",
    "MinMaxDesign",
    "LqSchedule",
    "minmax_lq",
    "finite_horizon_lq",
    "Controller",
    "Trajectory",
    "Constant",
    "Sine",
    "Sines",
    "SumOfSines",
    "RandomBounded",
    "TanhState",
    "simulate",
    "sweep_runs",
    "replay_run",
    "_paper_example",
]

__version__: str
#: The largest file oism reads (controller documents, configurations, checkpoint parts): 256 MiB.
MAX_FILE_BYTES: int

@final
class Plant:
    def __new__(
        cls,
        A: _ArrayLike,
        B: _ArrayLike,
        C: _ArrayLike,
        Q: Optional[_ArrayLike] = None,
        G: Optional[_ArrayLike] = None,
        d: _KnownInput = None,
    ) -> Plant: ...
    @classmethod
    def from_statespace(
        cls,
        sys: Any,
        Q: Optional[_ArrayLike] = None,
        G: Optional[_ArrayLike] = None,
        d: _KnownInput = None,
    ) -> Plant: ...
    @property
    def A(self) -> _F64: ...
    @property
    def B(self) -> _F64: ...
    @property
    def C(self) -> _F64: ...
    @property
    def Q(self) -> _F64: ...
    @property
    def G(self) -> _F64: ...
    @property
    def d(self) -> _KnownInput: ...
    @property
    def n(self) -> int: ...
    @property
    def m(self) -> int: ...
    @property
    def p(self) -> int: ...
    def d_at(self, t: float) -> _F64: ...

@final
class MultiPlant:
    def __new__(cls, plants: Sequence[Plant], R: Optional[_ArrayLike] = None) -> MultiPlant: ...
    def __len__(self) -> int: ...
    @property
    def N(self) -> int: ...
    @property
    def n(self) -> int: ...
    @property
    def m(self) -> int: ...
    @property
    def p(self) -> int: ...
    @property
    def plants(self) -> list[Plant]: ...
    @property
    def R(self) -> _F64: ...
    @property
    def A(self) -> _F64: ...
    @property
    def B(self) -> _F64: ...
    @property
    def C(self) -> _F64: ...
    @property
    def G(self) -> _F64: ...
    @property
    def A_tilde(self) -> _F64: ...
    @property
    def H(self) -> _F64: ...
    @property
    def H_pinv(self) -> _F64: ...
    @property
    def observability_index(self) -> int: ...
    @property
    def x_offsets(self) -> list[int]: ...
    @property
    def y_offsets(self) -> list[int]: ...
    def invariant_zeros(self) -> npt.NDArray[np.complex128]: ...
    def d(self, t: float) -> _F64: ...

@final
class MinMaxDesign:
    @property
    def weights(self) -> _F64: ...
    @property
    def costs(self) -> _F64: ...
    @property
    def value(self) -> float: ...
    @property
    def lower_bound(self) -> float: ...
    @property
    def gap(self) -> float: ...
    @property
    def iterations(self) -> int: ...
    @property
    def riccati_residual(self) -> float: ...
    @property
    def d_error(self) -> float: ...
    @property
    def x0(self) -> _F64: ...
    @property
    def T(self) -> float: ...
    @property
    def system(self) -> MultiPlant: ...
    @property
    def history(self) -> list[dict[str, Any]]: ...
    def gain(self, t: float) -> tuple[_F64, _F64]: ...
    def schedule(self) -> tuple[_F64, _F64, _F64]: ...
    def save(self, path: _Path, dt: float = 1e-4, q: float = 1.0, mu: float = 2.0) -> None: ...
    def plot(self) -> Any: ...

@final
class LqSchedule:
    @property
    def t(self) -> _F64: ...
    @property
    def T(self) -> float: ...
    @property
    def steps(self) -> int: ...
    @property
    def residual(self) -> float: ...
    def P(self, t: float) -> _F64: ...
    def p(self, t: float) -> _F64: ...
    def gain(self, t: float) -> tuple[_F64, _F64]: ...
    def cost(self, x0: _ArrayLike) -> float: ...
    def trajectory(self, x0: _ArrayLike) -> tuple[_F64, _F64, _F64]: ...

def minmax_lq(
    system: MultiPlant,
    x0: _ArrayLike,
    T: float,
    tol: float = 1e-9,
    *,
    grid: Optional[int] = None,
    max_iterations: int = 100,
) -> MinMaxDesign: ...
def finite_horizon_lq(
    A: _ArrayLike,
    B: _ArrayLike,
    Q: _ArrayLike,
    R: _ArrayLike,
    T: float,
    G: Optional[_ArrayLike] = None,
    d: _KnownInput = None,
    grid: Optional[int] = None,
) -> LqSchedule: ...
@final
class Constant:
    def __new__(cls, amplitude: _Amplitude) -> Constant: ...
    @property
    def amplitude(self) -> Union[float, _F64]: ...
    def bound(self, m: int = 1) -> float: ...
    def __reduce__(self) -> tuple[Any, ...]: ...

@final
class Sine:
    def __new__(cls, amplitude: _Amplitude, omega: float = 1.0, phase: float = 0.0) -> Sine: ...
    @property
    def amplitude(self) -> Union[float, _F64]: ...
    @property
    def omega(self) -> float: ...
    @property
    def phase(self) -> float: ...
    def bound(self, m: int = 1) -> float: ...
    def __reduce__(self) -> tuple[Any, ...]: ...

@final
class Sines:
    def __new__(cls, terms: Iterable[Sine]) -> Sines: ...
    def __len__(self) -> int: ...
    @property
    def terms(self) -> list[Sine]: ...
    def bound(self, m: int = 1) -> float: ...
    def __reduce__(self) -> tuple[Any, ...]: ...

SumOfSines = Sines

@final
class RandomBounded:
    def __new__(
        cls, amplitude: _Amplitude, seed: int = 0, interval: float = 0.1, smooth: bool = True
    ) -> RandomBounded: ...
    @property
    def amplitude(self) -> Union[float, _F64]: ...
    @property
    def seed(self) -> int: ...
    @property
    def interval(self) -> float: ...
    @property
    def smooth(self) -> bool: ...
    def bound(self, m: int = 1) -> float: ...
    def __reduce__(self) -> tuple[Any, ...]: ...

@final
class TanhState:
    def __new__(cls, amplitude: _Amplitude, c: float = 1.0, index: int = 0) -> TanhState: ...
    @property
    def amplitude(self) -> Union[float, _F64]: ...
    @property
    def c(self) -> float: ...
    @property
    def index(self) -> int: ...
    def bound(self, m: int = 1) -> float: ...
    def __reduce__(self) -> tuple[Any, ...]: ...

_Gamma = Union[
    None,
    float,
    Sequence[float],
    npt.NDArray[np.floating[Any]],
    Constant,
    Sine,
    Sines,
    RandomBounded,
    TanhState,
    Callable[[float, _F64], npt.ArrayLike],
]

@final
class Controller:
    def __new__(
        cls,
        des: MinMaxDesign,
        dt: float = 1e-4,
        q: Union[float, dict[str, Any]] = 1.0,
        mu: float = 2.0,
        tau: Optional[float] = None,
        # dict[str, Any]: the flat keys of earlier releases (deprecated).
        gains: Union[str, _GainOptions, dict[str, Any], None] = "auto",
        x_tilde0: Optional[_ArrayLike] = None,
    ) -> Controller: ...
    @property
    def gains(self) -> GainsReport: ...
    @property
    def dt(self) -> float: ...
    @property
    def horizon(self) -> float: ...
    @property
    def N(self) -> int: ...
    @property
    def n(self) -> int: ...
    @property
    def m(self) -> int: ...
    @property
    def p(self) -> int: ...
    @property
    def observability_index(self) -> int: ...
    @property
    def x_offsets(self) -> list[int]: ...
    @property
    def y_offsets(self) -> list[int]: ...
    @property
    def x0(self) -> Optional[_F64]: ...
    @property
    def x_tilde0(self) -> Optional[_F64]: ...
    @property
    def q(self) -> Optional[float]: ...
    @property
    def mu(self) -> Optional[float]: ...
    @property
    def designed_costs(self) -> Optional[_F64]: ...
    @property
    def designed_value(self) -> Optional[float]: ...
    @property
    def design(self) -> Optional[MinMaxDesign]: ...
    @property
    def L(self) -> _F64: ...
    def gain(self, t: float) -> tuple[_F64, _F64]: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(s: str) -> Controller: ...
    def save(self, path: _Path) -> None: ...
    @staticmethod
    def load(path: _Path) -> Controller: ...
    def export(
        self,
        rust: Optional[_Path] = None,
        c: Optional[_Path] = None,
        *,
        f32: bool = False,
        max_bytes: Optional[int] = None,
    ) -> dict[str, Any]: ...
    def __reduce__(self) -> tuple[Any, ...]: ...

# t and the series: column views on one row-major recording (not C-contiguous).
@final
class Trajectory:
    @property
    def t(self) -> _F64: ...
    @property
    def x(self) -> _F64: ...
    @property
    def x_hat(self) -> _F64: ...
    @property
    def y(self) -> _F64: ...
    @property
    def u(self) -> _F64: ...
    @property
    def u0(self) -> _F64: ...
    @property
    def u1(self) -> _F64: ...
    @property
    def s(self) -> _F64: ...
    @property
    def u0_true(self) -> _F64: ...
    @property
    def gamma(self) -> _F64: ...
    @property
    def costs(self) -> Optional[_F64]: ...
    @property
    def dt(self) -> float: ...
    @property
    def diverged(self) -> bool: ...
    @property
    def divergence(self) -> Optional[str]: ...
    def summary(self) -> dict[str, Any]: ...
    def __len__(self) -> int: ...
    def __reduce__(self) -> tuple[Any, ...]: ...
    @staticmethod
    def _from_state(state: dict[str, Any]) -> Trajectory: ...
    def plot(self, system: Optional[MultiPlant] = None) -> Any: ...
    def to_dataframe(self, system: Optional[MultiPlant] = None) -> Any: ...

def simulate(
    ctrl: Controller,
    x0: Optional[_ArrayLike],
    gamma: _Gamma = None,
    T: Optional[float] = None,
    full_state: bool = False,
    record_every: int = 1,
    *,
    error_window_start: Optional[float] = None,
    settle_tol: Optional[float] = None,
    noise: float = 0.0,
    noise_seed: int = 0,
    settle_time: Optional[float] = None,  # deprecated alias of error_window_start
) -> Trajectory: ...
def sweep_runs(
    ctrl: Controller,
    run_ids: Iterable[int],
    *,
    seed: int,
    mu: float,
    q: float,
    k: int = 3,
    omega_min: float = 0.2,
    omega_max: float = 5.0,
    T: Optional[float] = None,
    settle_time: Optional[float] = None,
) -> dict[str, npt.NDArray[Any]]: ...
def replay_run(
    ctrl: Controller,
    run_id: int,
    *,
    seed: int,
    mu: float,
    q: float,
    k: int = 3,
    omega_min: float = 0.2,
    omega_max: float = 5.0,
    T: Optional[float] = None,
    settle_time: Optional[float] = None,
    record_every: int = 1,
) -> Trajectory: ...
def _paper_example() -> tuple[MultiPlant, _F64, float]: ...
