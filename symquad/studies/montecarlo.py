"""Running a Monte Carlo study: chunks of flights, their table, its summary and files.

:func:`run_study` splits the samples of a :class:`~symquad.studies.study.Study` into chunks; each
chunk (:func:`run_chunk`) draws its samples (seeded by study seed and sample index) and flies
them with :func:`~symquad.sim.batch.simulate_batch`. Chunks run on a thread pool in this
process (the compiled batch releases the GIL) or as tasks on a ``dask.distributed`` cluster
(:mod:`symquad.studies.distributed`); either way the table is the same, sample by sample.

:func:`summarize_study` gives the success rate with its exact (Clopper-Pearson) 95 % confidence
interval, order-statistic percentiles of each metric and the worst samples;
:func:`save_samples_csv` writes the table with plain header names (``pandas.read_csv``
opens it with its defaults: ``inf`` for a flight that never settled, an empty field for
"not applicable") and :func:`save_summary_json` the summary. :func:`resimulate` flies one
sample again in full (a :class:`~symquad.sim.results.SimResult`).

A cascade study (``controller = "cascade"``, :mod:`symquad.studies.study`) flies each sample's
:class:`~symquad.control.cascade.CascadeController` (its drawn gains, designed for the nominal or the
drawn plant) on the batch path; its table adds the tracking metrics of
:data:`~symquad.sim.batch.CASCADE_METRICS` (``rms_position_error``, ``max_position_error`` [m]: the
3-D distance to the reference position over the samples) and ``tracked`` (the largest error within
the study's ``max_tracking_error``). Its ``status`` is the flight's outcome without the attitude
settling test (the attitude setpoint of a flying cascade moves), and a flight succeeds when its
status is ``"ok"`` and it tracked. Every flight of a study flies the study's one reference (a
hold of each flight's start, a point, a trajectory or a mission), so the batch samples it once
for all of them; its ``peak_attitude_error`` is the batch's cascade error (the tilt from the
commanded thrust direction and the heading error, :func:`~symquad.sim.batch.cascade_monitor`).
"""

from __future__ import annotations

import functools
import io
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import as_float, as_int
from .._io import atomic_write
from .._limits import MAX_STEPS, MAX_STUDY_STEPS, check_count, check_memory, check_steps
from ..codegen.batch_loop import default_threads
from ..control.cascade import CascadeController, cascade_controller
from ..control.gains import PIDGains
from ..control.pid import PIDController, pid_controller
from ..errors import ParameterError
from ..loop.step import DISTURBANCE_LABELS
from ..model.equations import STATE_LABELS, STATE_UNITS, QuadModel, build_model
from ..model.params import QuadParams
from ..sim.batch import CASCADE_METRICS, METRIC_UNITS, METRICS, simulate_batch
from ..sim.outcomes import OUTCOMES, classify, succeeded
from ..sim.results import SimResult
from ..sim.runner import describe_reference, periods, simulate
from .study import QUANTITY_UNITS, Draws, Study, check_spreads, draw, sample_params, sample_values

__all__ = [
    "run_study",
    "run_chunk",
    "check_study_size",
    "StudyResult",
    "summarize_study",
    "summarize",
    "binomial_ci",
    "save_samples_csv",
    "save_summary_json",
    "resimulate",
    "column_units",
    "chunks",
    "DEFAULT_CHUNK",
    "PERCENTILES",
    "study_metrics",
]

#: Samples per chunk (task) unless told otherwise.
DEFAULT_CHUNK = 250
#: The percentiles :func:`summarize_study` reports.
PERCENTILES: tuple[float, ...] = (0.0, 5.0, 25.0, 50.0, 75.0, 95.0, 100.0)
_FINAL = tuple(f"final_{s}" for s in STATE_LABELS)


@functools.lru_cache(maxsize=8)
def _setup(nominal: QuadParams, antiwindup: str, period: float, gains: tuple) -> tuple[QuadModel, PIDController]:
    """The nominal model and controller of a study, built once per process."""
    named = PIDGains.from_vector(gains)  # the study's (Kd, Kp, Ki), in the packed layout order
    return build_model(nominal), pid_controller(nominal, gains=named, antiwindup=antiwindup, period=period)


@functools.lru_cache(maxsize=8)
def _model(nominal: QuadParams) -> QuadModel:
    return build_model(nominal)


def _cascade_setup(study: Study, nominal: QuadParams) -> tuple[QuadModel, CascadeController]:
    """The nominal model and cascade of a cascade study: its gains, period, reference and outer ratio."""
    ctl = cascade_controller(
        nominal,
        study.cascade_gains(nominal),
        period=study.period,
        reference=study.trajectory,
        outer_ratio=study.outer_ratio,
    )
    return _model(nominal), ctl


def study_metrics(study: Study) -> tuple[str, ...]:
    """The per-sample metrics of a study's table: :data:`~symquad.sim.batch.METRICS`, and for a cascade
    study also :data:`~symquad.sim.batch.CASCADE_METRICS`.

    Examples
    --------
    >>> from symquad.studies.study import Study
    >>> study_metrics(Study(controller="cascade"))[-2:]
    ('rms_position_error', 'max_position_error')
    """
    return METRICS + (CASCADE_METRICS if study.controller == "cascade" else ())


def column_units(study: Study) -> dict[str, str]:
    """The columns of a study's table (``samples.csv``) and their units, in order."""
    units = {"index": "-"}
    units.update({n: QUANTITY_UNITS[n] for n in study.drawn})
    units.update({m: METRIC_UNITS[m] for m in study_metrics(study)})
    units["t_diverged"] = "s"
    units.update(zip(_FINAL, STATE_UNITS))
    if study.controller == "cascade":
        units["tracked"] = "-"
    units.update({"status": "-", "success": "-"})
    return units


def run_chunk(
    study: Study,
    nominal: QuadParams,
    start: int,
    stop: int,
    *,
    backend: str = "auto",
    cache_dir: Any = None,
    threads: int = 1,
) -> dict[str, np.ndarray]:
    """Draw and fly samples ``start .. stop-1`` of ``study``: their rows of the table.

    Parameters
    ----------
    study : Study
    nominal : QuadParams
    start, stop : int
        Sample indices.
    backend, cache_dir, threads
        As for :func:`~symquad.sim.batch.simulate_batch`.

    Returns
    -------
    dict of str to numpy.ndarray
        The columns of :func:`column_units`, one entry per sample.

    Examples
    --------
    >>> from symquad import presets
    >>> from symquad.studies.study import default_study
    >>> rows = run_chunk(default_study(samples=2, t_final=0.5), presets.gibiansky(), 0, 2, backend="casadi")
    >>> rows["index"].tolist(), rows["status"].tolist()  # half a second is too short to settle
    ([0, 1], ['not_settled', 'not_settled'])
    """
    if study.controller == "cascade":
        return _cascade_chunk(study, nominal, start, stop, backend=backend, cache_dir=cache_dir, threads=threads)
    d = draw(study, nominal, start, stop)
    model, ctl = _setup(nominal, study.antiwindup, study.period, study.gains)
    res = _fly(study, d, model, ctl, d.gains, backend=backend, cache_dir=cache_dir, threads=threads)
    cols: dict[str, np.ndarray] = {"index": d.index}
    cols.update(d.values)
    cols.update(res.metrics)
    cols["t_diverged"] = res.t_diverged
    cols.update(zip(_FINAL, res.final_state[:, : len(STATE_LABELS)].T))
    # the outcome (symquad.sim.outcomes) by the study's criterion; a flight succeeds when it is "ok"
    crit = study.success
    stops = _stops(res.status)
    cols["status"] = classify(
        stops,
        res.metrics["peak_attitude_error"],
        res.metrics["settling_time"],
        res.metrics["longest_saturation"],
        settle_by=crit.settle_by,
        max_saturation=crit.max_saturation,
    )
    cols["success"] = succeeded(cols["status"])
    return cols


def _fly(study: Study, d: Any, model: Any, ctl: Any, gains: Any, *, backend: str, cache_dir: Any, threads: int):
    """The chunk's flights on the batch path: the draws ``d`` flown by the study's controller with ``gains``."""
    return simulate_batch(
        model,
        ctl,
        d.x0,
        study.t_final,
        params=d.params,
        controller_params=d.controller_params,
        gains=gains,
        disturbances=d.disturbances,
        dt=study.dt,
        backend=backend,
        cache_dir=cache_dir,
        threads=threads,
        settle_tol=study.success.settle_tol,
        sensors=d.sensors,
        seed=0 if d.noise_seeds is None else d.noise_seeds.tolist(),
    )


def _stops(status: np.ndarray) -> np.ndarray:
    """How each flight ended (:data:`~symquad.sim.outcomes.STOPS`) from its status."""
    return np.where(status == "diverged", "theta_limit", np.where(status == "numerical_failure", "non_finite", ""))


def _cascade_chunk(
    study: Study, nominal: QuadParams, start: int, stop: int, *, backend: str, cache_dir: Any, threads: int
) -> dict[str, np.ndarray]:
    """:func:`run_chunk` of a cascade study: the batch, the tracking metrics, success."""
    d = draw(study, nominal, start, stop)
    model, ctl = _cascade_setup(study, nominal)
    res = _fly(study, d, model, ctl, d.cascade_gains, backend=backend, cache_dir=cache_dir, threads=threads)
    metrics = {m: np.asarray(res.metrics[m], dtype=float) for m in study_metrics(study)}
    status, t_div, final = np.asarray(res.status), np.asarray(res.t_diverged), res.final_state
    cols: dict[str, np.ndarray] = {"index": d.index}
    cols.update(d.values)
    cols.update(metrics)
    cols["t_diverged"] = t_div
    cols.update(zip(_FINAL, final[:, : len(STATE_LABELS)].T))
    crit = study.success
    # the flight's outcome without the attitude settling test (a flying cascade's attitude setpoint moves)
    cols["tracked"] = crit.tracked(metrics["max_position_error"])
    cols["status"] = classify(
        _stops(status),
        metrics["peak_attitude_error"],
        metrics["settling_time"],
        metrics["longest_saturation"],
        settle_by=math.inf,
        max_saturation=crit.max_saturation,
    )
    cols["success"] = succeeded(cols["status"]) & cols["tracked"]
    return cols


def _sample_cascade(
    d: Draws, row: int, model: QuadModel, ctl: CascadeController, nominal: QuadParams
) -> tuple[QuadModel, CascadeController]:
    """The plant and the cascade of one drawn flight, as the batch flies it."""
    design = nominal if d.controller_params is None else d.controller_params[row]
    flight = ctl.replace(params=design) if design is not nominal else ctl
    gains = d.cascade_gains[row] if d.cascade_gains is not None else flight.gains
    if gains is not flight.gains:
        flight = flight.replace(gains=gains)
    plant = sample_params(nominal, {name: float(col[row]) for name, col in d.values.items()})
    return model.with_params(plant), flight


def _sensor_kw(d: Draws, row: int) -> dict[str, Any]:
    """A flight's chain and noise seed (as the batch draws its noise: the same counter-based stream)."""
    if d.sensors is None:
        return {}
    return {"sensors": d.sensors[row], "seed": int(d.noise_seeds[row]) if d.noise_seeds is not None else 0}


#: Bytes a study holds per sample while it runs (its table, the drawn plants and the batch's buffers).
_BYTES_PER_SAMPLE = 4096


def check_study_size(study: Study) -> None:
    """Refuse a study too large to run before anything is drawn (:mod:`symquad._limits`).

    Each flight must take at most ``MAX_STEPS`` integration steps, all of them together at most
    ``MAX_STUDY_STEPS``, and the table must fit the memory budget.

    Raises
    ------
    ParameterError
        Naming the study's value and the limit.

    Examples
    --------
    >>> from symquad.studies.study import default_study
    >>> check_study_size(default_study(samples=10))
    >>> check_study_size(default_study(samples=10**6, t_final=1e3))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    symquad.errors.ParameterError: samples x steps per flight = ... (MAX_STUDY_STEPS): ...
    """
    if not isinstance(study, Study):
        raise ParameterError(f"study must be a Study, got {type(study).__name__}")
    step = study.period if study.dt is None else study.dt
    n_sub = max(1, round(study.period / step))
    per_flight = periods(study.t_final, study.period) * n_sub
    check_steps("t_final", study.t_final, per_flight, "shorten the flights or take a larger dt", MAX_STEPS)
    total = study.samples * per_flight
    check_count(
        "samples x steps per flight",
        f"{study.samples} x {per_flight}",
        total,
        MAX_STUDY_STEPS,
        "MAX_STUDY_STEPS",
        "run fewer or shorter flights",
    )
    check_memory("samples", study.samples, study.samples * _BYTES_PER_SAMPLE, "run fewer flights")


def chunks(samples: int, size: int) -> list[tuple[int, int]]:
    """``(start, stop)`` of consecutive chunks of at most ``size`` samples.

    Examples
    --------
    >>> chunks(5, 2)
    [(0, 2), (2, 4), (4, 5)]
    """
    size = as_int("chunk size", size, minimum=1)
    return [(s, min(s + size, samples)) for s in range(0, samples, size)]


def _concat(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


@dataclass(frozen=True, eq=False)
class StudyResult:
    """A finished study. Build it with :func:`run_study`.

    Attributes
    ----------
    study : Study
    params : QuadParams
        The nominal parameter set.
    columns : dict of str to numpy.ndarray
        The table, one entry per sample in index order (see :func:`column_units`).
    units : dict of str to str
    meta : dict
        How it ran: ``executor``, ``workers``, ``chunks``, ``wall_s``.
    """

    study: Study
    params: QuadParams
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.columns["index"])

    @property
    def success(self) -> np.ndarray:
        """Whether each flight succeeded."""
        return self.columns["success"]


def run_study(
    study: Study,
    params: QuadParams,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    threads: int | None = None,
    chunk: int = DEFAULT_CHUNK,
    backend: str = "auto",
    cache_dir: Any = None,
    progress: Callable[[int], None] | None = None,
) -> StudyResult:
    """Run every sample of ``study``.

    Parameters
    ----------
    study : Study
    params : QuadParams
        The nominal parameter set.
    workers : int, optional
        Start a ``dask.distributed.LocalCluster`` of this many processes and run there.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:8786``) to run on.
    threads : int, optional
        In-process threads (default: every core this process may use).
    chunk : int
        Samples per chunk (one task).
    backend : {"auto", "compiled", "casadi"}
    cache_dir : path-like, optional
        Cache of compiled code (on a cluster: a folder the workers share, else each
        worker's own default cache).
    progress : callable, optional
        Called with the number of samples of each finished chunk.

    Returns
    -------
    StudyResult

    Raises
    ------
    ParameterError
        On a bad argument, or if both ``workers`` and ``scheduler`` are given.
    SymquadError
        If Dask is asked for but not installed.
    """
    if not isinstance(study, Study):
        raise ParameterError(f"study must be a Study, got {type(study).__name__}")
    if not isinstance(params, QuadParams):
        raise ParameterError(f"params must be a QuadParams, got {type(params).__name__}")
    if workers is not None and scheduler is not None:
        raise ParameterError("give workers (a local cluster) or scheduler (an existing one), not both")
    check_study_size(study)
    check_spreads(study, params)
    parts = chunks(study.samples, chunk)
    t0 = time.perf_counter()
    kwargs = dict(backend=backend, cache_dir=cache_dir)
    if workers is not None or scheduler is not None:
        from .distributed import map_chunks

        results, info = map_chunks(
            run_chunk,
            [(study, params, a, b) for a, b in parts],
            kwargs,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
        )
    else:
        threads = default_threads() if threads is None else as_int("threads", threads, minimum=1)

        def one(bounds: tuple[int, int]) -> dict[str, np.ndarray]:
            out = run_chunk(study, params, *bounds, threads=1, **kwargs)
            if progress:
                progress(bounds[1] - bounds[0])
            return out

        if threads == 1 or len(parts) == 1:
            results = [one(b) for b in parts]
        else:
            with ThreadPoolExecutor(max_workers=threads) as pool:
                results = list(pool.map(one, parts))
        info = {"executor": "threads", "workers": threads}
    info.update(chunks=len(parts), wall_s=time.perf_counter() - t0)
    return StudyResult(study, params, _concat(results), column_units(study), info)


# ----- summary ---------------------------------------------------------------------------------
def binomial_ci(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper-Pearson) confidence interval of a success probability.

    ``lo`` solves ``P(X >= k | lo) = (1 - level) / 2`` and ``hi`` solves
    ``P(X <= k | hi) = (1 - level) / 2`` for ``X ~ Binomial(n, p)``; its coverage is at least
    ``level`` for every ``p``.

    Parameters
    ----------
    k : int
        Successes, ``0 <= k <= n``.
    n : int
        Trials, ``>= 1``.
    level : float
        Confidence level in (0, 1).

    Returns
    -------
    (float, float)

    Examples
    --------
    >>> lo, hi = binomial_ci(5, 10)
    >>> round(lo, 4), round(hi, 4)
    (0.1871, 0.8129)
    """
    from scipy.special import betaincinv

    n = as_int("n", n, minimum=1)
    k = as_int("k", k, minimum=0, maximum=n)
    level = as_float("level", level)
    if not 0 < level < 1:
        raise ParameterError(f"level must be in (0, 1), got {level!r}")
    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, a))
    hi = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1 - a))
    return lo, hi


def _json_number(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def summarize_study(result: StudyResult, worst: int = 10, level: float = 0.95) -> dict[str, Any]:
    """The summary of a study: success rate with its confidence interval, percentiles, worst samples.

    Percentiles are order statistics (``numpy.percentile(..., method="inverted_cdf")``):
    each is the value of one sample, ``None`` in JSON when not finite (a settling time of a
    flight that never settled). The worst samples are the failures first, then by peak
    attitude error (a cascade study's: by largest position error). A cascade study's summary
    also holds ``"tracking"``: the bound ``max_tracking_error`` [m] and how many flights stayed
    within it; its ``"study"`` the controller, the nominal ``[cascade]`` table, the reference
    (:func:`~symquad.sim.runner.describe_reference`) and the outer ratio.

    Parameters
    ----------
    result : StudyResult
    worst : int
        How many worst samples to list.
    level : float
        Confidence level of the success rate's interval.

    Returns
    -------
    dict
        JSON-able.
    """
    cols, n = result.columns, len(result)
    ok = np.asarray(cols["success"], dtype=bool)
    k = int(ok.sum())
    lo, hi = binomial_ci(k, n, level)
    s = result.study
    cascade = s.controller == "cascade"
    metrics = {}
    for name in study_metrics(s):
        v = np.asarray(cols[name], dtype=float)
        pct = np.percentile(v, PERCENTILES, method="inverted_cdf")
        finite = v[np.isfinite(v)]
        metrics[name] = {
            "unit": METRIC_UNITS[name],
            "non_finite": int(len(v) - len(finite)),
            "mean_of_finite": _json_number(finite.mean()) if len(finite) else None,
            **{f"p{q:g}": _json_number(x) for q, x in zip(PERCENTILES, pct)},
        }
    rank = np.asarray(cols["max_position_error" if cascade else "peak_attitude_error"], dtype=float)
    rank = np.where(np.isnan(rank), np.inf, rank)
    order = sorted(range(n), key=lambda i: (bool(ok[i]), -float(rank[i]), i))[:worst]
    worst_rows = [{c: _jsonable(cols[c][i]) for c in result.units} for i in order]
    success = (
        {"max_tracking_error": s.success.max_tracking_error, "max_saturation": s.success.max_saturation}
        if cascade
        else {
            "settle_tol_deg": math.degrees(s.success.settle_tol),
            "settle_by": s.success.settle_by,
            "max_saturation": s.success.max_saturation,
        }
    )
    controller: dict[str, Any] = (
        {
            "controller": "cascade",
            "cascade": s.cascade_gains(result.params).to_dict(),
            "reference": describe_reference(s.trajectory, s.x0),
            "outer_ratio": s.outer_ratio,
        }
        if cascade
        else {"antiwindup": s.antiwindup, "gains": list(s.gains)}
    )
    tracking = {}
    if cascade:
        tracked = int(np.sum(np.asarray(cols["tracked"], dtype=bool)))
        tracking = {
            "tracking": {
                "max_tracking_error": s.success.max_tracking_error,
                "unit": "m",
                "tracked": tracked,
                "off_track": n - tracked,
            }
        }
    return {
        "samples": n,
        "seed": s.seed,
        "params": result.params.name,
        "study": {
            "spreads": [sp.spec() for sp in s.spreads],
            "t_final": s.t_final,
            "period": s.period,
            "dt": s.dt,
            **controller,
            "design": s.design,
            "x0": list(s.x0),
            "success": success,
            **({} if s.sensors is None else {"sensors": s.sensors.to_dict()}),
        },
        "success": {
            "count": k,
            "rate": k / n,
            "ci": [lo, hi],
            "level": level,
            "method": "Clopper-Pearson (exact binomial)",
        },
        "diverged": int(np.sum(np.asarray(cols["status"]) == "diverged")),
        "outcomes": {o: int(np.sum(np.asarray(cols["status"]) == o)) for o in OUTCOMES},
        **tracking,
        "metrics": metrics,
        "worst": worst_rows,
        "columns": dict(result.units),
        "run": dict(result.meta),
    }


#: The study's summary under its first name (the same function; ``symquad.summarize``).
summarize = summarize_study


def _jsonable(v: Any) -> Any:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return _json_number(float(v))
    return str(v)


def _cell(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "True" if v else "False"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return ""
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    return str(v)


def save_samples_csv(result: StudyResult, path: str | os.PathLike) -> Path:
    """Write the table as CSV (atomically): a header of plain names, one row per sample.

    Floats are written to round-trip exactly (``repr``), ``inf`` as ``inf`` and NaN (e.g. the
    divergence time of a flight that did not diverge) as an empty field, so
    ``pandas.read_csv(path)`` reads it with its defaults.
    """
    names = list(result.units)
    cols = [result.columns[c] for c in names]
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    for i in range(len(result)):
        buf.write(",".join(_cell(c[i]) for c in cols) + "\n")
    return atomic_write(path, buf.getvalue())


def save_summary_json(summary: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Write a :func:`summarize_study` dict as JSON (atomically; non-finite numbers are ``null``)."""
    return atomic_write(path, json.dumps(summary, indent=2, allow_nan=False) + "\n")


def resimulate(result: StudyResult, index: int, *, backend: str = "auto", cache_dir: Any = None) -> SimResult:
    """Fly sample ``index`` of a study again with :func:`~symquad.sim.runner.simulate`: the full trajectory.

    Raises
    ------
    ParameterError
        If ``index`` is not a sample of the study.
    """
    s, nominal = result.study, result.params
    index = as_int("index", index, minimum=0, maximum=s.samples - 1)
    if s.controller == "cascade":
        return _resimulate_cascade(s, nominal, index, backend, cache_dir)
    if s.sensors is not None:
        raise ParameterError(
            "resimulate flies a sample with simulate, which takes no sensor chain yet: "
            "this study has a [sensors] table (fly its sample with simulate_batch and outputs='trajectories')"
        )
    v = sample_values(s, nominal, index)
    plant = sample_params(nominal, v)
    # the sample's drawn-and-clipped values, as the batch flew them: the rotor limit is the clipped one
    # even when w_max is not drawn (a drawn k or mass can need more than the nominal limit to hover)
    design = (
        plant
        if s.design == "plant"
        else (nominal.replace(w_max=v["w_max"]) if v["w_max"] != nominal.w_max else nominal)
    )
    model, nominal_ctl = _setup(nominal, s.antiwindup, s.period, s.gains)
    # as the batch flew it: the drawn gains in the nominal controller (its tracking time kept)
    ctl = pid_controller(
        design,
        gains=PIDGains(kd=v["Kd"], kp=v["Kp"], ki=v["Ki"]),
        antiwindup=s.antiwindup,
        period=s.period,
        tracking_time=nominal_ctl.tracking_time,
    )
    x0 = [v[f"{st}0"] for st in STATE_LABELS]
    dist = [v[dl] for dl in DISTURBANCE_LABELS]
    model = model.with_params(plant)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # a diverging flight says so in its status
        return simulate(
            model,
            ctl,
            x0,
            s.t_final,
            dt=s.dt,
            force=dist[:3],
            torque=dist[3:],
            backend=backend,
            cache_dir=cache_dir,
            meta={"scenario": f"study sample {index}", "seed": s.seed, "sample": index},
        )


def _resimulate_cascade(s: Study, nominal: QuadParams, index: int, backend: str, cache_dir: Any) -> SimResult:
    """A cascade study's sample flown again: its drawn plant, gains and design, its disturbance, its reference."""
    d = draw(s, nominal, index, index + 1)
    model, ctl = _cascade_setup(s, nominal)
    plant, flight = _sample_cascade(d, 0, model, ctl, nominal)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # a diverging flight says so in its status
        return simulate(
            plant,
            flight,
            d.x0[0],
            s.t_final,
            dt=s.dt,
            force=d.disturbances[0, :3],
            torque=d.disturbances[0, 3:],
            backend=backend,
            cache_dir=cache_dir,
            mission=s.mission,
            meta={"scenario": f"study sample {index}", "seed": s.seed, "sample": index},
            **_sensor_kw(d, 0),
        )
