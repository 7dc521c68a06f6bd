"""Figures of a Monte Carlo study: the spread of each metric, outcome against each drawn quantity.

Both figures are drawn from a :class:`~symquad.studies.montecarlo.StudyResult` and compute
nothing but the plotted values (angles in degrees); the worst flight re-simulated in full is
drawn by :func:`symquad.report.sim_figures.plot_overview`. :func:`save_study_figures` writes
all three as PNG.

Any study can be drawn: text that came from the user (the parameter set's name) is shown as
typed, never as mathtext (``$`` is escaped, :func:`plain_text`); values of any size are drawn
(a column whose finite values reach beyond 1e15 in magnitude is drawn in a power of ten
named in its label, :func:`display_scale`); values that are not finite are left out and
counted.
"""

from __future__ import annotations

import io
import math
import os
import warnings
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .._io import atomic_write, make_dir
from ..errors import ParameterError
from ..sim.batch import CASCADE_METRICS, METRICS
from ..sim.results import SimResult
from .sim_figures import _figure, plot_overview

__all__ = [
    "metric_histograms",
    "outcome_figure",
    "save_study_figures",
    "display_values",
    "display_scale",
    "plain_text",
    "FIGURES",
]

#: The files :func:`save_study_figures` writes.
FIGURES: tuple[str, ...] = ("metrics.png", "outcomes.png", "worst_flight.png")
_DEG = 180.0 / math.pi
#: Columns drawn in degrees: attitude and body rates (rotor speeds stay in rad/s).
_ANGULAR = frozenset({"peak_attitude_error", "phi0", "theta0", "psi0", "wx0", "wy0", "wz0"})


def _check(result):
    if not hasattr(result, "columns") or not hasattr(result, "study"):
        raise ParameterError(f"result must be a StudyResult, got {type(result).__name__}")
    return result


def display_values(result, name: str) -> tuple[np.ndarray, str]:
    """A column as plotted: angles and angular rates in degrees, the rest in its unit.

    Examples
    --------
    >>> class R:  # a stand-in for a StudyResult
    ...     columns = {"peak_attitude_error": np.array([np.pi])}
    ...     units = {"peak_attitude_error": "rad"}
    ...     study = None
    >>> display_values(R(), "peak_attitude_error")
    (array([180.]), 'deg')
    """
    v = np.asarray(result.columns[name], dtype=float)
    unit = result.units[name]
    if name in _ANGULAR:
        with np.errstate(over="ignore"):  # beyond the largest float: inf, counted as not finite
            return v * _DEG, unit.replace("rad", "deg")
    return v, unit


def plain_text(text: object) -> str:
    """``text`` as matplotlib shows it literally: every ``$`` escaped, so nothing is parsed as mathtext.

    Examples
    --------
    >>> print(plain_text("quad $x^2$"))
    quad \\$x^2\\$
    """
    return str(text).replace("\\$", "$").replace("$", "\\$")


#: Largest magnitude drawn as it is; larger columns are drawn in a power of ten.
_PLAIN_RANGE = 1e15


def display_scale(values: np.ndarray) -> tuple[np.ndarray, str]:
    """``values`` divided by a power of ten when their finite magnitudes exceed 1e15, and the label suffix.

    Matplotlib's bins, limits and ticks overflow for spans near the largest float; divided by
    ``10**k`` every finite value is at most 10 in magnitude. Non-finite values stay as they are.

    Examples
    --------
    >>> display_scale(np.array([1.0, 2.0]))
    (array([1., 2.]), '')
    >>> v, suffix = display_scale(np.array([1e308, -5e307, np.inf]))
    >>> v.tolist(), suffix
    ([1.0, -0.5, inf], ' x 1e308')
    """
    v = np.asarray(values, dtype=float)
    finite = v[np.isfinite(v)]
    peak = float(np.max(np.abs(finite))) if finite.size else 0.0
    if peak <= _PLAIN_RANGE:
        return v, ""
    k = int(math.floor(math.log10(peak)))
    with np.errstate(over="ignore", invalid="ignore"):
        return v / 10.0**k, f" x 1e{k}"


def _plot_values(result, name: str) -> tuple[np.ndarray, str]:
    """A column as plotted (:func:`display_values`, then :func:`display_scale`) and its axis label."""
    v, unit = display_values(result, name)
    v, suffix = display_scale(v)
    return v, plain_text(f"{name} [{unit}{suffix}]")


def metric_histograms(result, bins: int = 30) -> Figure:
    """A histogram of each metric over the samples (finite values; the others counted in the title).

    Parameters
    ----------
    result : StudyResult
    bins : int
        Bins per histogram (``numpy.histogram``'s, over the finite values).

    Returns
    -------
    matplotlib.figure.Figure
    """
    r = _check(result)
    ok = np.asarray(r.columns["success"], dtype=bool)
    fig, axes = _figure(2, 3, size=(12.0, 6.5))
    for ax, name in zip(axes.ravel(), METRICS):
        v, label = _plot_values(r, name)
        finite = np.isfinite(v)
        edges = np.histogram_bin_edges(v[finite], bins=bins) if finite.any() else bins
        ax.hist(
            [v[finite & ok], v[finite & ~ok]],
            bins=edges,
            stacked=True,
            color=["tab:blue", "tab:red"],
            label=["success", "failure"],
        )
        extra = f" ({int((~finite).sum())} not finite)" if (~finite).any() else ""
        ax.set_title(plain_text(f"{name}{extra}"), fontsize="small")
        ax.set_xlabel(label)
        ax.set_ylabel("samples")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize="small")
    rate = ok.mean()
    axes.ravel()[-1].axis("off")
    axes.ravel()[-1].text(
        0.0,
        0.5,
        f"{len(ok)} samples\nsuccess {100 * rate:.1f} %\ndiverged {int(np.sum(r.columns['status'] == 'diverged'))}",
        fontsize="medium",
        va="center",
    )
    fig.suptitle(plain_text(f"Monte Carlo study of '{r.params.name}': per-flight metrics"))  # the name as typed
    return fig


def outcome_figure(result, metric: str = "peak_attitude_error") -> Figure:
    """``metric`` of each sample against each drawn quantity, successes and failures apart.

    Parameters
    ----------
    result : StudyResult
    metric : str
        One of :data:`~symquad.sim.batch.METRICS` (a cascade study's also
        :data:`~symquad.sim.batch.CASCADE_METRICS`: its position errors).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ParameterError
        If the study draws nothing or ``metric`` is unknown.
    """
    r = _check(result)
    allowed = METRICS + (CASCADE_METRICS if r.study.controller == "cascade" else ())
    if metric not in allowed:
        raise ParameterError(f"metric must be one of {', '.join(allowed)}; got {metric!r}")
    drawn = r.study.drawn
    if not drawn:
        raise ParameterError("the study draws no quantity: there is nothing to plot the outcome against")
    cols = min(3, len(drawn))
    rows = -(-len(drawn) // cols)
    fig, axes = _figure(rows, cols, size=(4.2 * cols, 3.2 * rows + 0.6))
    ok = np.asarray(r.columns["success"], dtype=bool)
    y, ylabel = _plot_values(r, metric)
    for ax, name in zip(axes.ravel(), drawn):
        x, xlabel = _plot_values(r, name)
        shown = np.isfinite(x) & np.isfinite(y)  # matplotlib drops the others; said in the label
        ax.plot(x[ok & shown], y[ok & shown], ".", ms=3, color="tab:blue", label="success")
        ax.plot(x[~ok & shown], y[~ok & shown], "x", ms=4, color="tab:red", label="failure")
        hidden = int((~shown).sum())
        ax.set_xlabel(xlabel + (f" ({hidden} not finite)" if hidden else ""))
        ax.set_ylabel(ylabel, fontsize="small")
        ax.grid(True, alpha=0.3)
    for ax in axes.ravel()[len(drawn) :]:
        ax.axis("off")
    axes[0, 0].legend(fontsize="small")
    fig.suptitle(f"Outcome against each drawn quantity ({len(ok)} samples)")
    return fig


def save_study_figures(
    result, out_dir: str | os.PathLike, worst: SimResult | None = None, *, dpi: int = 100, skip_failed: bool = False
) -> list[Path]:
    """Write :data:`FIGURES` into ``out_dir`` (the worst flight only if ``worst`` is given).

    Parameters
    ----------
    result : StudyResult
    out_dir : path-like
    worst : SimResult, optional
        The worst flight re-simulated (:func:`symquad.studies.montecarlo.resimulate`).
    dpi : int
    skip_failed : bool
        A figure that cannot be drawn or written is skipped with one warning (``"metrics.png
        skipped: <reason>"``) and the others are still written; by default its error is raised.

    Returns
    -------
    list of Path
        The files written.
    """
    out = make_dir(out_dir)
    makers = {"metrics.png": lambda: metric_histograms(result)}
    if result.study.drawn:  # a cascade's flights are judged by how well they track, the PID's by the attitude
        metric = "max_position_error" if result.study.controller == "cascade" else "peak_attitude_error"
        makers["outcomes.png"] = lambda: outcome_figure(result, metric)
    if worst is not None:
        makers["worst_flight.png"] = lambda: plot_overview(worst)
    paths = []
    for name, make in makers.items():
        try:
            buf = io.BytesIO()
            with np.errstate(over="ignore", invalid="ignore"):  # huge values become inf, drawn as not finite
                make().savefig(buf, dpi=dpi, format="png")
            paths.append(atomic_write(out / name, buf.getvalue()))
        except Exception as exc:  # any failure of one figure (mathtext, overflow, a full disk)
            if not skip_failed:
                raise
            reason = " ".join(str(exc).split()) or type(exc).__name__
            warnings.warn(f"{name} skipped: {reason}", RuntimeWarning, stacklevel=2)
    return paths
