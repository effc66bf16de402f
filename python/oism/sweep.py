"""Deprecated module path: the Monte-Carlo code is the package :mod:`oism.montecarlo` (a module
named ``oism.sweep`` shadowed the function :func:`oism.sweep`). ``from oism.sweep import Ball``
and the like keep working for one release, with a ``DeprecationWarning``; the function
``oism.sweep(...)`` is unchanged."""

from __future__ import annotations

import warnings
from typing import Any

from . import montecarlo as _montecarlo


def __getattr__(name: str) -> Any:
    if name.startswith("__"):
        raise AttributeError(name)
    value = getattr(_montecarlo, name)
    warnings.warn(
        f"the module oism.sweep is deprecated: use oism.montecarlo.{name}",
        DeprecationWarning,
        stacklevel=2,
    )
    return value
