"""The symbolic closed loop: plant, zero-order hold and sampled controller as one map, and its linearisation.

One controller period is one CasADi Function ``cl_step(xa, r, d, p, c)`` of the augmented
state ``xa = [x (12), xi (4)]``, the setpoints ``r`` (4), the disturbance
``d = [F (3, inertial, N), tau (3, body, N m)]``, the plant parameters ``p`` (25) and the
controller vector ``c``: the controller update, its held command and ``n_substeps`` RK4 steps
of the plant. ``cl_rollout`` runs it over a chunk of periods (compiled: symquad's generated
driver loop). :mod:`symquad.sim.runner` only runs these Functions (prepared once per process by
:mod:`symquad.loop.kernels`).

This module is the one place that writes a period: :func:`period_map` (expressions) and
:func:`closed_loop_functions` (the Functions) build it for any actuator layout of
:mod:`symquad.loop.actuator` (loop-gain factors, input delay, motor lag on the path to the
rotors; ``layout=None`` is the plain loop, ``xa = [x, xi]``), and
:mod:`symquad.analysis.loop_breaking` linearises the same :func:`period_map`.

Its exact Jacobians at an operating point give a discrete linear model with the controller
period as sample time (:func:`linearize_closed_loop`): the model the nonlinear simulation is
checked against, including the zero-order hold and the RK4 substeps exactly as simulated.

With a sensor chain (``sensors=``, a :class:`~symquad.control.sensors.SensorLayout`; the values
a :class:`~symquad.control.sensors.SensorChain`) the controller reads the filtered gyro and the
attitude estimate instead of the true state: ``xa`` ends with the chain's named states, ``c``
with its runtime vector ``s`` and ``cl_step(xa, r, d, p, c, n)`` takes the sensor errors ``n``
of the period. The idealised chain (``SensorChain()``) has no layout and builds exactly the
Functions without a chain. :func:`closed_loop_linear` is the exact linear loop with the noise
inputs (:mod:`symquad.analysis.noise`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from .._checks import as_choice, as_int
from ..codegen.driver_loop import loop_function
from ..codegen.substep_loop import sampled_step
from ..control.cascade import (
    CASCADE_BREAK_POINTS,
    CASCADE_SETPOINT_LAYOUT,
    CASCADE_STATE_LAYOUT,
    CASCADE_VECTOR_LAYOUT,
    CascadeController,
    cascade_law,
)
from ..control.pid import (
    CONTROL_LAYOUT,
    CONTROLLER_STATE_LABELS,
    DEFAULT_ANTIWINDUP,
    N_C,
    N_XI,
    SETPOINT_LABELS,
    PIDController,
    control_law,
    unpack_control,
)
from ..control.sensors import (
    N_NOISE,
    N_S,
    NOISE_UNITS,
    SensorChain,
    SensorLayout,
    filter_states,
    gyro_filters,
    measure,
)
from ..control.state_feedback import N_SF, StateFeedbackController, state_feedback_law
from ..errors import ParameterError
from ..model.equations import N_INPUTS, N_PARAMS, N_STATES, STATE_LABELS, STATE_UNITS, QuadModel, dynamics
from ..model.integrate import rk4
from ..model.operating_point import OperatingPoint, reference_hover
from ..model.params import unpack_params
from .actuator import BREAK_POINTS, N_A, ActuatorLayout

if TYPE_CHECKING:  # python-control loads only when a linearisation is asked for
    import control

__all__ = [
    "check_structure",
    "closed_loop_functions",
    "period_map",
    "plant_rhs",
    "actuated_functions",
    "cvodes_plant",
    "linearize_closed_loop",
    "closed_loop_jacobians",
    "CLOSED_LOOP_STATE_LABELS",
    "CLOSED_LOOP_STATE_UNITS",
    "DISTURBANCE_LABELS",
    "DISTURBANCE_UNITS",
    "CONTROLLER_KINDS",
    "controller_kind",
    "sensor_layout",
    "sensor_rest_state",
    "accelerometer_state",
    "closed_loop_linear",
]

#: The disturbance vector: inertial force [N] and body torque [N m].
DISTURBANCE_LABELS: tuple[str, ...] = ("Fx", "Fy", "Fz", "tau_dx", "tau_dy", "tau_dz")
#: Units of :data:`DISTURBANCE_LABELS`.
DISTURBANCE_UNITS: tuple[str, ...] = ("N",) * 3 + ("N m",) * 3
_N_XA = N_STATES + N_XI
_PERIOD = CONTROL_LAYOUT.index("period")

#: States of the closed-loop model: the plant's, then the controller's integrators.
CLOSED_LOOP_STATE_LABELS: tuple[str, ...] = STATE_LABELS + CONTROLLER_STATE_LABELS
#: Units of :data:`CLOSED_LOOP_STATE_LABELS` (the integrators: rad s, m s).
CLOSED_LOOP_STATE_UNITS: tuple[str, ...] = STATE_UNITS + ("rad s",) * 3 + ("m s",)
#: The control laws the closed loop can run: the paper's PID, the state-feedback law and the cascade
#: (:mod:`symquad.control.cascade`; ``xa = [x, z (12)]``, ``r`` its 10 setpoints, ``c`` its vector ``k``;
#: the loop's Functions only, the runner flies the first two).
CONTROLLER_KINDS: tuple[str, ...] = ("pid", "state-feedback", "cascade")


def _kind_sizes(kind: str) -> tuple[int, int, int, int]:
    """``(memory states, setpoints, controller-vector entries, index of the period in it)`` of a law."""
    if kind == "cascade":
        return (
            len(CASCADE_STATE_LAYOUT),
            len(CASCADE_SETPOINT_LAYOUT),
            len(CASCADE_VECTOR_LAYOUT),
            CASCADE_VECTOR_LAYOUT.index("period"),
        )
    return N_XI, len(SETPOINT_LABELS), N_C if kind == "pid" else N_SF, _PERIOD


def controller_kind(controller) -> str:
    """``"pid"`` for a :class:`~symquad.control.pid.PIDController`, ``"state-feedback"`` for a
    :class:`~symquad.control.state_feedback.StateFeedbackController`, ``"cascade"`` for a
    :class:`~symquad.control.cascade.CascadeController`; ParameterError for anything else."""
    if isinstance(controller, PIDController):
        return "pid"
    if isinstance(controller, StateFeedbackController):
        return "state-feedback"
    if isinstance(controller, CascadeController):
        return "cascade"
    raise ParameterError(
        "controller must be a PIDController, a StateFeedbackController or a CascadeController, "
        f"got {type(controller).__name__}"
    )


def plant_rhs(x, u, p, d):
    """``xdot`` of the model plus an inertial force ``d[0:3]`` and a body torque ``d[3:6]``.

    Examples
    --------
    >>> import casadi as ca
    >>> from symquad import build_model
    >>> f = plant_rhs(ca.DM.zeros(12), ca.DM.zeros(4), build_model().p0, ca.DM([0, 0, 1, 0, 0, 0]))
    >>> float(f[5]) > -9.81                      # 1 N up against gravity
    True
    """
    xdot = dynamics(x, u, p)["xdot"]
    q = unpack_params(p)
    return xdot + ca.vertcat(ca.DM.zeros(3), d[0:3] / q["mass"], ca.DM.zeros(3), d[3:6] / q["inertia"])


def _delay_line(w, stages: list[list], q) -> tuple[Any, list]:
    """The command delayed by ``q`` whole periods (bits of ``q`` pass or bypass each stage), and the
    next content of the stages: each shifts its input in."""
    sig, nxt = w, []
    for i, stage in enumerate(stages):
        bit = ca.fmod(ca.floor(q / 2**i), 2)
        nxt.append([sig] + stage[:-1])
        sig = ca.if_else(bit > 0.5, stage[-1], sig)
    return sig, nxt


def _command(x, xi, r, c, a, antiwindup: str, kind: str, perturb: dict) -> dict[str, Any]:
    """The controller update of one period: the law, the gain factors ``a[0:3]`` on the torque
    commands (``a`` None: none), the perturbations at :data:`~symquad.loop.actuator.BREAK_POINTS`
    and the rotor-speed command held over the period."""
    if kind == "cascade":
        law = cascade_law(x, xi, r, c, perturb={k: v for k, v in perturb.items() if k in CASCADE_BREAK_POINTS})
        law["xi_next"] = law["z_next"]
    else:
        law = (control_law if kind == "pid" else state_feedback_law)(x, xi, r, c, antiwindup)
    v = law["v_cmd"]
    taps = {name: v[1 + i] for i, name in enumerate(BREAK_POINTS[:3])}
    taps.update(law.get("taps", {}))
    if a is None and not any(name in perturb for name in BREAK_POINTS[:3]):
        v_used, w_c = v, law["w"]  # the law's own command: the plain closed loop
    else:
        if a is not None:
            tau_c = a[0:3] * v[1:4]
            taps = {name: tau_c[i] for i, name in enumerate(BREAK_POINTS[:3])}
        if kind == "cascade":
            qk = CASCADE_VECTOR_LAYOUT.unpack(c)
            mix, w_max = ca.reshape(qk["mix"], 4, 4), qk["w_max"]
        else:
            q = unpack_control(c[:N_C])
            mix, w_max = q["mix"], q["w_max"]
        tau = ca.vertcat(*[taps[name] + perturb.get(name, 0) for name in BREAK_POINTS[:3]])
        v_used = ca.vertcat(v[0], tau)
        gamma = ca.fmin(ca.fmax(ca.mtimes(mix, v_used), 0), w_max**2)
        w_c = ca.sqrt(gamma)
    taps.update({name: w_c[i] for i, name in enumerate(BREAK_POINTS[3:])})
    if any(name in perturb for name in BREAK_POINTS[3:]):
        w = ca.vertcat(*[taps[name] + perturb.get(name, 0) for name in BREAK_POINTS[3:]])
    else:
        w = w_c
    return {"xi_next": law["xi_next"], "w": w, "v_cmd": v_used, "taps": taps}


def _rhs(z, u, p, d, tau_m):
    """The plant (and with ``tau_m`` the motor lag of the speeds ``z[12:]``) driven by ``u``."""
    if tau_m is None:
        return plant_rhs(z, u, p, d)
    return ca.vertcat(plant_rhs(z[:N_STATES], z[N_STATES:], p, d), (u - z[N_STATES:]) / tau_m)


def period_map(
    xa,
    r,
    d,
    p,
    c,
    a=None,
    antiwindup: str = DEFAULT_ANTIWINDUP,
    n_substeps: int = 1,
    layout: ActuatorLayout | None = None,
    *,
    kind: str = "pid",
    perturb: dict | None = None,
    continuous: bool = False,
    sensors: SensorLayout | None = None,
    s=None,
    n=None,
) -> dict[str, Any]:
    """One controller period of the closed loop (and its actuator path), as expressions.

    The one writing of the period: the controller update, the command held over the period
    (through the actuator path of ``layout``) and ``n_substeps`` RK4 substeps of the plant.
    :func:`closed_loop_functions` makes its ``cl_step`` from it (for the plain loop with
    substeps, from its two halves, the update and one substep, with the substeps a loop in C);
    :mod:`symquad.analysis.loop_breaking` linearises it.

    Parameters
    ----------
    xa : SX (16 + layout.n_states)
        ``[x, xi, motor speeds, delay line]``.
    r, d, p, c : SX
        Setpoints, disturbance, plant parameters, controller vector (:data:`~symquad.control.pid.N_C`
        entries for the PID, :data:`~symquad.control.state_feedback.N_SF` for the state feedback).
    a : SX (5), optional
        Actuator vector, :data:`~symquad.loop.actuator.ACTUATOR_LABELS`; None (with ``layout``
        None): the plain closed loop, the law's command straight to the rotors.
    antiwindup : str
    n_substeps : int
        RK4 steps per period.
    layout : ActuatorLayout, optional
        The actuator path's code structure (None: the plain closed loop).
    kind : str
        The control law, one of :data:`CONTROLLER_KINDS` (an actuator path needs the PID).
    perturb : dict, optional
        Signal name (:data:`~symquad.loop.actuator.BREAK_POINTS`) -> an expression added to the
        command at that signal on its way to the plant (a torque perturbation passes through the
        mixer into the rotor commands). Its Jacobians give the loops broken at any of these
        signals (:func:`symquad.analysis.loop_breaking.broken_loop`). The cascade adds the signals
        between its levels, :data:`~symquad.control.cascade.CASCADE_BREAK_POINTS` (``taps`` then
        holds them too).
    continuous : bool
        Return the time derivative of ``[x, xi, motor speeds]`` of the loop with the sampling
        removed (the controller acting continuously, ``xi' = (xi_next - xi) / period``) instead
        of the next sample. Needs a layout without delay line (and no sensor chain).
    sensors : SensorLayout, optional
        The sensor chain's code structure (:mod:`symquad.control.sensors`; None: the controller
        reads the true state, the paper's loop). Its states follow the actuator's in ``xa``;
        the control law reads :func:`~symquad.control.sensors.measure`'s ``x_meas`` (filtered
        gyro, estimated angles) and the accelerometer samples the specific force at the end of
        the period.
    s : SX (N_S), optional
        The runtime sensor vector (:data:`~symquad.control.sensors.SENSOR_VECTOR_LABELS`), with ``sensors``.
    n : SX (sensors.n_noise), optional
        The sensor errors of the period (:func:`~symquad.control.sensors.noise_labels`), with ``sensors``:
        :data:`~symquad.control.sensors.NOISE_LABELS` at the period's first sample, then those of the
        gyro's samples ``1 .. gyro_rate_multiple - 1`` inside the period (sample ``i`` reads the rates
        after ``i n_substeps / gyro_rate_multiple`` substeps plus ``n[7 + 3 (i - 1) : 7 + 3 i]``).

    Returns
    -------
    dict
        ``xa_next`` (or ``xa_dot``), ``w`` (rotor-speed commands leaving the controller side after
        the break, 4), ``v_cmd`` (thrust and torque commands after the gain factors, 4), and
        ``taps``: the controller-side value of each signal of :data:`~symquad.loop.actuator.BREAK_POINTS`
        by name (a torque's before its perturbation; the rotors' after the torques' perturbations);
        with ``sensors`` also ``meas`` (:func:`~symquad.control.sensors.measure`'s signals).

    Examples
    --------
    >>> import casadi as ca
    >>> xa, r, d, p, c = (ca.SX.sym(n, k) for n, k in (("xa", 16), ("r", 4), ("d", 6), ("p", 25), ("c", N_C)))
    >>> period_map(xa, r, d, p, c, antiwindup="none", n_substeps=2)["xa_next"].shape
    (16, 1)
    """
    perturb = dict(perturb or {})
    kind = as_choice("kind", kind, CONTROLLER_KINDS)
    points = BREAK_POINTS + (CASCADE_BREAK_POINTS if kind == "cascade" else ())
    unknown = sorted(set(perturb) - set(points))
    if unknown:
        raise ParameterError(
            f"perturb: unknown break point {unknown[0]!r} for a {kind} controller; allowed: {', '.join(points)}"
        )
    n_substeps = as_int("n_substeps", n_substeps, minimum=1)
    if (a is None) != (layout is None):
        raise ParameterError("period_map needs the actuator vector a and its layout together (or neither)")
    if layout is not None and kind != "pid":
        raise ParameterError(f"an actuator is supported with the PID only, not a {kind} controller")
    lay = layout or ActuatorLayout()
    if continuous and lay.delay_capacity:
        raise ParameterError("the continuous loop has no delay line: apply a delay as exp(-s tau)")
    if sensors is not None and not isinstance(sensors, SensorLayout):
        raise ParameterError(f"sensors must be a SensorLayout or None, got {type(sensors).__name__}")
    if (sensors is None) != (s is None) or (sensors is None) != (n is None):
        raise ParameterError("period_map needs the sensor layout, its vector s and the errors n together (or none)")
    if continuous and sensors is not None:
        raise ParameterError("the sensor chain is sampled: the continuous loop has no filters (use sampled=True)")
    if sensors is not None and n.numel() != sensors.n_noise:
        raise ParameterError(
            f"n must have the sensor layout's {sensors.n_noise} entries (gyro_rate_multiple "
            f"{sensors.gyro_rate_multiple}), got {n.numel()}"
        )
    if sensors is not None and n_substeps % sensors.gyro_rate_multiple:
        raise ParameterError(
            f"n_substeps must be a multiple of gyro_rate_multiple {sensors.gyro_rate_multiple} (the gyro samples "
            f"on the RK4 substeps), got {n_substeps}"
        )
    n_xi, _, _, i_period = _kind_sizes(kind)
    x, xi = xa[:N_STATES], xa[N_STATES : N_STATES + n_xi]
    k = N_STATES + n_xi
    wm = None
    if lay.motor_lag:
        wm, k = xa[k : k + N_INPUTS], k + N_INPUTS
    slot = [xa[k + N_INPUTS * i : k + N_INPUTS * (i + 1)] for i in range(lay.line_slots)]
    stages = [slot[2**i - 1 : 2 ** (i + 1) - 1] for i in range(lay.stages)]
    period = c[i_period]
    meas = None
    x_law = x
    if sensors is not None:
        k_s = k + N_INPUTS * lay.line_slots
        meas = measure(x, xa[k_s : k_s + sensors.n_states], n, s, period, sensors)
        x_law = meas["x_meas"]
    cmd = _command(x_law, xi, r, c, a, antiwindup, kind, perturb)
    w = cmd["w"]
    out = {"w": w, "v_cmd": cmd["v_cmd"], "taps": cmd["taps"]}
    if meas is not None:
        out["meas"] = meas
    tau_m = None if wm is None else a[4]
    z = x if wm is None else ca.vertcat(x, wm)
    if continuous:
        xi_dot = (cmd["xi_next"] - xi) / period
        zdot = _rhs(z, w, p, d, tau_m)
        out["xa_dot"] = ca.vertcat(zdot[:N_STATES], xi_dot, zdot[N_STATES:])
        return out
    h = period if n_substeps == 1 else period / n_substeps
    if slot:  # delay D = q n + r plant steps: substeps j < r apply the command of q + 1 periods ago
        q_periods = ca.floor((a[3] + 0.5) / n_substeps)
        rest = a[3] - q_periods * n_substeps
        newer, stages = _delay_line(w, stages, q_periods)
    u = w
    gyro_lay = sensors if sensors is not None and sensors.gyro_rate_multiple > 1 else None
    xf, inside = None, {}
    if gyro_lay is not None and meas is not None:  # the filters' states after the period's first sample
        xf = meas["xs_filters"][: filter_states(gyro_lay)]
        m_gyro = gyro_lay.gyro_rate_multiple  # the other samples: after these substeps (substep -> sample)
        inside = {i * n_substeps // m_gyro: i for i in range(1, m_gyro)}
    for j in range(n_substeps):
        u = w if not slot else ca.if_else(j < rest, slot[-1], newer)
        z = rk4(lambda zz, u=u: _rhs(zz, u, p, d, tau_m), z, h)
        if gyro_lay is not None and xf is not None and n is not None and j + 1 in inside:  # sample i, filtered
            i = inside[j + 1]
            xf = gyro_filters(xf, z[9:12] + n[N_NOISE + 3 * (i - 1) : N_NOISE + 3 * i], s, gyro_lay)[1]
    parts = [z[:N_STATES], cmd["xi_next"]]
    if wm is not None:
        parts.append(z[N_STATES:])
    if slot:
        parts += [v for stage in stages for v in stage] + [newer]
    if sensors is not None and meas is not None:
        if xf is not None:
            parts += [xf, meas["xs_filters"][filter_states(sensors) :]]  # the newest filter states
        else:
            parts.append(meas["xs_filters"])
        if sensors.estimator == "complementary":  # the accelerometer's sample at the end of the period
            spinning = u if wm is None else z[N_STATES:]
            parts.append(accelerometer_state(z[:N_STATES], spinning, p, d))
    out["xa_next"] = ca.vertcat(*parts)
    return out


def check_structure(kind: str, layout: ActuatorLayout | None, sensors: SensorLayout | None) -> str:
    """Check the structure of a closed loop: the controller kind (returned), the actuator layout and the
    sensor chain's layout (each None, or of its type; an actuator only with the PID).

    Raises
    ------
    ParameterError
        On a bad or unsupported combination.

    Examples
    --------
    >>> check_structure("pid", None, None)
    'pid'
    """
    kind = as_choice("kind", kind, CONTROLLER_KINDS)
    if layout is not None and not isinstance(layout, ActuatorLayout):
        raise ParameterError(f"layout must be an ActuatorLayout or None, got {type(layout).__name__}")
    if layout is not None and kind != "pid":
        raise ParameterError(f"an actuator is supported with the PID only, not a {kind} controller")
    if sensors is not None and not isinstance(sensors, SensorLayout):
        raise ParameterError(f"sensors must be a SensorLayout or None, got {type(sensors).__name__}")
    return kind


def closed_loop_functions(
    antiwindup: str,
    n_substeps: int = 1,
    chunk: int = 1000,
    kind: str = "pid",
    *,
    in_process: bool = True,
    layout: ActuatorLayout | None = None,
    sensors: SensorLayout | None = None,
) -> dict[str, ca.Function]:
    """The closed-loop step and rollout as CasADi Functions: the one builder of a controller period.

    Parameters
    ----------
    antiwindup : str
        One of :data:`symquad.control.pid.ANTIWINDUP`.
    n_substeps : int
        RK4 steps per controller period (``dt = period / n_substeps``).
    chunk : int
        Number of controller periods the rollout covers.
    kind : str
        The control law, one of :data:`CONTROLLER_KINDS`: ``"pid"`` (the paper's,
        :func:`symquad.control.pid.control_law`, ``c`` of the PID) or ``"state-feedback"``
        (:func:`symquad.control.state_feedback.state_feedback_law`, its longer ``c``) or
        ``"cascade"`` (:func:`symquad.control.cascade.cascade_law`: ``xa = [x, z (12)]``, ``r``
        the 10 entries of :data:`~symquad.control.cascade.CASCADE_SETPOINT_LAYOUT`, ``c`` its vector ``k``).
    in_process : bool
        ``False``: ``cl_rollout`` is only for code generation (no in-process ``mapaccum`` is
        built; see :func:`symquad.codegen.driver_loop.loop_function`).
    layout : ActuatorLayout, optional
        The actuator path between controller and rotors (:mod:`symquad.loop.actuator`): ``xa``
        then carries its states and ``c`` is ``[controller vector; actuator vector a]``
        (:data:`~symquad.control.pid.N_C` + :data:`~symquad.loop.actuator.N_A` entries). None
        (default): the plain closed loop, ``xa = [x, xi]``.
    sensors : SensorLayout, optional
        The sensor chain between plant and controller (:mod:`symquad.control.sensors`,
        :meth:`~symquad.control.sensors.SensorChain.layout`): ``xa`` then ends with its states,
        ``c`` with the sensor vector ``s`` (:data:`~symquad.control.sensors.N_S` entries) and
        ``cl_step`` takes a sixth input, the sensor errors ``n`` of the period
        (:func:`~symquad.control.sensors.noise_labels`, ``sensors.n_noise`` entries, one column per
        period in the rollout).
        None (default): the controller reads the true state, exactly the paper's loop.

    Returns
    -------
    dict
        ``cl_step(xa, r, d, p, c[, n]) -> (xa_next, w, v_cmd)`` and
        ``cl_rollout`` (``chunk`` periods of it, a :func:`symquad.codegen.driver_loop.loop_function`:
        ``r`` and ``d`` have one column per period, ``p`` and ``c`` are held, the outputs
        have one column per period).

    Examples
    --------
    >>> fns = closed_loop_functions("reset", 2, 10)
    >>> fns["cl_rollout"].size_in("r")
    (4, 10)
    >>> act = closed_loop_functions("none", 1, 10, layout=ActuatorLayout(motor_lag=True))
    >>> act["cl_step"].size_in("xa"), act["cl_step"].size_in("c")[0] - N_C
    ((20, 1), 5)
    """
    n_substeps = as_int("n_substeps", n_substeps, minimum=1)
    chunk = as_int("chunk", chunk, minimum=1)
    kind = check_structure(kind, layout, sensors)
    n_act = 0 if layout is None else layout.n_states
    n_sen = 0 if sensors is None else sensors.n_states
    n_xi, n_r, n_c, i_period = _kind_sizes(kind)
    xa = ca.SX.sym("xa", N_STATES + n_xi + n_act + n_sen)
    r = ca.SX.sym("r", n_r)
    d = ca.SX.sym("d", len(DISTURBANCE_LABELS))
    p = ca.SX.sym("p", N_PARAMS)
    n_a = 0 if layout is None else N_A
    c = ca.SX.sym("c", n_c + n_a + (0 if sensors is None else N_S))
    ctl = c if layout is None and sensors is None else c[:n_c]
    a = None if layout is None else c[N_C : N_C + N_A]
    # What the rotors deliver and how many saturate follow from w and v_cmd: computed in
    # numpy after the run (see ClosedLoop._result), which keeps the kernel lean.
    names_in, names_out = ["xa", "r", "d", "p", "c"], ["xa_next", "w", "v_cmd"]
    step: ca.Function
    if sensors is not None:
        sv, nv = c[n_c + n_a :], ca.SX.sym("n", sensors.n_noise)
        m = period_map(xa, r, d, p, ctl, a, antiwindup, n_substeps, layout, kind=kind, sensors=sensors, s=sv, n=nv)
        outs = ca.cse([m["xa_next"], m["w"], m["v_cmd"]])
        names_in = names_in + ["n"]
        step = ca.Function("cl_step", [xa, r, d, p, c, nv], outs, names_in, names_out)
    elif layout is None and n_substeps > 1:
        # the substeps as a loop, in C too: code size and compile time independent of n_substeps
        cmd = _command(xa[:N_STATES], xa[N_STATES:], r, ctl, None, antiwindup, kind, {})
        held = ca.vertcat(cmd["w"], p, d, ctl[i_period] / n_substeps)
        law_fn = ca.Function(
            "cl_law",
            [xa, r, d, p, c],
            ca.cse([held, cmd["xi_next"], cmd["w"], cmd["v_cmd"]]),
            names_in,
            ["held", "xi_next", "w", "v_cmd"],
        )
        step = sampled_step(law_fn, _substep_function(), n_substeps, name="cl_step", names_out=names_out)
    else:
        m = period_map(xa, r, d, p, ctl, a, antiwindup, n_substeps, layout, kind=kind)
        outs = ca.cse([m["xa_next"], m["w"], m["v_cmd"]])
        step = ca.Function("cl_step", [xa, r, d, p, c], outs, names_in, names_out)
    # In process this is a mapaccum; compiled it becomes symquad's generated driver loop.
    rollout = loop_function(
        step,
        chunk,
        name="cl_rollout",
        per_step=[True, True, False, False] + ([True] if sensors is not None else []),
        names_in=names_in,
        names_out=names_out,
        in_process=in_process,
    )
    return {"cl_step": step, "cl_rollout": rollout}


def actuated_functions(antiwindup: str, n_substeps: int, chunk: int, layout: ActuatorLayout) -> dict[str, ca.Function]:
    """:func:`closed_loop_functions` with the actuator path of ``layout`` (PID), a thin wrapper.

    Examples
    --------
    >>> fns = actuated_functions("none", 1, 10, ActuatorLayout(motor_lag=True))
    >>> fns["cl_step"].size_in("xa")
    (20, 1)
    """
    if not isinstance(layout, ActuatorLayout):
        raise ParameterError(f"layout must be an ActuatorLayout, got {type(layout).__name__}")
    return closed_loop_functions(antiwindup, n_substeps, chunk, layout=layout)


def _substep_function() -> ca.Function:
    """One RK4 substep ``cl_sub(x, held) -> x_next`` of the plant, ``held = [w (4), p, d (6), h]``."""
    x = ca.SX.sym("x", N_STATES)
    held = ca.SX.sym("held", N_INPUTS + N_PARAMS + len(DISTURBANCE_LABELS) + 1)
    w, p = held[:N_INPUTS], held[N_INPUTS : N_INPUTS + N_PARAMS]
    d, h = held[N_INPUTS + N_PARAMS : -1], held[-1]
    x_next = rk4(lambda z: _rhs(z, w, p, d, None), x, h)
    return ca.Function("cl_sub", [x, held], ca.cse([x_next]), ["x", "held"], ["x_next"])


def cvodes_plant(period: float, rtol: float, atol: float) -> ca.Function:
    """The plant over one controller period by CVODES: ``plant(x0, u=[w (4), d (6)], p) -> xf``.

    The accurate reference of the ``"cvodes"`` backend; the controller is evaluated between calls.
    """
    x = ca.SX.sym("x", N_STATES)
    u = ca.SX.sym("u", N_INPUTS + len(DISTURBANCE_LABELS))
    p = ca.SX.sym("p", N_PARAMS)
    ode = plant_rhs(x, u[:N_INPUTS], p, u[N_INPUTS:])
    return ca.integrator(
        "plant",
        "cvodes",
        {"x": x, "u": u, "p": p, "ode": ode},
        0.0,
        period,
        {"abstol": atol, "reltol": rtol, "max_num_steps": 100000},
    )


def sensor_layout(sensors: SensorChain | None) -> SensorLayout | None:
    """The code structure of a sensor chain argument: None for None or the idealised chain.

    Raises
    ------
    ParameterError
        If ``sensors`` is neither None nor a :class:`~symquad.control.sensors.SensorChain`.

    Examples
    --------
    >>> sensor_layout(None) is None, sensor_layout(SensorChain()) is None
    (True, True)
    >>> sensor_layout(SensorChain(gyro_cutoff=30.0)).tag
    'lp'
    """
    if sensors is None:
        return None
    if not isinstance(sensors, SensorChain):
        raise ParameterError(f"sensors must be a SensorChain or None, got {type(sensors).__name__}")
    return sensors.layout()


def accelerometer_state(x, u, p, d):
    """The accelerometer's sample as the loop keeps it (:data:`~symquad.control.sensors.ACCEL_STATE_LABELS`):
    the thrust's specific force ``T / m`` [m/s^2] along the body's z axis and the rest,
    ``(F - kd v) / m`` [m/s^2] inertial (drag and the disturbance force ``d[0:3]``), so that
    ``acc_thrust e3 + R^T acc_e`` is :func:`~symquad.control.sensors.specific_force` of
    :func:`plant_rhs` without a rotation here.

    Examples
    --------
    >>> import casadi as ca
    >>> from symquad import build_model
    >>> from symquad.control.sensors import specific_force
    >>> m = build_model()
    >>> x, u, d = ca.DM.zeros(12), ca.DM.ones(4) * 400.0, ca.DM([0, 0, 0, 0, 0, 0])
    >>> a = accelerometer_state(x, u, m.p0, d)
    >>> f = specific_force(x, plant_rhs(x, u, m.p0, d), m.params.gravity)
    >>> bool(abs(float(a[0]) - float(f[2])) < 1e-12)
    True
    """
    q = unpack_params(p)
    thrust = dynamics(x, u, p)["thrust"]
    return ca.vertcat(thrust / q["mass"], (d[0:3] - q["kd"] * x[3:6]) / q["mass"])


def sensor_rest_state(model: QuadModel, op: OperatingPoint, sensors: SensorChain, period: float) -> np.ndarray:
    """The sensor states at an operating point: filters at rest at its body rates, the estimate at
    its angles, the accelerometer's sample there (:func:`accelerometer_state`,
    :meth:`SensorChain.initial_state`)."""
    acc = accelerometer_state(ca.DM(op.x), ca.DM(op.u), model.p0, ca.DM.zeros(len(DISTURBANCE_LABELS)))
    return sensors.initial_state(sensors.layout(), op.x, np.array(ca.evalf(acc)).ravel(), period)


def _linearizable_kind(controller) -> str:
    """The kind of a controller whose closed loop linearises about zero integrators (the PID's and the
    state feedback's); the cascade's memory has a trim of its own: ParameterError pointing to it."""
    kind = controller_kind(controller)
    if kind == "cascade":
        raise ParameterError(
            "the cascade's closed loop is linearised by symquad.analysis.linearize_cascade (its memory holds "
            "a trim: the held thrust, the previous samples), not by linearize_closed_loop"
        )
    return kind


def closed_loop_linear(
    model: QuadModel,
    controller: PIDController,
    sensors: SensorChain,
    op: OperatingPoint | None = None,
    n_substeps: int = 1,
) -> dict[str, Any]:
    """The exact linear sampled closed loop with a sensor chain, its noise inputs and outputs.

    ``xa+ = A xa + B_d d + B_n n``, the rotor-speed commands ``w = C_w xa + D_w n`` and the
    thrust and torque commands ``v_cmd = C_v xa + D_v n`` (the sample's errors reach the command
    at once), all as deviations about the operating point.

    Returns
    -------
    dict
        ``A, B_d, B_n, C_w, D_w, C_v, D_v`` (numpy), ``xa0`` (the operating point's augmented
        state), ``op``, ``states`` (labels) and ``layout``.

    Examples
    --------
    >>> from symquad import build_model, presets
    >>> from symquad.control.pid import pid_controller
    >>> m = build_model(presets.gibiansky())
    >>> lin = closed_loop_linear(m, pid_controller(m.params), SensorChain(gyro_cutoff=30.0))
    >>> lin["A"].shape, lin["B_n"].shape, lin["states"][16]
    ((22, 22), (22, 7), 'gyro_lp_x1_wx')
    """
    if not isinstance(model, QuadModel):
        raise ParameterError(f"model must be a QuadModel, got {type(model).__name__}")
    if not isinstance(sensors, SensorChain):
        raise ParameterError(f"sensors must be a SensorChain, got {type(sensors).__name__}")
    kind = _linearizable_kind(controller)
    op = reference_hover(model) if op is None else op
    if not isinstance(op, OperatingPoint):
        raise ParameterError(f"op must be an OperatingPoint, got {type(op).__name__}")
    sensors.check_rate(controller.period)
    lay = sensors.layout() or SensorLayout()
    step = closed_loop_functions(controller.antiwindup, n_substeps, 1, kind=kind, sensors=lay)["cl_step"]
    xa = ca.SX.sym("xa", step.size1_in(0))
    d = ca.SX.sym("d", len(DISTURBANCE_LABELS))
    nv = ca.SX.sym("n", lay.n_noise)
    r = controller.setpoints([0.0], z0=float(op.x[2]))[0]
    c = np.concatenate([controller.vector(), sensors.vector(controller.period)])
    nxt, w, v = step(xa, r, d, model.p0, c, nv)
    jac = ca.Function(
        "cl_linear",
        [xa, d, nv],
        [ca.jacobian(nxt, xa), ca.jacobian(nxt, d), ca.jacobian(nxt, nv)]
        + [ca.jacobian(y, z) for y in (w, v) for z in (xa, nv)],
    )
    xs0 = sensor_rest_state(model, op, sensors, controller.period) if sensors.layout() else np.zeros(0)
    xa0 = np.concatenate([op.x, np.zeros(len(CONTROLLER_STATE_LABELS)), xs0])
    vals = [np.array(v) for v in jac(xa0, np.zeros(len(DISTURBANCE_LABELS)), np.zeros(lay.n_noise))]
    names = ("A", "B_d", "B_n", "C_w", "D_w", "C_v", "D_v")
    out: dict[str, Any] = dict(zip(names, vals))
    out.update(xa0=xa0, op=op, layout=lay, states=tuple(CLOSED_LOOP_STATE_LABELS) + tuple(lay.state_labels()))
    return out


def closed_loop_jacobians(
    model: QuadModel, controller: PIDController, op: OperatingPoint | None = None, n_substeps: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray, OperatingPoint]:
    """The exact Jacobians of one closed-loop period about an operating point (no python-control).

    Returns ``(A, B, xa0, op)``: ``A`` the Jacobian of the next augmented state with respect to
    the augmented state, ``B`` with respect to the disturbance, both at ``xa0`` (the operating
    point's plant state, zero integrators) and zero disturbance; see :func:`linearize_closed_loop`.

    Examples
    --------
    >>> from symquad import build_model, presets
    >>> from symquad.control.pid import pid_controller
    >>> m = build_model(presets.gibiansky())
    >>> A, B, xa0, op = closed_loop_jacobians(m, pid_controller(m.params))
    >>> A.shape, B.shape
    ((16, 16), (16, 6))
    """
    if not isinstance(model, QuadModel):
        raise ParameterError(f"model must be a QuadModel, got {type(model).__name__}")
    kind = _linearizable_kind(controller)
    op = reference_hover(model) if op is None else op
    if not isinstance(op, OperatingPoint):
        raise ParameterError(f"op must be an OperatingPoint, got {type(op).__name__}")
    step = closed_loop_functions(controller.antiwindup, n_substeps, 1, kind=kind)["cl_step"]
    xa = ca.SX.sym("xa", step.size1_in(0))
    d = ca.SX.sym("d", len(DISTURBANCE_LABELS))
    r = controller.setpoints([0.0], z0=float(op.x[2]))[0]
    nxt = step(xa, r, d, model.p0, controller.vector())[0]
    jac = ca.Function("cl_jacobians", [xa, d], [ca.jacobian(nxt, xa), ca.jacobian(nxt, d)])
    xa0 = np.concatenate([op.x, np.zeros(len(CONTROLLER_STATE_LABELS))])
    A, B = (np.array(v) for v in jac(xa0, np.zeros(len(DISTURBANCE_LABELS))))
    return A, B, xa0, op


def linearize_closed_loop(
    model: QuadModel,
    controller: PIDController,
    op: OperatingPoint | None = None,
    n_substeps: int = 1,
    *,
    sensors: SensorChain | None = None,
) -> control.StateSpace:
    """The discrete closed loop about an operating point, from exact Jacobians.

    Parameters
    ----------
    model : QuadModel
        The plant.
    controller : PIDController or StateFeedbackController
        The sampled controller (its period is the sample time). Its setpoint is taken as
        constant, the value at ``t = 0``.
    op : OperatingPoint, optional
        Where to linearise: the plant state and zero integrators. Hover at 10 m by default.
    n_substeps : int
        RK4 steps per controller period, as in the simulation.
    sensors : SensorChain, optional
        The sensor chain the controller reads through (None or the idealised chain: the true
        state). A chain with a layout adds its states (after the integrators) and the sensor
        errors :func:`~symquad.control.sensors.noise_labels` as inputs after the disturbance.

    Returns
    -------
    control.StateSpace
        Discrete (``dt = controller.period``); states :data:`CLOSED_LOOP_STATE_LABELS` as
        deviations from the operating point; inputs the disturbance
        :data:`~symquad.sim.runner.DISTURBANCE_LABELS` (force N, torque N m), held over each
        period; outputs the states. ``sys.linearization`` is its
        :class:`~symquad.linear.linearization.Linearization` record (``x0``: the operating point's augmented state).

    Raises
    ------
    ParameterError
        On arguments of the wrong type.

    Examples
    --------
    >>> from symquad import build_model, presets
    >>> from symquad.control.pid import pid_controller
    >>> m = build_model(presets.gibiansky())
    >>> sys = linearize_closed_loop(m, pid_controller(m.params, antiwindup="none"))
    >>> sys.dt, int(sum(abs(sys.poles()) < 1 - 1e-9))  # all but x, y, z and the idle xi_z decay
    (0.005, 12)
    """
    states, units = CLOSED_LOOP_STATE_LABELS, CLOSED_LOOP_STATE_UNITS
    inputs, input_units = DISTURBANCE_LABELS, DISTURBANCE_UNITS
    if sensors is None or sensor_layout(sensors) is None:
        A, B, xa0, op = closed_loop_jacobians(model, controller, op, n_substeps)
    else:
        lin = closed_loop_linear(model, controller, sensors, op, n_substeps)
        A, B, xa0, op = lin["A"], np.hstack([lin["B_d"], lin["B_n"]]), lin["xa0"], lin["op"]
        states, units = lin["states"], units + tuple(lin["layout"].state_units())
        lay = lin["layout"]  # the errors of the period's first sample, then of the gyro's other samples
        inputs = inputs + lay.noise_labels()
        input_units = input_units + NOISE_UNITS + ("rad/s",) * (lay.n_noise - len(NOISE_UNITS))
    import control  # here, not at the top: simulations never load python-control

    from ..linear.linearization import Linearization

    n = len(states)
    sys = control.ss(
        A,
        B,
        np.eye(n),
        np.zeros((n, B.shape[1])),
        controller.period,
        states=list(states),
        inputs=list(inputs),
        outputs=list(states),
        name="closed_loop",
    )
    sys.linearization = Linearization(
        x0=xa0,
        u0=np.zeros(len(inputs)),
        y0=xa0,
        states=tuple(states),
        inputs=tuple(inputs),
        outputs=tuple(states),
        state_units=tuple(units),
        input_units=tuple(input_units),
        output_units=tuple(units),
        params_name=model.params.name,
        input_set="disturbance",
        output_set="full",
        dt=controller.period,
        operating_point=op,
    )
    return sys
