"""The cascaded flight controller (PX4's order) as CasADi expressions: gains, limits and the law.

A flight stack flies a cascade, each loop slower than the one inside it::

    position P (+ velocity and acceleration feed-forward)
      -> velocity PID per axis group (xy, z), integrators limited  -> acceleration setpoint
      -> thrust vector and attitude setpoint: tilt limit, vertical-thrust priority, yaw setpoint
      -> attitude P on the error computed from rotations, rate limits  -> body-rate setpoint
      -> rate PID with feed-forward, integrator limited  -> torques
      -> the allocation and rotor clamp of the paper's PID (:func:`symquad.control.pid.mix_and_clamp`).

Conventions (the model's: z up, gravity ``-g e_z``, ``R = Rz Ry Rx`` body to inertial):

* **Position**: ``v_sp = pos_p (p_ref - p) + v_ff``, its horizontal norm limited to ``vel_max.xy``
  and its vertical component to ``+-vel_max.z`` [m/s].
* **Velocity**: ``a_sp = vel_p e_v + I_v - vel_d dv/dt + a_ff + (kd / m) v_ff,xy`` with ``e_v = v_sp - v``
  (the last term feeds the model's horizontal drag along the reference velocity forward); the
  derivative is the backward difference of the measured velocity over one period (PX4 uses the
  measured acceleration, not the error's derivative, so a setpoint step does not kick); the
  integrator ``I_v`` is held in acceleration units, ``I_v <- clip(I_v + vel_i e_v period,
  +-vel_int_max)`` [m/s^2].
* **Acceleration to thrust** (PX4's ``PositionControl::_accelerationControl`` and
  ``_velocityControl``): the thrust direction ``b3 = normalize(a_x, a_y, g)`` tilted at most
  ``tilt_max`` from vertical; the collective thrust ``T = (m (a_z + g) + kd v_z) / b3_z`` (so the
  vertical component is the one asked for; the model's linear drag is compensated), at least
  ``thrust_min`` of the maximum thrust ``T_max = 4 k w_max^2``. Then **vertical priority**: the
  vertical thrust is limited to ``sqrt(Tm^2 - min(|F_xy|, thrust_xy_margin Tm)^2)`` with
  ``Tm = thrust_max T_max`` and the horizontal thrust to what is left, ``sqrt(Tm^2 - F_z^2)``.
* **Attitude setpoint** (PX4's ``ControlMath::bodyzToAttitude``): ``b1 = normalize(y_c x b3)``
  with ``y_c = (-sin psi_sp, cos psi_sp, 0)``, ``b2 = b3 x b1``, ``R_sp = [b1 b2 b3]``.
* **Attitude** (PX4's ``AttitudeControl``, without its yaw de-prioritisation): the error
  ``e_R = 2 sign(q_w) q_vec`` of the rotation ``R_e = R^T R_sp`` (current to setpoint, body
  frame), computed from the matrix as ``vee(R_e - R_e^T) / (2 q_w)``, ``q_w = sqrt(1 + tr R_e)
  / 2``: ``2 sin(angle / 2)`` about the error axis, no Euler angle, no gimbal singularity (it
  is ill-defined only at a 180 degree error, where ``q_w`` is kept above ``1e-6``). The rate
  setpoint ``w_sp = att_p e_R`` is limited per axis to ``rate_max``.
* **Rates**: ``alpha = rate_p e_w + I_w - rate_d dw/dt + rate_ff w_sp`` [rad/s^2], ``e_w =
  w_sp - w``, ``I_w <- clip(I_w + rate_i e_w period, +-rate_int_max)``; torques ``tau = I alpha``
  (no gyroscopic compensation, as PX4).

The controller's memory is the state vector :data:`CASCADE_STATE_LAYOUT` (integrators and the
previous velocity and rate samples of the D terms); its numbers are the vector
:data:`CASCADE_VECTOR_LAYOUT`; the trajectory's setpoint is :data:`CASCADE_SETPOINT_LAYOUT`.
The one symbolic closed loop runs it as the kind ``"cascade"`` of
:func:`symquad.loop.step.closed_loop_functions`.

* **Break points** (:data:`CASCADE_BREAK_POINTS`): each signal between two levels passes a
  loop-gain factor of ``k`` (1 as designed) and can take a perturbation, so the loop broken there
  has its exact linearisation and its margins are checked on the nonlinear flight with the same
  compiled code, only ``k`` changed.
* **Multi-rate**: ``outer_ratio = N`` runs the outer loops every ``N`` samples and holds their
  thrust vector in between (the memory's ``thrust_held`` and ``outer_phase``).

Not here: PX4's yaw de-prioritisation, integrator anti-windup while the thrust saturates.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from .._checks import as_choice, as_float, as_int, as_positive, as_vector, check_keys
from .._layout import VectorLayout
from ..errors import ParameterError
from ..model.allocation import allocation_matrix, mixer_matrix
from ..model.equations import N_STATES
from ..model.frames import rotation_matrix
from ..model.params import QuadParams
from .missions import Trajectory
from .pid import DEFAULT_PERIOD, mix_and_clamp, period_argument

__all__ = [
    "AxisGains",
    "RotationGains",
    "CascadeGains",
    "cascade_fields",
    "cascade_from_table",
    "default_cascade",
    "CascadeController",
    "cascade_controller",
    "cascade_law",
    "attitude_error",
    "thrust_to_attitude",
    "acceleration_to_thrust",
    "CASCADE_STATE_LAYOUT",
    "CASCADE_STATE_UNITS",
    "CASCADE_SETPOINT_LAYOUT",
    "CASCADE_SETPOINT_UNITS",
    "CASCADE_VECTOR_LAYOUT",
    "CASCADE_BREAK_POINTS",
    "CASCADE_BREAK_UNITS",
    "OUTER_BREAK_POINTS",
    "MAX_OUTER_RATIO",
]


def _as_pair(name: str, value: Any, keys: tuple[str, str], unit: str, positive: bool) -> tuple[float, float]:
    if isinstance(value, dict):
        check_keys(name, value, keys)
        missing = [k for k in keys if k not in value]
        if missing:
            raise ParameterError(f"{name}: missing key {missing[0]!r}; needs {', '.join(keys)}")
        items = tuple(value[k] for k in keys)
    elif isinstance(value, (AxisGains, RotationGains)):
        items = tuple(value)
    else:
        raise ParameterError(f"{name} must be a table with keys {', '.join(keys)} [{unit}], got {value!r}")
    check = as_positive if positive else _as_nonneg
    return tuple(check(f"{name}.{k}", v, unit) for k, v in zip(keys, items, strict=True))  # type: ignore[return-value]


def _as_nonneg(name: str, value: Any, unit: str) -> float:
    v = as_float(name, value, unit)
    if v < 0:
        raise ParameterError(f"{name} must be >= 0 [{unit}], got {v!r}")
    return v


@dataclass(frozen=True)
class AxisGains:
    """A translational loop's value per axis group: horizontal ``xy`` and vertical ``z``."""

    xy: float
    z: float

    def __iter__(self):
        return iter((self.xy, self.z))


@dataclass(frozen=True)
class RotationGains:
    """A rotational loop's value per axis group: ``roll_pitch`` and ``yaw``."""

    roll_pitch: float
    yaw: float

    def __iter__(self):
        return iter((self.roll_pitch, self.yaw))


_XYZ = ("xy", "z")
_RPY = ("roll_pitch", "yaw")


def _meta(unit: str, label: str, keys: tuple[str, ...] = (), positive: bool = False) -> dict:
    return {"unit": unit, "label": label, "keys": keys, "positive": positive}


@dataclass(frozen=True)
class CascadeGains:
    """Gains and limits of the cascade, validated; the ``[cascade]`` table. Units in the field metadata.

    Paired fields are :class:`AxisGains` (``xy``, ``z``) or :class:`RotationGains`
    (``roll_pitch``, ``yaw``); a dict with those keys is accepted and converted. The
    proportional gains and the limits must be > 0, the integral, derivative and feed-forward
    gains >= 0. See :func:`default_cascade` for values that fly a parameter set.

    Raises
    ------
    ParameterError
        On a bad value, naming the field (``vel_p.xy``); on ``thrust_min >= thrust_max``.

    Examples
    --------
    >>> from symquad import presets
    >>> g = default_cascade(presets.gibiansky())
    >>> g.replace(pos_p={"xy": 1.0, "z": 1.5}).pos_p
    AxisGains(xy=1.0, z=1.5)
    """

    pos_p: AxisGains = field(metadata=_meta("1/s", "position P", _XYZ, True))
    vel_p: AxisGains = field(metadata=_meta("1/s", "velocity P", _XYZ, True))
    vel_i: AxisGains = field(metadata=_meta("1/s^2", "velocity I", _XYZ))
    vel_d: AxisGains = field(metadata=_meta("-", "velocity D", _XYZ))
    att_p: RotationGains = field(metadata=_meta("1/s", "attitude P", _RPY, True))
    rate_p: RotationGains = field(metadata=_meta("1/s", "rate P", _RPY, True))
    rate_i: RotationGains = field(metadata=_meta("1/s^2", "rate I", _RPY))
    rate_d: RotationGains = field(metadata=_meta("-", "rate D", _RPY))
    rate_ff: RotationGains = field(metadata=_meta("1/s", "rate feed-forward", _RPY))
    vel_max: AxisGains = field(metadata=_meta("m/s", "velocity limit", _XYZ, True))
    tilt_max: float = field(metadata=_meta("rad", "tilt limit", (), True))
    rate_max: RotationGains = field(metadata=_meta("rad/s", "body-rate limit", _RPY, True))
    vel_int_max: AxisGains = field(metadata=_meta("m/s^2", "velocity integrator limit", _XYZ, True))
    rate_int_max: RotationGains = field(metadata=_meta("rad/s^2", "rate integrator limit", _RPY, True))
    thrust_min: float = field(metadata=_meta("-", "minimum collective thrust, fraction of 4 k w_max^2"))
    thrust_max: float = field(metadata=_meta("-", "maximum collective thrust, fraction of 4 k w_max^2", (), True))
    thrust_xy_margin: float = field(metadata=_meta("-", "horizontal thrust kept under vertical priority, fraction"))

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            name, meta, value = f.name, f.metadata, getattr(self, f.name)
            if meta["keys"]:
                pair = _as_pair(name, value, meta["keys"], meta["unit"], meta["positive"])
                cls = AxisGains if meta["keys"] == _XYZ else RotationGains
                object.__setattr__(self, name, cls(*pair))
            else:
                check = as_positive if meta["positive"] else _as_nonneg
                object.__setattr__(self, name, check(name, value, meta["unit"]))
        if not self.tilt_max < math.pi / 2:
            raise ParameterError(f"tilt_max must be < pi/2 [rad], got {self.tilt_max!r}")
        for n in ("thrust_max", "thrust_xy_margin"):
            if getattr(self, n) > 1:
                raise ParameterError(f"{n} must be <= 1 (a fraction of the maximum thrust), got {getattr(self, n)!r}")
        if self.thrust_min >= self.thrust_max:
            raise ParameterError(
                f"thrust_min must be below thrust_max, got thrust_min={self.thrust_min!r}, "
                f"thrust_max={self.thrust_max!r}"
            )

    def replace(self, **changes: Any) -> CascadeGains:
        """A copy with some fields changed, validated again."""
        check_keys("CascadeGains", changes, [f.name for f in dataclasses.fields(self)], what="field")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The gains as the ``[cascade]`` table (plain floats and dicts; :func:`cascade_from_table` reads it back)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = dict(zip(f.metadata["keys"], v, strict=True)) if f.metadata["keys"] else v
        return out

    def vector_values(self) -> dict[str, float]:
        """The gains by their label in :data:`CASCADE_VECTOR_LAYOUT` (``pos_p_xy``, ``tilt_max``, ...)."""
        out: dict[str, float] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.metadata["keys"]:
                for k, x in zip(f.metadata["keys"], v, strict=True):
                    out[f"{f.name}_{k}"] = x
            else:
                out[f.name] = v
        return out


def cascade_fields() -> tuple[tuple[str, str, str], ...]:
    """``(name, label, unit)`` of each field of :class:`CascadeGains`, in declaration order.

    Examples
    --------
    >>> cascade_fields()[0]
    ('pos_p', 'position P', '1/s')
    """
    return tuple((f.name, f.metadata["label"], f.metadata["unit"]) for f in dataclasses.fields(CascadeGains))


def cascade_from_table(table: Any, base: CascadeGains | None = None, where: str = "[cascade]") -> CascadeGains:
    """:class:`CascadeGains` from a ``[cascade]`` table (a dict, e.g. parsed TOML), every value validated.

    Parameters
    ----------
    table : dict
        Keys are the fields of :class:`CascadeGains`; paired fields are tables with keys ``xy`` and
        ``z`` or ``roll_pitch`` and ``yaw``.
    base : CascadeGains, optional
        Supplies what the table leaves out (a paired field given in the table replaces only the
        keys it names). Without it every field is required.
    where : str
        The table's name in error messages.

    Raises
    ------
    ParameterError
        On an unknown or missing key or a bad value, naming the field.

    Examples
    --------
    >>> from symquad import presets
    >>> base = default_cascade(presets.gibiansky())
    >>> cascade_from_table({"vel_p": {"z": 2.5}, "tilt_max": 0.5}, base).vel_p.z
    2.5
    >>> cascade_from_table({"vel_p": {"zz": 1}}, base)
    Traceback (most recent call last):
    ...
    symquad.errors.ParameterError: [cascade] vel_p: unknown key 'zz'; allowed: xy, z
    """
    if not isinstance(table, dict):
        raise ParameterError(f"{where} must be a table of cascade gains and limits, got {table!r}")
    fields = {f.name: f for f in dataclasses.fields(CascadeGains)}
    for key in table:
        if key not in fields:
            raise ParameterError(f"{where}: unknown key {key!r}; allowed: {', '.join(fields)}")
    values: dict[str, Any] = {}
    for name, f in fields.items():
        keys = f.metadata["keys"]
        if name in table:
            v = table[name]
            if keys:
                if not isinstance(v, dict):
                    raise ParameterError(
                        f"{where} {name} must be a table with keys {', '.join(keys)} [{f.metadata['unit']}], got {v!r}"
                    )
                check_keys(f"{where} {name}", v, keys)
                old = dict(zip(keys, getattr(base, name), strict=True)) if base is not None else {}
                v = {**old, **v}
            values[name] = v
        elif base is not None:
            values[name] = getattr(base, name)
        else:
            raise ParameterError(f"{where}: missing key {name!r} ({f.metadata['label']} [{f.metadata['unit']}])")
    try:
        return CascadeGains(**values)
    except ParameterError as exc:
        raise ParameterError(f"{where} {exc}") from None


#: Ratio between the bandwidths of consecutive loops of :func:`default_cascade`.
LOOP_SEPARATION = 4.5


def _torque_headroom(params: QuadParams) -> tuple[float, float]:
    """Largest roll/pitch and yaw angular accelerations [rad/s^2] at hover, one axis at a time."""
    mix = mixer_matrix(params)
    gh = params.hover_speed**2
    room = min(gh, params.w_max**2 - gh)
    out = []
    for axis, inertia in ((1, params.Ixx), (2, params.Iyy), (3, params.Izz)):
        col = mix[:, axis]  # squared speeds per unit torque about the axis
        tau = room / float(np.max(np.abs(col)))
        out.append(tau / inertia)
    return min(out[0], out[1]), out[2]


def default_cascade(params: QuadParams, period: float = DEFAULT_PERIOD) -> CascadeGains:
    """Gains and limits derived from the plant, each loop :data:`LOOP_SEPARATION` (4.5) times slower than the next.

    The **rate loop** (``w' = alpha`` on ``1 / s`` once the torques are divided by the inertia)
    has the bandwidth ``rate_p``. It is the smaller of a tenth of the Nyquist frequency
    ``pi / (10 period)`` and the torque headroom ``alpha_max / rate_max``: ``alpha_max`` is the
    largest angular acceleration about the axis at hover before a rotor reaches 0 or ``w_max``,
    so a rate error as large as the rate limit (220 deg/s roll and pitch, 200 deg/s yaw, PX4's
    defaults) just saturates. The rate integrator's zero sits a factor 4.5 below (``rate_i =
    rate_p^2 / 4.5``), no D. The **attitude** P is ``rate_p / 4.5``; the **velocity** PID's P
    is the attitude's / 4.5 horizontally (the horizontal loop acts through the attitude) and
    the roll-pitch rate loop's / 4.5 vertically (the vertical loop acts on thrust directly),
    with the integrator's zero a factor 4.5 below; the **position** P is the velocity's / 4.5.
    Limits: 5 m/s horizontal, 3 m/s vertical, 35 degrees of tilt, integrators at half of g
    and at ``alpha_max``, thrust between 5 % and 90 % of ``4 k w_max^2``, 30 % kept for the
    horizontal under vertical priority (PX4's ``MPC_THR_XY_MARG``).

    Parameters
    ----------
    params : QuadParams
    period : float
        Controller period [s] (the paper's 5 ms by default).

    Examples
    --------
    >>> from symquad import presets
    >>> g = default_cascade(presets.gibiansky())
    >>> round(g.rate_p.roll_pitch / g.att_p.roll_pitch, 6), round(g.att_p.roll_pitch / g.vel_p.xy, 6)
    (4.5, 4.5)
    """
    if not isinstance(params, QuadParams):
        raise ParameterError(f"params must be a QuadParams, got {type(params).__name__}")
    period = period_argument(period)
    s = LOOP_SEPARATION
    rate_max_rp, rate_max_y = math.radians(220.0), math.radians(200.0)
    a_rp, a_y = _torque_headroom(params)
    nyq = math.pi / (10.0 * period)
    w_rp = min(nyq, a_rp / rate_max_rp)
    w_y = min(nyq, a_y / rate_max_y)
    att_rp, att_y = w_rp / s, w_y / s
    vel_xy, vel_z = att_rp / s, w_rp / s
    return CascadeGains(
        pos_p=AxisGains(vel_xy / s, vel_z / s),
        vel_p=AxisGains(vel_xy, vel_z),
        vel_i=AxisGains(vel_xy**2 / s, vel_z**2 / s),
        vel_d=AxisGains(0.0, 0.0),
        att_p=RotationGains(att_rp, att_y),
        rate_p=RotationGains(w_rp, w_y),
        rate_i=RotationGains(w_rp**2 / s, w_y**2 / s),
        rate_d=RotationGains(0.0, 0.0),
        rate_ff=RotationGains(0.0, 0.0),
        vel_max=AxisGains(5.0, 3.0),
        tilt_max=math.radians(35.0),
        rate_max=RotationGains(rate_max_rp, rate_max_y),
        vel_int_max=AxisGains(0.5 * params.gravity, 0.5 * params.gravity),
        rate_int_max=RotationGains(a_rp, a_y),
        thrust_min=0.05,
        thrust_max=0.9,
        thrust_xy_margin=0.3,
    )


# --- layouts ---------------------------------------------------------------------------------

_GAIN_LABELS: tuple[str, ...] = tuple(
    f"{f.name}_{k}" if f.metadata["keys"] else f.name
    for f in dataclasses.fields(CascadeGains)
    for k in (f.metadata["keys"] or ("",))
)
#: The signals between the cascade's levels where a loop can be broken (and a loop-gain factor
#: applied), ``<level>_<axis>``: the body-rate setpoint [rad/s], the attitude setpoint (roll and
#: pitch as the tilt of the thrust direction in the heading frame, ``sin`` of the angle [rad at
#: small angles]; yaw the heading [rad]), the acceleration setpoint [m/s^2], the velocity
#: setpoint [m/s], and the collective thrust's deviation from the hover thrust ``m g`` [N] (so that
#: a loop-gain factor there scales the thrust's feedback, not the weight it carries). The torques
#: and rotor speeds are the closed loop's (:data:`symquad.loop.actuator.BREAK_POINTS`).
CASCADE_BREAK_POINTS: tuple[str, ...] = (
    tuple(f"rate_sp_{a}" for a in ("roll", "pitch", "yaw"))
    + tuple(f"att_sp_{a}" for a in ("roll", "pitch", "yaw"))
    + tuple(f"acc_sp_{a}" for a in "xyz")
    + tuple(f"vel_sp_{a}" for a in "xyz")
    + ("thrust",)
)
#: Units of :data:`CASCADE_BREAK_POINTS`.
CASCADE_BREAK_UNITS: tuple[str, ...] = ("rad/s",) * 3 + ("rad",) * 3 + ("m/s^2",) * 3 + ("m/s",) * 3 + ("N",)
#: The break points the multi-rate cascade samples at the outer rate (held over ``outer_ratio`` periods).
OUTER_BREAK_POINTS: tuple[str, ...] = tuple(
    b
    for b in CASCADE_BREAK_POINTS
    if b.startswith(("att_sp_roll", "att_sp_pitch", "acc_sp", "vel_sp")) or b == "thrust"
)
_LOOP_GAIN_LABELS = tuple(f"loop_gain_{b}" for b in CASCADE_BREAK_POINTS)
#: The cascade's numeric vector ``k``: gains and limits (:meth:`CascadeGains.vector_values`), the
#: period and the plant constants the law uses, ``tan(tilt_max)``, the mixer and allocation matrices (column-major),
#: a loop-gain factor at each of :data:`CASCADE_BREAK_POINTS` (1: the loop as designed) and the
#: outer loops' rate divider ``outer_ratio``.
CASCADE_VECTOR_LAYOUT = VectorLayout(
    "k",
    _GAIN_LABELS
    + ("period", "mass", "gravity", "drag", "Ixx", "Iyy", "Izz", "w_max", "max_thrust", "tan_tilt_max")
    + tuple(f"mix{i}{j}" for j in range(4) for i in range(4))
    + tuple(f"alloc{i}{j}" for j in range(4) for i in range(4))
    + _LOOP_GAIN_LABELS
    + ("outer_ratio",),
    {
        "inertia": ("Ixx", "Iyy", "Izz"),
        "mix": tuple(f"mix{i}{j}" for j in range(4) for i in range(4)),
        "alloc": tuple(f"alloc{i}{j}" for j in range(4) for i in range(4)),
        "loop_gains": _LOOP_GAIN_LABELS,
    },
)
_MEMORY_GROUPS = ("vel_int", "rate_int", "vel_prev", "rate_prev", "thrust_held")
#: The controller's memory ``z``: velocity integrators [m/s^2], rate integrators [rad/s^2] (both
#: in the units of the term they add), the previous velocity [m/s] and body-rate [rad/s] samples,
#: the thrust vector the outer loops hold [N] and the phase of the outer loops (0 when they run).
CASCADE_STATE_LAYOUT = VectorLayout(
    "z",
    tuple(f"{g}_{a}" for g in _MEMORY_GROUPS for a in "xyz") + ("outer_phase",),
    {g: tuple(f"{g}_{a}" for a in "xyz") for g in _MEMORY_GROUPS},
)
#: Units of :data:`CASCADE_STATE_LAYOUT`.
CASCADE_STATE_UNITS: tuple[str, ...] = (
    ("m/s^2",) * 3 + ("rad/s^2",) * 3 + ("m/s",) * 3 + ("rad/s",) * 3 + ("N",) * 3 + ("-",)
)
#: The trajectory's setpoint ``r``: position [m], velocity and acceleration feed-forward [m/s,
#: m/s^2], yaw [rad].
CASCADE_SETPOINT_LAYOUT = VectorLayout(
    "r",
    ("x_ref", "y_ref", "z_ref", "vx_ff", "vy_ff", "vz_ff", "ax_ff", "ay_ff", "az_ff", "yaw_ref"),
    {
        "position": ("x_ref", "y_ref", "z_ref"),
        "velocity": ("vx_ff", "vy_ff", "vz_ff"),
        "acceleration": ("ax_ff", "ay_ff", "az_ff"),
    },
)
#: Units of :data:`CASCADE_SETPOINT_LAYOUT`.
CASCADE_SETPOINT_UNITS: tuple[str, ...] = ("m",) * 3 + ("m/s",) * 3 + ("m/s^2",) * 3 + ("rad",)


# --- the law, stage by stage -----------------------------------------------------------------


def _clip(v: Any, lim: Any) -> Any:
    return ca.fmin(ca.fmax(v, -lim), lim)


def _norm(v: Any) -> Any:
    """The Euclidean norm of a vector that is never zero (a direction's, a thrust vector's)."""
    return ca.sqrt(ca.sumsqr(v))


def _norm0(v: Any) -> Any:
    """The norm of a vector that is zero at hover (a horizontal setpoint or thrust): the same value,
    with derivative 0 at the origin instead of sqrt's infinite one, so that the Jacobians at hover are
    finite (the exact linearisation of the cascade)."""
    s = ca.sumsqr(v)
    return ca.if_else(s > 0, ca.sqrt(s), 0)


def attitude_error(R: Any, R_sp: Any) -> Any:
    """The attitude error ``2 sign(q_w) q_vec`` of the rotation ``R^T R_sp``, from the matrices.

    Body frame, ``2 sin(angle / 2)`` about the axis that turns ``R`` into ``R_sp``; for small
    errors the rotation vector. No Euler angle appears, so it is defined at any attitude
    (ill-conditioned only at 180 degrees).

    Examples
    --------
    >>> import numpy as np
    >>> from symquad.model.frames import rotation_matrix
    >>> e = attitude_error(rotation_matrix(0, np.pi / 2, 0), rotation_matrix(0, 0, 0))
    >>> np.round(np.array(e).ravel(), 12).tolist()
    [0.0, -1.414213562373, 0.0]
    """
    Re = ca.mtimes(ca.transpose(R), R_sp)
    qw = 0.5 * ca.sqrt(ca.fmax(1 + Re[0, 0] + Re[1, 1] + Re[2, 2], 4e-12))
    vee = ca.vertcat(Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1])
    return vee / (2 * qw)


def thrust_to_attitude(b3: Any, yaw: Any) -> Any:
    """The attitude setpoint ``[b1 b2 b3]`` with body z along ``b3`` (unit) and the heading ``yaw``
    (PX4's ``bodyzToAttitude``: ``b1 = normalize(y_c x b3)``, ``y_c = (-sin yaw, cos yaw, 0)``)."""
    yc = ca.vertcat(-ca.sin(yaw), ca.cos(yaw), 0)
    b1 = ca.cross(yc, b3)
    b1 = b1 / _norm(b1)
    b2 = ca.cross(b3, b1)
    return ca.horzcat(b1, b2, b3)


def acceleration_to_thrust(a_sp: Any, vz: Any, q: dict[str, Any]) -> dict[str, Any]:
    """PX4's acceleration setpoint to thrust vector: tilt limit, then vertical-thrust priority.

    Parameters
    ----------
    a_sp : shape (3,)
        Acceleration setpoint [m/s^2], inertial, z up.
    vz : scalar
        Vertical velocity [m/s] (for the drag compensation).
    q : dict
        The unpacked vector ``k`` (:data:`CASCADE_VECTOR_LAYOUT`).

    Returns
    -------
    dict
        ``F`` (3, thrust vector [N]), ``T`` (its norm [N]), ``b3`` (its direction), ``b3_tilt``
        (the direction after the tilt limit, before saturation).

    Examples
    --------
    >>> import casadi as ca
    >>> from symquad import presets
    >>> ctl = cascade_controller(presets.gibiansky())
    >>> q = CASCADE_VECTOR_LAYOUT.unpack(ctl.vector())
    >>> F = acceleration_to_thrust(ca.DM([0, 0, 0]), 0.0, q)["F"]
    >>> round(float(F[2]), 9) == round(ctl.params.mass * ctl.params.gravity, 9)
    True
    """
    m, g, kd, t_max = q["mass"], q["gravity"], q["drag"], q["max_thrust"]
    # tilt limit (ControlMath::limitTilt: d = (a_x, a_y, g) turned towards vertical, keeping its
    # azimuth): tilt <= tilt_max is |d_xy| <= g tan(tilt_max), so the horizontal part is scaled down
    # to that, no trigonometry in the step
    horiz = _norm0(a_sp[0:2])
    lim = g * q["tan_tilt_max"]
    scale = ca.if_else(horiz > lim, lim / ca.fmax(horiz, 1e-12), 1)
    d = ca.vertcat(a_sp[0] * scale, a_sp[1] * scale, g)
    b3 = d / _norm(d)
    T = (m * (a_sp[2] + g) + kd * vz) / b3[2]
    T = ca.fmax(T, q["thrust_min"] * t_max)
    F = T * b3
    # vertical priority (PositionControl::_velocityControl)
    tm = q["thrust_max"] * t_max
    fxy = _norm0(F[0:2])
    keep = ca.fmin(fxy, q["thrust_xy_margin"] * tm)
    fz = ca.fmin(F[2], ca.sqrt(tm**2 - keep**2))
    fxy_max = ca.sqrt(ca.fmax(tm**2 - fz**2, 0))
    sxy = ca.if_else(fxy > fxy_max, fxy_max / ca.fmax(fxy, 1e-12), 1)
    F = ca.vertcat(F[0] * sxy, F[1] * sxy, fz)
    Tn = _norm(F)
    return {"F": F, "T": Tn, "b3": F / Tn, "b3_tilt": b3}


def cascade_law(x: Any, z: Any, r: Any, k: Any, rates: Any = None, perturb: dict | None = None) -> dict[str, Any]:
    """One sample of the cascade as expressions (any CasADi type).

    Parameters
    ----------
    x : shape (12,)
        Plant state (or its estimate), order :data:`~symquad.model.equations.STATE_LABELS`.
    z : shape (len(CASCADE_STATE_LAYOUT),)
        The controller's memory, :data:`CASCADE_STATE_LAYOUT`.
    r : shape (10,)
        The setpoint, :data:`CASCADE_SETPOINT_LAYOUT`.
    k : shape (len(CASCADE_VECTOR_LAYOUT),)
        Gains, limits and constants, :data:`CASCADE_VECTOR_LAYOUT`.
    rates : shape (3,), optional
        Body rates the rate loop reads [rad/s] (the filtered gyro of
        :mod:`symquad.control.sensors`); ``x[9:12]`` by default.
    perturb : dict, optional
        Break point name (:data:`CASCADE_BREAK_POINTS`) -> an expression added to that signal on
        its way down the cascade, after its loop-gain factor ``loop_gain_<name>`` of ``k``: the
        loop opened there (:mod:`symquad.analysis.loop_breaking`).

    Returns
    -------
    dict
        ``gamma`` (4, clamped squared rotor speeds), ``w`` (4, rad/s), ``z_next``, ``v_cmd``
        (``T, tau`` commanded), ``v_sat``, ``n_sat``, the signals between the levels:
        ``vel_sp`` (3), ``acc_sp`` (3), ``thrust_sp`` (3, N), ``R_sp`` (3x3, flattened
        column-major, 9), ``att_err`` (3), ``rate_sp`` (3), ``alpha`` (3, rad/s^2), and ``taps``:
        each break point's value before its factor and perturbation, by name.

    Notes
    -----
    With ``outer_ratio = N > 1`` the outer loops (position, velocity, acceleration to thrust
    vector) run when ``outer_phase`` is 0, every ``N`` samples, with the period ``N period`` in
    their integrator and derivative; in between the thrust vector is held (``thrust_held``).
    The attitude setpoint follows from the held thrust direction and the current yaw setpoint.
    """
    perturb = dict(perturb or {})
    unknown = sorted(set(perturb) - set(CASCADE_BREAK_POINTS))
    if unknown:
        raise ParameterError(f"perturb: unknown break point {unknown[0]!r}; allowed: {', '.join(CASCADE_BREAK_POINTS)}")
    q = CASCADE_VECTOR_LAYOUT.unpack(k)
    zz = CASCADE_STATE_LAYOUT.unpack(z)
    rr = CASCADE_SETPOINT_LAYOUT.unpack(r)
    dt = q["period"]
    ratio = q["outer_ratio"]
    dt_outer = ratio * dt
    pos, vel = x[0:3], x[3:6]
    w = x[9:12] if rates is None else rates
    taps: dict[str, Any] = {}

    def cut(name: str, value: Any) -> Any:
        taps[name] = value
        return value * q[f"loop_gain_{name}"] + perturb.get(name, 0)

    def cut3(level: str, axes: tuple[str, ...] | str, v: Any) -> Any:
        return ca.vertcat(*[cut(f"{level}_{a}", v[i]) for i, a in enumerate(axes)])

    def axis3(name: str) -> Any:
        return ca.vertcat(q[f"{name}_xy"], q[f"{name}_xy"], q[f"{name}_z"])

    def rot3(name: str) -> Any:
        return ca.vertcat(q[f"{name}_roll_pitch"], q[f"{name}_roll_pitch"], q[f"{name}_yaw"])

    # --- the outer loops (every outer_ratio samples) -------------------------------------
    # position P + velocity feed-forward, velocity limits (xy by norm, z per component)
    v_sp = axis3("pos_p") * (rr["position"] - pos) + rr["velocity"]
    nxy = _norm0(v_sp[0:2])
    sxy = ca.if_else(nxy > q["vel_max_xy"], q["vel_max_xy"] / ca.fmax(nxy, 1e-12), 1)
    v_sp = cut3("vel_sp", "xyz", ca.vertcat(v_sp[0] * sxy, v_sp[1] * sxy, _clip(v_sp[2], q["vel_max_z"])))
    # velocity PID (D on the measurement, backward difference), integrator in acceleration units
    e_v = v_sp - vel
    dv = (vel - zz["vel_prev"]) / dt_outer
    # the model's horizontal drag along the reference velocity fed forward (the vertical drag is
    # compensated in the thrust, from the measured velocity): with it the flatness feed-forward
    # of a trajectory is exact (symquad.control.missions.flatness_feedforward)
    drag_ff = q["drag"] / q["mass"] * ca.vertcat(rr["velocity"][0], rr["velocity"][1], 0)
    a_ff = rr["acceleration"] + drag_ff
    a_sp = cut3("acc_sp", "xyz", axis3("vel_p") * e_v + zz["vel_int"] - axis3("vel_d") * dv + a_ff)
    vel_int = _clip(zz["vel_int"] + axis3("vel_i") * e_v * dt_outer, axis3("vel_int_max"))
    th = acceleration_to_thrust(a_sp, vel[2], q)
    run = zz["outer_phase"] < 0.5
    F = ca.if_else(run, th["F"], zz["thrust_held"])
    vel_int = ca.if_else(run, vel_int, zz["vel_int"])
    vel_prev = ca.if_else(run, vel, zz["vel_prev"])
    phase = ca.if_else(zz["outer_phase"] + 1 > ratio - 0.5, 0, zz["outer_phase"] + 1)
    # --- the attitude setpoint: the held thrust direction, tilt in the heading frame, and the yaw
    T = _norm(F)
    b3 = F / T
    # the heading first (its sine and cosine serve the tilt's frame and the setpoint's), then the
    # tilt of the thrust direction in that heading's frame: pitch along its x, roll about it
    yaw = cut("att_sp_yaw", rr["yaw_ref"])
    cy, sy = ca.cos(yaw), ca.sin(yaw)
    pitch_sp = cut("att_sp_pitch", cy * b3[0] + sy * b3[1])
    roll_sp = cut("att_sp_roll", sy * b3[0] - cy * b3[1])
    bh = ca.vertcat(pitch_sp, -roll_sp, b3[2])
    bh = bh / _norm(bh)
    b3 = ca.vertcat(cy * bh[0] - sy * bh[1], sy * bh[0] + cy * bh[1], bh[2])
    R_sp = thrust_to_attitude(b3, yaw)
    R = rotation_matrix(x[6], x[7], x[8])
    e_att = attitude_error(R, R_sp)
    w_sp = cut3("rate_sp", ("roll", "pitch", "yaw"), _clip(rot3("att_p") * e_att, rot3("rate_max")))
    # --- rate PID with feed-forward
    e_w = w_sp - w
    dw = (w - zz["rate_prev"]) / dt
    alpha = rot3("rate_p") * e_w + zz["rate_int"] - rot3("rate_d") * dw + rot3("rate_ff") * w_sp
    rate_int = _clip(zz["rate_int"] + rot3("rate_i") * e_w * dt, rot3("rate_int_max"))
    tau = q["inertia"] * alpha
    hover = q["mass"] * q["gravity"]  # the thrust break carries the deviation from the hover thrust
    v_cmd = ca.vertcat(hover + cut("thrust", T - hover), tau)
    mix = ca.reshape(q["mix"], 4, 4)
    alloc = ca.reshape(q["alloc"], 4, 4)
    gamma, n_sat, v_sat = mix_and_clamp(v_cmd, mix, alloc, q["w_max"])
    z_next = ca.vertcat(vel_int, rate_int, vel_prev, w, F, phase)
    return {
        "gamma": gamma,
        "w": ca.sqrt(gamma),
        "z_next": z_next,
        "v_cmd": v_cmd,
        "v_sat": v_sat,
        "n_sat": n_sat,
        "vel_sp": v_sp,
        "acc_sp": a_sp,
        "thrust_sp": F,
        "R_sp": ca.reshape(R_sp, 9, 1),
        "att_err": e_att,
        "rate_sp": w_sp,
        "alpha": alpha,
        "taps": taps,
    }


_OUTPUTS = (
    "gamma",
    "w",
    "z_next",
    "v_cmd",
    "v_sat",
    "n_sat",
    "vel_sp",
    "acc_sp",
    "thrust_sp",
    "R_sp",
    "att_err",
    "rate_sp",
    "alpha",
)


def _loop_gains_argument(value: Any, base: tuple[float, ...] | None = None) -> tuple[float, ...]:
    """Loop-gain factors as a tuple in :data:`CASCADE_BREAK_POINTS` order from None, a dict or a tuple."""
    if value is None:
        return (1.0,) * len(CASCADE_BREAK_POINTS)
    if isinstance(value, dict):
        check_keys("loop_gains", value, CASCADE_BREAK_POINTS, what="break point")
        out = dict(zip(CASCADE_BREAK_POINTS, base or (1.0,) * len(CASCADE_BREAK_POINTS), strict=True))
        out.update({name: as_float(f"loop_gains[{name!r}]", v) for name, v in value.items()})
        return tuple(out[b] for b in CASCADE_BREAK_POINTS)
    return tuple(float(v) for v in as_vector("loop_gains", value, len(CASCADE_BREAK_POINTS)))


@functools.lru_cache(maxsize=1)
def _cascade_function() -> ca.Function:
    """``cascade(x, z, r, k)``: the law as one SX Function (the same for every controller; built once)."""
    x = ca.SX.sym("x", N_STATES)
    z = ca.SX.sym("z", len(CASCADE_STATE_LAYOUT))
    r = ca.SX.sym("r", len(CASCADE_SETPOINT_LAYOUT))
    k = ca.SX.sym("k", len(CASCADE_VECTOR_LAYOUT))
    ex = cascade_law(x, z, r, k)
    return ca.Function("cascade", [x, z, r, k], [ex[n] for n in _OUTPUTS], ["x", "z", "r", "k"], list(_OUTPUTS))


@dataclass(frozen=True)
class CascadeController:
    """The cascade bound to a parameter set, its gains, its period and its reference. Build it with
    :func:`cascade_controller`; change it with :meth:`replace`.

    Attributes
    ----------
    params : QuadParams
        The parameter set the controller is designed for (mass, drag, inertia, allocation, ``w_max``).
    gains : CascadeGains
    period : float
        Controller period [s] (the rate and attitude loops').
    reference : Trajectory or None
        What it flies (:mod:`symquad.control.missions`); None: hold the start position and heading.
    loop_gains : tuple of float
        A factor at each of :data:`CASCADE_BREAK_POINTS` (1: as designed): the nonlinear flight
        with a loop's gain changed, for validating its margins.
    outer_ratio : int
        The outer loops (position, velocity, thrust vector) run every ``outer_ratio`` periods.
    function : casadi.Function
        ``cascade(x, z, r, k) -> gamma, w, z_next, ...`` (the outputs of :func:`cascade_law`).
    """

    params: QuadParams
    gains: CascadeGains
    period: float
    function: ca.Function = field(repr=False, compare=False)
    reference: Any = None
    loop_gains: tuple[float, ...] = (1.0,) * len(CASCADE_BREAK_POINTS)
    outer_ratio: int = 1

    def vector(self) -> np.ndarray:
        """The numeric vector ``k``, order :data:`CASCADE_VECTOR_LAYOUT` (a copy)."""
        return self._vector.copy()

    @cached_property
    def _vector(self) -> np.ndarray:
        p = self.params
        values: dict[str, Any] = {
            **self.gains.vector_values(),
            "period": self.period,
            "mass": p.mass,
            "gravity": p.gravity,
            "drag": p.kd,
            "inertia": (p.Ixx, p.Iyy, p.Izz),
            "w_max": p.w_max,
            "max_thrust": p.max_thrust,
            "tan_tilt_max": math.tan(self.gains.tilt_max),
            "mix": mixer_matrix(p).ravel(order="F"),
            "alloc": allocation_matrix(p).ravel(order="F"),
            "loop_gains": self.loop_gains,
            "outer_ratio": float(self.outer_ratio),
        }
        v = np.full(len(CASCADE_VECTOR_LAYOUT), np.nan)
        for key, val in values.items():
            v[CASCADE_VECTOR_LAYOUT.slice(key)] = val
        return v

    def loop_gain(self, name: str) -> float:
        """The loop-gain factor at a break point of :data:`CASCADE_BREAK_POINTS`."""
        as_choice("name", name, CASCADE_BREAK_POINTS)
        return self.loop_gains[CASCADE_BREAK_POINTS.index(name)]

    def replace(self, **changes: Any) -> CascadeController:
        """A copy with some of ``params``, ``gains`` (a :class:`CascadeGains`, or a ``[cascade]`` table over
        the current gains), ``period``, ``reference``, ``loop_gains`` (a dict changes the named factors
        only) or ``outer_ratio`` changed, validated again.

        Examples
        --------
        >>> from symquad import presets
        >>> ctl = cascade_controller(presets.gibiansky())
        >>> ctl.replace(loop_gains={"acc_sp_x": 1.5}).loop_gain("acc_sp_x")
        1.5
        """
        allowed = ("params", "gains", "period", "reference", "loop_gains", "outer_ratio")
        check_keys("CascadeController", changes, allowed, what="field")
        gains = changes.get("gains", self.gains)
        if isinstance(gains, dict):
            gains = cascade_from_table(gains, self.gains)
        loop = changes.get("loop_gains", self.loop_gains)
        return cascade_controller(
            changes.get("params", self.params),
            gains,
            period=changes.get("period", self.period),
            reference=changes.get("reference", self.reference),
            loop_gains=_loop_gains_argument(loop, self.loop_gains) if isinstance(loop, dict) else loop,
            outer_ratio=changes.get("outer_ratio", self.outer_ratio),
        )

    def initial_memory(self, x0: Any) -> np.ndarray:
        """The memory at the start of a flight from ``x0``: integrators zero, previous samples at ``x0``,
        the held thrust the hover thrust (overwritten at once: the outer loops run at the first sample),
        the outer phase 0."""
        xv = as_vector("x0", x0, N_STATES)
        hover = self.params.mass * self.params.gravity
        return np.concatenate([np.zeros(6), xv[3:6], xv[9:12], [0.0, 0.0, hover], [0.0]])

    def setpoints(self, times: Any, x0: Any = None) -> np.ndarray:
        """The setpoint vectors ``r`` (N, len(CASCADE_SETPOINT_LAYOUT)) at the given times [s]: the
        reference's, or (reference None) holding the position and heading of ``x0`` (the origin by default).

        Examples
        --------
        >>> from symquad import presets
        >>> ctl = cascade_controller(presets.gibiansky())
        >>> ctl.setpoints([0.0, 1.0], [1, 2, 3] + [0] * 9)[1].tolist()
        [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        """
        t = np.atleast_1d(np.asarray(times, dtype=float))
        if self.reference is None:
            xv = np.zeros(N_STATES) if x0 is None else as_vector("x0", x0, N_STATES)
            row = np.zeros(len(CASCADE_SETPOINT_LAYOUT))
            row[CASCADE_SETPOINT_LAYOUT.slice("position")] = xv[0:3]
            row[CASCADE_SETPOINT_LAYOUT.index("yaw_ref")] = xv[8]
            return np.tile(row, (len(t), 1))
        out = np.asarray(self.reference.setpoint(t), dtype=float)
        if out.shape != (len(t), len(CASCADE_SETPOINT_LAYOUT)) or not np.all(np.isfinite(out)):
            raise ParameterError(
                f"reference {self.reference!r} gave setpoints of shape {out.shape} (or non-finite values); "
                f"needs ({len(t)}, {len(CASCADE_SETPOINT_LAYOUT)}) finite numbers"
            )
        return out

    def evaluate(self, x: Any, r: Any, z: Any = None) -> dict[str, np.ndarray]:
        """One controller sample numerically (memory :meth:`initial_memory` of ``x`` by default).

        Examples
        --------
        >>> from symquad import presets
        >>> ctl = cascade_controller(presets.gibiansky())
        >>> out = ctl.evaluate([0, 0, 10] + [0] * 9, [0, 0, 10] + [0] * 7)
        >>> bool(abs(out["w"] - ctl.params.hover_speed).max() < 1e-9)
        True
        """
        xv = as_vector("x", x, N_STATES)
        rv = as_vector("r", r, len(CASCADE_SETPOINT_LAYOUT))
        zv = self.initial_memory(xv) if z is None else as_vector("z", z, len(CASCADE_STATE_LAYOUT))
        res = self.function.call({"x": xv, "z": zv, "r": rv, "k": self.vector()})
        return {name: np.array(v).ravel() for name, v in res.items()}


def cascade_controller(
    params: QuadParams,
    gains: CascadeGains | dict | None = None,
    *,
    period: float = DEFAULT_PERIOD,
    reference: Any = None,
    loop_gains: Any = None,
    outer_ratio: int = 1,
) -> CascadeController:
    """The cascade for a parameter set.

    Parameters
    ----------
    params : QuadParams
    gains : CascadeGains or dict, optional
        The gains (a dict is a ``[cascade]`` table over the defaults); :func:`default_cascade`
        by default.
    period : float
        Controller period [s].
    reference : Trajectory, optional
        What to fly (:mod:`symquad.control.missions`: :class:`~symquad.control.missions.HoldPoint`,
        :class:`~symquad.control.missions.Circle`, a mission's
        :meth:`~symquad.control.missions.WaypointMission.trajectory`, ...); None: hold the start.
    loop_gains : dict or sequence, optional
        Loop-gain factors at :data:`CASCADE_BREAK_POINTS` (by name, the rest 1).
    outer_ratio : int
        The outer loops run every ``outer_ratio`` controller periods (1: all at the period).

    Raises
    ------
    ParameterError
        On a bad value.

    Examples
    --------
    >>> from symquad import presets
    >>> from symquad.control.missions import Circle
    >>> ctl = cascade_controller(presets.gibiansky(), reference=Circle(radius=2.0, speed=1.0), outer_ratio=2)
    >>> ctl.outer_ratio, ctl.setpoints([0.0]).shape
    (2, (1, 10))
    """
    if not isinstance(params, QuadParams):
        raise ParameterError(f"params must be a QuadParams, got {type(params).__name__}")
    mixer_matrix(params)
    period = period_argument(period)
    if gains is None:
        g = default_cascade(params, period)
    elif isinstance(gains, dict):
        g = cascade_from_table(gains, default_cascade(params, period))
    elif isinstance(gains, CascadeGains):
        g = gains
    else:
        raise ParameterError(f"gains must be a CascadeGains or a [cascade] table, got {gains!r}")
    if reference is not None and not isinstance(reference, Trajectory):
        raise ParameterError(
            f"reference must be a Trajectory of symquad.control.missions (HoldPoint, Circle, FigureEight, "
            f"MinimumSnap) or None, got {type(reference).__name__}"
        )
    loops = _loop_gains_argument(loop_gains)
    ratio = as_int("outer_ratio", outer_ratio, minimum=1)
    if ratio > MAX_OUTER_RATIO:
        raise ParameterError(f"outer_ratio must be at most {MAX_OUTER_RATIO}, got {ratio}")
    return CascadeController(params, g, period, _cascade_function(), reference, loops, ratio)


#: Largest :attr:`CascadeController.outer_ratio` (outer loops 100 times slower than the rate loop).
MAX_OUTER_RATIO = 100
