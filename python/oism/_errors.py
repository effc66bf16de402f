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
    "CheckpointWarning",
    "OismWarning",
    "ConditioningWarning",
]


class OismError(Exception):
    """Base class of every error raised by oism.

    Parameters
    ----------
    message : str
        The one-line explanation (``str(error)``, also ``.message``).
    **attributes
        Set as attributes of the error (the subclasses name theirs).

    Examples
    --------
    >>> try:
    ...     oism.Sine(float("nan"))
    ... except oism.OismError as e:
    ...     print(type(e).__name__, e.name)
    InvalidValueError amplitude
    """

    def __init__(self, message: str = "", **attributes: Any) -> None:
        super().__init__(message)
        for key, value in attributes.items():
            setattr(self, key, value)

    @property
    def message(self) -> str:
        """The message the error was raised with."""
        return str(self.args[0]) if self.args else ""

    def __reduce__(self) -> tuple[Any, ...]:
        return (self.__class__, (self.message,), dict(self.__dict__))


class ShapeError(OismError, ValueError):
    """An argument has the wrong dimensions; ``.name`` names it.

    Also a :class:`ValueError`.

    Parameters
    ----------
    message : str
    name : str, optional
        The argument (``"x0"``, ``"plants[1].B"``, ...).
    expected, got : str, optional
        The shapes, as text (``"(9,)"``).

    Examples
    --------
    >>> ex = oism.examples.paper()
    >>> try:
    ...     oism.minmax_lq(ex.system, [1.0, 2.0], 5.0)
    ... except oism.ShapeError as e:
    ...     print(e.name, isinstance(e, ValueError))
    x0 True
    """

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
    """An argument has a bad value (NaN, not positive definite, ...); ``.name`` names it.

    Also a :class:`ValueError`; ``oism.OismValueError`` is the same class.

    Parameters
    ----------
    message : str
    name : str, optional
        The argument (``"dt"``, ``"gains.tau"``, ...).

    Examples
    --------
    >>> ex = oism.examples.paper()
    >>> try:
    ...     oism.minmax_lq(ex.system, ex.x0, T=-1.0)
    ... except oism.InvalidValueError as e:
    ...     print(e.name)
    T
    """

    name: Optional[str]

    def __init__(self, message: str = "", *, name: Optional[str] = None) -> None:
        super().__init__(message, name=name)


#: Alias of :class:`InvalidValueError`.
OismValueError = InvalidValueError


class AssumptionError(OismError):
    """An assumption of the method fails; ``.assumption`` is ``"A1"``, ``"A4"`` or ``"A5"``.

    Parameters
    ----------
    message : str
        Which plant and what fails (an A5 failure lists the invariant zeros).
    assumption : str, optional
        ``"A1"`` (controllable and observable), ``"A4"`` (rank CB = m) or ``"A5"`` (no
        invariant zeros).

    Examples
    --------
    >>> pl = oism.Plant([[1, 0], [0, 1]], [[1], [0]], [[1, 0], [0, 1]])  # x2 uncontrollable
    >>> try:
    ...     oism.MultiPlant([pl])
    ... except oism.AssumptionError as e:
    ...     print(e.assumption)
    A1
    """

    assumption: Optional[str]

    def __init__(self, message: str = "", *, assumption: Optional[str] = None) -> None:
        super().__init__(message, assumption=assumption)


class DesignError(OismError):
    """A solver failed, or the min-max did not reach its gap target.

    Parameters
    ----------
    message : str

    Examples
    --------
    >>> ex = oism.examples.paper()
    >>> try:
    ...     oism.minmax_lq(ex.system, ex.x0, 5.0, tol=1e-15, max_iterations=2)
    ... except oism.DesignError as e:
    ...     print("DesignError")
    DesignError
    """


class DivergenceError(OismError):
    """The closed loop diverged.

    Parameters
    ----------
    message : str
    t : float
        Time of the failure.
    step : int
        Sample index.
    plant : int or None
        0-based plant index, or None when not plant-specific.
    quantity : str
        ``"x"``, ``"x_hat"``, ``"u"``, ``"s"``, ...
    value : float
        Its norm (may be NaN or inf).
    trajectory : Trajectory or None
        What was recorded up to the failure.

    Examples
    --------
    >>> e = oism.DivergenceError("x diverged", t=1.5, step=15000, quantity="x", value=float("inf"))
    >>> e.t, e.quantity, e.trajectory is None
    (1.5, 'x', True)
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
    Also a :class:`ValueError`.

    Parameters
    ----------
    message : str, optional
        Default: ``"path: key: problem"``.
    key : str, optional
        The dotted key at fault.
    path : str, optional
        The config file.
    problem : str, optional
        What is wrong (default: the message).

    Examples
    --------
    >>> import oism.config
    >>> try:
    ...     oism.config.loads("title = 'x'", path="bad.toml")
    ... except oism.ConfigError as e:
    ...     print(e.key, "|", e)
    plants | bad.toml: plants: required key is missing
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
    """Base class of the warnings oism issues (``warnings.warn``).

    Parameters
    ----------
    message : str

    Examples
    --------
    >>> issubclass(oism.CheckpointWarning, oism.OismWarning)
    True
    """


class ConditioningWarning(OismWarning):
    """The tuning found the estimate poorly conditioned: the observability stack H or the
    finite-time observer's window has a small σ_min/σ_max, or the estimate is predicted to miss
    its target. Issued by :class:`oism.Controller`; the message states the figure (the same
    text is in ``Controller.gains["diagnostics"]["warnings"]``).

    Parameters
    ----------
    message : str
        What is poorly conditioned, with the figure.

    Examples
    --------
    >>> issubclass(oism.ConditioningWarning, oism.OismWarning)
    True
    """


class CheckpointWarning(OismWarning):
    """A sweep checkpoint part failed its checks on resume (checksum, identity, contents, or
    its writer was interrupted before recording it); its runs are recomputed. The message names
    the part and what is wrong with it.

    Parameters
    ----------
    message : str
        The part's path and why it was set aside.

    Examples
    --------
    >>> import warnings
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("error", oism.CheckpointWarning)
    ...     try:
    ...         warnings.warn("part-0.parquet: checksum mismatch", oism.CheckpointWarning)
    ...     except oism.CheckpointWarning as w:
    ...         print(w)
    part-0.parquet: checksum mismatch
    """
