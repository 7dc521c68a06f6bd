"""The result of a closed-loop simulation: named signals with units, saved as .npz or CSV.

:class:`SimResult` holds the sample times, the plant states, the rotor speeds, the
controller's internals (integrators, commanded and achieved thrust and torques, the number
of saturated motors), the setpoints and the external disturbances, each as a named signal
with a unit, plus the run's status: one of :data:`~symquad.sim.outcomes.OUTCOMES` (``"ok"``,
``"not_settled"``, ``"saturated"``, ``"left_envelope"``, ``"diverged"``, ``"numerical_failure"``),
decided from the signals by the criteria of :mod:`symquad.sim.outcomes`, with the time the run
stopped if it did.

Files open in the tools people already use, and read back exactly:

* ``run.csv``: plain CSV, one header row ``time,x,y,z,...,w1,...`` (the signal names, no
  comment lines, no units in the names) and one row per sample with 17 significant digits:
  ``pandas.read_csv(path)`` and ``numpy.genfromtxt(path, names=True, delimiter=",")`` read it
  with their defaults;
* ``run.npz``: one array per column keyed by its name (``np.load(path)["phi"]``), so
  ``pandas.DataFrame(dict(np.load(path)))`` is the table;
* ``run.json`` beside either (the *sidecar*): the columns with their units, the status, the
  settling check, the scenario and the parameters (``meta``). :func:`load_result` needs it.

Without pandas as a dependency, ``pandas.DataFrame(result.columns())`` gives the table of a
result in memory.

Every run is also checked for settling: :attr:`SimResult.settled` is true when the attitude
stays within :data:`SETTLE_TOL_DEG` of its setpoint over the last :data:`SETTLE_FRACTION` of
the run (a run can complete without diverging and still not settle, e.g. with no control: its
status is then ``"not_settled"``).
"""

from __future__ import annotations

import io
import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_write
from ..errors import ParameterError
from ..model.equations import INPUT_LABELS, STATE_LABELS
from .outcomes import OUTCOME_CRITERIA, OUTCOMES, SETTLE_FRACTION, SETTLE_TOL_DEG, classify, default_settle_by

__all__ = [
    "SimResult",
    "load_result",
    "sidecar_path",
    "settling_time",
    "STATUSES",
    "SETTLE_TOL_DEG",
    "SETTLE_FRACTION",
    "RESULT_FORMAT",
]

#: Values of :attr:`SimResult.status` (:data:`symquad.sim.outcomes.OUTCOMES`; the criteria are there).
STATUSES: tuple[str, ...] = OUTCOMES
#: The ``format`` entry of a result's sidecar JSON.
RESULT_FORMAT = "symquad-result-2"
_ATTITUDE = (("phi", "phi_ref"), ("theta", "theta_ref"), ("psi", "psi_ref"))


def settling_time(time: Any, values: Any, tol: float) -> float | None:
    """The first sample time after which every ``|values|`` stays within ``tol`` to the end.

    Parameters
    ----------
    time : array_like (N,)
    values : array_like (N,) or (N, k)
        Errors (any unit, the unit of ``tol``).
    tol : float
        Band.

    Returns
    -------
    float or None
        ``time[0]`` if always inside; None if the last sample is outside the band.

    Examples
    --------
    >>> settling_time([0, 1, 2, 3], [5.0, -2.0, 0.5, 0.1], 1.0)
    2.0
    """
    t = np.asarray(time, dtype=float).ravel()
    mag = np.abs(np.asarray(values, dtype=float).reshape(len(t), -1)).max(axis=1, initial=0.0)
    outside = np.flatnonzero(~(mag <= tol))
    if len(outside) == 0:
        return float(t[0]) if len(t) else None
    if outside[-1] == len(t) - 1:
        return None
    return float(t[outside[-1] + 1])


def sidecar_path(path: str | os.PathLike) -> Path:
    """The sidecar JSON of a result file: ``run.csv`` and ``run.npz`` -> ``run.json``.

    Examples
    --------
    >>> sidecar_path("out/trajectory.csv").as_posix()
    'out/trajectory.json'
    """
    return Path(path).with_suffix(".json")


@dataclass(eq=False)
class SimResult:
    """Time histories of one simulation.

    Attributes
    ----------
    time : numpy.ndarray, shape (N,)
        Sample times [s] (the controller's sampling instants).
    signals : dict of str to numpy.ndarray
        Each signal, shape (N,), in a fixed order; see :attr:`names`.
    units : dict of str to str
        The unit of each signal.
    status : str
        The outcome, one of :data:`STATUSES`, by the criteria of :mod:`symquad.sim.outcomes`.
        Given as ``"ok"`` (the run reached its end) or ``"diverged"`` (stopped at
        ``t_diverged``; ``message`` says why: ``|theta| reached ...`` or a non-finite state),
        the words a runner knows, or left out, it is classified from the signals on
        construction (``"ok"`` may become ``"not_settled"``, ``"saturated"`` or ``"left_envelope"``;
        a stop on a non-finite number is ``"numerical_failure"``); any other status of
        :data:`STATUSES` (a saved file's) is kept as given.
    t_diverged : float or None
        When the run was stopped [s] (None if it reached its end); the signals stop at the
        last good sample.
    message : str
        Why the run stopped, if it did.
    meta : dict
        Description of the run (scenario, gains, backend, parameter TOML, ...); JSON-able.

    Examples
    --------
    >>> r = SimResult(np.array([0.0, 0.1]), {"x": np.array([1.0, 2.0])}, {"x": "m"})
    >>> r["x"].tolist(), r.unit("x")
    ([1.0, 2.0], 'm')
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    units: dict[str, str]
    status: str | None = None
    t_diverged: float | None = None
    message: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.time = np.asarray(self.time, dtype=float).ravel()
        n = len(self.time)
        sig = {}
        for name, v in self.signals.items():
            arr = np.asarray(v, dtype=float).ravel()
            if arr.shape != (n,):
                raise ParameterError(f"signal {name!r} must have {n} samples like time, got shape {arr.shape}")
            sig[name] = arr
        self.signals = sig
        if "time" in sig:
            raise ParameterError("a signal cannot be named 'time' (the first column of the files)")
        missing = [k for k in sig if k not in self.units]
        if missing:
            raise ParameterError(f"units missing for signals {missing}")
        if self.status is None or self.status in ("ok", "diverged"):
            self.status = self._classify()
        if self.status not in STATUSES:
            raise ParameterError(f"status must be one of {', '.join(STATUSES)}; got {self.status!r}")

    def stop_reason(self) -> str:
        """How the run ended, one of :data:`~symquad.sim.outcomes.STOPS`: ``""`` (it reached its end),
        ``"theta_limit"`` or ``"non_finite"`` (a non-finite number or a failed integrator step)."""
        if self.t_diverged is None:
            return ""
        return "theta_limit" if self.message.startswith("|theta|") else "non_finite"

    def longest_saturation(self) -> float:
        """The longest stretch [s] of samples with a clamped motor command (``n_sat > 0``), the
        command of the final sample (held beyond the run) not counted; 0 without ``n_sat``."""
        if "n_sat" not in self.signals or len(self) < 2:
            return 0.0
        sat = np.concatenate([[False], self.signals["n_sat"][:-1] > 0, [False]])
        edges = np.flatnonzero(np.diff(sat.astype(np.int8)))  # starts and ends of the clamped stretches
        longest = int(np.max(edges[1::2] - edges[::2], initial=0))
        return float(longest * self._period())

    def _period(self) -> float:
        period = self.meta.get("period")
        return float(period) if period else float(self.time[1] - self.time[0])

    def _classify(self) -> str:
        stop = self.stop_reason()
        if not all(n in self.signals for n, _ in _ATTITUDE) or len(self) == 0:  # nothing to judge but the stop
            return str(classify(stop, 0.0, 0.0, 0.0, settle_by=0.0))
        err = np.abs(self.attitude_error())
        peak = float(err.max()) if np.all(np.isfinite(err)) else math.nan
        ts = self.settling_time()
        by = default_settle_by(self.time[0], self.time[-1]) if len(self) >= 2 else -math.inf
        return str(classify(stop, peak, math.inf if ts is None else ts, self.longest_saturation(), settle_by=by))

    # ----- access ----------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        """Signal names in order."""
        return list(self.signals)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise ParameterError(f"no signal {name!r}; signals are {', '.join(self.signals)}") from None

    def __len__(self) -> int:
        return len(self.time)

    def unit(self, name: str) -> str:
        """The unit of signal ``name``."""
        self[name]
        return self.units[name]

    def stack(self, names: Any) -> np.ndarray:
        """Signals ``names`` as columns, shape (N, len(names))."""
        return np.column_stack([self[n] for n in names]) if len(names) else np.empty((len(self), 0))

    @property
    def states(self) -> np.ndarray:
        """Plant states (N, 12), order :data:`~symquad.model.equations.STATE_LABELS`."""
        return self.stack(STATE_LABELS)

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Rotor speeds (N, 4) [rad/s] commanded at each sample and held to the next."""
        return self.stack(INPUT_LABELS)

    @property
    def completed(self) -> bool:
        """True if the run reached its final time (it was not stopped); the outcome is :attr:`status`."""
        return self.t_diverged is None and self.status not in ("diverged", "numerical_failure")

    @property
    def ok(self) -> bool:
        """True if the run reached its final time, as :attr:`completed` (kept for compatibility:
        a completed run may still have ``status`` ``"not_settled"``, ``"saturated"`` or
        ``"left_envelope"``; ``status == "ok"`` is the flight that succeeded)."""
        return self.completed

    def columns(self) -> dict[str, np.ndarray]:
        """``time`` and every signal, by name: ``pandas.DataFrame(result.columns())`` is the table."""
        return {"time": self.time, **self.signals}

    def attitude_error(self) -> np.ndarray:
        """Roll, pitch and yaw minus their setpoints [rad], shape (N, 3); yaw wrapped to (-pi, pi].

        A setpoint missing from the signals counts as zero.

        Raises
        ------
        ParameterError
            If the result has no ``phi``, ``theta`` or ``psi`` signal.
        """
        cols = []
        for name, ref in _ATTITUDE:
            e = self[name] - (self.signals.get(ref, 0.0))
            cols.append(np.angle(np.exp(1j * e)) if name == "psi" else e)
        return np.column_stack(cols) if cols else np.empty((len(self), 0))

    def settling_time(self, tol_deg: float = SETTLE_TOL_DEG) -> float | None:
        """When the attitude error entered the ``tol_deg`` band for good [s]; None if it ends outside.

        Examples
        --------
        >>> t = np.linspace(0.0, 4.0, 5)
        >>> zero = np.zeros(5)
        >>> r = SimResult(t, {"phi": np.radians([10, 3, 0.5, 0.2, 0.1]), "theta": zero, "psi": zero},
        ...               {"phi": "rad", "theta": "rad", "psi": "rad"})
        >>> r.settling_time(), r.settled
        (2.0, True)
        """
        return settling_time(self.time, np.degrees(self.attitude_error()), tol_deg)

    @property
    def settled(self) -> bool:
        """True if the run is ``ok`` and its attitude stayed within :data:`SETTLE_TOL_DEG` of the
        setpoint over at least the last :data:`SETTLE_FRACTION` of the run (False without attitude)."""
        if not self.completed or len(self) < 2 or not all(n in self.signals for n, _ in _ATTITUDE):
            return False
        ts = self.settling_time()
        return ts is not None and bool(ts <= self.time[-1] - SETTLE_FRACTION * (self.time[-1] - self.time[0]))

    def describe_status(self) -> str:
        """The status in one line with what decided it, e.g. ``"ok, settled within 1 deg at t = 2.3 s"``.

        Examples
        --------
        >>> t = np.linspace(0.0, 4.0, 5)
        >>> zero = np.zeros(5)
        >>> r = SimResult(t, {"phi": np.radians([10, 3, 2, 2, 2]), "theta": zero, "psi": zero},
        ...               {"phi": "rad", "theta": "rad", "psi": "rad"})
        >>> r.describe_status()[:75]
        'not_settled (completed but not settled): the attitude error is 2 deg at the'
        """
        s = self.status
        assert s is not None  # __post_init__ classified the run: None is only a constructor argument
        if s in ("diverged", "numerical_failure"):
            return f"{s.upper()} at t = {self.t_diverged:.4g} s ({self.message})" if self.t_diverged is not None else s
        if not all(n in self.signals for n, _ in _ATTITUDE) or len(self) == 0:
            return s
        err = np.degrees(np.abs(self.attitude_error()))
        if s == "left_envelope":
            axis = ("roll", "pitch", "yaw")[int(np.argmax(err.max(axis=0)))]
            return (
                f"left_envelope: the {axis} error reached {err.max():.4g} deg (more than 90 deg from its setpoint"
                + ("" if axis == "yaw" else ": it tumbled")
                + ")"
            )
        if s == "saturated":
            from .outcomes import MAX_SATURATION

            return (
                f"saturated: a motor command stayed clamped for {self.longest_saturation():.3g} s in one stretch "
                f"(more than {MAX_SATURATION:g} s)"
            )
        if s == "not_settled":
            return (
                f"not_settled (completed but not settled): the attitude error is {err[-1].max():.4g} deg at the "
                f"end (settled means within "
                f"{SETTLE_TOL_DEG:g} deg over the last {SETTLE_FRACTION:.0%} of the run)"
            )
        ts = self.settling_time()
        return f"ok, settled within {SETTLE_TOL_DEG:g} deg at t = {ts:.3g} s" if ts is not None else s

    def params(self):
        """The plant's :class:`~symquad.model.params.QuadParams` if recorded in ``meta``, else None."""
        from ..model.paramfile import params_from_toml

        text = self.meta.get("plant_params_toml")
        return params_from_toml(text) if text else None

    def equals(self, other: SimResult) -> bool:
        """True if both results hold the same signals, units, status and metadata exactly."""
        return (
            self.names == other.names
            and self.units == other.units
            and self.status == other.status
            and _same_float(self.t_diverged, other.t_diverged)
            and self.message == other.message
            and self.meta == other.meta
            and np.array_equal(self.time, other.time)
            and all(np.array_equal(self[n], other[n]) for n in self.names)
        )

    # ----- files ------------------------------------------------------------------------
    def _sidecar(self) -> dict[str, Any]:
        settled = self.settled
        ts = self.settling_time() if all(n in self.signals for n, _ in _ATTITUDE) and len(self) else None
        meta = dict(self.meta)
        tracking = meta.pop("tracking", None)  # a cascade flight's: at the top, where a reader looks for it
        out = {
            "format": RESULT_FORMAT,
            "columns": [{"name": "time", "unit": "s"}] + [{"name": n, "unit": self.units[n]} for n in self.names],
            "samples": len(self),
            "status": self.status,
            "status_means": OUTCOME_CRITERIA.get(str(self.status), ""),
            "t_diverged": self.t_diverged,
            "message": self.message,
            "settled": settled,
            "settling_time": ts,
            "settle_tol_deg": SETTLE_TOL_DEG,
            **({} if tracking is None else {"tracking": tracking}),
            "meta": meta,
        }
        return out

    def _write_sidecar(self, path: Path) -> None:
        atomic_write(sidecar_path(path), json.dumps(self._sidecar(), indent=1) + "\n")

    def save_npz(self, path: str | os.PathLike) -> Path:
        """Write the result as ``.npz`` (one array per column, keyed by name) and its sidecar JSON.

        Returns
        -------
        pathlib.Path
            The ``.npz`` path (the sidecar is :func:`sidecar_path` of it).

        Raises
        ------
        ParameterError
            If the file name does not end in ``.npz``.
        OutputError
            If a file cannot be written (an ``OSError`` too).
        """
        path = Path(path)
        if path.suffix != ".npz":
            raise ParameterError(f"path must end in .npz, got {str(path)!r}")
        buf = io.BytesIO()
        np.savez_compressed(buf, allow_pickle=False, **self.columns())
        self._write_sidecar(path)
        return atomic_write(path, buf.getvalue())

    def save_csv(self, path: str | os.PathLike) -> Path:
        """Write the result as plain CSV (header ``time,x,...``, one row per sample) and its sidecar JSON.

        Returns
        -------
        pathlib.Path
            The ``.csv`` path (the sidecar is :func:`sidecar_path` of it).

        Raises
        ------
        ParameterError
            If the file name does not end in ``.csv``.
        OutputError
            If a file cannot be written (an ``OSError`` too).
        """
        path = Path(path)
        if path.suffix != ".csv":
            raise ParameterError(f"path must end in .csv, got {str(path)!r}")
        data = np.column_stack([self.time] + [self.signals[n] for n in self.names])
        buf = io.StringIO()
        buf.write(",".join(["time"] + self.names) + "\n")
        np.savetxt(buf, data, delimiter=",", fmt="%.17g")
        self._write_sidecar(path)
        return atomic_write(path, buf.getvalue())

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``.npz`` or ``.csv`` according to the file name (and the sidecar JSON)."""
        suffix = Path(path).suffix
        if suffix == ".npz":
            return self.save_npz(path)
        if suffix == ".csv":
            return self.save_csv(path)
        raise ParameterError(f"path must end in .npz or .csv, got {str(path)!r}")


def _same_float(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is b
    return a == b or (math.isnan(a) and math.isnan(b))


def load_result(path: str | os.PathLike) -> SimResult:
    """Read a :class:`SimResult` written by :meth:`SimResult.save_npz` or ``save_csv``.

    Parameters
    ----------
    path : str or path-like
        A ``.npz`` or ``.csv`` file; its sidecar JSON (:func:`sidecar_path`) must be beside it.

    Returns
    -------
    SimResult
        Its ``meta`` has the controller period as ``period`` [s] (a file whose sidecar names it
        ``controller_period``, the former key, is read the same).

    Raises
    ------
    ParameterError
        If a file does not exist or is not a symquad result.
    """
    path = Path(path)
    side = sidecar_path(path)
    for f in (path, side):
        if not f.is_file():
            raise ParameterError(
                f"path {str(f)!r} is not a file" + (" (the result's sidecar JSON)" if f is side else "")
            )
    try:
        header = json.loads(side.read_text(encoding="utf-8"))
        if not isinstance(header, dict) or header.get("format") != RESULT_FORMAT:
            raise ValueError(f"{str(side)!r} is not a {RESULT_FORMAT} sidecar")
        cols = [c["name"] for c in header["columns"]]
        units = {c["name"]: c["unit"] for c in header["columns"]}
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                data = {n: z[n] for n in cols}
        elif path.suffix == ".csv":
            with open(path, encoding="utf-8") as fh:
                names = fh.readline().rstrip("\n").split(",")
                if names != cols:
                    raise ValueError(f"the header row {names[:4]}... does not match the sidecar's columns")
                with warnings.catch_warnings():  # a result with no samples is valid
                    warnings.simplefilter("ignore", UserWarning)
                    table = np.loadtxt(fh, delimiter=",", ndmin=2)
            table = table.reshape(-1, len(cols))
            data = {n: table[:, i] for i, n in enumerate(cols)}
        else:
            raise ValueError("the file name must end in .npz or .csv")
        signals = {n: data[n] for n in cols[1:]}
        meta = dict(header["meta"])
        if "tracking" in header:
            meta["tracking"] = header["tracking"]
        if "controller_period" in meta and "period" not in meta:  # the key's former name
            meta["period"] = meta.pop("controller_period")
        return SimResult(
            data["time"],
            signals,
            {n: units[n] for n in cols[1:]},
            status=header["status"],
            t_diverged=header["t_diverged"],
            message=header["message"],
            meta=meta,
        )
    except (KeyError, TypeError, ValueError, IndexError, OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{str(path)!r} is not a symquad result file: {exc}") from None
