"""The exceptions of oism: one class per variant of the Rust ``oism_core::Error``.

The bindings (``crates/oism-py/src/errors.rs``) raise these with their attributes filled in.
Each class pickles with its attributes (needed to send errors across processes, e.g. dask).
"""

from __future__ import annotations

import math
from typing import Any, Optional

__all__ = [
    "OismError",
    "ShapeError",
    "InvalidValueError",
    "OismValueError",
    "AssumptionError",
    "DesignError",
    "DivergenceError",
    "ConfigError",
    "OismWarning",
    "ConditioningWarning",
]


class OismError(Exception):
    """Base class of every error raised by oism."""

    def __init__(self, message: str = "", **attributes: Any) -> None:
        super().__init__(message)
        for key, value in attributes.items():
            setattr(self, key, value)

    @property
    def message(self) -> str:
        return str(self.args[0]) if self.args else ""

    def __reduce__(self) -> tuple[Any, ...]:
        return (self.__class__, (self.message,), dict(self.__dict__))


class ShapeError(OismError, ValueError):
    """An argument has the wrong dimensions; ``.name`` names it."""

    name: Optional[str]
    expected: Optional[str]
    got: Optional[str]

    def __init__(
        self,
        message: str = "",
        *,
        name: Optional[str] = None,
        expected: Optional[str] = None,
        got: Optional[str] = None,
    ) -> None:
        super().__init__(message, name=name, expected=expected, got=got)


class InvalidValueError(OismError, ValueError):
    """An argument has a bad value (NaN, not positive definite, ...); ``.name`` names it."""

    name: Optional[str]

    def __init__(self, message: str = "", *, name: Optional[str] = None) -> None:
        super().__init__(message, name=name)


#: Alias of :class:`InvalidValueError`.
OismValueError = InvalidValueError


class AssumptionError(OismError):
    """An assumption of the method fails; ``.assumption`` is ``"A1"``, ``"A4"`` or ``"A5"``."""

    assumption: Optional[str]

    def __init__(self, message: str = "", *, assumption: Optional[str] = None) -> None:
        super().__init__(message, assumption=assumption)


class DesignError(OismError):
    """A solver failed, or the min-max did not reach its gap target."""


class DivergenceError(OismError):
    """The closed loop diverged.

    Attributes: ``t`` (time), ``step`` (sample index), ``plant`` (0-based index, or None when
    not plant-specific), ``quantity`` (``"x"``, ``"x_hat"``, ``"u"``, ``"s"``, ...), ``value``
    (its norm, may be NaN or inf) and ``trajectory`` (what was recorded up to the failure, or
    None).
    """

    t: float
    step: int
    plant: Optional[int]
    quantity: str
    value: float
    trajectory: Any

    def __init__(
        self,
        message: str = "",
        *,
        t: float = math.nan,
        step: int = -1,
        plant: Optional[int] = None,
        quantity: str = "",
        value: float = math.nan,
        trajectory: Any = None,
    ) -> None:
        super().__init__(
            message, t=t, step=step, plant=plant, quantity=quantity, value=value, trajectory=trajectory
        )


class ConfigError(OismError, ValueError):
    """A run configuration (``oism run CONFIG.toml``, :mod:`oism.config`) is bad.

    ``.key`` is the dotted key that is wrong (``"plants[1].A"``, ``"controller.q"``, or ``None``
    when the file itself cannot be read or parsed), ``.path`` the config file (or ``None``) and
    ``.problem`` what is wrong with it. ``str(error)`` is one line: ``"path: key: problem"``.
    """

    key: Optional[str]
    path: Optional[str]
    problem: str

    def __init__(
        self,
        message: str = "",
        *,
        key: Optional[str] = None,
        path: Optional[str] = None,
        problem: Optional[str] = None,
    ) -> None:
        if problem is None:
            problem = message
        if not message:
            message = ": ".join(part for part in (path, key, problem) if part)
        super().__init__(message, key=key, path=path, problem=problem)


class OismWarning(UserWarning):
    """Base class of the warnings oism issues (``warnings.warn``)."""


class ConditioningWarning(OismWarning):
    """The tuning found the estimate poorly conditioned: the observability stack H or the
    finite-time observer's window has a small σ_min/σ_max, or the estimate is predicted to miss
    its target. Issued by :class:`oism.Controller`; the message states the figure (the same
    text is in ``Controller.gains["warnings"]``)."""
