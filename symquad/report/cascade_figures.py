"""Figures of the whole flight controller: a cascade flight's 3-D path and its tracking error.

:func:`path_figure` draws the flown position against the reference position in 3-D (equal
aspect), the mission's waypoints marked and labelled with when each was reached, or "not
reached". :func:`tracking_error_figure` draws the 3-D distance ``|p - p_ref|`` [m] over time,
the waypoints' ``reached_at`` marked. Both read the flight (a cascade's
:class:`~symquad.sim.results.SimResult`, its ``meta["tracking"]`` from
:func:`~symquad.sim.metrics.tracking_metrics`) and compute nothing else.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..errors import ParameterError
from ..sim.metrics import REFERENCE_POSITION_LABELS
from ..sim.results import SimResult

__all__ = ["path_figure", "tracking_error_figure", "position_error"]

_POSITION = ("x", "y", "z")


def _flight(result: Any) -> tuple[SimResult, dict]:
    if not isinstance(result, SimResult):
        raise ParameterError(f"result must be a SimResult, got {type(result).__name__}")
    missing = [n for n in _POSITION + REFERENCE_POSITION_LABELS if n not in result.signals]
    if missing:
        raise ParameterError(
            f"result has no signal {missing[0]!r}: the figure needs a cascade flight (x, y, z and x_ref, y_ref, z_ref)"
        )
    tracking = result.meta.get("tracking")
    if not isinstance(tracking, dict) or "waypoints" not in tracking:
        raise ParameterError("result has no meta['tracking'] with 'waypoints' (a cascade flight's tracking metrics)")
    return result, tracking


def position_error(result: SimResult) -> np.ndarray:
    """The 3-D distance between the position and the reference position at each sample [m].

    Examples
    --------
    >>> sig = {n: np.zeros(2) for n in ("x", "y", "z", "x_ref", "y_ref", "z_ref")}
    >>> sig["x"] = np.array([0.0, 3.0]); sig["z"] = np.array([0.0, 4.0])
    >>> position_error(SimResult(np.array([0.0, 1.0]), sig, dict.fromkeys(sig, "m"))).tolist()
    [0.0, 5.0]
    """
    if not isinstance(result, SimResult):
        raise ParameterError(f"result must be a SimResult, got {type(result).__name__}")
    return np.linalg.norm(result.stack(list(_POSITION)) - result.stack(list(REFERENCE_POSITION_LABELS)), axis=1)


def _waypoint_label(i: int, reached_at: float | None) -> str:
    return f"{i}: not reached" if reached_at is None else f"{i}: {reached_at:.1f} s"


def path_figure(result: SimResult, title: str | None = None) -> Figure:
    """The flown 3-D path against the reference, the waypoints marked and labelled.

    Parameters
    ----------
    result : SimResult
        A cascade flight with ``meta["tracking"]`` (its ``waypoints`` may be empty: a trajectory
        or a hold has none).
    title : str, optional
        The axes' title (default: the tracking RMS and the waypoints reached).

    Returns
    -------
    matplotlib.figure.Figure
        One 3-D axes, equal aspect; the lines have the gids ``"flown"`` and ``"reference"``, the
        reached waypoints ``"reached"`` and the others ``"not_reached"``; each waypoint's label
        (``"<n>: <t> s"`` or ``"<n>: not reached"``, numbered from 1) is a text of the axes.

    Raises
    ------
    ParameterError
        If ``result`` is not a cascade flight with tracking metrics.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> from symquad.sim.runner import simulate
    >>> m = build_model()
    >>> res = simulate(m, cascade_controller(m.params), [0, 0, 10] + [0] * 9, 1.0, backend="casadi")
    >>> path_figure(res).axes[0].get_zlabel()
    'z [m]'
    """
    result, tracking = _flight(result)
    fig = Figure(figsize=(7.0, 6.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    ref = result.stack(list(REFERENCE_POSITION_LABELS))
    pos = result.stack(list(_POSITION))
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "--", color="0.45", lw=1.2, label="reference", gid="reference")
    ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], "-", color="C0", lw=1.5, label="flown", gid="flown")
    wps = tracking["waypoints"]
    for reached, color, marker, label in ((True, "C2", "o", "waypoint reached"), (False, "C3", "X", "not reached")):
        pts = [(i, w) for i, w in enumerate(wps, start=1) if (w["reached_at"] is not None) == reached]
        if not pts:
            continue
        xyz = np.array([w["position"] for _, w in pts], dtype=float)
        ax.scatter(
            xyz[:, 0],
            xyz[:, 1],
            xyz[:, 2],
            s=45,
            color=color,
            marker=marker,
            depthshade=False,
            label=label,
            gid="reached" if reached else "not_reached",
        )
    labels: dict[tuple[float, ...], list[str]] = {}  # waypoints at one position (a closed loop) share a label
    for i, w in enumerate(wps, start=1):
        labels.setdefault(tuple(float(v) for v in w["position"]), []).append(_waypoint_label(i, w["reached_at"]))
    for (x, y, z), texts in labels.items():
        ax.text(x, y, z, "  " + ", ".join(texts), fontsize=8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_aspect("equal")
    n_reached = sum(w["reached_at"] is not None for w in wps)
    head = f"RMS position error {tracking['rms_position_error']:.3g} m"
    if wps:
        head += f", {n_reached} of {len(wps)} waypoints reached"
    ax.set_title(head if title is None else title, fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    return fig


def tracking_error_figure(result: SimResult) -> Figure:
    """The 3-D position error ``|p - p_ref|`` [m] over time, the waypoints' ``reached_at`` marked.

    Parameters
    ----------
    result : SimResult
        A cascade flight with ``meta["tracking"]``.

    Returns
    -------
    matplotlib.figure.Figure
        One axes: the error (gid ``"error"``), its RMS as a dashed line (gid ``"rms"``), and a
        vertical line at each reached waypoint's time (gid ``"reached"``, labelled with the
        waypoint's number).

    Raises
    ------
    ParameterError
        If ``result`` is not a cascade flight with tracking metrics.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> from symquad.sim.runner import simulate
    >>> m = build_model()
    >>> res = simulate(m, cascade_controller(m.params), [0, 0, 10] + [0] * 9, 1.0, backend="casadi")
    >>> tracking_error_figure(res).axes[0].get_ylabel()
    'position error |p - p_ref| [m]'
    """
    result, tracking = _flight(result)
    fig = Figure(figsize=(8.0, 3.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    err = position_error(result)
    ax.plot(result.time, err, color="C0", lw=1.3, label="3-D distance to the reference", gid="error")
    rms = float(tracking["rms_position_error"])
    ax.axhline(rms, color="0.4", ls="--", lw=1, label=f"RMS {rms:.3g} m", gid="rms")
    first = True
    for i, w in enumerate(tracking["waypoints"], start=1):
        t = w["reached_at"]
        if t is None:
            continue
        ax.axvline(t, color="C2", lw=0.8, ls=":", gid="reached", label="waypoint reached" if first else None)
        ax.annotate(
            str(i),
            (t, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(2, -10),
            textcoords="offset points",
            fontsize=8,
        )
        first = False
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error |p - p_ref| [m]")
    ax.set_xlim(float(result.time[0]), float(result.time[-1]))
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return fig
