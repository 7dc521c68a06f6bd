"""The loop of the controller as it flies, broken at a named signal: exact loop transfer functions.

The one symbolic closed loop (:func:`symquad.loop.step.period_map`: the plant, the
zero-order hold, the control law with its integrator update as implemented, the period,
the actuator path) is opened at one or more of the signals :data:`BREAK_POINTS`:

* ``tau_phi``, ``tau_theta``, ``tau_psi``: a body-torque command between the control law and
  the mixer;
* ``w1`` .. ``w4``: a rotor-speed command between the mixer and the rotors.

The plant side receives an external signal ``u`` in place of the controller's command (held
over the period), every other loop stays closed, and the controller side's value ``y`` of
the same signal is the loop's return. The exact Jacobians of one period at the operating
point give ``x+ = A x + B u``, ``y = C x``; the loop transfer function in the
negative-feedback convention is ``L(z) = -C (zI - A)^-1 B``, so closing ``u = y`` gives back
the closed loop of :func:`symquad.loop.step.linearize_closed_loop`. With
``sampled=False`` the same symbolic controller acts continuously (the sampling removed:
``xi' = (xi_next - xi) / period``) and ``L(s) = -C (sI - A)^-1 B``.

Opened at one signal this is the loop-at-a-time loop (SISO); opened at all torques or all
rotors at once, the multiloop (MIMO) transfer for simultaneous margins.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import casadi as ca
import control
import numpy as np

from .._checks import as_choice, as_int, as_nonnegative
from ..control.cascade import CascadeController
from ..control.pid import N_C, N_XI, SETPOINT_LABELS, PIDController
from ..control.sensors import N_S, SensorChain, SensorLayout
from ..errors import ParameterError
from ..loop.actuator import BREAK_POINTS, N_A, Actuator, ActuatorLayout
from ..loop.step import CLOSED_LOOP_STATE_LABELS, DISTURBANCE_LABELS, period_map, sensor_layout, sensor_rest_state
from ..model.axes import AXES
from ..model.equations import N_PARAMS, N_STATES, QuadModel
from ..model.operating_point import OperatingPoint, reference_hover
from .margins import structural_core

__all__ = ["broken_loop", "BREAK_POINTS", "AXIS_OF", "plant_substeps"]

#: The attitude axis of each torque break point.
AXIS_OF: dict[str, str] = {a.torque: a.name for a in AXES}


def plant_substeps(period: float, delay: float = 0.0, motor_tau: float = 0.0, max_substeps: int = 200) -> int:
    """The fewest RK4 plant steps per controller period such that a delay [s] is a whole number of
    them and a motor lag ``tau_m`` [s] is resolved (step at most ``tau_m / 2``).

    Raises
    ------
    ParameterError
        If no number up to ``max_substeps`` makes ``delay`` a whole number of plant steps.

    Examples
    --------
    >>> plant_substeps(0.005), plant_substeps(0.005, delay=0.012), plant_substeps(0.005, motor_tau=0.002)
    (1, 5, 5)
    """
    delay = as_nonnegative("delay", delay, "s")
    motor_tau = as_nonnegative("motor_tau", motor_tau, "s")
    n0 = 1 if motor_tau == 0 else max(1, math.ceil(2 * period / motor_tau - 1e-9))
    for n in range(n0, max_substeps + 1):
        steps = delay * n / period
        if abs(steps - round(steps)) <= 1e-6:
            return n
    raise ParameterError(
        f"delay must be a whole number of plant steps period / n (n <= {max_substeps}) "
        f"of the controller period {period:g} s, got {delay!r} s"
    )


def _state_labels(layout: ActuatorLayout, sensors: SensorLayout | None = None) -> list[str]:
    return list(CLOSED_LOOP_STATE_LABELS) + layout.state_labels() + ([] if sensors is None else sensors.state_labels())


def _points(at) -> tuple[str, ...]:
    pts = (at,) if isinstance(at, str) else tuple(at)
    if not pts:
        raise ParameterError(f"at must name one or more of {', '.join(BREAK_POINTS)}; got none")
    for p in pts:
        as_choice("at", p, BREAK_POINTS)
    if len(set(pts)) != len(pts):
        raise ParameterError(f"at names a signal twice: {list(pts)}")
    kinds = {p.startswith("tau") for p in pts}
    if len(kinds) > 1:
        raise ParameterError(f"at must be torques or rotors, not both: {list(pts)}")
    return pts


@lru_cache(maxsize=64)
def _jacobians(
    antiwindup: str, n_substeps: int, layout: ActuatorLayout, sampled: bool, sensors: SensorLayout | None = None
) -> ca.Function:
    """``loop_jac(xa, du, r, p, c, a[, s]) -> (f, A, B, C, y)``: the closed loop with a perturbation ``du``
    added at every signal of :data:`BREAK_POINTS` and their values ``y``; one build serves every break.
    With ``sensors`` the loop reads through the sensor chain (runtime vector ``s``, errors zero)."""
    n_xa = N_STATES + N_XI + layout.n_states + (0 if sensors is None else sensors.n_states)
    xa = ca.SX.sym("xa", n_xa)
    du = ca.SX.sym("du", len(BREAK_POINTS))
    r = ca.SX.sym("r", len(SETPOINT_LABELS))
    p = ca.SX.sym("p", N_PARAMS)
    c = ca.SX.sym("c", N_C)
    a = ca.SX.sym("a", N_A)
    sv = None if sensors is None else ca.SX.sym("s", N_S)
    m = period_map(
        xa,
        r,
        ca.DM.zeros(len(DISTURBANCE_LABELS)),
        p,
        c,
        a,
        antiwindup,
        n_substeps,
        layout,
        perturb={pt: du[i] for i, pt in enumerate(BREAK_POINTS)},
        continuous=not sampled,
        sensors=sensors,
        s=sv,
        n=None if sensors is None else ca.DM.zeros(sensors.n_noise),
    )
    f = m["xa_next"] if sampled else m["xa_dot"]
    y = ca.vertcat(*[m["taps"][pt] for pt in BREAK_POINTS])
    ins, names = [xa, du, r, p, c, a], ["xa", "du", "r", "p", "c", "a"]
    if sv is not None:
        ins, names = ins + [sv], names + ["s"]
    return ca.Function(
        "loop_jac",
        ins,
        [f, ca.jacobian(f, xa), ca.jacobian(f, du), ca.jacobian(y, xa), y],
        names,
        ["f", "A", "B", "C", "y"],
    )


def broken_loop(
    model: QuadModel,
    controller: PIDController | CascadeController,
    at: str | Sequence[str],
    *,
    sampled: bool = True,
    op: OperatingPoint | None = None,
    n_substeps: int | None = None,
    delay_steps: int = 0,
    motor_tau: float = 0.0,
    minimal: bool = True,
    sensors: SensorChain | None = None,
) -> control.StateSpace:
    """The loop transfer function of the closed loop broken at ``at``.

    Parameters
    ----------
    model : QuadModel
        The plant.
    controller : PIDController or CascadeController
        The controller (its period, gains, anti-windup as flown; its setpoint at ``t = 0``). A
        :class:`~symquad.control.cascade.CascadeController` is broken at any signal of
        :data:`symquad.analysis.cascade_margins.CASCADE_POINTS` by
        :func:`symquad.analysis.cascade_margins.cascade_loop` (no delay or motor lag).
    at : str or sequence of str
        One signal of :data:`BREAK_POINTS` (loop at a time, SISO) or several torques or rotors
        (multiloop, MIMO, in the given order).
    sampled : bool
        The sampled loop (discrete, ``dt = controller.period``) or the continuous one.
    op : OperatingPoint, optional
        Where to linearise (hover at 10 m by default); integrators at zero.
    n_substeps : int, optional
        RK4 plant steps per period (default :func:`plant_substeps` of the delay and lag).
    delay_steps : int
        Input delay on the rotor commands [plant steps] (sampled loop only; for the continuous
        loop use ``symquad.analysis.margins.loop_margins(L, delay=...)``). A delay of ``q`` whole periods
        and ``r`` plant steps is the loop with the ``r``-step delay line times ``z^-q``; the
        result holds the latter as ``q`` shift states per input, and ``sys.core`` /
        ``sys.delay_periods`` give the two factors (``loop_margins(sys.core, delay=q * period)``
        is the same loop, cheaper).
    motor_tau : float
        Motor time constant ``tau_m`` [s] (0: instant motors).
    minimal : bool
        Keep only the states of the loop: those reachable from ``u`` and seen by ``y``
        (structurally, so the entries stay exact: :func:`symquad.analysis.margins.structural_core`).
    sensors : SensorChain, optional
        The sensor chain the controller reads through (gyro filters, attitude estimate; the sensor
        errors at zero). None or the idealised chain: the true state, the paper's loop. The chain
        is sampled, so it needs ``sampled=True``.

    Returns
    -------
    control.StateSpace
        ``L``: inputs ``at`` (the plant-side signals), outputs ``<at>_fb`` (minus the
        controller's commands); ``sys.operating_point`` and ``sys.u0`` (the commands at the
        operating point) attached.

    Raises
    ------
    ParameterError
        On a bad argument.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.pid import pid_controller
    >>> m = build_model()
    >>> L = broken_loop(m, pid_controller(m.params), "tau_phi", sampled=False)
    >>> s = 0.7j
    >>> bool(abs(complex(L(s)) - (4 * s**2 + 3 * s + 5.5) / s**3) < 1e-9)
    True
    """
    if not isinstance(model, QuadModel):
        raise ParameterError(f"model must be a QuadModel, got {type(model).__name__}")
    if isinstance(controller, CascadeController):  # its loop and break points: symquad.analysis.cascade_margins
        from .cascade_margins import cascade_loop

        if delay_steps or motor_tau:
            raise ParameterError("delay_steps and motor_tau need the actuator path, which the cascade's loop has not")
        return cascade_loop(
            model, controller, at, sampled=sampled, op=op, n_substeps=n_substeps or 1, minimal=minimal, sensors=sensors
        )
    if not isinstance(controller, PIDController):
        raise ParameterError(
            f"controller must be a PIDController or a CascadeController, got {type(controller).__name__}"
        )
    points = _points(at)
    op = reference_hover(model) if op is None else op
    if not isinstance(op, OperatingPoint):
        raise ParameterError(f"op must be an OperatingPoint, got {type(op).__name__}")
    delay_steps = as_int("delay_steps", delay_steps, minimum=0)
    motor_tau = as_nonnegative("motor_tau", motor_tau, "s")
    if delay_steps and not sampled:
        raise ParameterError(
            "delay_steps applies to the sampled loop; give the continuous loop's delay to "
            "symquad.analysis.margins.loop_margins(L, delay=...)"
        )
    if n_substeps is None:
        n_substeps = plant_substeps(controller.period, motor_tau=motor_tau)
    n_substeps = as_int("n_substeps", n_substeps, minimum=1)
    q_periods, rest = divmod(delay_steps, n_substeps)
    act = Actuator(delay_steps=rest, motor_tau=motor_tau)
    layout = act.layout(n_substeps)
    slay = sensor_layout(sensors)
    if slay is not None and not sampled:
        raise ParameterError("the sensor chain is sampled: break the loop with sensors with sampled=True")
    fn = _jacobians(controller.antiwindup, n_substeps, layout, bool(sampled), slay)
    r = controller.setpoints([0.0], z0=float(op.x[2]))[0]
    xa0 = np.concatenate([op.x, np.zeros(N_XI), act.initial_state(layout, op.u)])
    args = [xa0, np.zeros(len(BREAK_POINTS)), r, model.p0, controller.vector(), act.vector()]
    if slay is not None and sensors is not None:
        sensors.check_rate(controller.period)
        args[0] = np.concatenate([xa0, sensor_rest_state(model, op, sensors, controller.period)])
        args.append(sensors.vector(controller.period))
    _, A_cl, B_all, C_all, y = (np.array(v) for v in fn(*args))
    idx = [BREAK_POINTS.index(pt) for pt in points]
    B, C, u0 = B_all[:, idx], C_all[idx], y.ravel()[idx]
    # Opening the loops: the plant side no longer receives y + du but du alone. Products that cancel
    # an entry of A_cl leave rounding behind; they are exact zeros (else a multiple pole splits).
    A = A_cl - B @ C
    A[np.abs(A) <= 1e-13 * np.maximum(np.abs(A_cl), np.abs(B) @ np.abs(C))] = 0.0
    names = _state_labels(layout, slay)
    if minimal:
        keep = structural_core(A, B, C)
        A, B, C, names = A[np.ix_(keep, keep)], B[keep], C[:, keep], [names[i] for i in keep]
    n_u = len(points)
    L = control.ss(
        A,
        B,
        -C,
        np.zeros((n_u, n_u)),
        controller.period if sampled else 0,
        inputs=list(points),
        outputs=[f"{pt}_fb" for pt in points],
        states=names,
        name="L_" + "_".join(points) + ("" if sampled else "_continuous"),
    )
    L.operating_point = op
    L.u0 = u0
    if not q_periods:
        L.core, L.delay_periods = L, 0
        return L
    full = _whole_period_delay(L, q_periods)
    full.operating_point, full.u0, full.core, full.delay_periods = op, u0, L, q_periods
    return full


def _whole_period_delay(L: control.StateSpace, q: int) -> control.StateSpace:
    """``L(z) z^-q``: ``q`` shift states per input in front of ``L``."""
    n_u, n = L.ninputs, L.nstates
    nd = q * n_u
    Ad = np.eye(nd, k=-n_u)  # s_1 <- u, s_k <- s_(k-1)
    Bd = np.vstack([np.eye(n_u), np.zeros((nd - n_u, n_u))])
    Cd = np.hstack([np.zeros((n_u, nd - n_u)), np.eye(n_u)])
    A = np.block([[Ad, np.zeros((nd, n))], [L.B @ Cd, L.A]])
    B = np.vstack([Bd, np.zeros((n, n_u))])
    C = np.hstack([np.zeros((L.noutputs, nd)), L.C])
    states = [f"{u}_z{k}" for k in range(1, q + 1) for u in L.input_labels] + list(L.state_labels)
    return control.ss(
        A, B, C, L.D, L.dt, inputs=list(L.input_labels), outputs=list(L.output_labels), states=states, name=L.name
    )
