"""Figures of one closed-loop response: peak, settling time, overshoot, final value; tracking errors.

Computed from a :class:`~symquad.sim.results.SimResult` after the run; the report, the
design comparison and the CLI print them, and the tests check them against analytic
responses. :func:`tracking_metrics` judges a cascade flight against its reference: the 3-D
distance of the position to the reference position, and for a waypoint mission when each
waypoint was reached.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._checks import as_positive
from ..control.missions import WaypointMission, waypoints_reached
from ..errors import ParameterError
from .results import SimResult, settling_time

__all__ = ["ResponseSummary", "summarize_response", "tracking_metrics", "REFERENCE_POSITION_LABELS"]

#: The reference position signals of a cascade flight [m] (:data:`~symquad.control.cascade.CASCADE_SETPOINT_LAYOUT`).
REFERENCE_POSITION_LABELS: tuple[str, ...] = ("x_ref", "y_ref", "z_ref")


@dataclass(frozen=True)
class ResponseSummary:
    """Figures of one closed-loop response, from :func:`summarize_response`.

    Attributes
    ----------
    peak : float
        Largest ``|signal|`` over the signals [deg].
    settle : float or None
        Time after which every signal stays within the tolerance of zero [s]; None if they
        never do within the run.
    overshoot : float
        For the first signal: the largest excursion of opposite sign after its peak [deg].
    final : float
        The first signal's last value [rad].
    """

    peak: float
    settle: float | None
    overshoot: float
    final: float


def summarize_response(result: SimResult, names=("phi", "theta", "psi"), tol_deg: float = 1.0) -> ResponseSummary:
    """Peak, settling time, overshoot and final value of angle signals of a simulation.

    Parameters
    ----------
    result : SimResult
    names : sequence of str
        Angle signals [rad].
    tol_deg : float
        Settling band [deg].

    Returns
    -------
    ResponseSummary

    Examples
    --------
    >>> r = SimResult(np.arange(5.0), {"phi": np.radians([0, 10, -5, 0.5, 0])}, {"phi": "rad"})
    >>> s = summarize_response(r, ["phi"])
    >>> round(s.peak, 6), s.settle, round(s.overshoot, 6)
    (10.0, 3.0, 5.0)
    """
    if not isinstance(result, SimResult):
        raise ParameterError(f"result must be a SimResult, got {type(result).__name__}")
    tol = as_positive("tol_deg", tol_deg, "deg")
    deg = np.degrees(result.stack(list(names)))
    mag = np.abs(deg).max(axis=1)
    settle = settling_time(result.time, mag, tol)
    first = deg[:, 0]
    i0 = int(np.argmax(np.abs(first)))
    after = first[i0:]
    overshoot = float(max(0.0, -after.min() if first[i0] > 0 else after.max()))
    return ResponseSummary(peak=float(mag.max()), settle=settle, overshoot=overshoot, final=float(result[names[0]][-1]))


def tracking_metrics(result: SimResult, mission: WaypointMission | None = None) -> dict[str, Any]:
    """How well a flight followed its reference position: RMS and largest 3-D error, waypoints reached.

    The error at each sample is the distance ``|p - p_ref|`` [m] between the position ``(x, y, z)``
    and the reference position ``(x_ref, y_ref, z_ref)`` of that sample (the setpoint the cascade
    was given then); the RMS is over all samples of the result (a stopped flight's kept ones).

    Parameters
    ----------
    result : SimResult
        A flight with the signals ``x, y, z`` and ``x_ref, y_ref, z_ref`` (a cascade's).
    mission : WaypointMission, optional
        The waypoint mission flown: ``waypoints`` then lists each waypoint with the time it was
        first reached within the acceptance radius, in order
        (:func:`~symquad.control.missions.waypoints_reached`), or None. Without a mission (a
        trajectory, a hold) the list is empty.

    Returns
    -------
    dict
        ``{"rms_position_error": m, "max_position_error": m, "waypoints": [{"position": [x, y, z],
        "reached_at": s or None}, ...]}``, JSON-able (the sidecar's ``"tracking"``); the errors are
        NaN for a result without samples.

    Raises
    ------
    ParameterError
        If the result lacks a position or reference signal, or ``mission`` is not a WaypointMission.

    Examples
    --------
    >>> t = np.array([0.0, 1.0])
    >>> sig = {"x": np.array([0.0, 3.0]), "y": np.zeros(2), "z": np.array([0.0, 4.0])}
    >>> sig.update({"x_ref": np.zeros(2), "y_ref": np.zeros(2), "z_ref": np.zeros(2)})
    >>> r = SimResult(t, sig, dict.fromkeys(sig, "m"))
    >>> m = tracking_metrics(r)
    >>> round(m["rms_position_error"] ** 2, 12), m["max_position_error"], m["waypoints"]
    (12.5, 5.0, [])
    """
    if not isinstance(result, SimResult):
        raise ParameterError(f"result must be a SimResult, got {type(result).__name__}")
    if mission is not None and not isinstance(mission, WaypointMission):
        raise ParameterError(f"mission must be a WaypointMission or None, got {type(mission).__name__}")
    missing = [n for n in ("x", "y", "z") + REFERENCE_POSITION_LABELS if n not in result.signals]
    if missing:
        raise ParameterError(
            f"result has no signal {missing[0]!r}: tracking needs the position and the reference position "
            "(a cascade flight's x_ref, y_ref, z_ref)"
        )
    pos = result.stack(["x", "y", "z"])
    err = np.linalg.norm(pos - result.stack(list(REFERENCE_POSITION_LABELS)), axis=1)
    rms = float(np.sqrt(np.mean(err**2))) if len(err) else math.nan
    peak = float(err.max()) if len(err) else math.nan
    waypoints: list[dict[str, Any]] = []
    if mission is not None:
        reached = waypoints_reached(mission, result.time, pos) if len(result) else [None] * len(mission.waypoints)
        waypoints = [
            {"position": [float(v) for v in w.position], "reached_at": None if t is None else float(t)}
            for w, t in zip(mission.waypoints, reached, strict=True)
        ]
    return {"rms_position_error": rms, "max_position_error": peak, "waypoints": waypoints}


def __getattr__(name: str) -> Any:
    # ``summarize`` was this module's name for :func:`summarize_response` (``symquad.summarize``
    # is the Monte Carlo study's summary): a deprecated alias.
    if name == "summarize":
        warnings.warn(
            "symquad.sim.metrics.summarize is deprecated, use summarize_response", DeprecationWarning, stacklevel=2
        )
        return summarize_response
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
