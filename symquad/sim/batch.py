"""Many closed-loop flights at once: :func:`simulate_batch` and its :class:`BatchResult`.

``N`` flights of the closed loop of :mod:`symquad.loop.step` (the very ``cl_step`` that
:func:`symquad.sim.runner.simulate` runs), each with its own initial state, plant parameters,
controller vector (gains, or the parameters the controller was designed for) and constant
disturbance, run by one generated C driver (:mod:`symquad.codegen.batch_loop`) spread over
threads. The flights are judged as they go by a monitor Function (:func:`metrics_monitor`),
so only per-sample metrics are kept unless trajectories are asked for:

``peak_attitude_error`` [rad]
    the largest ``|angle - setpoint|`` over roll, pitch and yaw (wrapped) and all samples;
``settling_time`` [s]
    the first sample time from which that error stays within ``settle_tol`` to the end
    (``inf`` if it is outside at the final sample, or the flight diverged);
``peak_rotor_speed`` [rad/s]
    the largest commanded rotor speed;
``time_saturated`` [s]
    the controller period times the number of periods whose motor command is clamped (the
    command of the final sample, held beyond the flight, does not count);
``longest_saturation`` [s]
    the longest run of consecutive such samples, times the period;

and the final state, the status (one of :data:`~symquad.sim.outcomes.OUTCOMES`, decided by
:func:`~symquad.sim.outcomes.classify` from the metrics: ``"ok"``, ``"not_settled"``,
``"saturated"``, ``"left_envelope"``, ``"diverged"``, ``"numerical_failure"``) and the time a
stopped flight stopped, all exactly as a single :func:`~symquad.sim.runner.simulate` of the
same flight reports them (the samples of a stopped flight end with the one before the bad
state). The driver's per-flight codes (:data:`~symquad.codegen.batch_loop.STATUS`) say
whether a flight stopped; a stopped flight's next step, evaluated once more, says why
(``|theta|`` at the limit: ``"diverged"``; a non-finite number: ``"numerical_failure"``), and
a failed step is a ``"numerical_failure"`` of that flight.

With a cascade (:mod:`symquad.control.cascade`: one
:class:`~symquad.control.cascade.CascadeController`, or one per flight with its own gains, loop
gains, outer ratio or design parameters) the flights hold their start or a
:class:`~symquad.control.missions.HoldPoint` (each its own), or all fly one moving reference (a
mission or trajectory of :mod:`symquad.control.missions`, sampled once at the controller instants
into a table of ``n_periods + 1`` setpoints the driver reads by period, shared by every flight: the
flights are then their :func:`~symquad.sim.runner.simulate` bit for bit). Their memory starts from
:meth:`~symquad.control.cascade.CascadeController.initial_memory`. They are judged by the lean
:func:`cascade_monitor`, which does not evaluate the law again: the attitude error at a sample is
the larger of the **tilt error** (the angle between the body z axis and the thrust direction the
cascade commands, its held thrust vector) and the wrapped **yaw error** to the reference's
heading, so ``peak_attitude_error`` and ``settling_time`` (and so the status) are those of this
error, not of :func:`~symquad.sim.runner.simulate`'s Z-Y-X angle errors to ``R_sp`` (nearly the
same for small tilts; the yaw error is the same); the metrics add :data:`CASCADE_METRICS`, the
tracking errors of :func:`~symquad.sim.metrics.tracking_metrics` (the same values).

With a sensor chain (``sensors=``, one :class:`~symquad.control.sensors.SensorChain` or one per
flight, all of one :meth:`~symquad.control.sensors.SensorChain.layout`) the flights fly the loop
with sensors: the controller vector gains the chain's runtime vector ``s``, the state its filter
and estimator states (at rest at each flight's initial rates and angles, the accelerometer's
sample the specific force under the first command, as :func:`~symquad.sim.runner.simulate`
starts them), and the sensor errors of each period are drawn by
the driver from the counter-based stream of :mod:`symquad.control.noise_stream`, flight ``i``
with the seed ``flight_seeds(seed, N)[i]`` (or the seeds given): a flight's noise, and so its
result, is the same whatever the threads, the blocks or the other flights.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from .._checks import as_choice, as_int, as_matrix, as_positive, as_vector
from .._limits import check_memory
from ..codegen.batch_loop import CompiledBatch, InProcessBatch, default_threads
from ..control.cascade import (
    CASCADE_SETPOINT_LAYOUT,
    CASCADE_STATE_LAYOUT,
    CASCADE_VECTOR_LAYOUT,
    CascadeController,
    CascadeGains,
)
from ..control.missions import HoldPoint
from ..control.noise_stream import as_seeds, chain_noise_parameters, flight_seeds
from ..control.pid import CONTROL_LAYOUT, CONTROLLER_STATE_LABELS, N_XI, SETPOINT_LABELS, PIDController, unpack_control
from ..control.sensors import SensorChain, SensorLayout, specific_force
from ..errors import ParameterError
from ..loop.kernels import kernel_key, prepare
from ..loop.step import CLOSED_LOOP_STATE_LABELS, DISTURBANCE_LABELS, plant_rhs
from ..model.equations import N_PARAMS, N_STATES, STATE_LABELS, QuadModel
from ..model.frames import rotation_matrix
from ..model.params import PARAM_LAYOUT, QuadParams
from .outcomes import classify, default_settle_by
from .runner import DEFAULT_THETA_LIMIT, KindAdapter, describe_reference, kind_adapter, periods, substeps

__all__ = [
    "simulate_batch",
    "BatchResult",
    "metrics_monitor",
    "cascade_monitor",
    "METRICS",
    "CASCADE_METRICS",
    "CASCADE_MONITOR_LABELS",
    "METRIC_UNITS",
    "MONITOR_LABELS",
    "OUTPUTS",
    "DEFAULT_SETTLE_TOL",
    "batch_kernel",
]

#: The per-sample metrics of a :class:`BatchResult`.
METRICS: tuple[str, ...] = (
    "peak_attitude_error",
    "settling_time",
    "peak_rotor_speed",
    "time_saturated",
    "longest_saturation",
)
#: Units of :data:`METRICS`.
METRIC_UNITS: dict[str, str] = {
    "peak_attitude_error": "rad",
    "settling_time": "s",
    "peak_rotor_speed": "rad/s",
    "time_saturated": "s",
    "longest_saturation": "s",
    "rms_position_error": "m",
    "max_position_error": "m",
}
#: The monitor state folded along each flight: samples seen, the peak attitude error [rad],
#: the sample count after the last one out of tolerance, the peak rotor speed [rad/s], the
#: saturated samples, the current and the longest run of them.
MONITOR_LABELS: tuple[str, ...] = (
    "samples",
    "peak_att",
    "settle_after",
    "peak_w",
    "sat_samples",
    "sat_run",
    "sat_run_max",
)
#: The metrics a batch of cascade flights adds [m]: the RMS and the largest 3-D distance of the position
#: to the reference position over the samples (:func:`~symquad.sim.metrics.tracking_metrics` of the flight).
CASCADE_METRICS: tuple[str, ...] = ("rms_position_error", "max_position_error")
#: The cascade's monitor state (:func:`cascade_monitor`): samples seen, the peak squared tilt chord
#: ``(2 sin(tilt / 2))^2``, the peak yaw error [rad], then as :data:`MONITOR_LABELS` from the settling
#: count on, then the sum of the squared position errors [m^2] and the largest position error [m].
CASCADE_MONITOR_LABELS: tuple[str, ...] = (
    "samples",
    "peak_tilt_chord_sq",
    "peak_yaw",
    "settle_after",
    "peak_w",
    "sat_samples",
    "sat_run",
    "sat_run_max",
    "pos_err_sq",
    "pos_err_max",
)
#: What :func:`simulate_batch` keeps: the metrics only, or also the states every ``stride`` periods.
OUTPUTS: tuple[str, ...] = ("metrics", "trajectories")
#: Default tolerance of the settling time [rad] (1 deg).
DEFAULT_SETTLE_TOL = math.radians(1.0)
_ANGLES = tuple(STATE_LABELS.index(a) for a in ("phi", "theta", "psi"))
_REFS = tuple(SETPOINT_LABELS.index(a) for a in ("phi_ref", "theta_ref", "psi_ref"))
_THETA = STATE_LABELS.index("theta")
_XI = tuple(CLOSED_LOOP_STATE_LABELS.index(a) for a in CONTROLLER_STATE_LABELS)
_M = {name: i for i, name in enumerate(MONITOR_LABELS)}


def _max(a, b):
    """``max(a, b)`` as a comparison (C's ``?:``; ``fmax`` is a library call in the generated C)."""
    return ca.if_else(a > b, a, b)


def metrics_monitor(step: ca.Function) -> ca.Function:
    """The monitor of the metrics for the closed-loop ``step`` (``cl_step(xa, r, d, p, c) -> (xa_next, w, v_cmd)``).

    Parameters
    ----------
    step : casadi.Function
        The closed-loop step; its input and output sizes are taken from it.

    Returns
    -------
    casadi.Function
        ``metrics(m, xa, r, d, p, c, w, v_cmd, q) -> m_next`` (SX), ``m`` ordered as
        :data:`MONITOR_LABELS`, ``q = [settle_tol (rad), n (periods)]``; it observes one
        sample: the state ``xa`` and the command ``w``, ``v_cmd`` computed from it. The
        command at the final sample (``m[samples] = n``) would hold beyond the flight, so
        its saturation is not counted.

    Examples
    --------
    >>> from symquad.loop.step import closed_loop_functions
    >>> mon = metrics_monitor(closed_loop_functions("reset", 1, 1)["cl_step"])
    >>> mon.name_in()[:2], mon.size_out(0)
    (['m', 'xa'], (7, 1))
    """
    sym = [ca.SX.sym(step.name_in(i), step.size_in(i)) for i in range(step.n_in())]
    xa, r, c = sym[0], sym[1], sym[4]
    w, v = ca.SX.sym("w", step.size_out(1)), ca.SX.sym("v_cmd", step.size_out(2))
    m, q = ca.SX.sym("m", len(MONITOR_LABELS)), ca.SX.sym("q", 2)
    err = _attitude_error(xa, [r[j] for j in _REFS])
    ctl = unpack_control(c)
    nxt = _fold(m, err, ctl["mix"], ctl["w_max"], w, v, q)
    names = ["m", *step.name_in(), "w", "v_cmd", "q"]
    return ca.Function(
        "cl_metrics", [m, *sym, w, v, q], [ca.vertcat(*[nxt[n] for n in MONITOR_LABELS])], names, ["m_next"]
    )


def _attitude_error(xa: Any, refs: list) -> Any:
    """The largest ``|angle - setpoint|`` over roll, pitch and yaw (wrapped)."""
    e = [xa[i] - refs[j] for j, i in enumerate(_ANGLES)]
    # the yaw error wrapped to [-pi, pi] without trigonometry (the controller's atan2(sin, cos) up to rounding)
    e[2] = e[2] - 2 * math.pi * ca.floor(e[2] / (2 * math.pi) + 0.5)
    return _max(_max(ca.fabs(e[0]), ca.fabs(e[1])), ca.fabs(e[2]))


def _fold(m: Any, err: Any, mix: Any, w_max: Any, w: Any, v: Any, q: Any) -> dict[str, Any]:
    """The next monitor state of :data:`MONITOR_LABELS` at one sample, by label."""
    at = {name: m[i] for name, i in _M.items()}
    nxt = _fold_common(at, err > q[0], mix, w_max, w, v, q)
    nxt["peak_att"] = _max(at["peak_att"], err)
    return {name: nxt[name] for name in MONITOR_LABELS}


def _fold_common(at: dict[str, Any], out: Any, mix: Any, w_max: Any, w: Any, v: Any, q: Any) -> dict[str, Any]:
    """The monitor states both monitors fold, by label: ``at`` the current ones, ``out`` whether the
    sample's attitude error is beyond ``settle_tol``."""
    gamma = ca.mtimes(mix, v)
    gmax = w_max**2
    sat = functools.reduce(ca.logic_or, [ca.logic_or(gamma[i] < 0, gamma[i] > gmax) for i in range(gamma.numel())])
    k = at["samples"]
    sat = ca.logic_and(sat, k < q[1])
    run = ca.if_else(sat, at["sat_run"] + 1, 0)
    return {
        "samples": k + 1,
        "settle_after": ca.if_else(out, k + 1, at["settle_after"]),
        "peak_w": functools.reduce(_max, [at["peak_w"]] + [w[i] for i in range(w.numel())]),
        "sat_samples": at["sat_samples"] + sat,
        "sat_run": run,
        "sat_run_max": _max(at["sat_run_max"], run),
    }


def cascade_monitor(step: ca.Function, sensors: SensorLayout | None = None) -> ca.Function:
    """The lean monitor of a cascade's closed-loop ``step``: the metrics without evaluating the law again.

    It observes sample ``k`` through the state ``xa_k``, the next state ``xa_(k+1)`` (whose memory
    holds the thrust vector ``F`` the cascade commanded at sample ``k``: ``thrust_held`` of
    ``z_next``), the setpoint ``r_k`` and the command, and folds (:data:`CASCADE_MONITOR_LABELS`):

    * the **tilt error** at ``k``: the angle between the body z axis (from the true angles of
      ``x_k``) and the commanded thrust direction ``F / |F|``, folded as the squared chord
      ``|b_z - F/|F||^2 = (2 sin(tilt / 2))^2`` (exact for small angles, no inverse trigonometry);
    * the **yaw error** at ``k``: ``psi - yaw_ref`` wrapped to ``[-pi, pi]`` (the reference's heading,
      which is the attitude setpoint's Z-Y-X yaw);
    * the attitude error ``max(tilt, |yaw error|)`` against ``settle_tol`` for the settling time
      (``q = [settle_tol, n, (2 sin(settle_tol / 2))^2]``);
    * the peak rotor speed and the saturation as :func:`metrics_monitor`, and the sum of the squared
      distances ``|p - p_ref|^2`` and the largest distance.

    The only trigonometry is the sine and cosine of the three angles (the body z axis), the only
    roots two square roots. ``sensors`` is accepted for compatibility: the chain does not change
    what the monitor reads (the true state and the memory).

    Examples
    --------
    >>> from symquad.loop.step import closed_loop_functions
    >>> mon = cascade_monitor(closed_loop_functions("none", 1, 1, kind="cascade")["cl_step"])
    >>> mon.name_in()[:3], mon.size_out(0)
    (['m', 'xa', 'xa_next'], (10, 1))
    """
    sym = [ca.SX.sym(step.name_in(i), step.size_in(i)) for i in range(step.n_in())]
    xa, r, c = sym[0], sym[1], sym[4]
    xn = ca.SX.sym("xa_next", step.size_in(0))
    w, v = ca.SX.sym("w", step.size_out(1)), ca.SX.sym("v_cmd", step.size_out(2))
    m, q = ca.SX.sym("m", len(CASCADE_MONITOR_LABELS)), ca.SX.sym("q", 3)
    at = {name: m[i] for i, name in enumerate(CASCADE_MONITOR_LABELS)}
    n_k = len(CASCADE_VECTOR_LAYOUT)
    x, k = xa[:N_STATES], c[:n_k]
    held = CASCADE_STATE_LAYOUT.slice("thrust_held")
    F = xn[N_STATES + held.start : N_STATES + held.stop]
    b_z = rotation_matrix(x[6], x[7], x[8])[:, 2]
    chord2 = ca.sumsqr(b_z - F / ca.sqrt(ca.sumsqr(F)))
    e_yaw = x[8] - r[CASCADE_SETPOINT_LAYOUT.index("yaw_ref")]
    e_yaw = ca.fabs(e_yaw - 2 * math.pi * ca.floor(e_yaw / (2 * math.pi) + 0.5))
    out = ca.logic_or(chord2 > q[2], e_yaw > q[0])
    qk = CASCADE_VECTOR_LAYOUT.unpack(k)
    nxt = _fold_common(at, out, ca.reshape(qk["mix"], 4, 4), qk["w_max"], w, v, q)
    nxt["peak_tilt_chord_sq"] = _max(at["peak_tilt_chord_sq"], chord2)
    nxt["peak_yaw"] = _max(at["peak_yaw"], e_yaw)
    e2 = ca.sumsqr(x[0:3] - r[CASCADE_SETPOINT_LAYOUT.slice("position")])
    nxt["pos_err_sq"] = at["pos_err_sq"] + e2
    nxt["pos_err_max"] = _max(at["pos_err_max"], ca.sqrt(e2))
    names = ["m", step.name_in(0), "xa_next", *step.name_in()[1:], "w", "v_cmd", "q"]
    return ca.Function(
        "cl_cascade_metrics",
        [m, xa, xn, *sym[1:], w, v, q],
        [ca.vertcat(*[nxt[n] for n in CASCADE_MONITOR_LABELS])],
        names,
        ["m_next"],
    )


def _cascade_tilt(chord_sq: Any) -> Any:
    """The tilt angle [rad] of a squared chord ``|b_z - F/|F||^2`` of :func:`cascade_monitor`.

    Examples
    --------
    >>> round(float(_cascade_tilt((2 * np.sin(0.05)) ** 2)), 12)
    0.1
    """
    return 2.0 * np.arcsin(np.minimum(np.sqrt(np.asarray(chord_sq, dtype=float)) / 2.0, 1.0))


def batch_kernel(
    antiwindup: str,
    n_substeps: int = 1,
    *,
    backend: str = "auto",
    cache_dir: Any = None,
    sensors: SensorLayout | None = None,
    noise: bool = False,
    kind: str = "pid",
) -> tuple[CompiledBatch | InProcessBatch, str]:
    """The batch kernel of a closed loop (the PID's by default), built (and compiled or loaded) once per
    process (in the one cache of prepared code, :mod:`symquad.loop.kernels`).

    Parameters
    ----------
    antiwindup : str
        See :data:`symquad.control.pid.ANTIWINDUP`.
    n_substeps : int
        RK4 steps per controller period.
    backend : {"auto", "compiled", "casadi"}
        As for :func:`simulate_batch`.
    cache_dir : path-like, optional
        Cache of compiled code.
    sensors : SensorLayout, optional
        The sensor chain's structure (its ``cl_step`` takes the sensor errors ``n``).
    noise : bool
        Whether the driver draws ``n`` (else it is a held input).
    kind : {"pid", "cascade"}
        The control law (:data:`~symquad.loop.step.CONTROLLER_KINDS`); the cascade's kernel observes
        its flights with :func:`cascade_monitor`.

    Returns
    -------
    (kernel, backend)
        The kernel and the backend it runs on (``"auto"`` resolved).

    Raises
    ------
    CodegenError
        With ``backend="compiled"``, when compiling fails.
    """
    as_choice("backend", backend, ("auto", "compiled", "casadi"))
    key = kernel_key(
        "batch",
        antiwindup,
        as_int("n_substeps", n_substeps, minimum=1),
        kind=kind,
        backend=backend,
        cache_dir=cache_dir,
        sensors=sensors,
        noise=noise,
    )
    if key.kind == "cascade":
        return prepare(key, cascade_monitor)
    return prepare(key, metrics_monitor)


@dataclass(frozen=True, eq=False)
class BatchResult:
    """The outcome of :func:`simulate_batch`: one row per flight.

    Attributes
    ----------
    status : numpy.ndarray (N,) of str
        The outcome of each flight, one of :data:`~symquad.sim.outcomes.OUTCOMES` (criteria there;
        settled means within ``settle_tol`` over the last 10 % of the flight).
    t_diverged : numpy.ndarray (N,)
        When a stopped flight (``"diverged"``, ``"numerical_failure"``) stopped [s] (NaN otherwise).
    metrics : dict of str to numpy.ndarray (N,)
        :data:`METRICS` (units :data:`METRIC_UNITS`).
    final_state : numpy.ndarray (N, n_xa)
        The state at the last sample kept, order :data:`~symquad.loop.step.CLOSED_LOOP_STATE_LABELS`.
    period : float
        Controller period [s].
    dt : float
        RK4 step [s].
    n_periods : int
        Controller periods of a whole flight (its final sample is at ``n_periods * period``).
    time : numpy.ndarray or None
        Times of the kept trajectory samples [s].
    trajectories : numpy.ndarray (N, len(time), n_xa) or None
        The states every ``stride`` periods (NaN after a divergence).
    meta : dict
        How the batch ran (backend, threads, antiwindup, settle_tol, theta_limit; ``controller``,
        the law's kind; ``reference``, the moving reference the cascades flew as
        :func:`~symquad.sim.runner.describe_reference` gives it, None when each held its own).
    state_labels : tuple of str or None
        The labels of the columns of :attr:`final_state` (None: :data:`~symquad.loop.step.CLOSED_LOOP_STATE_LABELS`,
        the PID's); a cascade's are the plant's states then its memory
        (:data:`~symquad.control.cascade.CASCADE_STATE_LAYOUT`).
    """

    status: np.ndarray
    t_diverged: np.ndarray
    metrics: dict[str, np.ndarray]
    final_state: np.ndarray
    period: float
    dt: float
    n_periods: int
    time: np.ndarray | None = None
    trajectories: np.ndarray | None = field(default=None, repr=False)
    meta: dict[str, Any] = field(default_factory=dict)
    state_labels: tuple[str, ...] | None = None

    def __len__(self) -> int:
        return len(self.status)

    @property
    def completed(self) -> np.ndarray:
        """True where the flight reached its final time (was not stopped)."""
        return np.isnan(self.t_diverged)

    @property
    def ok(self) -> np.ndarray:
        """True where the flight reached its final time, as :attr:`completed` (kept for compatibility;
        ``status == "ok"`` is the flight that succeeded)."""
        return self.completed

    def columns(self) -> dict[str, np.ndarray]:
        """The flat table: ``status``, ``t_diverged``, the metrics, ``final_<state>`` per state.

        Examples
        --------
        >>> r = BatchResult(np.array(["ok"]), np.array([np.nan]), {"peak_rotor_speed": np.array([700.0])},
        ...                 np.zeros((1, 2)), 0.005, 0.005, 10)
        >>> list(r.columns())
        ['status', 't_diverged', 'peak_rotor_speed', 'final_x', 'final_y']
        """
        cols: dict[str, np.ndarray] = {"status": self.status, "t_diverged": self.t_diverged}
        cols.update(self.metrics)
        known = CLOSED_LOOP_STATE_LABELS if self.state_labels is None else tuple(self.state_labels)
        labels = known + tuple(f"xa{i}" for i in range(len(known), self.final_state.shape[1]))
        for j in range(self.final_state.shape[1]):
            cols[f"final_{labels[j]}"] = self.final_state[:, j]
        return cols


# ----- building the inputs -----------------------------------------------------------------
def _rows(name: str, value: Any, n: int, size: int, unit: str = "") -> np.ndarray:
    """``value`` as one shared row ``(size,)`` or ``n`` rows ``(n, size)``."""
    if np.ndim(value) <= 1:
        return as_vector(name, value, size, unit)
    rows = as_matrix(name, value, size, unit)
    if len(rows) != n:
        raise ParameterError(f"{name} must have one row per sample ({n}), got {len(rows)}")
    return rows


def _params_rows(params: Any, model: QuadModel, n: int) -> np.ndarray:
    if params is None:
        return model.p0
    if isinstance(params, QuadParams):
        return params.to_vector()
    if isinstance(params, (list, tuple)) and params and all(isinstance(p, QuadParams) for p in params):
        if len(params) != n:
            raise ParameterError(f"params must be one QuadParams or one per sample ({n}), got {len(params)}")
        return np.array([p.to_vector() for p in params])
    rows = _rows("params", params, n, N_PARAMS)
    block = np.atleast_2d(rows)
    for label in ("mass", "Ixx", "Iyy", "Izz", "k", "b", "gravity"):
        col = block[:, PARAM_LAYOUT.index(label)]
        if np.any(col <= 0):
            bad = int(np.flatnonzero(col <= 0)[0])
            raise ParameterError(
                f"params[{bad}] has {label} = {col[bad]!r}; it must be > 0 (rows as QuadParams.to_vector gives them)"
            )
    return rows


def _controller_rows(controller: PIDController, controller_params: Any, gains: Any, n: int) -> np.ndarray:
    """The controller vectors: the controller's, designed for other parameters, other gains."""
    if controller_params is None:
        c = controller.vector()
    elif isinstance(controller_params, QuadParams):
        c = replace(controller, params=controller_params).vector()
    elif isinstance(controller_params, (list, tuple)) and all(isinstance(p, QuadParams) for p in controller_params):
        if len(controller_params) != n:
            raise ParameterError(
                f"controller_params must be one QuadParams or one per sample ({n}), got {len(controller_params)}"
            )
        vectors: dict[QuadParams, np.ndarray] = {}
        for p in controller_params:
            if p not in vectors:
                vectors[p] = replace(controller, params=p).vector()
        c = np.array([vectors[p] for p in controller_params])
    else:
        raise ParameterError(
            f"controller_params must be None, a QuadParams or a list of them, got {type(controller_params).__name__}"
        )
    if gains is not None:
        g = _rows("gains", gains, n, 3)
        if np.any(g < 0):
            raise ParameterError(f"gains must be >= 0 (Kd, Kp, Ki), got a minimum of {g.min()!r}")
        if c.ndim == 1 and g.ndim == 2:
            c = np.tile(c, (n, 1))
        c = c.copy()
        c[..., CONTROL_LAYOUT.slice("gains")] = g
    return c


def simulate_batch(
    model: QuadModel,
    controller: PIDController | CascadeController | Sequence[CascadeController],
    x0: Any,
    t_final: float = 10.0,
    *,
    params: Any = None,
    controller_params: Any = None,
    gains: Any = None,
    disturbances: Any = None,
    outputs: str = "metrics",
    stride: int = 1,
    dt: float | None = None,
    backend: str = "auto",
    cache_dir: Any = None,
    threads: int | None = None,
    settle_tol: float = DEFAULT_SETTLE_TOL,
    theta_limit: float = DEFAULT_THETA_LIMIT,
    xi0: Any = None,
    progress: Callable[[int], None] | None = None,
    sensors: Any = None,
    seed: Any = 0,
) -> BatchResult:
    """Simulate ``N`` closed-loop flights, each with its own state, parameters, gains and disturbance.

    Parameters
    ----------
    model : QuadModel
        The plant (its bound parameters unless ``params`` is given).
    controller : PIDController, CascadeController or sequence of N CascadeController
        The controller: its anti-windup, period, setpoints (constant) and, unless
        ``controller_params`` or ``gains`` say otherwise, its vector. A cascade
        (:mod:`symquad.control.cascade`), one for all or one per flight (gains, loop gains, outer
        ratio, design parameters may differ; one period), holds each flight's start (reference
        None) or its :class:`~symquad.control.missions.HoldPoint`, or flies one moving reference
        shared by all flights (a trajectory or mission; controllers with different moving references
        are refused). Its flights are judged by :func:`cascade_monitor` (tilt and yaw error) and
        get :data:`CASCADE_METRICS`.
    x0 : array_like (N, 12)
        Initial states (m, m/s, rad, rad/s); the number of flights is its number of rows.
    t_final : float
        Duration [s], rounded up to whole controller periods.
    params : QuadParams, sequence of N QuadParams, or array (N, 25), optional
        The plant parameters of each flight (rows as :meth:`QuadParams.to_vector`).
    controller_params : QuadParams or sequence of N QuadParams, optional
        The parameters the controller is designed for (default: the controller's own, so a
        drawn plant flies with the nominal controller: parameter mismatch).
    gains : 3 floats or array (N, 3), optional
        ``(Kd, Kp, Ki)`` of each flight (default: the controller's). Only these three entries
        of the controller vector change (the back-calculation tracking time stays). For a cascade:
        a :class:`~symquad.control.cascade.CascadeGains` or a ``[cascade]`` table (over each flight's
        controller's gains), or a sequence of N of them.
    disturbances : 6 floats or array (N, 6), optional
        Constant inertial force [N] and body torque [N m] per flight (default none): a wind force
        per flight is its first three columns.
    outputs : {"metrics", "trajectories"}
        Keep only the per-flight metrics, or also the states every ``stride`` periods.
    stride : int
        Controller periods between kept states (``outputs="trajectories"``).
    dt : float, optional
        RK4 step [s], a whole fraction of the controller period (default: the period).
    backend : {"auto", "compiled", "casadi"}
        Compiled C (``"auto"`` falls back to CasADi's virtual machine with a warning).
    cache_dir : path-like, optional
        Cache of compiled code.
    threads : int, optional
        Threads running flights at once (default: every core this process may use).
    settle_tol : float
        Tolerance of the settling time [rad].
    theta_limit : float
        ``|theta|`` [rad] at which a flight stops as diverged, in (0, pi/2].
    xi0 : array_like, optional
        Initial integrator states (zeros); a cascade's whole memory ``z`` (default each flight's
        :meth:`~symquad.control.cascade.CascadeController.initial_memory`).
    progress : callable, optional
        Called with the number of flights of each finished block.
    sensors : SensorChain or sequence of N SensorChain, optional
        The sensor chain of every flight or of each (one layout); None: the idealised loop.
    seed : int or sequence of N int
        The noise seed of the batch (flight ``i`` draws with ``flight_seeds(seed, N)[i]``), or
        each flight's own seed, in ``[0, 2^64)``; used only by a chain with random errors.

    Returns
    -------
    BatchResult

    Raises
    ------
    ParameterError
        On a bad argument (the message names it). A flight whose generated step reports a
        failure is not an error: its status is ``"numerical_failure"``.

    Examples
    --------
    >>> from symquad import build_model, presets
    >>> from symquad.control.pid import pid_controller
    >>> m = build_model(presets.gibiansky())
    >>> x0 = np.zeros((2, 12)); x0[:, 2] = 10.0; x0[:, 9] = [0.5, 1.0]   # two roll-rate kicks [rad/s]
    >>> res = simulate_batch(m, pid_controller(m.params), x0, 3.0, gains=[[4, 3, 5.5], [1, 3, 0]],
    ...                      backend="casadi")
    >>> res.status.tolist(), bool(res.metrics["peak_attitude_error"][1] > res.metrics["peak_attitude_error"][0])
    (['ok', 'not_settled'], True)

    Two cascades holding their start against a wind force of 0.2 N, the second without velocity
    integrators (its offset is ``F / (m vel_p pos_p)`` = 0.72 m):

    >>> from symquad.control.cascade import cascade_controller
    >>> x0 = np.zeros((2, 12)); x0[:, 2] = 10.0
    >>> res = simulate_batch(m, cascade_controller(m.params), x0, 20.0, gains=[{}, {"vel_i": {"xy": 0.0}}],
    ...                      disturbances=[[0.2, 0, 0, 0, 0, 0]] * 2, backend="casadi")
    >>> res.final_state[:, 0].round(2).tolist(), res.metrics["max_position_error"].round(1).tolist()
    ([0.0, 0.72], [0.3, 0.7])

    Two cascades flying one circle (its setpoints sampled once, a table the driver reads by period),
    the second 20 % heavier than the controller thinks (it sags 2 cm at first):

    >>> from symquad.control.missions import Circle
    >>> ctl = cascade_controller(m.params, reference=Circle(radius=2.0, speed=1.0))
    >>> x0 = np.zeros((2, 12)); x0[:, 0] = 2.0; x0[:, 2] = 10.0
    >>> res = simulate_batch(m, ctl, x0, 2.0, params=[m.params, m.params.replace(mass=1.2 * m.params.mass)],
    ...                      backend="casadi")
    >>> res.meta["reference"]["type"], res.final_state[:, 2].round(2).tolist()
    ('Circle', [10.0, 9.98])
    """
    if not isinstance(model, QuadModel):
        raise ParameterError(f"model must be a QuadModel, got {type(model).__name__}")
    cascade = isinstance(controller, CascadeController) or (
        isinstance(controller, (list, tuple)) and bool(controller) and isinstance(controller[0], CascadeController)
    )
    pid = controller if isinstance(controller, PIDController) else None
    if not cascade and pid is None:
        raise ParameterError(
            "controller must be a PIDController, a CascadeController or a sequence of CascadeControllers, "
            f"got {type(controller).__name__}"
        )
    if pid is not None and (callable(pid.setpoint) or callable(pid.altitude)):
        raise ParameterError(
            "simulate_batch holds the setpoints constant: the controller's setpoint and altitude "
            "must not be functions of time (use simulate for those)"
        )
    as_choice("outputs", outputs, OUTPUTS)
    as_choice("backend", backend, ("auto", "compiled", "casadi"))
    x0 = np.atleast_2d(as_matrix("x0", x0, N_STATES, "m, m/s, rad, rad/s"))
    n = len(x0)
    t_final = as_positive("t_final", t_final, "s")
    theta_limit = as_positive("theta_limit", theta_limit, "rad")
    if theta_limit > math.pi / 2:
        raise ParameterError(f"theta_limit must be in (0, pi/2] rad, got {theta_limit!r}")
    high = np.flatnonzero(np.abs(x0[:, _THETA]) >= theta_limit)
    if len(high):
        raise ParameterError(
            f"x0[{high[0]}] has |theta| = {abs(x0[high[0], _THETA]):.4g} rad, at or beyond "
            f"theta_limit {theta_limit:.4g} rad"
        )
    settle_tol = as_positive("settle_tol", settle_tol, "rad")
    threads = default_threads() if threads is None else as_int("threads", threads, minimum=1)
    ctls = _cascade_rows(controller, n, controller_params, gains) if cascade else None
    base: Any = pid if ctls is None else ctls[0]
    law = kind_adapter(base)
    period = base.period
    n_sub = substeps(period, dt)
    n_per = periods(t_final, period)
    moving = ctls is not None and _moves(ctls[0].reference)
    if moving:  # one shared table of the mission's setpoints, bounded before any work
        check_memory(
            "t_final",
            t_final,
            8.0 * (n_per + 1) * len(CASCADE_SETPOINT_LAYOUT),
            f"a setpoint table of {n_per + 1:.3g} periods at {period:g} s; shorten t_final",
        )
    table = None if ctls is None or not moving else _shared_table(ctls, period * np.arange(n_per + 1))
    chains = _chains(sensors, n, period)
    lay = None if chains is None else chains[0].layout() or SensorLayout()
    noisy = chains is not None and any(
        ch.gyro_noise or ch.gyro_bias_walk or ch.accel_noise or ch.heading_noise for ch in chains
    )
    kernel, used = batch_kernel(
        law.antiwindup(base), n_sub, backend=backend, cache_dir=cache_dir, sensors=lay, noise=noisy, kind=law.kind
    )

    p = _params_rows(params, model, n)
    d = (
        np.zeros(len(DISTURBANCE_LABELS))
        if disturbances is None
        else _rows("disturbances", disturbances, n, len(DISTURBANCE_LABELS), "N, N m")
    )
    xa0 = np.zeros((n, kernel.nx))
    xa0[:, :N_STATES] = x0
    if pid is not None:
        c = _controller_rows(pid, controller_params, gains, n)
        r = pid.setpoints([0.0], z0=0.0)[0]
        if pid.altitude is None:  # the altitude setpoint is each flight's initial altitude
            r = np.tile(r, (n, 1))
            r[:, SETPOINT_LABELS.index("z_ref")] = x0[:, STATE_LABELS.index("z")]
        xa0[:, list(_XI)] = 0.0 if xi0 is None else as_vector("xi0", xi0, N_XI)
    elif ctls is not None:  # each flight's vector k, its held setpoint (its start, or the HoldPoint), its memory
        vectors: dict[int, np.ndarray] = {}  # by identity: a reference with arrays does not hash
        for ctl in ctls:
            if id(ctl) not in vectors:
                vectors[id(ctl)] = ctl.vector()
        c = np.array([vectors[id(ctl)] for ctl in ctls])
        if table is not None:  # the mission sampled at the controller instants, one table for all
            r = table[0]
        else:
            r = np.array([ctl.setpoints([0.0], x0=x0[i])[0] for i, ctl in enumerate(ctls)])
        mem = slice(N_STATES, N_STATES + law.n_memory)
        xa0[:, mem] = [law.memory0(ctl, x0[i], xi0) for i, ctl in enumerate(ctls)]
    held: list[Any] = [r, d, p, c]
    noise_kw: dict[str, Any] = {}
    if chains is not None and lay is not None:
        c, xa0, err = _sensor_rows(law, base, chains, lay, c, xa0, np.atleast_2d(r), d, p, n, period)
        held = [r, d, p, c] + ([] if noisy else [err])
        if noisy:
            noise_kw = dict(noise=err, seeds=_flight_seed_rows(seed, n))
    stride_ = None
    if outputs == "trajectories":
        stride_ = as_int("stride", stride, minimum=1)
        check_memory(
            "outputs",
            outputs,
            8.0 * n * (n_per // stride_ + 1) * kernel.nx,
            f"{n} trajectories of {n_per // stride_ + 1} samples; take a larger stride or fewer flights",
        )
    m0 = np.zeros(len(MONITOR_LABELS if ctls is None else CASCADE_MONITOR_LABELS))
    q = [settle_tol, n_per] + ([] if ctls is None else [(2.0 * math.sin(settle_tol / 2.0)) ** 2])
    if table is not None:
        held[0] = None  # the driver reads the setpoint of period k from the table
        noise_kw["table"] = table
    job = kernel.job(
        xa0,
        held,
        m0,
        q,
        n_per,
        guard_index=_THETA,
        guard_limit=theta_limit,
        stride=stride_,
        **noise_kw,
    )
    kernel.run(job, threads=threads, progress=progress)
    return _assemble(
        kernel,
        job,
        period,
        period / n_sub,
        n_per,
        stride_,
        {
            "backend": used,
            "threads": threads,
            "controller": law.kind,
            "antiwindup": law.antiwindup(base),
            "settle_tol": settle_tol,
            "theta_limit": theta_limit,
            "sensors": None if chains is None else [ch.to_dict() for ch in dict.fromkeys(chains)],
            "noise": bool(noise_kw.get("seeds") is not None),
            "reference": describe_reference(ctls[0].reference, x0[0]) if ctls is not None and moving else None,
        },
        None if ctls is None else STATE_LABELS + law.memory_labels + (() if lay is None else tuple(lay.state_labels())),
    )


def _cascade_rows(controller: Any, n: int, controller_params: Any, gains: Any) -> list[CascadeController]:
    """The cascade of each flight: one or N controllers, designed for other parameters, other gains."""
    ctls = [controller] * n if isinstance(controller, CascadeController) else list(controller)
    if len(ctls) != n or not all(isinstance(c, CascadeController) for c in ctls):
        raise ParameterError(
            f"controller must be one CascadeController or one per flight ({n}), got {len(ctls)} "
            f"({', '.join(sorted({type(c).__name__ for c in ctls}))})"
        )
    periods_ = sorted({c.period for c in ctls})
    if len(periods_) > 1:
        raise ParameterError(f"the cascades of one batch must share one period, got periods {periods_} s")
    moving = [i for i, ctl in enumerate(ctls) if _moves(ctl.reference)]
    if moving and len(moving) < n:
        _refuse_references(ctls, moving[0], next(i for i in range(n) if not _moves(ctls[i].reference)))
    if controller_params is not None:
        if isinstance(controller_params, QuadParams):
            designs = [controller_params] * n
        elif isinstance(controller_params, (list, tuple)) and all(isinstance(p, QuadParams) for p in controller_params):
            designs = list(controller_params)
        else:
            raise ParameterError(
                "controller_params must be None, a QuadParams or a list of them, "
                f"got {type(controller_params).__name__}"
            )
        if len(designs) != n:
            raise ParameterError(
                f"controller_params must be one QuadParams or one per flight ({n}), got {len(designs)}"
            )
        ctls = _each(ctls, designs, "params")
    if gains is not None:
        table = isinstance(gains, (CascadeGains, dict))
        rows = [gains] * n if table else list(gains) if isinstance(gains, (list, tuple)) else None
        if rows is None or len(rows) != n or not all(isinstance(g, (CascadeGains, dict)) for g in rows):
            raise ParameterError(
                "gains of a cascade batch must be a CascadeGains or a [cascade] table, or one per flight "
                f"({n}), got {type(gains).__name__}"
            )
        ctls = _each(ctls, rows, "gains")
    return ctls


def _moves(reference: Any) -> bool:
    """Whether a cascade's reference moves (a trajectory; None and a HoldPoint hold)."""
    return reference is not None and not isinstance(reference, HoldPoint)


def _refuse_references(ctls: list[CascadeController], i: int, j: int) -> None:
    raise ParameterError(
        "the flights of a batch share one moving reference (a mission sampled once for all): flight "
        f"{i} flies {ctls[i].reference!r}, flight {j} {ctls[j].reference!r} "
        "(hold references, None or HoldPoint, may differ per flight)"
    )


def _shared_table(ctls: list[CascadeController], times: np.ndarray) -> np.ndarray:
    """The setpoints of the flights' one moving reference at ``times``: each distinct reference object is
    sampled, and they must give the same table (equal trajectories built twice are the same)."""
    tables: dict[int, np.ndarray] = {}
    first = None
    for i, ctl in enumerate(ctls):
        key = id(ctl.reference)
        if key not in tables:
            tables[key] = ctl.setpoints(times)
            if first is None:
                first = i
            elif not np.array_equal(tables[key], tables[id(ctls[first].reference)]):
                _refuse_references(ctls, first, i)
    return tables[id(ctls[0].reference)]


def _each(ctls: list[CascadeController], values: list, name: str) -> list[CascadeController]:
    """Each controller with ``name`` replaced by its value (one replacement per distinct pair)."""
    done: dict[tuple, CascadeController] = {}
    out = []
    for ctl, v in zip(ctls, values, strict=True):
        key = (id(ctl), id(v))
        if key not in done:
            done[key] = ctl.replace(**{name: v})
        out.append(done[key])
    return out


def _chains(sensors: Any, n: int, period: float) -> list[SensorChain] | None:
    """The chain of each flight (None: the idealised loop), one layout, checked against the period."""
    if sensors is None:
        return None
    chains = (
        [sensors] * n
        if isinstance(sensors, SensorChain)
        else list(sensors)
        if isinstance(sensors, (list, tuple))
        else None
    )
    if chains is None or not all(isinstance(ch, SensorChain) for ch in chains):
        raise ParameterError(f"sensors must be a SensorChain or a list of them, got {type(sensors).__name__}")
    if len(chains) != n:
        raise ParameterError(f"sensors must be one SensorChain or one per flight ({n}), got {len(chains)}")
    layouts = {ch.layout() or SensorLayout() for ch in chains}
    if len(layouts) > 1:
        shown = sorted(map(str, layouts))
        raise ParameterError(f"sensors of one batch must share one structure (filters, estimator), got {shown}")
    for ch in dict.fromkeys(chains):
        ch.check_rate(period)
    if all(ch.layout() is None for ch in chains):
        return None  # the idealised chain: the paper's loop
    return chains


def _flight_seed_rows(seed: Any, n: int) -> np.ndarray:
    if np.ndim(seed) == 0:
        return flight_seeds(seed, n)
    return as_seeds("seed", seed, n)


def _sensor_rows(
    law: KindAdapter,
    controller: Any,
    chains: list[SensorChain],
    lay: SensorLayout,
    c: np.ndarray,
    xa0: np.ndarray,
    r: np.ndarray,
    d: np.ndarray,
    p: np.ndarray,
    n: int,
    period: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Controller rows with ``s``, initial states with the sensor states, and the error rows
    (``(bias, white, walk)`` per flight for a drawn ``n``, the bias alone for a held one)."""
    c_rows = np.atleast_2d(c)
    if len(c_rows) == 1:
        c_rows = np.repeat(c_rows, n, axis=0)
    s = np.array([ch.vector(period) for ch in chains])
    c_out = np.concatenate([c_rows, s], axis=1)
    p_rows, d_rows, r_rows = (np.broadcast_to(np.atleast_2d(a), (n, np.shape(a)[-1])) for a in (p, d, r))
    n_base = xa0.shape[1] - lay.n_states
    x_out = xa0.copy()
    for i, ch in enumerate(chains):
        x = xa0[i, :N_STATES]
        f0 = np.zeros(3)
        if lay.estimator == "complementary":  # the accelerometer's first sample: under the first command
            xd = ca.DM(x)
            mem = ca.DM(xa0[i, N_STATES : N_STATES + law.n_memory])
            w0 = law.call(controller, xd, mem, r_rows[i], c_rows[i])
            acc = plant_rhs(xd, w0["w"], ca.DM(p_rows[i]), ca.DM(d_rows[i]))
            f0 = np.array(ca.evalf(specific_force(xd, acc, p_rows[i][PARAM_LAYOUT.index("gravity")]))).ravel()
        x_out[i, n_base:] = ch.initial_state(lay, x, f0, period)
    par = np.array([chain_noise_parameters(ch, period) for ch in chains])
    noisy = bool(np.any(par[:, lay.n_noise :]))
    err = par if noisy else par[:, : lay.n_noise]
    return c_out, x_out, err


def _stops(kernel, job, theta_limit: float) -> np.ndarray:
    """How each flight ended (:data:`~symquad.sim.outcomes.STOPS`): a stopped flight's next step is
    evaluated once more from its last good state to tell a ``|theta|`` stop from a non-finite number."""
    stops = np.full(len(job.status), "", dtype=object)
    stops[job.status >= 2] = "non_finite"  # the generated step (or the monitor) reported a failure
    for i in np.flatnonzero(job.status == 1):
        args = [inp[i] if np.ndim(inp) == 2 else inp for inp in job.inputs]
        if kernel.noise_input is not None:  # the errors of the period it stopped in
            args[kernel.noise_input - 1] = kernel.noise_of(job, i)[job.steps[i]]
        if job.table is not None and kernel.table_input is not None:  # the setpoint of that period
            args[kernel.table_input - 1] = job.table[job.steps[i]]
        try:
            outs = [np.array(o, dtype=float).ravel() for o in kernel.step(job.x_final[i], *args)]
        except RuntimeError:
            stops[i] = "non_finite"
            continue
        finite = all(np.all(np.isfinite(o)) for o in outs)
        stops[i] = "theta_limit" if finite and abs(outs[0][_THETA]) >= theta_limit else "non_finite"
    return stops


def _assemble(
    kernel,
    job,
    period: float,
    dt: float,
    n_per: int,
    stride: int | None,
    meta: dict,
    state_labels: tuple[str, ...] | None = None,
) -> BatchResult:
    """Per-flight metrics from the monitor states, as :func:`simulate` would report them (a cascade's
    monitor, :data:`CASCADE_MONITOR_LABELS`: its attitude error, and :data:`CASCADE_METRICS`)."""
    ok = job.status == 0
    labels = MONITOR_LABELS if job.m_final.shape[1] == len(MONITOR_LABELS) else CASCADE_MONITOR_LABELS
    mon = {name: job.m_final[:, i] for i, name in enumerate(labels)}
    if "peak_att" not in mon:  # the cascade's: the larger of the peak tilt and the peak yaw error
        mon["peak_att"] = np.maximum(_cascade_tilt(mon["peak_tilt_chord_sq"]), mon["peak_yaw"])
    settle = mon["settle_after"] * period
    settle[~ok | (mon["settle_after"] > n_per)] = np.inf
    metrics = {
        "peak_attitude_error": mon["peak_att"].copy(),
        "settling_time": settle,
        "peak_rotor_speed": mon["peak_w"].copy(),
        "time_saturated": mon["sat_samples"] * period,
        "longest_saturation": mon["sat_run_max"] * period,
    }
    if "pos_err_sq" in mon:
        metrics["rms_position_error"] = np.sqrt(mon["pos_err_sq"] / np.maximum(mon["samples"], 1))
        metrics["max_position_error"] = mon["pos_err_max"].copy()
    t_div = np.where(ok, np.nan, (job.steps + 1) * period)
    stops = _stops(kernel, job, meta["theta_limit"])
    by = default_settle_by(0.0, n_per * period)
    status = classify(stops, metrics["peak_attitude_error"], settle, metrics["longest_saturation"], settle_by=by)
    time = None if stride is None else period * stride * np.arange(job.trajectories.shape[1])
    return BatchResult(
        status, t_div, metrics, job.x_final, period, dt, n_per, time, job.trajectories, meta, state_labels
    )
