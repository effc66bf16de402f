"""Methods of the extension's classes that are plain Python (plots, frames, the gains report):
attached here, so the Rust extension never imports its own package.

``MinMaxDesign.plot``, ``Trajectory.plot`` and ``Trajectory.to_dataframe`` call
:mod:`oism.plots` / :mod:`oism.frames` (matplotlib and pandas are imported only then);
``Controller.gains`` wraps the extension's record in a :class:`GainsReport`, a dict that still
answers the flat keys of earlier releases (with a ``DeprecationWarning`` naming the new path).
"""

from __future__ import annotations

import warnings
from typing import Any, Optional

from . import _oism

#: The flat keys of earlier releases' ``ctrl.gains`` that moved into a part: the new path.
#: Every other flat key is under ``"diagnostics"``.
FLAT_PATHS: dict[str, tuple[str, ...]] = {
    "coordinates": ("observer", "coordinates"),
    "l_gain": ("observer", "L"),
    "tau": ("observer", "tau"),
    "filter_order": ("observer", "filter_order"),
    "lag_compensation": ("observer", "lag_compensation"),
    "injection": ("observer", "estimator", "kind"),
    "beta": ("sliding", "beta"),
    "eps_s": ("sliding", "eps_s"),
    "beta_margin": ("sliding", "margin"),
    "bound": ("bound", "kind"),
    "kappa": ("bound", "kappa"),
    "eta": ("bound", "eta"),
}
#: The estimator's own parameters: their flat name → their name in ``observer.estimator``.
_ESTIMATOR_KEYS = {
    "t_c": "t_c",
    "noise": "noise",
    "m": "M",
    "st_alpha": "alpha",
    "st_lambda": "lambda",
    "lipschitz": "lipschitz",
    "delta_term": "delta_term",
    "m_margin": "margin",
    "m_floor": "floor",
}


def _path(p: tuple[str, ...]) -> str:
    return "".join(f"[{k!r}]" for k in p)


class GainsReport(dict):  # type: ignore[type-arg]
    """``ctrl.gains``: the values the tuning chose, in the shape of ``gains=`` (``"observer"``,
    ``"sliding"``, ``"bound"``, ``"divergence_limit"``) plus ``"diagnostics"``. The flat keys
    of earlier releases (``ctrl.gains["tau"]``, ``["u1"]``, ``["warnings"]``, ...) still work for
    one release, with a ``DeprecationWarning`` naming the new path."""

    def __missing__(self, key: Any) -> Any:
        if not isinstance(key, str):
            raise KeyError(key)
        value, path = self._flat(key)
        warnings.warn(
            f"ctrl.gains[{key!r}] is deprecated: use ctrl.gains{path} "
            "(the flat keys are removed in the next release)",
            DeprecationWarning,
            stacklevel=2,
        )
        return value

    def __contains__(self, key: object) -> bool:
        if dict.__contains__(self, key):
            return True
        try:
            self._flat(key) if isinstance(key, str) else None
        except KeyError:
            return False
        return isinstance(key, str)

    def get(self, key: Any, default: Any = None) -> Any:
        if dict.__contains__(self, key):
            return dict.__getitem__(self, key)
        try:
            return self.__missing__(key)
        except KeyError:
            return default

    def flat(self) -> dict[str, Any]:
        """The report in the flat form of earlier releases (no warnings): every key of
        ``"diagnostics"`` and each part's value under its old name."""
        if not dict.__contains__(self, "diagnostics"):
            return dict(self)
        out: dict[str, Any] = dict(dict.__getitem__(self, "diagnostics"))
        for key in (*FLAT_PATHS, *_ESTIMATOR_KEYS, "u1", "u1_width"):
            try:
                out[key] = self._flat(key)[0]
            except KeyError:
                pass
        out["divergence_limit"] = dict.get(self, "divergence_limit")
        return out

    def _flat(self, key: str) -> tuple[Any, str]:
        def at(p: tuple[str, ...]) -> Any:
            node: Any = dict(self)
            for k in p:
                if not isinstance(node, dict) or k not in node:
                    raise KeyError(key)
                node = node[k]
            return node

        if key in ("u1", "u1_width"):
            sw = at(("sliding", "switching"))
            law = sw.get("law")
            if key == "u1":
                return law, _path(("sliding", "switching", "law"))
            return sw.get("width"), _path(("sliding", "switching", "width"))
        if key == "divergence_limit":
            return at(("divergence_limit",)), _path(("divergence_limit",))
        if key in FLAT_PATHS:
            return at(FLAT_PATHS[key]), _path(FLAT_PATHS[key])
        est = dict.get(self, "observer", {}).get("estimator", {})
        if key in _ESTIMATOR_KEYS and _ESTIMATOR_KEYS[key] in est:
            e = ("observer", "estimator", _ESTIMATOR_KEYS[key])
            return at(e), _path(e)
        d = ("diagnostics", key)
        return at(d), _path(d)


_raw_gains = _oism.Controller.gains


def _gains(self: Any) -> GainsReport:
    return GainsReport(_raw_gains.__get__(self))


_gains.__doc__ = _raw_gains.__doc__


def _check(self: Any, cls: type, method: str) -> None:
    # As a method of the extension's class refuses another self (a TypeError).
    if not isinstance(self, cls):
        raise TypeError(f"{cls.__name__}.{method} needs a {cls.__name__}, got {type(self).__name__}")


def _design_plot(self: Any) -> Any:
    """The design figure: :func:`oism.plots.plot_design` (λ* and the gain schedule; needs
    matplotlib).

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check(self, _oism.MinMaxDesign, "plot")
    from .plots import plot_design

    return plot_design(self)


def _trajectory_plot(self: Any, system: Optional[Any] = None) -> Any:
    """An overview figure of the run: :func:`oism.plots.plot_trajectory` (needs matplotlib).

    Parameters
    ----------
    system : MultiPlant, optional
        Splits x by plant.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ImportError
        If matplotlib cannot be imported.
    """
    _check(self, _oism.Trajectory, "plot")
    from .plots import plot_trajectory

    return plot_trajectory(self, system=system)


def _trajectory_frame(self: Any, system: Optional[Any] = None) -> Any:
    """The run as a pandas DataFrame, one row per recorded sample:
    :func:`oism.frames.trajectory_frame` (needs pandas, ``pip install '.[pandas]'``).

    Parameters
    ----------
    system : MultiPlant, optional
        Splits x and y by plant (columns ``x1_1``, ...).

    Returns
    -------
    pandas.DataFrame

    Raises
    ------
    ImportError
        If pandas is not installed.
    """
    _check(self, _oism.Trajectory, "to_dataframe")
    from .frames import trajectory_frame

    return trajectory_frame(self, system)


def attach() -> None:
    """Attaches the methods (once, at ``import oism``)."""
    _oism.Controller.gains = property(_gains, doc=_raw_gains.__doc__)  # type: ignore[method-assign,assignment]
    _oism.MinMaxDesign.plot = _design_plot  # type: ignore[method-assign]
    _oism.Trajectory.plot = _trajectory_plot  # type: ignore[method-assign]
    _oism.Trajectory.to_dataframe = _trajectory_frame  # type: ignore[method-assign]
