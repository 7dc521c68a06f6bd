"""Nonlinear closed-loop simulation: the plant with a sampled controller (PID, state feedback, cascade).

The controller (:mod:`symquad.control.pid`, :mod:`symquad.control.state_feedback` or the cascade of
:mod:`symquad.control.cascade`) samples the state every ``period`` seconds and
holds its rotor-speed command (zero-order hold); the plant (:func:`symquad.model.equations.dynamics`
plus the external disturbances) is integrated over each period by ``n_substeps`` fixed RK4
steps of ``dt`` (:mod:`symquad.model.integrate`), or by CVODES as the accurate reference.

What depends on the controller's kind (the names of its law Function's memory and vector, its
memory's and setpoint's signals, its first memory, its setpoints, its mixer, its metadata and the
signals it adds) is one :class:`KindAdapter` per kind (:func:`kind_adapter`). A cascade flight's
memory is ``z`` (:data:`~symquad.control.cascade.CASCADE_STATE_LAYOUT`, from
:meth:`~symquad.control.cascade.CascadeController.initial_memory`), its setpoints its reference's
(:meth:`~symquad.control.cascade.CascadeController.setpoints`); after the run the law is evaluated
once more over all samples (one vectorised call) for the signals between its levels
(:data:`CASCADE_SIGNALS`, the attitude setpoint as angles :data:`ATTITUDE_SETPOINT_LABELS`), and
``meta["tracking"]`` holds :func:`~symquad.sim.metrics.tracking_metrics`.

The closed-loop step (controller update, hold, RK4 substeps) is one CasADi Function
``cl_step(xa, r, d, p, c)`` of the augmented state ``xa = [x (12), xi (4)]`` (the cascade's
``[x, z]``), the setpoints ``r`` (4; the cascade's :data:`~symquad.control.cascade.CASCADE_SETPOINT_LAYOUT`),
the disturbance ``d = [F (3, inertial, N), tau (3, body, N m)]``, the plant
parameters ``p`` (25) and the controller vector ``c``. ``cl_rollout`` is its ``mapaccum``
over a chunk of periods, so the loop over periods runs inside (compiled) CasADi; Python
only loops over chunks and checks each for divergence. Backends:

``"auto"`` (default)
    ``"compiled"`` where a C compiler works, else ``"casadi"`` with one warning that says why;
``"compiled"``
    ``cl_step`` and ``cl_rollout`` generated as C, compiled and cached (on disk by
    :mod:`symquad.codegen.generate`, once per process by :mod:`symquad.loop.kernels`); a failing
    compiler raises ``CodegenError``;
``"casadi"``
    the same Functions in CasADi's virtual machine;
``"cvodes"``
    ``casadi.integrator`` (CVODES, tolerances ``rtol``, ``atol``) over each period, the
    controller evaluated in between: the accurate reference, slow.

Setpoints and disturbances are sampled at the controller instants and held over the period.
Divergence (a non-finite state or ``|theta| >= theta_limit``) stops the run: the result
keeps the samples before it, with ``status="diverged"`` and the time.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .._checks import as_choice, as_int, as_positive, as_vector
from .._limits import check_memory, check_steps
from .._progress import progress
from ..codegen.generate import BACKENDS as CODE_BACKENDS
from ..control.cascade import (
    CASCADE_BREAK_POINTS,
    CASCADE_SETPOINT_LAYOUT,
    CASCADE_SETPOINT_UNITS,
    CASCADE_STATE_LAYOUT,
    CASCADE_STATE_UNITS,
    CASCADE_VECTOR_LAYOUT,
    CascadeController,
)
from ..control.missions import WaypointMission
from ..control.pid import CONTROLLER_STATE_LABELS, N_XI, SETPOINT_LABELS, PIDController, unpack_control
from ..control.sensors import N_S, SensorChain, SensorLayout, measure, specific_force
from ..control.state_feedback import StateFeedbackController
from ..errors import ParameterError, SimulationError
from ..loop.actuator import Actuator
from ..loop.kernels import kernel_key, prepare
from ..loop.step import (
    CLOSED_LOOP_STATE_UNITS,
    DISTURBANCE_LABELS,
    DISTURBANCE_UNITS,
    controller_kind,
    cvodes_plant,
    plant_rhs,
    sensor_layout,
)
from ..loop.step import closed_loop_functions as closed_loop_functions  # its former home: imports keep working
from ..model.allocation import VIRTUAL_INPUT_LABELS, VIRTUAL_INPUT_UNITS
from ..model.equations import INPUT_LABELS, INPUT_UNITS, N_INPUTS, N_STATES, STATE_LABELS, STATE_UNITS, QuadModel
from ..model.paramfile import params_to_toml
from .metrics import tracking_metrics
from .results import SimResult

__all__ = [
    "simulate",
    "closed_loop",
    "ClosedLoop",
    "BACKENDS",
    "DEFAULT_THETA_LIMIT",
    "substeps",
    "periods",
    "describe_reference",
    "attitude_setpoint_angles",
    "CASCADE_SIGNALS",
    "ATTITUDE_SETPOINT_LABELS",
    "Controller",
    "KindAdapter",
    "CascadeAdapter",
    "kind_adapter",
]

#: Integration backends of :func:`simulate`.
BACKENDS: tuple[str, ...] = CODE_BACKENDS + ("cvodes",)
#: Default ``|theta|`` at which a run counts as diverged [rad] (the Euler singularity is at 90 deg).
DEFAULT_THETA_LIMIT = math.radians(89.0)
_CMD_LABELS = tuple(f"{n}_cmd" for n in VIRTUAL_INPUT_LABELS)
#: Doubles held per sample while a run is built: rollout outputs, inputs and the result's signals.
_DOUBLES_PER_SAMPLE = 120
#: Most RK4 steps one rollout call takes (a chunk is shortened for fine steps).
_CHUNK_STEPS = 10**6


#: The controllers a closed loop flies: the paper's PID, the state feedback, the cascade.
Controller = PIDController | StateFeedbackController | CascadeController
_cvodes_plant = functools.lru_cache(maxsize=16)(cvodes_plant)  # one integrator per (period, rtol, atol)
#: The signals a flight with a sensor chain adds: what the control law reads.
SENSOR_SIGNAL_LABELS: tuple[str, ...] = ("wx_meas", "wy_meas", "wz_meas", "phi_meas", "theta_meas", "psi_meas")
#: Units of :data:`SENSOR_SIGNAL_LABELS`.
SENSOR_SIGNAL_UNITS: tuple[str, ...] = ("rad/s",) * 3 + ("rad",) * 3


@functools.lru_cache(maxsize=16)
def _measured(layout: SensorLayout) -> ca.Function:
    """``sensor_meas(x, xs, n, s, period) -> [rates; angles]``: what the control law read at a sample."""
    x, xs = ca.SX.sym("x", N_STATES), ca.SX.sym("xs", layout.n_states)
    n, sv, period = ca.SX.sym("n", layout.n_noise), ca.SX.sym("s", N_S), ca.SX.sym("period")
    m = measure(x, xs, n, sv, period, layout)
    return ca.Function("sensor_meas", [x, xs, n, sv, period], [ca.vertcat(m["rates"], m["angles"])])


@functools.lru_cache(maxsize=256)
def _params_toml(params) -> str:
    return params_to_toml(params)


def _sample(name: str, fun: Any, times: np.ndarray, unit: str) -> np.ndarray:
    """A disturbance (None, 3 constants, or a function of time) sampled at ``times``: (N, 3)."""
    if fun is None:
        return np.zeros((len(times), 3))
    if not callable(fun):
        return np.tile(as_vector(name, fun, 3, unit), (len(times), 1))
    return np.array([as_vector(f"{name}(t)", fun(float(t)), 3, unit) for t in times])


def _plain(value: Any) -> Any:
    """A JSON-able copy of a reference's field (arrays and tuples as lists)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def describe_reference(reference: Any, x0: Any = None) -> dict[str, Any]:
    """What a cascade flies, as a JSON-able table: the reference's type and its defining fields.

    ``None`` (the controller holds its start) is ``{"type": "HoldStart", "position": x0[:3],
    "yaw": x0[8]}``; a trajectory of :mod:`symquad.control.missions` gives its class name and its
    constructor fields (a :class:`~symquad.control.missions.MinimumSnap` its points and speed or
    durations, not its solved coefficients).

    Examples
    --------
    >>> from symquad.control.missions import Circle
    >>> describe_reference(Circle(radius=2.0, speed=1.0))["type"]
    'Circle'
    >>> describe_reference(None, [1, 2, 3] + [0] * 9)
    {'type': 'HoldStart', 'position': [1.0, 2.0, 3.0], 'yaw': 0.0}
    """
    if reference is None:
        xv = np.zeros(N_STATES) if x0 is None else as_vector("x0", x0, N_STATES)
        return {"type": "HoldStart", "position": xv[0:3].tolist(), "yaw": float(xv[8])}
    out: dict[str, Any] = {"type": type(reference).__name__}
    if dataclasses.is_dataclass(reference):
        for f in dataclasses.fields(reference):
            if f.init:
                out[f.name] = _plain(getattr(reference, f.name))
    else:
        out["repr"] = repr(reference)
    return out


@dataclass
class _Extra:
    """Signals (rows of ``m`` samples) and meta entries added to a result beyond the common ones."""

    m: int
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def put(self, names: Any, unit: Any, rows: np.ndarray) -> None:
        """Signals ``names`` from the rows of ``rows`` (one unit for all, or one each)."""
        units = [unit] * len(names) if isinstance(unit, str) else list(unit)
        for j, (name, u) in enumerate(zip(names, units, strict=True)):
            self.signals[name] = np.ascontiguousarray(rows[j])
            self.units[name] = u


class KindAdapter:
    """What the runner needs of one controller kind, in one place (:func:`kind_adapter` gives a controller's).

    The PID and the state feedback share this one: their law Function takes ``(x, xi, r, c)`` and
    returns ``xi_next``, their memory is the 4 integrators from zero, their setpoints the attitude
    and the altitude. :class:`CascadeAdapter` overrides what differs.
    """

    memory, vector, memory_next = "xi", "c", "xi_next"
    memory_labels: tuple[str, ...] = CONTROLLER_STATE_LABELS
    memory_units: tuple[str, ...] = CLOSED_LOOP_STATE_UNITS[N_STATES:]
    setpoint_labels: tuple[str, ...] = SETPOINT_LABELS
    setpoint_units: tuple[str, ...] = ("rad",) * 3 + ("m",)
    #: Doubles per sample a flight holds beyond the common ones (its added signals, their evaluation).
    extra_doubles = 0

    def __init__(self, kind: str):
        self.kind = kind

    @property
    def n_memory(self) -> int:
        return len(self.memory_labels)

    def antiwindup(self, ctl: Any) -> str:
        return str(ctl.antiwindup)

    def memory0(self, ctl: Any, x0: np.ndarray, xi0: Any) -> np.ndarray:
        return np.zeros(N_XI) if xi0 is None else as_vector("xi0", xi0, N_XI)

    def setpoints(self, ctl: Any, times: np.ndarray, x0: np.ndarray) -> np.ndarray:
        return np.asarray(ctl.setpoints(times, z0=float(x0[2])))

    def call(self, ctl: Any, x: Any, mem: Any, r: Any, c: Any) -> dict[str, Any]:
        """The law at one sample: its outputs by name (the memory's next value as ``memory_next``)."""
        return ctl.function.call({"x": x, self.memory: mem, "r": r, self.vector: c})

    def mixer(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(mix, alloc, w_max)`` from the controller vector."""
        q = unpack_control(c)
        return q["mix"], q["alloc"], float(q["w_max"])

    def meta(self, ctl: Any, x0: np.ndarray) -> dict[str, Any]:
        return {"antiwindup": ctl.antiwindup, "gains": list(ctl.gains)}

    def add_signals(self, loop: ClosedLoop, extra: _Extra, xa: np.ndarray, refs: np.ndarray, x_law: Any) -> None:
        """Signals a kind adds after the run, over the ``extra.m`` samples kept (none for the PID)."""


#: The signals between the cascade's levels (:func:`~symquad.control.cascade.cascade_law`'s outputs)
#: a cascade flight adds, ``(output, names, unit)``; ``phi_ref, theta_ref, psi_ref`` are the attitude
#: setpoint ``R_sp`` as Z-Y-X angles, so a cascade result's attitude error (its status) is the attitude loop's.
CASCADE_SIGNALS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("vel_sp", ("vel_sp_x", "vel_sp_y", "vel_sp_z"), "m/s"),
    ("acc_sp", ("acc_sp_x", "acc_sp_y", "acc_sp_z"), "m/s^2"),
    ("thrust_sp", ("thrust_sp_x", "thrust_sp_y", "thrust_sp_z"), "N"),
    ("att_err", ("att_err_roll", "att_err_pitch", "att_err_yaw"), "rad"),
    ("rate_sp", ("rate_sp_roll", "rate_sp_pitch", "rate_sp_yaw"), "rad/s"),
    ("alpha", ("alpha_roll", "alpha_pitch", "alpha_yaw"), "rad/s^2"),
)
#: The attitude setpoint of a cascade flight as Z-Y-X angles [rad] (from ``R_sp``).
ATTITUDE_SETPOINT_LABELS: tuple[str, ...] = ("phi_ref", "theta_ref", "psi_ref")


def attitude_setpoint_angles(R_sp: np.ndarray) -> np.ndarray:
    """Z-Y-X angles (N, 3) [rad] of rotation matrices given flattened column-major, shape (N, 9).

    Examples
    --------
    >>> from symquad.model.frames import rotation_matrix
    >>> R = np.array(rotation_matrix(0.1, -0.2, 0.3)).ravel(order="F")
    >>> attitude_setpoint_angles(R[None, :]).round(12).tolist()
    [[0.1, -0.2, 0.3]]
    """
    R = np.asarray(R_sp, dtype=float)
    # R[i, j] sits at i + 3 j
    return np.column_stack(
        [np.arctan2(R[:, 5], R[:, 8]), -np.arcsin(np.clip(R[:, 2], -1.0, 1.0)), np.arctan2(R[:, 1], R[:, 0])]
    )


class CascadeAdapter(KindAdapter):
    """The cascade (:mod:`symquad.control.cascade`): ``cascade(x, z, r, k)``, its memory ``z`` from
    :meth:`~symquad.control.cascade.CascadeController.initial_memory`, its setpoints the reference's."""

    memory, vector, memory_next = "z", "k", "z_next"
    memory_labels = CASCADE_STATE_LAYOUT.labels
    memory_units = CASCADE_STATE_UNITS
    setpoint_labels = CASCADE_SETPOINT_LAYOUT.labels
    setpoint_units = CASCADE_SETPOINT_UNITS
    extra_doubles = 160  # the memory, the setpoint, the law's outputs over the samples and their signals

    def antiwindup(self, ctl: Any) -> str:
        return "none"  # the cascade's integrators are limited in the law; the key's anti-windup is unused

    def memory0(self, ctl: Any, x0: np.ndarray, xi0: Any) -> np.ndarray:
        if xi0 is None:
            return np.asarray(ctl.initial_memory(x0), dtype=float)
        return as_vector("xi0", xi0, self.n_memory)  # the whole memory z, order CASCADE_STATE_LAYOUT

    def setpoints(self, ctl: Any, times: np.ndarray, x0: np.ndarray) -> np.ndarray:
        return np.asarray(ctl.setpoints(times, x0=x0), dtype=float)

    def mixer(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        q = CASCADE_VECTOR_LAYOUT.unpack(c[: len(CASCADE_VECTOR_LAYOUT)])
        return q["mix"].reshape(4, 4, order="F"), q["alloc"].reshape(4, 4, order="F"), float(q["w_max"])

    def meta(self, ctl: Any, x0: np.ndarray) -> dict[str, Any]:
        return {
            "gains": ctl.gains.to_dict(),
            "reference": describe_reference(ctl.reference, x0),
            "loop_gains": dict(zip(CASCADE_BREAK_POINTS, (float(g) for g in ctl.loop_gains), strict=True)),
            "outer_ratio": int(ctl.outer_ratio),
        }

    def add_signals(self, loop: ClosedLoop, extra: _Extra, xa: np.ndarray, refs: np.ndarray, x_law: Any) -> None:
        """The signals between the levels, from one vectorised call of the law over the samples."""
        m = extra.m
        ctl = loop.controller
        x = xa[:m, :N_STATES] if x_law is None else x_law[:m]
        ins = {"x": x, "z": xa[:m, N_STATES : N_STATES + self.n_memory], "r": refs[:m]}
        keys = [key for key, _, _ in CASCADE_SIGNALS] + ["R_sp"]
        rows: dict[str, list[np.ndarray]] = {key: [] for key in keys}
        block = min(m, _MAP_BLOCK)
        law = _law_map(ctl.function, block)
        k = ctl.vector()
        for start in range(0, m, block):  # blocks of one mapped Function: its cost does not grow with m
            stop = min(start + block, m)
            cols = {}
            for name, a in ins.items():
                part = a[start:stop]
                if stop - start < block:  # the last block padded with its last sample
                    part = np.vstack([part, np.repeat(part[-1:], block - (stop - start), axis=0)])
                cols[name] = np.ascontiguousarray(part.T)
            out = law.call({**cols, "k": k})
            for key in keys:
                rows[key].append(np.array(out[key])[:, : stop - start])
        vals = {key: np.hstack(v) for key, v in rows.items()}
        for key, names, unit in CASCADE_SIGNALS:
            extra.put(names, unit, vals[key])
        extra.put(ATTITUDE_SETPOINT_LABELS, "rad", attitude_setpoint_angles(vals["R_sp"].T).T)


#: Samples per call of the mapped law that evaluates a cascade flight's signals.
_MAP_BLOCK = 1024


@functools.lru_cache(maxsize=8)
def _law_map(function: ca.Function, block: int) -> ca.Function:
    """The law Function mapped over ``block`` samples (built once per law and size)."""
    return function.map(block)


_LAWS: dict[str, KindAdapter] = {
    "pid": KindAdapter("pid"),
    "state-feedback": KindAdapter("state-feedback"),
    "cascade": CascadeAdapter("cascade"),
}


def kind_adapter(controller: Any) -> KindAdapter:
    """What the runner and the batch need of a controller's kind (ParameterError for anything else).

    Examples
    --------
    >>> from symquad import presets
    >>> from symquad.control.cascade import cascade_controller
    >>> a = kind_adapter(cascade_controller(presets.gibiansky()))
    >>> a.kind, a.memory, a.vector, a.setpoint_labels[:3]
    ('cascade', 'z', 'k', ('x_ref', 'y_ref', 'z_ref'))
    """
    return _LAWS[controller_kind(controller)]


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """A plant and a controller ready to simulate. Build it with :func:`closed_loop`.

    Attributes
    ----------
    model : QuadModel
        The plant (its bound parameters are the plant's).
    controller : PIDController, StateFeedbackController or CascadeController
        The controller (its parameters may differ from the plant's: mismatch).
    dt : float
        RK4 step [s]; ``controller.period = n_substeps * dt``.
    n_substeps : int
    backend : str
    functions : dict
        ``cl_step`` and ``cl_rollout`` (compiled externals for ``"compiled"``), or the
        CVODES integrator ``plant`` for ``"cvodes"``.
    chunk : int
        Periods per rollout call.
    actuator : Actuator or None
        Loop-gain factors, input delay and motor lag between controller and rotors
        (:mod:`symquad.loop.actuator`); None for the plain closed loop.
    sensors : SensorChain or None
        The sensor chain the controller reads through (:mod:`symquad.control.sensors`); None
        (or a chain without layout, the idealised one) for the paper's loop.
    """

    model: QuadModel
    controller: Controller
    dt: float
    n_substeps: int
    backend: str
    functions: dict[str, ca.Function] = field(repr=False)
    chunk: int = 1000
    actuator: Actuator | None = None
    sensors: SensorChain | None = None

    @property
    def sensor_layout(self) -> SensorLayout | None:
        """The code structure of :attr:`sensors` (None: the controller reads the true state)."""
        return sensor_layout(self.sensors)

    def with_actuator(self, actuator: Actuator) -> ClosedLoop:
        """The same compiled closed loop with other actuator values (torque gains, delay, ``tau_m``).

        Raises
        ------
        ParameterError
            If ``actuator`` needs other code (a motor lag where there is none, or a longer delay
            line than was built): build it with :func:`closed_loop` instead.
        """
        if not isinstance(actuator, Actuator):
            raise ParameterError(f"actuator must be an Actuator, got {type(actuator).__name__}")
        built = None if self.actuator is None else self.actuator.layout(self.n_substeps)
        need = actuator.layout(self.n_substeps)
        if built is None or need.motor_lag != built.motor_lag or need.delay_capacity > built.delay_capacity:
            raise ParameterError(
                f"actuator {actuator} needs code this closed loop was not built with ({built}); "
                "build it with closed_loop(..., actuator=...)"
            )
        return dataclasses.replace(self, actuator=dataclasses.replace(actuator, delay_capacity=built.delay_capacity))

    def run(
        self,
        x0: Any = None,
        t_final: float = 10.0,
        *,
        force: Any = None,
        torque: Any = None,
        xi0: Any = None,
        theta_limit: float = DEFAULT_THETA_LIMIT,
        meta: dict | None = None,
        seed: int = 0,
        mission: WaypointMission | None = None,
    ) -> SimResult:
        """Simulate from ``x0`` for ``t_final`` seconds.

        Parameters
        ----------
        x0 : array_like (12,), optional
            Initial state (default: at rest, level, at the origin).
        t_final : float
            Duration [s], rounded up to whole controller periods.
        force, torque : callable or 3 floats, optional
            External force on the body in the inertial frame [N] and torque in the body
            frame [N m], constant or functions of time [s]; sampled at the controller
            instants and held over the period.
        xi0 : array_like, optional
            The controller's initial memory: the PID's 4 integrator states (zeros by default); the
            cascade's whole memory ``z``, order :data:`~symquad.control.cascade.CASCADE_STATE_LAYOUT`
            (default :meth:`~symquad.control.cascade.CascadeController.initial_memory` of ``x0``).
        theta_limit : float
            ``|theta|`` [rad] at which the run stops as diverged, in (0, pi/2].
        meta : dict, optional
            Extra JSON-able entries for :attr:`SimResult.meta`.
        seed : int
            Seed of the sensor errors (:meth:`~symquad.control.sensors.SensorChain.noise_sequence`,
            one column per period); used only with a noisy chain (a noise-free one gets zeros).
        mission : WaypointMission, optional
            The mission a cascade flies (its reference the mission's
            :meth:`~symquad.control.missions.WaypointMission.trajectory`): the tracking metrics then
            say when each waypoint was reached. Only with a cascade.

        Returns
        -------
        SimResult

        Raises
        ------
        ParameterError
            On a bad argument (a wrong shape, non-finite value, or ``|theta0|`` at the limit).
        SimulationError
            If the compiled rollout reports a failed step (the message names the period).
        """
        law = kind_adapter(self.controller)
        x0v = np.zeros(N_STATES) if x0 is None else as_vector("x0", x0, N_STATES)
        xi0v = law.memory0(self.controller, x0v, xi0)
        if mission is not None and (law.kind != "cascade" or not isinstance(mission, WaypointMission)):
            raise ParameterError(
                f"mission must be a WaypointMission flown by a CascadeController, got {type(mission).__name__} "
                f"with a {law.kind} controller"
            )
        t_final = as_positive("t_final", t_final, "s")
        theta_limit = as_positive("theta_limit", theta_limit, "rad")
        if theta_limit > math.pi / 2:
            raise ParameterError(f"theta_limit must be in (0, pi/2] rad, got {theta_limit!r}")
        if abs(x0v[7]) >= theta_limit:
            raise ParameterError(
                f"x0 has |theta| = {abs(x0v[7]):.4g} rad, at or beyond theta_limit {theta_limit:.4g} rad"
            )
        period = self.controller.period
        n = periods(t_final, period)
        check_steps(
            "t_final", t_final, n * self.n_substeps, f"at dt = {self.dt:g} s; shorten t_final or take a larger dt"
        )
        check_memory(
            "t_final",
            t_final,
            (n + 1) * 8.0 * (_DOUBLES_PER_SAMPLE + law.extra_doubles),
            f"{n + 1:.3g} samples at the controller period {period:g} s; shorten t_final",
        )
        times = period * np.arange(n + 1)
        refs = law.setpoints(self.controller, times, x0v)
        if force is None and torque is None:
            dist = np.zeros((len(times), len(DISTURBANCE_LABELS)))
        else:
            dist = np.hstack([_sample("force", force, times, "N"), _sample("torque", torque, times, "N m")])
        p = self.model.p0
        c = self.controller.vector()
        xa0 = np.concatenate([x0v, xi0v])
        lay = self.sensor_layout
        if self.actuator is not None or lay is not None:  # the first command, from the true state
            w0 = law.call(self.controller, x0v, xi0v, refs[0], c)["w"]
        if self.actuator is not None:  # [c; a] and the actuator states, started at the first command
            xa0 = np.concatenate([xa0, self.actuator.initial_state(self.actuator.layout(self.n_substeps), w0)])
            c = np.concatenate([c, self.actuator.vector()])
        noise = None
        if lay is not None and self.sensors is not None:  # [c; a; s], the sensor states and the errors n
            x0d = ca.DM(x0v)
            f0 = specific_force(x0d, plant_rhs(x0d, w0, p, ca.DM(dist[0])), self.model.params.gravity)
            xa0 = np.concatenate([xa0, self.sensors.initial_state(lay, x0v, np.array(ca.evalf(f0)).ravel(), period)])
            c = np.concatenate([c, self.sensors.vector(period)])
            if self.sensors.noisy:
                noise = np.ascontiguousarray(self.sensors.noise_sequence(n + 1, period, seed).T)
            else:
                noise = np.zeros((n + 1, lay.n_noise))
        if self.backend == "cvodes":
            xa, ctrl, bad, msg = self._run_cvodes(law, xa0, refs, dist, p, c, theta_limit)
            w, v = ctrl[:, :N_INPUTS], ctrl[:, N_INPUTS:]
        else:
            xa, w, v, bad, msg = self._run_rollout(xa0, refs, dist, p, c, theta_limit, noise)
        m = len(xa)  # samples kept
        if bad is None and noise is not None:  # the command at the final sample, through the chain
            out = self.functions["cl_step"](xa[-1], refs[m - 1], dist[m - 1], p, c, noise[m - 1])
            w_last, v_last = (np.array(o).ravel() for o in out[1:])
            if len(w) < m:
                w, v = np.vstack([w, w_last]), np.vstack([v, v_last])
            else:
                w[m - 1], v[m - 1] = w_last, v_last
        elif bad is None:  # the command at the final sample
            mem = xa[-1, N_STATES : N_STATES + law.n_memory]
            last = law.call(self.controller, xa[-1, :N_STATES], mem, refs[m - 1], self.controller.vector())
            w_last, v_last = (np.array(last[k]).ravel() for k in ("w", "v_cmd"))
            if len(w) < m:
                w, v = np.vstack([w, w_last]), np.vstack([v, v_last])
            else:  # the rollout left a spare row for it
                w[m - 1], v[m - 1] = w_last, v_last
        extra = _Extra(m)
        x_law = None
        if noise is not None and self.sensors is not None and lay is not None:
            x_law = self._add_sensor_signals(extra, xa, noise[:m], c[-N_S:], self.sensors, lay, seed)
        law.add_signals(self, extra, xa, refs, x_law)
        res = self._result(
            law, x0v, times[:m], xa, w[:m], v[:m], refs[:m], dist[:m], bad, msg, theta_limit, meta, extra
        )
        if law.kind == "cascade":
            res.meta["tracking"] = tracking_metrics(res, mission)
        return res

    def _add_sensor_signals(self, extra: _Extra, xa, noise, s, chain: SensorChain, lay: SensorLayout, seed) -> Any:
        """The filtered rates and the estimate the law read at each sample, and the chain in the meta;
        returns the state the law read (N, 12): the true one with the rates and angles replaced."""
        k = xa.shape[1] - lay.n_states
        read = np.array(_measured(lay)(xa[:, :N_STATES].T, xa[:, k:].T, noise.T, s, self.controller.period))
        extra.put(SENSOR_SIGNAL_LABELS, SENSOR_SIGNAL_UNITS, read)
        extra.meta["sensors"] = chain.to_dict()
        extra.meta["noise_seed"] = seed if chain.noisy else None
        x_law = xa[:, :N_STATES].copy()
        x_law[:, 9:12], x_law[:, 6:9] = read[0:3].T, read[3:6].T
        return x_law

    # ----- the loops --------------------------------------------------------------------
    @staticmethod
    def _first_bad(xs: np.ndarray, theta_limit: float, *ctrl: np.ndarray) -> int | None:
        # A row sum is non-finite exactly when the row holds a nan or an inf (or overflows,
        # which is divergence too); nan compares False against the theta limit. The usual
        # case, nothing bad, is settled by one contiguous sum per block.
        if np.isfinite(sum(float(b.sum()) for b in (xs,) + ctrl)) and np.abs(xs[:, 7]).max(initial=0.0) < theta_limit:
            return None
        total = xs.sum(axis=1)
        for block in ctrl:
            total += block.sum(axis=1)
        good = np.isfinite(total) & (np.abs(xs[:, 7]) < theta_limit)
        idx = np.flatnonzero(~good)
        return int(idx[0]) if len(idx) else None

    def _run_rollout(self, xa0, refs, dist, p, c, theta_limit, noise=None):
        # Zero-copy evaluation: CasADi's dense matrices are column-major, so an (n, k)
        # C-ordered numpy block is the (k, n) CasADi matrix of n columns. The state buffer
        # holds x0 in row 0 and the state after period j in row j + 1, the command buffers
        # a spare last row for the command at the final sample: the rollout writes straight
        # into the arrays of the result. Only a last, partial chunk runs in scratch.
        roll = self.functions["cl_rollout"]
        n, chunk = len(refs) - 1, self.chunk
        xs = np.empty((n + 1, roll.size1_out(0)))
        xs[0] = xa0
        w = np.empty((n + 1, roll.size1_out(1)))
        v = np.empty((n + 1, roll.size1_out(2)))
        refs, dist = np.ascontiguousarray(refs, dtype=float), np.ascontiguousarray(dist, dtype=float)
        per = (refs, dist) if noise is None else (refs, dist, noise)  # the inputs with one column per period
        p = np.ascontiguousarray(p, dtype=float)
        c = np.ascontiguousarray(c, dtype=float)
        # casadi's stub gives set_arg/set_res the C++ byte size, which its Python wrapper takes from the buffer
        buf: Any
        buf, evaluate = roll.buffer()
        buf.set_arg(3, p.data)  # ndarray.data: the array's memoryview
        buf.set_arg(4, c.data)
        ins: tuple[np.ndarray, ...]
        res: tuple[np.ndarray, ...]
        for start in progress(range(0, n, chunk), desc="simulating", unit="chunk"):
            stop = min(start + chunk, n)
            if stop - start == chunk:
                ins = tuple(a[start:stop] for a in per)
                res = (xs[start + 1 : stop + 1], w[start:stop], v[start:stop])
            else:  # inputs held at their last sample over the rest of the chunk
                ins = tuple(
                    np.ascontiguousarray(
                        np.vstack([a[start:stop], np.repeat(a[stop - 1 : stop], start + chunk - stop, axis=0)])
                    )
                    for a in per
                )
                res = tuple(np.empty((chunk, o.shape[1])) for o in (xs, w, v))
            buf.set_arg(0, xs[start].data)
            buf.set_arg(1, ins[0].data)
            buf.set_arg(2, ins[1].data)
            if noise is not None:
                buf.set_arg(5, ins[2].data)
            for i, o in enumerate(res):
                buf.set_res(i, o.data)
            evaluate()
            if buf.ret():  # the generated driver returns 1 + k when its step k failed
                k = buf.ret() - 1
                where = f" at period {start + k}" if 0 <= k < chunk else ""
                raise SimulationError(
                    f"the closed-loop rollout failed{where} (code {buf.ret()} in the chunk "
                    f"of periods {start}..{start + chunk - 1})"
                )
            if res[0].base is not xs:
                xs[start + 1 : stop + 1], w[start:stop], v[start:stop] = (o[: stop - start] for o in res)
            state = xs[stop]
            if not (np.all(np.isfinite(state)) and abs(state[7]) < theta_limit):
                break  # diverged in this chunk: the check below finds where
        # sample j+1 is good if its state and the command that led to it are finite.
        bad = self._first_bad(xs[1:], theta_limit, w[:n], v[:n])
        if bad is not None:
            t_bad = (bad + 1) * self.controller.period
            return xs[: bad + 1], w[: bad + 1], v[: bad + 1], t_bad, self._why(xs[bad + 1], theta_limit)
        return xs, w, v, None, ""

    def _run_cvodes(self, law: KindAdapter, xa0, refs, dist, p, c, theta_limit):
        plant = self.functions["plant"]
        n = len(refs) - 1
        xs, cs = [xa0], []
        xa = xa0
        for k in range(n):
            out = law.call(self.controller, xa[:N_STATES], xa[N_STATES:], refs[k], c)
            ctrl = np.concatenate([np.array(out[key]).ravel() for key in ("w", "v_cmd")])
            t_bad = (k + 1) * self.controller.period
            try:
                xf = np.array(plant(x0=xa[:N_STATES], u=np.concatenate([ctrl[:N_INPUTS], dist[k]]), p=p)["xf"]).ravel()
            except RuntimeError as exc:
                cs.append(ctrl)
                return np.array(xs), np.array(cs), t_bad, f"CVODES failed: {str(exc).splitlines()[0]}"
            nxt = np.concatenate([xf, np.array(out[law.memory_next]).ravel()])
            cs.append(ctrl)
            if self._first_bad(nxt[None, :], theta_limit, ctrl[None, :]) is not None:
                return np.array(xs), np.array(cs), t_bad, self._why(nxt, theta_limit)
            xs.append(nxt)
            xa = nxt
        return np.array(xs), np.array(cs), None, ""

    @staticmethod
    def _why(xa: np.ndarray, theta_limit: float) -> str:
        if not np.all(np.isfinite(xa)):
            return "non-finite state"
        return f"|theta| reached {math.degrees(theta_limit):.3g} deg (Euler-angle singularity at 90 deg)"

    def _result(
        self, law: KindAdapter, x0, times, xa, w, v, refs, dist, t_bad, msg, theta_limit, meta, extra: _Extra
    ) -> SimResult:
        signals: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}

        def put(labels, unit_list, cols):
            for j, (name, unit) in enumerate(zip(labels, unit_list)):
                signals[name] = cols[:, j]
                units[name] = unit

        # one transposed copy each, so that every signal is a contiguous row (of the plant and
        # integrator states only: an actuator's delay line can hold thousands of states per sample)
        n_mem = law.n_memory
        xa_t, w_t, v_t = (np.ascontiguousarray(a.T) for a in (xa[:, : N_STATES + n_mem], w, v))
        put(STATE_LABELS, STATE_UNITS, xa_t[:N_STATES].T)
        put(INPUT_LABELS, INPUT_UNITS, w_t.T)
        put(law.memory_labels, law.memory_units, xa_t[N_STATES : N_STATES + n_mem].T)
        put(_CMD_LABELS, VIRTUAL_INPUT_UNITS, v_t.T)
        mix, alloc, w_max = law.mixer(self.controller.vector())
        gamma_cmd = v @ mix.T
        gmax = w_max**2
        put(VIRTUAL_INPUT_LABELS, VIRTUAL_INPUT_UNITS, (w**2) @ alloc.T)
        saturated = ((gamma_cmd < 0) | (gamma_cmd > gmax)).astype(float)
        put(("n_sat",), ("-",), saturated @ np.ones((saturated.shape[1], 1)))  # a matrix product: fast
        put(law.setpoint_labels, law.setpoint_units, refs)
        put(DISTURBANCE_LABELS, DISTURBANCE_UNITS, dist)
        ctl = self.controller
        info = {
            "backend": self.backend,
            "controller": law.kind,
            **law.meta(ctl, x0),
            "period": ctl.period,
            "dt": self.dt,
            "plant": self.model.params.name,
            "controller_params": ctl.params.name,
            "theta_limit": theta_limit,
            "plant_params_toml": _params_toml(self.model.params),
        }
        info.update(meta or {})
        info.update(extra.meta)
        signals.update(extra.signals)
        units.update(extra.units)
        return SimResult(
            times,
            signals,
            units,
            status="ok" if t_bad is None else "diverged",
            t_diverged=t_bad,
            message=msg,
            meta=info,
        )


def substeps(period: float, dt: float | None) -> int:
    """RK4 steps of ``dt`` per controller ``period`` (``dt`` None: one), checked.

    Raises
    ------
    ParameterError
        If ``dt`` does not divide the period into whole steps, or into too many.

    Examples
    --------
    >>> substeps(0.005, 0.001)
    5
    """
    dt = period if dt is None else as_positive("dt", dt, "s")
    n_sub = int(round(period / dt))
    if n_sub < 1 or abs(n_sub * dt - period) > 1e-9 * period:
        raise ParameterError(f"dt must divide the controller period {period!r} s into whole steps, got {dt!r} s")
    check_steps("dt", dt, n_sub, f"one controller period of {period:g} s alone; take a larger dt")
    return n_sub


def periods(t_final: float, period: float) -> int:
    """Controller periods covering ``t_final`` seconds (rounded up, at least one).

    Examples
    --------
    >>> periods(10.0, 0.005), periods(0.0001, 0.005)
    (2000, 1)
    """
    return max(1, int(math.ceil(t_final / period - 1e-9)))


def closed_loop(
    model: QuadModel,
    controller: Controller,
    *,
    dt: float | None = None,
    backend: str = "auto",
    cache_dir: Any = None,
    chunk: int = 1000,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    actuator: Actuator | None = None,
    sensors: SensorChain | None = None,
) -> ClosedLoop:
    """Prepare (build, and for ``"compiled"`` compile or load from the cache) a closed loop.

    Parameters
    ----------
    model : QuadModel
        The plant.
    controller : PIDController, StateFeedbackController or CascadeController
        The controller; its period must be a whole multiple of ``dt``. A
        :class:`~symquad.control.cascade.CascadeController` flies its reference (or holds its start)
        on every backend; its rate loop reads the filtered gyro of a sensor chain.
    dt : float, optional
        RK4 step [s] (default: the controller period). Ignored by ``"cvodes"``.
    backend : str
        One of :data:`BACKENDS`.
    cache_dir : path-like, optional
        Cache of compiled code (default: ``$SYMQUAD_CACHE_DIR``, see :mod:`symquad.codegen.generate`).
    chunk : int
        Controller periods per rollout call (fewer when that would exceed 10^6 RK4 steps).
    rtol, atol : float
        CVODES tolerances.
    actuator : Actuator, optional
        Torque loop-gain factors, an input delay (whole plant steps ``dt``) and a motor lag
        between controller and rotors (:mod:`symquad.loop.actuator`); not with ``"cvodes"``.
    sensors : SensorChain, optional
        The sensor chain the controller reads through (:mod:`symquad.control.sensors`): gyro
        filters, estimator and sensor errors in the compiled loop; not with ``"cvodes"``. None or
        the idealised ``SensorChain()`` give the paper's loop.

    Returns
    -------
    ClosedLoop

    Raises
    ------
    ParameterError
        On a bad argument.
    CodegenError
        If compiling fails.
    """
    if not isinstance(model, QuadModel):
        raise ParameterError(f"model must be a QuadModel, got {type(model).__name__}")
    kind = controller_kind(controller)  # a PIDController, a StateFeedbackController or a CascadeController
    as_choice("backend", backend, BACKENDS)
    period = controller.period
    n_sub = substeps(period, dt)
    sen = sensor_layout(sensors)  # refuses anything but a SensorChain or None
    if sen is not None and sensors is not None:
        sensors.check_rate(period)
    if backend == "cvodes":
        rtol = as_positive("rtol", rtol)
        atol = as_positive("atol", atol)
        if actuator is not None:
            raise ParameterError("actuator is not supported by the cvodes backend; use compiled or casadi")
        if sen is not None:
            raise ParameterError("sensors is not supported by the cvodes backend; use compiled or casadi")
        plant = _cvodes_plant(period, rtol, atol)
        return ClosedLoop(model, controller, period, 1, backend, {"plant": plant}, chunk)
    chunk = as_int("chunk", chunk, minimum=1)
    chunk = max(1, min(chunk, _CHUNK_STEPS // n_sub))  # each call short enough for Ctrl-C and progress
    if actuator is not None and not isinstance(actuator, Actuator):
        raise ParameterError(f"actuator must be an Actuator or None, got {type(actuator).__name__}")
    layout = None if actuator is None else actuator.layout(n_sub)
    key = kernel_key(
        "rollout",
        _LAWS[kind].antiwindup(controller),
        n_sub,
        chunk,
        kind=kind,
        layout=layout,
        backend=backend,
        cache_dir=cache_dir,
        sensors=sen,
    )
    fns, used = prepare(key)
    return ClosedLoop(model, controller, period / n_sub, n_sub, used, fns, chunk, actuator, sensors)


def simulate(
    model: QuadModel,
    controller: Controller,
    x0: Any = None,
    t_final: float = 10.0,
    *,
    dt: float | None = None,
    backend: str = "auto",
    force: Any = None,
    torque: Any = None,
    xi0: Any = None,
    theta_limit: float = DEFAULT_THETA_LIMIT,
    cache_dir: Any = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    meta: dict | None = None,
    actuator: Actuator | None = None,
    sensors: SensorChain | None = None,
    seed: int = 0,
    mission: WaypointMission | None = None,
) -> SimResult:
    """Simulate the plant under a sampled controller: the paper's PID, a state feedback or the cascade.

    Parameters
    ----------
    model : QuadModel
        The plant; for parameter mismatch bind it to other parameters than the
        controller's (``model.with_params(...)``).
    controller : PIDController, StateFeedbackController or CascadeController
        See :func:`symquad.control.pid.pid_controller` and :func:`symquad.control.cascade.cascade_controller`.
    x0 : array_like (12,), optional
        Initial state (m, m/s, rad, rad/s); default at rest at the origin.
    t_final : float
        Duration [s].
    dt : float, optional
        RK4 step [s], a whole fraction of the controller period (default: the period).
    backend : str
        ``"auto"`` (default: compiled, else in-process with a warning), ``"compiled"``,
        ``"casadi"`` or ``"cvodes"``; see the module docstring.
    force, torque : callable or 3 floats, optional
        External inertial force [N] and body torque [N m], constant or functions of time.
    xi0 : array_like, optional
        The controller's initial memory (the PID's 4 integrators; the cascade's whole memory ``z``,
        default :meth:`~symquad.control.cascade.CascadeController.initial_memory` of ``x0``).
    theta_limit : float
        ``|theta|`` [rad] at which the run is stopped as diverged.
    cache_dir : path-like, optional
        Cache for the compiled backend.
    rtol, atol : float
        CVODES tolerances.
    meta : dict, optional
        Extra entries for the result's metadata.
    actuator : Actuator, optional
        Torque gain factors, input delay, motor lag (see :func:`closed_loop`).
    sensors : SensorChain, optional
        The sensor chain the controller reads through (see :func:`closed_loop`); the result then
        has the signals :data:`SENSOR_SIGNAL_LABELS` (what the law read) and its meta the chain.
    seed : int
        Seed of the sensor errors of a noisy chain.
    mission : WaypointMission, optional
        The waypoint mission a cascade flies (for the tracking metrics' waypoints).

    Returns
    -------
    SimResult
        A cascade flight also has its memory (:data:`~symquad.control.cascade.CASCADE_STATE_LAYOUT`),
        its setpoint (:data:`~symquad.control.cascade.CASCADE_SETPOINT_LAYOUT`), the signals between its
        levels (:data:`CASCADE_SIGNALS`) and its attitude setpoint as angles
        (:data:`ATTITUDE_SETPOINT_LABELS`); its ``meta`` the gains as the ``[cascade]`` table, the
        reference (:func:`describe_reference`), the loop gains, the outer ratio and ``"tracking"``
        (:func:`~symquad.sim.metrics.tracking_metrics`).

    Raises
    ------
    ParameterError
        On a bad argument.

    Examples
    --------
    >>> from symquad import build_model, presets
    >>> from symquad.control.pid import pid_controller
    >>> m = build_model(presets.gibiansky())
    >>> ctl = pid_controller(m.params)
    >>> res = simulate(m, ctl, [0, 0, 10, 0, 0, 0, 0, 0, 0, 1, 0, 0], 5.0, backend="casadi")
    >>> res.status, bool(abs(res["phi"][-1]) < 0.05)
    ('ok', True)

    The cascade holds its start against a wind force (its integrators take the offset out):

    >>> from symquad.control.cascade import cascade_controller
    >>> res = simulate(m, cascade_controller(m.params), [0, 0, 10] + [0] * 9, 20.0, force=[0.2, 0, 0],
    ...                backend="casadi")
    >>> res.meta["controller"], bool(abs(res["x"][-1]) < 0.01), bool(res.meta["tracking"]["max_position_error"] < 0.5)
    ('cascade', True, True)
    """
    loop = closed_loop(
        model,
        controller,
        dt=dt,
        backend=backend,
        cache_dir=cache_dir,
        rtol=rtol,
        atol=atol,
        actuator=actuator,
        sensors=sensors,
    )
    return loop.run(
        x0, t_final, force=force, torque=torque, xi0=xi0, theta_limit=theta_limit, meta=meta, seed=seed, mission=mission
    )
