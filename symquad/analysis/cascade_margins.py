"""The cascade's margins at every level: its exact linearisation, each loop broken, bandwidths, separations, validation.

The whole flight controller (:mod:`symquad.control.cascade`) flies in the one symbolic closed
loop (:func:`symquad.loop.step.period_map`, kind ``"cascade"``: plant, zero-order hold, the
cascade with its memory as implemented, the period). Every signal between two levels is a break
point, :data:`CASCADE_POINTS`:

* ``rate_sp_<roll|pitch|yaw>``: the body-rate setpoint, the output of the attitude loop (the
  loop broken there is the **attitude** loop, the rate loop closed inside it);
* ``att_sp_<roll|pitch|yaw>``: the attitude setpoint (roll and pitch: the tilt of the thrust
  direction; yaw: the heading setpoint, which the reference gives: **not a loop**);
* ``acc_sp_<x|y|z>``: the acceleration setpoint, the output of the **velocity** loop;
* ``vel_sp_<x|y|z>``: the velocity setpoint, the output of the **position** loop;
* ``thrust``: the collective thrust (the vertical velocity loop);
* ``tau_phi``, ``tau_theta``, ``tau_psi``: the torques, the output of the **rate** loop;
* ``w1`` .. ``w4``: the rotor speeds.

Broken at one of them, the plant side receives an external signal ``u`` in place of the
cascade's value (held over the period), every other loop stays closed, and the cascade's value
``y`` is the return: ``L = -C (zI - A)^-1 B`` from the exact Jacobians of one period at the
operating point (:func:`cascade_loop`; ``sampled=False``: the same cascade acting continuously).
Each loop is measured by the margin engine (:func:`symquad.analysis.margins.loop_margins`), its
**bandwidth** is the -3 dB frequency of ``T = L / (1 + L)`` (:func:`loop_bandwidth`) and its
**crossover** the highest gain crossover; the **separation** of two consecutive levels is the
ratio of their bandwidths, per axis (rate/att for roll, pitch, yaw; att/vel for x (pitch) and
y (roll); vel/pos for x, y, z).

**Operating points.** Hover (the reference hover at 10 m by default) or a constant-velocity trim
(:func:`symquad.model.operating_point.trim`): the reference then moves at the trim's velocity
(position ``p0 + v t``, velocity feed-forward ``v``), so the errors are zero and the cascade's
memory holds what the trim needs beyond the feed-forward (the velocity integrators the rest of
the acceleration the trim's thrust vector asks for, the rate integrators any trim torque):
:func:`cascade_trim`. The linearisation is the same at every instant of that flight (the loop
is invariant under translation).

**Multi-rate** (``outer_ratio = N > 1``): the outer loops run every ``N`` periods, so one period
is not the same map at every sample. The loops broken at the outer break points
(:data:`~symquad.control.cascade.OUTER_BREAK_POINTS`: attitude setpoint roll and pitch, acceleration
and velocity setpoints, thrust: the signals the outer rate samples and holds) are the exact
lifted loops over ``N`` periods (sample time ``N period``, the signal held over the ``N``
periods, as the cascade holds it). A loop broken at an inner point (rate setpoint, torques,
rotors) runs at the fast rate against a periodically varying outer loop: it has no SISO
transfer function, and asking for it is a :class:`~symquad.errors.ParameterError`. The
continuous loops are the single-rate cascade's acting continuously (the reference the sampled
figures erode from).

**Validation** (:func:`analyze_cascade` with ``validate``): the gain margins of each loop at
:data:`~symquad.control.cascade.CASCADE_BREAK_POINTS` found again on the nonlinear flight: the
cascade's loop-gain factor at the break point (``loop_gain_<name>`` of its vector ``k``: the same
compiled closed loop, only the vector changes) is bisected for the boundary where a small kick
stops decaying (:func:`symquad.analysis.validation.boundary_by_bisection`; the envelope is
measured until the kicked state leaves :data:`GROWTH_WINDOW` kicks, before a limit bounds it).
The factor scales the whole signal; where the signal's trim value is not zero the flights offset
it through the reference's feed-forward (velocity and acceleration setpoints), so that the
factor scales the deviation from the trim as the linear margin does. The thrust and a tilted
attitude setpoint have no such offset: their flights scale the trim too and are reported as
such (:attr:`CascadeValidation.factor_on`). The torque and rotor loops and the delay margins are
not flown: the cascade's loop has no actuator path (loop-gain factors there, delay line) yet.

:meth:`CascadeMargins.to_dict` is the JSON of ``symquad margins --controller cascade``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import casadi as ca
import control
import numpy as np
from scipy.optimize import brentq

from .._checks import as_int
from .._version import __version__
from ..control.cascade import (
    CASCADE_BREAK_POINTS,
    CASCADE_SETPOINT_LAYOUT,
    CASCADE_STATE_LAYOUT,
    CASCADE_VECTOR_LAYOUT,
    OUTER_BREAK_POINTS,
    CascadeController,
    CascadeGains,
)
from ..control.missions import Trajectory
from ..control.sensors import N_S, SensorChain, SensorLayout
from ..errors import ParameterError
from ..loop.actuator import BREAK_POINTS
from ..loop.step import DISTURBANCE_LABELS, period_map, sensor_layout, sensor_rest_state
from ..model.axes import AXES
from ..model.equations import N_PARAMS, N_STATES, STATE_LABELS, QuadModel
from ..model.frames import rotation_matrix
from ..model.operating_point import OperatingPoint, reference_hover
from ..model.params import QuadParams
from .flown import MultiloopMargins
from .margins import (
    LoopMargins,
    disk_margin,
    frequency_grid,
    frequency_response,
    loop_margins,
    structural_core,
)
from .validation import boundary_by_bisection, growth_rate

__all__ = [
    "CASCADE_POINTS",
    "CASCADE_LEVELS",
    "CASCADE_MULTILOOPS",
    "LOOP_LEVELS",
    "SEPARATIONS",
    "CascadePointMargins",
    "CascadeValidation",
    "CascadeMargins",
    "analyze_cascade",
    "cascade_loop",
    "cascade_trim",
    "linearize_cascade",
    "period_jacobians",
    "loop_bandwidth",
    "point_level",
    "FLIGHT_SECONDS",
    "GROWTH_WINDOW",
]

#: Every signal of the cascade's loop where it can be broken: the signals between its levels
#: (:data:`~symquad.control.cascade.CASCADE_BREAK_POINTS`), then the torques and rotor speeds
#: (:data:`~symquad.loop.actuator.BREAK_POINTS`).
CASCADE_POINTS: tuple[str, ...] = CASCADE_BREAK_POINTS + BREAK_POINTS
#: The levels of :data:`CASCADE_POINTS` (the ``<level>`` of ``<level>_<axis>``), outer to inner last.
CASCADE_LEVELS: tuple[str, ...] = ("vel_sp", "acc_sp", "att_sp", "rate_sp", "thrust", "torque", "rotor")
#: The loop each bandwidth belongs to and the break points that open it, by axis: the rate loop
#: opened at the torques, the attitude loop at the rate setpoint, the velocity loop at the
#: acceleration setpoint, the position loop at the velocity setpoint.
LOOP_LEVELS: dict[str, dict[str, str]] = {
    "rate": {a.name: a.torque for a in AXES},
    "att": {a.name: f"rate_sp_{a.name}" for a in AXES},
    "vel": {a: f"acc_sp_{a}" for a in "xyz"},
    "pos": {a: f"vel_sp_{a}" for a in "xyz"},
}
#: The separations reported: ``(name, inner loop, outer loop, {axis: (inner axis, outer axis)})``;
#: the horizontal velocity loop acts through the attitude (x through pitch, y through roll).
SEPARATIONS: tuple[tuple[str, str, str, dict[str, tuple[str, str]]], ...] = (
    ("rate/att", "rate", "att", {a: (a, a) for a in ("roll", "pitch", "yaw")}),
    ("att/vel", "att", "vel", {"x": ("pitch", "x"), "y": ("roll", "y")}),
    ("vel/pos", "vel", "pos", {a: (a, a) for a in "xyz"}),
)
#: The multiloop break sets: all rotors, all torques.
CASCADE_MULTILOOPS: tuple[tuple[str, ...], ...] = (("w1", "w2", "w3", "w4"), tuple(a.torque for a in AXES))

_AXIS_OF_TORQUE = {a.torque: a.name for a in AXES}
_N_Z = len(CASCADE_STATE_LAYOUT)


def point_level(at: str) -> tuple[str, str | None]:
    """``(level, axis)`` of a break point of :data:`CASCADE_POINTS`.

    Examples
    --------
    >>> point_level("acc_sp_x"), point_level("tau_psi"), point_level("thrust"), point_level("w3")
    (('acc_sp', 'x'), ('torque', 'yaw'), ('thrust', 'z'), ('rotor', None))
    """
    if at not in CASCADE_POINTS:
        raise ParameterError(f"at must be one of {', '.join(CASCADE_POINTS)}; got {at!r}")
    if at == "thrust":
        return "thrust", "z"
    if at in _AXIS_OF_TORQUE:
        return "torque", _AXIS_OF_TORQUE[at]
    if at in BREAK_POINTS:
        return "rotor", None
    level, _, axis = at.rpartition("_")
    return level, axis


def _points(at: str | Sequence[str]) -> tuple[str, ...]:
    pts = (at,) if isinstance(at, str) else tuple(at)
    if not pts:
        raise ParameterError(f"at must name one or more of {', '.join(CASCADE_POINTS)}; got none")
    for p in pts:
        point_level(p)
    if len(set(pts)) != len(pts):
        raise ParameterError(f"at names a signal twice: {list(pts)}")
    return pts


# ----- the operating point ---------------------------------------------------------------------
class _Steady(Trajectory):
    """The reference of a trim: from ``start`` at the constant ``velocity``, heading ``yaw``; the
    velocity and acceleration feed-forward ``velocity + vel_offset`` and ``acc_offset``."""

    def __init__(self, start: Any, velocity: Any, yaw: float, vel_offset: Any = None, acc_offset: Any = None):
        self.start, self.velocity, self.yaw = np.array(start, float), np.array(velocity, float), float(yaw)
        self.vel_offset = np.zeros(3) if vel_offset is None else np.array(vel_offset, float)
        self.acc_offset = np.zeros(3) if acc_offset is None else np.array(acc_offset, float)

    def __repr__(self) -> str:
        return f"_Steady(start={self.start.tolist()}, velocity={self.velocity.tolist()}, yaw={self.yaw})"

    def sample(self, t: Any) -> dict[str, np.ndarray]:
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        zero = np.zeros((len(tt), 3))
        return {
            "position": self.start[None, :] + tt[:, None] * self.velocity[None, :],
            "velocity": np.tile(self.velocity + self.vel_offset, (len(tt), 1)),
            "acceleration": np.tile(self.acc_offset, (len(tt), 1)),
            "jerk": zero,
            "snap": zero,
            "yaw": np.full(len(tt), self.yaw),
        }


def _check(model: Any, controller: Any, op: Any) -> OperatingPoint:
    if not isinstance(model, QuadModel):
        raise ParameterError(f"model must be a QuadModel, got {type(model).__name__}")
    if not isinstance(controller, CascadeController):
        raise ParameterError(f"controller must be a CascadeController, got {type(controller).__name__}")
    op = reference_hover(model) if op is None else op
    if not isinstance(op, OperatingPoint):
        raise ParameterError(f"op must be an OperatingPoint, got {type(op).__name__}")
    return op


def cascade_trim(
    model: QuadModel, controller: CascadeController, op: OperatingPoint | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The closed loop's state and the setpoint at an operating point: ``(xa0, r0)``.

    ``xa0 = [x, z]``: the trim's plant state and the memory the cascade holds there (velocity
    integrators: what the acceleration setpoint whose thrust vector is the trim's needs beyond the
    feed-forward, the errors being zero; rate integrators: likewise the trim's torques over the
    inertia; previous samples the trim's velocity and rates; the held thrust the trim's; outer
    phase 0). ``r0``: the reference
    at ``t = 0``, the trim's position, velocity (feed-forward), no acceleration, its yaw.

    Raises
    ------
    ParameterError
        If the cascade cannot hold the point with zero errors (a limit active: tilt, thrust,
        integrator or velocity limit), naming the residual.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> m = build_model()
    >>> xa0, r0 = cascade_trim(m, cascade_controller(m.params))
    >>> xa0.shape == (12 + len(CASCADE_STATE_LAYOUT),), r0[:3].tolist()
    (True, [0.0, 0.0, 10.0])
    """
    op = _check(model, controller, op)
    q = CASCADE_VECTOR_LAYOUT.unpack(controller.vector())
    m, g, kd = float(q["mass"]), float(q["gravity"]), float(q["drag"])
    R = np.array(rotation_matrix(*op.x[6:9]), dtype=float)
    virtual = op.virtual
    F = R[:, 2] * virtual[0]
    if F[2] <= 0:
        raise ParameterError(f"op: the cascade cannot hold an operating point whose thrust points down, F = {F}")
    vel = op.x[3:6]
    a_sp = np.array([g * F[0] / F[2], g * F[1] / F[2], (F[2] - kd * vel[2]) / m - g])  # what gives F
    z = np.zeros(_N_Z)
    z[CASCADE_STATE_LAYOUT.slice("vel_prev")] = vel
    z[CASCADE_STATE_LAYOUT.slice("rate_prev")] = op.x[9:12]
    z[CASCADE_STATE_LAYOUT.slice("thrust_held")] = F
    r0 = np.zeros(len(CASCADE_SETPOINT_LAYOUT))
    r0[CASCADE_SETPOINT_LAYOUT.slice("position")] = op.x[0:3]
    r0[CASCADE_SETPOINT_LAYOUT.slice("velocity")] = vel
    r0[CASCADE_SETPOINT_LAYOUT.index("yaw_ref")] = op.x[8]
    k = controller.vector()

    def law(zz: np.ndarray) -> dict[str, np.ndarray]:
        res = controller.function.call({"x": op.x, "z": zz, "r": r0, "k": k})
        return {n: np.array(v).ravel() for n, v in res.items()}

    # the integrators enter their setpoints with factor 1: they hold what the rest (feed-forward) leaves
    gains = np.array([controller.loop_gain(f"acc_sp_{a}") for a in "xyz"])
    z[CASCADE_STATE_LAYOUT.slice("vel_int")] = a_sp / gains - law(z)["acc_sp"] / gains
    alpha = virtual[1:4] / np.asarray(q["inertia"], dtype=float).ravel()
    z[CASCADE_STATE_LAYOUT.slice("rate_int")] = alpha - law(z)["alpha"]
    xa0 = np.concatenate([op.x, z])
    out = law(z)
    z_next, w = out["z_next"], out["w"]
    z_next[CASCADE_STATE_LAYOUT.index("outer_phase")] -= 1 % controller.outer_ratio  # the outer loops' clock
    scale = np.maximum(np.abs(z), 1.0)
    bad = max(float(np.max(np.abs(z_next - z) / scale)), float(np.max(np.abs(w - op.u)) / max(op.u.max(), 1.0)))
    if not bad <= 1e-9:
        raise ParameterError(
            f"op: the cascade cannot hold this operating point ({op.kind}, velocity {op.velocity.tolist()} m/s) "
            f"with zero errors (a tilt, thrust, velocity or integrator limit is active): residual {bad:.3g}"
        )
    return xa0, r0


# ----- the Jacobians of one period -------------------------------------------------------------
@lru_cache(maxsize=16)
def _jacobians(n_substeps: int, sampled: bool, sensors: SensorLayout | None) -> ca.Function:
    """``cascade_jac(xa, du, r, p, k[, s]) -> (f, A, B, C, y, B_d)``: one period of the cascade's closed loop
    with a perturbation ``du`` at every signal of :data:`CASCADE_POINTS`, their values ``y``, and the
    Jacobian ``B_d`` of the next state with respect to the disturbance (force, torque) at zero."""
    n_xa = N_STATES + _N_Z + (0 if sensors is None else sensors.n_states)
    xa = ca.SX.sym("xa", n_xa)
    du = ca.SX.sym("du", len(CASCADE_POINTS))
    d = ca.SX.sym("d", len(DISTURBANCE_LABELS))
    r = ca.SX.sym("r", len(CASCADE_SETPOINT_LAYOUT))
    p = ca.SX.sym("p", N_PARAMS)
    k = ca.SX.sym("k", len(CASCADE_VECTOR_LAYOUT))
    sv = None if sensors is None else ca.SX.sym("s", N_S)
    m = period_map(
        xa,
        r,
        d,
        p,
        k,
        n_substeps=n_substeps,
        kind="cascade",
        perturb={pt: du[i] for i, pt in enumerate(CASCADE_POINTS)},
        continuous=not sampled,
        sensors=sensors,
        s=sv,
        n=None if sensors is None else ca.DM.zeros(sensors.n_noise),
    )
    f = m["xa_next"] if sampled else m["xa_dot"]
    y = ca.vertcat(*[m["taps"][pt] for pt in CASCADE_POINTS])
    ins, names = [xa, du, r, p, k], ["xa", "du", "r", "p", "k"]
    if sv is not None:
        ins, names = ins + [sv], names + ["s"]
    outs = [f, ca.jacobian(f, xa), ca.jacobian(f, du), ca.jacobian(y, xa), y, ca.jacobian(f, d)]
    outs = [ca.substitute(o, d, ca.DM.zeros(len(DISTURBANCE_LABELS))) for o in outs]
    return ca.Function("cascade_jac", ins, outs, names, ["f", "A", "B", "C", "y", "B_d"])


def _state_labels(sensors: SensorLayout | None) -> list[str]:
    return list(STATE_LABELS) + list(CASCADE_STATE_LAYOUT.labels) + ([] if sensors is None else sensors.state_labels())


def _period_jacobians(model, controller, op, sampled, n_substeps, sensors, phase=0):
    """``(A, B, C, y, xa0, labels)`` of one period at the operating point (the outer loops at ``phase``)."""
    slay = sensor_layout(sensors) if sampled else None
    xa0, r0 = cascade_trim(model, controller, op)
    xa0 = xa0.copy()
    xa0[N_STATES + CASCADE_STATE_LAYOUT.index("outer_phase")] = phase
    args = [xa0, np.zeros(len(CASCADE_POINTS)), r0, model.p0, controller.vector()]
    if slay is not None and sensors is not None:
        sensors.check_rate(controller.period)
        args[0] = np.concatenate([xa0, sensor_rest_state(model, op, sensors, controller.period)])
        args.append(sensors.vector(controller.period))
    fn = _jacobians(n_substeps, bool(sampled), slay)
    _f, A, B, C, y, _B_d = (np.array(v) for v in fn(*args))
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(C))):
        raise ParameterError("the cascade's Jacobians at the operating point are not finite")  # pragma: no cover
    return A, B, C, y.ravel(), args[0], _state_labels(slay)


def period_jacobians(
    model: QuadModel,
    controller: CascadeController,
    op: OperatingPoint | None = None,
    *,
    n_substeps: int = 1,
    phase: int = 0,
) -> dict[str, Any]:
    """The exact Jacobians of one sampled period of the cascade at a trim, the outer loops at ``phase``.

    The pieces a multi-rate cascade's map over one outer period is made of (``A_{N-1} .. A_0`` for
    phases ``0 .. N-1``), for designs that need more than :func:`linearize_cascade` gives.

    Returns
    -------
    dict
        ``A`` (next state / state), ``B`` (/ the perturbations at :data:`CASCADE_POINTS`), ``B_d``
        (/ the disturbance :data:`~symquad.loop.step.DISTURBANCE_LABELS`: force [N], torque [N m]),
        ``C`` (the signals at :data:`CASCADE_POINTS` / state), ``y`` (their trim values), ``xa0``.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> m = build_model()
    >>> jac = period_jacobians(m, cascade_controller(m.params))
    >>> jac["A"].shape == (len(jac["xa0"]),) * 2, jac["B_d"].shape[1]
    (True, 6)
    """
    op = _check(model, controller, op)
    n_substeps = as_int("n_substeps", n_substeps, minimum=1)
    phase = as_int("phase", phase, minimum=0)
    if phase >= controller.outer_ratio:
        raise ParameterError(f"phase must be below outer_ratio {controller.outer_ratio}, got {phase}")
    xa0, r0 = cascade_trim(model, controller, op)
    xa0 = xa0.copy()
    xa0[N_STATES + CASCADE_STATE_LAYOUT.index("outer_phase")] = phase
    args = [xa0, np.zeros(len(CASCADE_POINTS)), r0, model.p0, controller.vector()]
    _f, A, B, C, y, B_d = (np.array(v) for v in _jacobians(n_substeps, True, None)(*args))
    return {"A": A, "B": B, "B_d": B_d, "C": C, "y": y.ravel(), "xa0": xa0}


def linearize_cascade(
    model: QuadModel,
    controller: CascadeController,
    op: OperatingPoint | None = None,
    *,
    n_substeps: int = 1,
    sampled: bool = True,
) -> control.StateSpace:
    """The exact linearisation of the whole cascade's closed loop at an operating point.

    Parameters
    ----------
    model : QuadModel
    controller : CascadeController
        With ``outer_ratio = 1`` for the sampled loop (a multi-rate loop is periodic, not one map).
    op : OperatingPoint, optional
        Hover at 10 m by default, or a constant-velocity trim (the reference moving with it).
    n_substeps : int
        RK4 plant steps per period.
    sampled : bool
        One period (discrete, ``dt = period``) or the cascade acting continuously.

    Returns
    -------
    control.StateSpace
        ``xa+ = A xa`` (or ``xa' = A xa``) in deviations from the trim, states the plant's then the
        memory's (:data:`~symquad.control.cascade.CASCADE_STATE_LAYOUT`); inputs the perturbations
        at :data:`CASCADE_POINTS`, outputs the values of those signals; ``sys.xa0`` the trim.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> m = build_model()
    >>> sys = linearize_cascade(m, cascade_controller(m.params))
    >>> bool(max(abs(sys.poles())) < 1.0 + 1e-9), sys.dt
    (True, 0.005)
    """
    op = _check(model, controller, op)
    n_substeps = as_int("n_substeps", n_substeps, minimum=1)
    if sampled and controller.outer_ratio != 1:
        raise ParameterError(
            f"the multi-rate cascade (outer_ratio={controller.outer_ratio}) is periodic, not one map per period: "
            "linearise it with outer_ratio=1, or break it at an outer point (cascade_loop)"
        )
    ctl = controller if sampled else controller.replace(outer_ratio=1)
    A, B, C, _y, xa0, labels = _period_jacobians(model, ctl, op, sampled, n_substeps, None)
    sys = control.ss(
        A,
        B,
        C,
        np.zeros((C.shape[0], B.shape[1])),
        controller.period if sampled else 0,
        states=labels,
        inputs=list(CASCADE_POINTS),
        outputs=list(CASCADE_POINTS),
        name="cascade_closed_loop" + ("" if sampled else "_continuous"),
    )
    sys.xa0, sys.operating_point = xa0, op
    return sys


def cascade_loop(
    model: QuadModel,
    controller: CascadeController,
    at: str | Sequence[str],
    *,
    sampled: bool = True,
    op: OperatingPoint | None = None,
    n_substeps: int = 1,
    minimal: bool = True,
    sensors: SensorChain | None = None,
) -> control.StateSpace:
    """The cascade's loop broken at one signal (SISO) or several at once (MIMO).

    Parameters
    ----------
    model : QuadModel
    controller : CascadeController
    at : str or sequence of str
        Signals of :data:`CASCADE_POINTS`.
    sampled : bool
        The sampled loop (``dt = period``, or ``outer_ratio * period`` for the lifted loop at an
        outer point of a multi-rate cascade) or the continuous one (the single-rate cascade acting
        continuously).
    op : OperatingPoint, optional
        Hover at 10 m by default, or a constant-velocity trim.
    n_substeps : int
        RK4 plant steps per period.
    minimal : bool
        Keep only the states of the loop (:func:`symquad.analysis.margins.structural_core`);
        a signal no loop passes (``att_sp_yaw``: the reference's heading) gives a loop of no state, 0.
    sensors : SensorChain, optional
        The sensor chain the cascade reads through (sampled loops only; sensor errors zero).

    Returns
    -------
    control.StateSpace
        ``L`` in the negative-feedback convention: inputs ``at``, outputs ``<at>_fb``; attached
        ``sys.operating_point``, ``sys.u0`` (the signals at the trim), ``sys.outer_ratio`` (the
        periods of one sample).

    Raises
    ------
    ParameterError
        On a bad argument; an inner break point of a multi-rate cascade (see the module docstring).

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> m = build_model()
    >>> L = cascade_loop(m, cascade_controller(m.params), "rate_sp_roll")
    >>> L.dt, L.ninputs, cascade_loop(m, cascade_controller(m.params), "att_sp_yaw").nstates
    (0.005, 1, 0)
    """
    op = _check(model, controller, op)
    points = _points(at)
    n_substeps = as_int("n_substeps", n_substeps, minimum=1)
    if not sampled and sensor_layout(sensors) is not None:
        raise ParameterError("the sensor chain is sampled: break the loop with sensors with sampled=True")
    ratio = controller.outer_ratio if sampled else 1
    inner = [p for p in points if p not in OUTER_BREAK_POINTS]
    if ratio > 1 and inner:
        raise ParameterError(
            f"at {inner[0]!r} is an inner break point of a multi-rate cascade (outer_ratio={ratio}): the loop "
            f"runs at the fast rate against the periodic outer loops and has no SISO transfer function; break "
            f"it at an outer point ({', '.join(OUTER_BREAK_POINTS)}) or analyse the cascade with outer_ratio=1"
        )
    ctl = controller if ratio == controller.outer_ratio else controller.replace(outer_ratio=1)
    idx = [CASCADE_POINTS.index(p) for p in points]
    A_open = None
    B = None
    for phase in range(ratio):
        A_cl, B_all, C_all, y, _xa0, names = _period_jacobians(model, ctl, op, sampled, n_substeps, sensors, phase)
        Bp, Cp = B_all[:, idx], C_all[idx]
        # Opening the loops: the plant side no longer receives y + du but du alone. Products that cancel
        # an entry of A_cl leave rounding behind; they are exact zeros (else a multiple pole splits).
        Ap = A_cl - Bp @ Cp
        Ap[np.abs(Ap) <= 1e-13 * np.maximum(np.abs(A_cl), np.abs(Bp) @ np.abs(Cp))] = 0.0
        if phase == 0:
            A_open, B, C, u0 = Ap, Bp, Cp, y[idx]
        else:  # the lifted map: the signal held over the outer period, its value at the outer sample
            A_open, B = Ap @ A_open, Ap @ B + Bp
    assert A_open is not None and B is not None  # ratio >= 1
    if minimal:
        keep = structural_core(A_open, B, C)
        A_open, B, C, names = A_open[np.ix_(keep, keep)], B[keep], C[:, keep], [names[i] for i in keep]
    n_u = len(points)
    L = control.ss(
        A_open,
        B,
        -C,
        np.zeros((n_u, n_u)),
        ratio * controller.period if sampled else 0,
        inputs=list(points),
        outputs=[f"{pt}_fb" for pt in points],
        states=names,
        name="L_" + "_".join(points) + ("" if sampled else "_continuous"),
    )
    L.operating_point, L.u0, L.outer_ratio = op, u0, ratio
    return L


# ----- bandwidth -------------------------------------------------------------------------------
def loop_bandwidth(L: control.StateSpace) -> float | None:
    """The -3 dB frequency [rad/s] of the complementary sensitivity ``T = L / (1 + L)`` of a SISO loop.

    The lowest frequency at which ``|T|`` falls below ``1 / sqrt(2)`` of its low-frequency value
    (1 for a loop with integral action; taken 4 decades below the loop's slowest characteristic
    frequency), refined by Brent's method; None if it never does (below
    the Nyquist frequency of a discrete loop) or if ``L`` is zero.

    Examples
    --------
    >>> import control
    >>> round(loop_bandwidth(control.ss(control.tf([2.0], [1.0, 0.0]))), 9)   # T = 2 / (s + 2)
    2.0
    """
    if L.nstates == 0 and not np.any(np.asarray(L.D)):
        return None
    w = frequency_grid(L, points_per_decade=100)
    w = np.concatenate([np.logspace(math.log10(w[0]) - 4, math.log10(w[0]), 100, endpoint=False), w])

    def mag(v: Any) -> np.ndarray:
        lv = frequency_response(L, v)
        with np.errstate(all="ignore"):
            return np.abs(np.where(np.isinf(lv), 1.0, lv / (1.0 + lv)))

    t = mag(w)
    ref = float(t[0])
    if not math.isfinite(ref) or ref <= 0:
        return None
    level = ref / math.sqrt(2.0)
    below = np.flatnonzero(t < level)
    if below.size == 0 or below[0] == 0:
        return None
    i = int(below[0])
    return float(brentq(lambda x: float(mag([x])[0]) - level, w[i - 1], w[i], xtol=1e-12 * w[i], rtol=1e-12))


# ----- results ---------------------------------------------------------------------------------
def _none_if_inf(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


@dataclass(frozen=True, eq=False)
class CascadePointMargins:
    """The cascade's loop broken at one signal.

    Attributes
    ----------
    at : str
        The break point, ``<level>_<axis>`` (:data:`CASCADE_POINTS`).
    level : str
        :data:`CASCADE_LEVELS`.
    axis : str or None
        ``x``, ``y``, ``z``, ``roll``, ``pitch``, ``yaw`` (None for a rotor).
    loop : bool
        False where no loop passes the signal (the loop transfer function is 0): no margins then.
    continuous, sampled : LoopMargins or None
        The engine's margins (None when there is no loop, or no such loop: the continuous loop
        of a multi-rate cascade is the single-rate cascade's).
    bandwidth, crossover : dict
        ``{"continuous": w or None, "sampled": w or None}`` [rad/s]: the -3 dB frequency of
        ``T = L / (1 + L)`` (:func:`loop_bandwidth`; None for an unstable loop) and the highest
        verified gain crossover.
    dt : float
        Sample time of the sampled loop [s] (``outer_ratio * period`` for a lifted loop).
    loop_continuous, loop_sampled : control.StateSpace
    """

    at: str
    level: str
    axis: str | None
    loop: bool
    continuous: LoopMargins | None
    sampled: LoopMargins | None
    bandwidth: dict
    crossover: dict
    dt: float
    loop_continuous: control.StateSpace | None = field(default=None, repr=False)
    loop_sampled: control.StateSpace | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        """``{"at", "axis", "level", "loop", "continuous", "sampled", "bandwidth", "crossover", "dt"}``
        (margins as :meth:`~symquad.analysis.margins.LoopMargins.to_dict`, null without a loop)."""
        return {
            "at": self.at,
            "axis": self.axis,
            "continuous": None if self.continuous is None else self.continuous.to_dict(),
            "sampled": None if self.sampled is None else self.sampled.to_dict(),
            "level": self.level,
            "loop": self.loop,
            "bandwidth": dict(self.bandwidth),
            "crossover": dict(self.crossover),
            "dt": self.dt,
        }


@dataclass(frozen=True)
class CascadeValidation:
    """The gain margins of one loop, linear and on the nonlinear flight.

    Attributes
    ----------
    at : str
        A break point of :data:`~symquad.control.cascade.CASCADE_BREAK_POINTS`.
    lower, upper : (float, float or None)
        ``(linear, nonlinear)`` gain-reduction and gain-increase factors (nonlinear None: not
        searched, the linear margin being 0 or infinite, or no boundary found).
    runs : int
        Flights used.
    trim_value : float
        The signal's value at the operating point.
    factor_on : str
        ``"deviation"``: the flights scale the signal's deviation from its trim value, as the linear
        margin does (the trim value is zero, or the reference's feed-forward offsets it: the velocity
        and acceleration setpoints); ``"signal"``: the loop-gain factor scales the whole signal, so it
        also moves the trim (the thrust, a tilted attitude setpoint) and the flights need not meet the
        linear figure.
    """

    at: str
    lower: tuple[float, float | None]
    upper: tuple[float, float | None]
    runs: int
    trim_value: float = 0.0
    factor_on: str = "deviation"

    def to_dict(self) -> dict:
        """``{"at", "gain_margin": {"lower": {"linear", "nonlinear"}, "upper": {...}}, "runs", "trim_value",
        "factor_on"}`` (inf as null)."""
        return {
            "at": self.at,
            "gain_margin": {
                "lower": {"linear": self.lower[0], "nonlinear": self.lower[1]},
                "upper": {"linear": _none_if_inf(self.upper[0]), "nonlinear": self.upper[1]},
            },
            "runs": self.runs,
            "trim_value": self.trim_value,
            "factor_on": self.factor_on,
        }


@dataclass(frozen=True, eq=False)
class CascadeMargins:
    """Everything :func:`analyze_cascade` found for one cascade.

    Attributes
    ----------
    params : QuadParams
        The plant's parameters.
    gains : CascadeGains
    period : float
        Controller period [s].
    outer_ratio : int
    operating_point : OperatingPoint
    loops : tuple of CascadePointMargins
        One per break point analysed, in :data:`CASCADE_POINTS` order.
    multiloop : tuple of MultiloopMargins
        At all rotors and all torques at once (single-rate cascades).
    bandwidths : dict
        ``{"rate"|"att"|"vel"|"pos": {axis: w or None}}`` [rad/s], the sampled loops' (:data:`LOOP_LEVELS`).
    separations : dict
        ``{"rate/att"|"att/vel"|"vel/pos": {axis: ratio or None}}`` (:data:`SEPARATIONS`).
    validation : tuple of CascadeValidation or None
    sensors : SensorChain or None
    controller : CascadeController
    """

    params: QuadParams
    gains: CascadeGains
    period: float
    outer_ratio: int
    operating_point: OperatingPoint
    loops: tuple[CascadePointMargins, ...]
    multiloop: tuple[MultiloopMargins, ...]
    bandwidths: dict
    separations: dict
    validation: tuple[CascadeValidation, ...] | None = None
    sensors: SensorChain | None = None
    controller: CascadeController | None = field(default=None, repr=False)

    def loop(self, at: str) -> CascadePointMargins:
        """The :class:`CascadePointMargins` of one break point."""
        for pm in self.loops:
            if pm.at == at:
                return pm
        raise ParameterError(f"at must be one of {', '.join(p.at for p in self.loops)}; got {at!r}")

    def to_dict(self) -> dict:
        """The JSON of ``symquad margins --controller cascade`` (``validation`` only when it was run)."""
        op = self.operating_point
        out: dict[str, Any] = {
            "symquad": __version__,
            "controller": "cascade",
            "params": self.params.name,
            "gains": self.gains.to_dict(),
            "period": self.period,
            "outer_ratio": self.outer_ratio,
            "operating_point": {"kind": op.kind, "velocity": op.velocity.tolist(), "yaw": op.yaw},
            "loops": [pm.to_dict() for pm in self.loops],
            "multiloop": [ml.to_dict() for ml in self.multiloop],
            "bandwidths": {k: dict(v) for k, v in self.bandwidths.items()},
            "separations": {k: dict(v) for k, v in self.separations.items()},
        }
        if self.validation is not None:
            out["validation"] = [v.to_dict() for v in self.validation]
        if self.sensors is not None:
            out["sensors"] = self.sensors.to_dict()
        return out


# ----- the analysis ----------------------------------------------------------------------------
def _is_zero(L: control.StateSpace) -> bool:
    if L.nstates == 0:
        return not np.any(np.asarray(L.D))
    return not (np.any(np.asarray(L.C)) and np.any(np.asarray(L.B)))


def _point_margins(model, ctl, at, op, sensors) -> CascadePointMargins:
    level, axis = point_level(at)
    ratio = ctl.outer_ratio
    dt = ratio * ctl.period
    Lc = cascade_loop(model, ctl, at, sampled=False, op=op)
    Ld = cascade_loop(model, ctl, at, sampled=True, op=op, sensors=sensors)
    if _is_zero(Lc) and _is_zero(Ld):
        none = {"continuous": None, "sampled": None}
        return CascadePointMargins(at, level, axis, False, None, None, dict(none), dict(none), dt, Lc, Ld)
    mc, md = loop_margins(Lc), loop_margins(Ld)
    bw = {
        "continuous": loop_bandwidth(Lc) if mc.stable else None,
        "sampled": loop_bandwidth(Ld) if md.stable else None,
    }
    gc = {"continuous": max(mc.w_gc, default=None), "sampled": max(md.w_gc, default=None)}
    return CascadePointMargins(at, level, axis, True, mc, md, bw, gc, dt, Lc, Ld)


def _tables(loops: Sequence[CascadePointMargins]) -> tuple[dict, dict]:
    by_at = {pm.at: pm for pm in loops}
    bands: dict[str, dict[str, float | None]] = {}
    for name, axes in LOOP_LEVELS.items():
        bands[name] = {
            axis: (by_at[at].bandwidth["sampled"] if at in by_at and by_at[at].loop else None)
            for axis, at in axes.items()
        }
    seps: dict[str, dict[str, float | None]] = {}
    for name, inner, outer, pairs in SEPARATIONS:
        row: dict[str, float | None] = {}
        for axis, (ai, ao) in pairs.items():
            wi, wo = bands[inner].get(ai), bands[outer].get(ao)
            row[axis] = None if wi is None or wo is None or wo == 0 else wi / wo
        seps[name] = row
    return bands, seps


def _validate_choice(validate: Any, loops: Sequence[CascadePointMargins]) -> list[str]:
    if validate is False or validate is None:
        return []
    flyable = [pm.at for pm in loops if pm.loop and pm.at in CASCADE_BREAK_POINTS]
    if validate is True:
        return flyable
    names = [validate] if isinstance(validate, str) else list(validate)
    for at in names:
        if at not in CASCADE_BREAK_POINTS:
            raise ParameterError(
                f"validate must be True, False or break points of the cascade with a loop-gain factor "
                f"({', '.join(CASCADE_BREAK_POINTS)}); got {at!r}"
            )
        if at not in flyable:
            raise ParameterError(f"validate: {at!r} is not a loop of this analysis (nothing to validate)")
    return names


def analyze_cascade(
    model: QuadModel,
    controller: CascadeController,
    *,
    op: OperatingPoint | None = None,
    points: Sequence[str] | None = None,
    validate: Any = False,
    sensors: SensorChain | None = None,
    n_substeps: int = 1,
    backend: str = "auto",
    cache_dir: Any = None,
) -> CascadeMargins:
    """The cascade's margins at every level, its bandwidths and separations, optionally validated in flight.

    Parameters
    ----------
    model : QuadModel
        The plant.
    controller : CascadeController
        The cascade as it flies (gains, limits, period, outer ratio; its own reference is not used:
        the reference of the analysis is the operating point's).
    op : OperatingPoint, optional
        Hover at 10 m (default) or a constant-velocity trim (:func:`symquad.model.operating_point.trim`).
    points : sequence of str, optional
        The break points (:data:`CASCADE_POINTS`); all by default (for a multi-rate cascade the
        outer ones, :data:`~symquad.control.cascade.OUTER_BREAK_POINTS`).
    validate : bool or sequence of str
        Also find the gain margins on the nonlinear flight: True for every loop at a point of
        :data:`~symquad.control.cascade.CASCADE_BREAK_POINTS` analysed, or the names.
    sensors : SensorChain, optional
        The sensor chain the cascade reads through, in the sampled loops and the flights (errors off).
    n_substeps : int
        RK4 plant steps per period (analysis and flights).
    backend, cache_dir
        Of the validation's flights (:func:`symquad.sim.runner.closed_loop`).

    Returns
    -------
    CascadeMargins

    Raises
    ------
    ParameterError
        On a bad argument, an operating point the cascade cannot hold, or an inner point of a
        multi-rate cascade.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> m = build_model()
    >>> cm = analyze_cascade(m, cascade_controller(m.params), points=["tau_phi", "rate_sp_roll", "att_sp_yaw"])
    >>> round(cm.separations["rate/att"]["roll"], 2), cm.loop("att_sp_yaw").loop
    (3.71, False)
    """
    op = _check(model, controller, op)
    n_substeps = as_int("n_substeps", n_substeps, minimum=1)
    if sensors is not None and not isinstance(sensors, SensorChain):
        raise ParameterError(f"sensors must be a SensorChain or None, got {type(sensors).__name__}")
    if sensors is not None and sensors.layout() is None:
        sensors = None
    if sensors is not None:
        sensors.check_rate(controller.period)
    cascade_trim(model, controller, op)  # an operating point the cascade cannot hold fails here
    if points is None:
        chosen = CASCADE_POINTS if controller.outer_ratio == 1 else OUTER_BREAK_POINTS
    else:
        chosen = _points(points)
    loops = tuple(_point_margins(model, controller, at, op, sensors) for at in CASCADE_POINTS if at in chosen)
    multi: list[MultiloopMargins] = []
    if points is None and controller.outer_ratio == 1:
        for pts in CASCADE_MULTILOOPS:
            Lc = cascade_loop(model, controller, pts, sampled=False, op=op)
            Ld = cascade_loop(model, controller, pts, sampled=True, op=op, sensors=sensors)
            multi.append(MultiloopMargins(pts, disk_margin(Lc), disk_margin(Ld)))
    bands, seps = _tables(loops)
    which = _validate_choice(validate, loops)
    validation = None
    if which:
        validation = tuple(
            _validate(
                model, controller, op, {pm.at: pm for pm in loops}, which, sensors, n_substeps, backend, cache_dir
            )
        )
    return CascadeMargins(
        model.params,
        controller.gains,
        controller.period,
        controller.outer_ratio,
        op,
        loops,
        tuple(multi),
        bands,
        seps,
        validation,
        sensors,
        controller,
    )


# ----- validation on the nonlinear flight ------------------------------------------------------
#: The state whose envelope decides stability in the flights of each loop, and the kick given to it:
#: a body rate [rad/s] for the rate and attitude loops, a velocity [m/s] for the outer loops.
_WATCH: dict[str, tuple[str, float]] = {
    **{f"rate_sp_{a.name}": (a.rate, math.radians(0.01)) for a in AXES},
    "att_sp_roll": ("vy", 2e-4),
    "att_sp_pitch": ("vx", 2e-4),
    "att_sp_yaw": ("r", math.radians(0.01)),
    **{f"acc_sp_{a}": (f"v{a}", 2e-4) for a in "xyz"},
    **{f"vel_sp_{a}": (f"v{a}", 2e-4) for a in "xyz"},
    "thrust": ("vz", 2e-4),
}
#: A validation flight's envelope is measured until the watched state leaves this many kicks.
GROWTH_WINDOW = 50.0
#: Shortest and longest validation flight [s].
FLIGHT_SECONDS = (8.0, 120.0)


def _flight_seconds(w: float, period: float) -> float:
    """About 15 periods of the boundary's oscillation (``w`` rad/s; 0 or nan: a slow real mode)."""
    if not (math.isfinite(w) and w > 0):
        return FLIGHT_SECONDS[1]
    w = min(w, math.pi / period)
    return float(min(max(15 * 2 * math.pi / w, FLIGHT_SECONDS[0]), FLIGHT_SECONDS[1]))


def _at_time(rate: Any, t_final: float, k: float) -> float:
    return float(rate(k, t_final))


def _offsets(at: str, k: float, y0: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The feed-forward offsets (velocity, acceleration) that make the factor ``k`` on the whole signal at
    ``at`` a factor on its deviation from the trim value ``y0``: None where no feed-forward sits before
    the signal (the factor then moves the trim too)."""
    level, axis = point_level(at)
    if level not in ("vel_sp", "acc_sp") or axis is None:
        return None
    off = np.zeros(3)
    off["xyz".index(axis)] = y0 * (1.0 / k - 1.0)  # k (y0 + off + dev) = y0 + k dev
    return (off, np.zeros(3)) if level == "vel_sp" else (np.zeros(3), off)


def _validate(model, controller, op, by_at, which, sensors, n_substeps, backend, cache_dir) -> list[CascadeValidation]:
    from ..sim.runner import closed_loop  # the sim layer is below analysis; imported when flights are asked for

    xa0, r0 = cascade_trim(model, controller, op)
    x_trim, z_trim = xa0[:N_STATES], xa0[N_STATES:]
    a_trim = controller.evaluate(x_trim, r0, z_trim)["acc_sp"]
    quiet = None if sensors is None else sensors.noise_free()
    h = controller.period / n_substeps
    out = []
    for at in which:
        pm = by_at[at]
        sm, Ld = pm.sampled, pm.loop_sampled
        assert sm is not None and Ld is not None
        y0 = float(Ld.u0[0])
        exact = abs(y0) <= 1e-12 * max(1.0, float(np.max(np.abs(x_trim)))) or _offsets(at, 2.0, y0) is not None
        name, kick = _WATCH[at]
        i = STATE_LABELS.index(name)
        x0 = x_trim.copy()
        x0[i] += kick
        runs = 0

        def rate(k: float, t_final: float, at=at, i=i, x0=x0, y0=y0, kick=kick) -> float:
            nonlocal runs
            runs += 1
            vel_off, acc_off = _offsets(at, k, y0) or (None, None)
            start, v, yaw = op.x[0:3], op.x[3:6], float(op.x[8])
            ctl = controller.replace(reference=_Steady(start, v, yaw, vel_off, acc_off), loop_gains={at: k})
            if vel_off is not None and acc_off is not None:  # what else the velocity feed-forward feeds (the
                # drag's) stays the trim's: the acceleration feed-forward takes it back
                moved = ctl.evaluate(x_trim, ctl.setpoints([0.0])[0], z_trim)["acc_sp"]
                ctl = ctl.replace(reference=_Steady(start, v, yaw, vel_off, acc_off + a_trim - moved))
            # the same prepared kernel (the kernel cache's key holds the structure, not k)
            flight = closed_loop(model, ctl, dt=h, backend=backend, cache_dir=cache_dir, sensors=quiet)
            res = flight.run(x0, t_final, xi0=z_trim)
            t, sig = np.asarray(res.time), np.asarray(res[STATE_LABELS[i]]) - x_trim[i]
            # the envelope's growth before a limit (tilt, thrust, rotor speeds) bounds it into a limit cycle
            big = np.flatnonzero(~(np.abs(sig) <= GROWTH_WINDOW * kick))
            if big.size:
                t, sig = t[: big[0]], sig[: big[0]]
            if len(sig) < 16:
                return 1.0  # diverged at once
            return growth_rate(t, sig, t_start=0.25 * float(t[-1]))

        found: list[float | None] = []
        for j, lin in enumerate(sm.gain_margin):
            if not (math.isfinite(lin) and lin > 0) or (j == 0 and lin >= 1) or (j == 1 and lin <= 1):
                found.append(None)
                continue
            t_final = _flight_seconds(sm.w_gain_margin[j], pm.dt)
            nl, _ = boundary_by_bisection(functools.partial(_at_time, rate, t_final), 0.8 * lin, 1.2 * lin)
            found.append(nl)
        lo, hi = sm.gain_margin
        out.append(
            CascadeValidation(
                at, (float(lo), found[0]), (float(hi), found[1]), runs, y0, "deviation" if exact else "signal"
            )
        )
    return out
