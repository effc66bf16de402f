"""oism: min-max output integral sliding mode control for multiplant linear uncertain systems.

After Bejarano, Poznyak & Fridman, "Min-Max Output Integral Sliding Mode Control for
Multiplant Linear Uncertain Systems", ACC 2007. The numerics are in Rust (``oism._oism``);
this package re-exports them and adds pure-Python helpers.

>>> import oism
>>> ex = oism.examples.paper()
>>> des = oism.minmax_lq(ex.system, ex.x0, ex.T)
>>> des.weights.round(3).tolist()  # doctest: +SKIP
[0.0, 0.431, 0.569]
"""

from __future__ import annotations

from . import _methods, _oism, examples, montecarlo, studies

# The deprecated module path oism.sweep is loaded first, so that importing it later does not
# rebind the name oism.sweep (the function) to the module.
from . import sweep as _sweep_module  # noqa: F401
from ._errors import (
    AssumptionError,
    CheckpointWarning,
    ConditioningWarning,
    ConfigError,
    DesignError,
    DivergenceError,
    InvalidValueError,
    OismError,
    OismValueError,
    OismWarning,
    ShapeError,
)
from ._files import MAX_FILE_BYTES
from ._oism import (
    Constant,
    Controller,
    LqSchedule,
    MinMaxDesign,
    MultiPlant,
    Plant,
    RandomBounded,
    Sine,
    Sines,
    SumOfSines,
    TanhState,
    Trajectory,
    finite_horizon_lq,
    minmax_lq,
    simulate,
)
from .montecarlo import Ball, RandomSines, SweepResult, replay, sweep

__version__: str = _oism.__version__

# plot, to_dataframe and the gains report: Python methods of the extension's classes.
_methods.attach()

__all__ = [
    "Plant",
    "MultiPlant",
    "MinMaxDesign",
    "LqSchedule",
    "minmax_lq",
    "finite_horizon_lq",
    "Controller",
    "Trajectory",
    "simulate",
    "Constant",
    "Sine",
    "Sines",
    "SumOfSines",
    "RandomBounded",
    "TanhState",
    "examples",
    "studies",
    "montecarlo",
    "OismError",
    "ShapeError",
    "InvalidValueError",
    "OismValueError",
    "AssumptionError",
    "DesignError",
    "DivergenceError",
    "ConfigError",
    "CheckpointWarning",
    "MAX_FILE_BYTES",
    "OismWarning",
    "ConditioningWarning",
    "sweep",
    "replay",
    "Ball",
    "RandomSines",
    "SweepResult",
    "__version__",
]
