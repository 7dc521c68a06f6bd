"""Monte Carlo studies as data: what is drawn, how, and what counts as a success.

A :class:`Study` names the spread (:class:`Spread`) of any of the :data:`QUANTITIES`:

* plant parameters ``mass Ixx Iyy Izz k b kd w_max arm_length`` (the nominal values are the
  parameter set's; ``arm_length`` scales every arm vector);
* the initial state ``x0 y0 z0 vx0 vy0 vz0 phi0 theta0 psi0 wx0 wy0 wz0`` (nominal
  :attr:`Study.x0`, level hover at 10 m), the kick of the paper being ``wx0 wy0 wz0``;
* constant disturbances ``Fx Fy Fz`` [N, inertial] and ``tau_dx tau_dy tau_dz`` [N m, body]
  (nominal zero);
* the PID gains ``Kd Kp Ki`` (nominal :attr:`Study.gains`);
* with a sensor chain (:attr:`Study.sensors`, a ``[sensors]`` table of the study file read by
  :func:`~symquad.control.sensors.sensor_chain_from_table`) its scalar fields
  ``gyro_cutoff gyro_noise gyro_bias_walk accel_noise heading_noise tau_cf`` (nominal: the
  chain's; a spread of ``gyro_cutoff`` needs a chain with a low-pass). A drawn cutoff is clipped
  below the gyro's Nyquist frequency, the noise densities at zero. Each sample's sensor noise is
  drawn by the batch from its own seed, ``sample_seeds(seed, index)``
  (:mod:`symquad.control.noise_stream`), so it too does not depend on the chunks.

A spread is ``uniform`` (half-width) or ``normal`` (standard deviation), either relative to
the nominal value (``"10%"``, a fraction of it) or absolute (in the quantity's unit), or a
``choice`` among listed values. Drawn values are clipped to valid ones: positive quantities
stay at or above a thousandth of their nominal value, ``kd`` and the gains at or above zero, each
inertia at most the sum of the other two (``Ixx``, then ``Iyy``, then ``Izz``), ``w_max``
above what hovering needs (also when ``w_max`` is not drawn: a drawn ``k`` or ``mass`` may need
a higher rotor limit than the nominal one, and the controller then clamps at the raised limit),
``|theta0|`` below the divergence limit. The clipped values are what is flown, what is recorded
and what :func:`~symquad.studies.montecarlo.resimulate` flies again.

What is refused rather than clipped: a ``choice`` lists values as they are flown, so a value
no plant or controller can have (a mass, inertia, ``k``, ``b``, ``w_max`` or arm <= 0, a negative
``kd`` or gain) is an error naming it; a uniform or normal spread whose draws can overflow the
range of floats is refused before anything is drawn (:func:`check_spreads`); a study of more
than ``MAX_SAMPLES`` flights or ``MAX_STUDY_STEPS`` integration steps in all is refused
(:mod:`symquad._limits`); ``symquad montecarlo`` also refuses nominal gains and a controller
period whose sampled attitude loop is unstable. A finite choice that makes flights fail
(``Ki = "choice:1e308"``) is flown: its samples say ``diverged`` or ``numerical_failure``.

Sample ``i`` draws from ``numpy.random.default_rng(numpy.random.SeedSequence([seed, i]))``,
one number per spread in the order of :data:`QUANTITIES`, so a sample does not depend on how
many samples there are, on how they are split into chunks, or on who runs them.

The controller is designed for the nominal parameters by default (``design = "nominal"``:
parameter mismatch, as a fielded controller would be) or for each drawn plant
(``design = "plant"``); ``w_max`` is the rotors' limit, so a drawn ``w_max`` is where the
controller clamps the commands either way.

A flight succeeds (:class:`Criterion`) when it does not diverge, its attitude error settles
within ``settle_tol`` by ``settle_by`` seconds and no motor stays saturated for longer than
``max_saturation`` seconds at a stretch.

**The cascade** (:mod:`symquad.control.cascade`): ``controller = "cascade"`` flies the whole
flight controller instead of the paper's attitude PID (``"pid"``, the default). The cascade
is chosen by that key alone: a ``[cascade]`` table, a reference or ``outer_ratio`` without it is
an error naming the key (as ``symquad simulate`` refuses the cascade's options with
``--controller pid``), and so are the PID's ``gains`` and ``antiwindup`` with it. Its parts:

* ``[cascade]``: gains and limits over :func:`~symquad.control.cascade.default_cascade` of the
  nominal parameter set and the period (:func:`~symquad.control.cascade.cascade_from_table`; a
  paired gain ``vel_p = {z = 2.5}`` replaces only the keys it names);
* the reference, at most one of a ``[mission]`` table
  (:func:`~symquad.control.missions.mission_from_table`: ``speed``, ``acceptance_radius``,
  ``[[mission.waypoints]]``; flown as its minimum-snap trajectory), ``trajectory =
  "circle:radius=R,speed=V"`` or ``"figure8:size=S,speed=V"``
  (:func:`~symquad.control.missions.trajectory_from_spec`) and ``hold = [x, y, z]`` [m]; none:
  each flight holds its start position and heading. Without ``x0`` a flight starts at rest,
  level, at the reference's start (position and heading; 10 m above the origin without one);
* ``outer_ratio``: the outer loops run every ``outer_ratio`` periods (1);
* the **cascade's gains as spreads** (:data:`CASCADE_QUANTITIES`): each paired field of
  :class:`~symquad.control.cascade.CascadeGains` by its key, ``pos_p.xy``, ``vel_p.z``,
  ``rate_p.roll_pitch``, ``rate_max.yaw``, ... (nominal: the study's gains; a proportional gain
  or a limit clipped at a thousandth of its nominal value, the others at zero). In TOML
  ``vel_p.xy = "uniform:20%"`` (a dotted key) and ``vel_p = {xy = "uniform:20%"}`` are the same
  spread. Wind is ``Fx Fy Fz``; a payload is a spread ``mass`` with ``design = "nominal"`` (the
  controller keeps the nominal mass). With ``design = "plant"`` each flight's cascade is built
  for its drawn plant (mass, drag, inertia, allocation, rotor limit) with the study's gains;
* **success**: the flight does not diverge (nor fail numerically, nor leave the attitude
  envelope), no motor stays saturated longer than ``max_saturation``, and its largest distance
  to the reference position stays within ``max_tracking_error`` [m] (``[success]
  max_tracking_error``, :data:`DEFAULT_MAX_TRACKING_ERROR` by default); the attitude settling
  criterion (``settle_tol_deg``, ``settle_by``) is the PID's and is refused for the cascade.

A study is written as TOML (:func:`load_study`) or as ``--vary NAME=SPEC`` options
(:func:`parse_spread`)::

    samples = 1000
    seed = 1
    t_final = 10.0          # s
    period = 0.005          # s between controller updates (controller_dt: deprecated alias)
    antiwindup = "reset"
    gains = [4.0, 3.0, 5.5]
    design = "nominal"      # or "plant"
    kick = 300.0            # deg/s: wx0, wy0, wz0 uniform in +-kick (unless given below)

    [vary]
    mass = "uniform:10%"
    Izz = {dist = "normal", width = 0.05, relative = true}
    tau_dx = "normal:1e-3"  # N m
    Ki = "choice:5.5,40"

    [success]
    settle_tol_deg = 1.0
    settle_by = 10.0        # s
    max_saturation = 0.5    # s

and a cascade study flying a circle in a wind with spread velocity gains::

    controller = "cascade"
    samples = 500
    t_final = 20.0
    trajectory = "circle:radius=2,speed=1"

    [cascade]
    vel_p = {xy = 1.5}

    [vary]
    Fx = "normal:0.2"       # N
    mass = "uniform:10%"
    vel_p.xy = "uniform:20%"
    pos_p.z = "normal:10%"

    [success]
    max_tracking_error = 0.5    # m
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import as_bool, as_choice, as_float, as_int, as_nonnegative, as_positive, as_vector
from .._limits import MAX_SAMPLES, check_count
from .._userfile import read_toml
from ..control.cascade import MAX_OUTER_RATIO, CascadeGains, cascade_from_table, default_cascade
from ..control.missions import (
    HoldPoint,
    MinimumSnap,
    Trajectory,
    WaypointMission,
    mission_from_table,
    trajectory_from_spec,
)
from ..control.noise_stream import sample_seeds
from ..control.pid import ANTIWINDUP, DEFAULT_ANTIWINDUP, DEFAULT_PERIOD, PAPER_GAINS
from ..control.sensors import SensorChain, sensor_chain_from_table
from ..errors import ParameterError
from ..loop.step import DISTURBANCE_LABELS, DISTURBANCE_UNITS
from ..model import presets
from ..model.equations import N_STATES, STATE_LABELS, STATE_UNITS, level_state
from ..model.params import PARAM_LAYOUT, QuadParams, RotorLayout
from ..sim.runner import DEFAULT_THETA_LIMIT

__all__ = [
    "Spread",
    "Criterion",
    "Study",
    "Draws",
    "QUANTITIES",
    "QUANTITY_UNITS",
    "DISTRIBUTIONS",
    "DESIGNS",
    "parse_spread",
    "load_study",
    "study_from_dict",
    "default_study",
    "draw",
    "sample_params",
    "sample_values",
    "check_spreads",
    "MAX_DRAWN",
    "CASCADE_QUANTITIES",
    "STUDY_CONTROLLERS",
    "DEFAULT_MAX_TRACKING_ERROR",
]

_PLANT: tuple[str, ...] = ("mass", "Ixx", "Iyy", "Izz", "k", "b", "kd", "w_max", "arm_length")
_PLANT_UNITS = ("kg", "kg m^2", "kg m^2", "kg m^2", "N s^2/rad^2", "N m s^2/rad^2", "kg/s", "rad/s", "m")
_STATE0 = tuple(f"{s}0" for s in STATE_LABELS)
_GAINS = ("Kd", "Kp", "Ki")
#: The sensor chain's fields a study can spread (with :attr:`Study.sensors`), drawn after the others.
SENSOR_QUANTITIES: tuple[str, ...] = (
    "gyro_cutoff",
    "gyro_noise",
    "gyro_bias_walk",
    "accel_noise",
    "heading_noise",
    "tau_cf",
)
_SENSOR_UNITS = ("Hz", "rad/s/sqrt(Hz)", "rad/s^2/sqrt(Hz)", "m/s^2/sqrt(Hz)", "rad/sqrt(Hz)", "s")
#: ``quantity -> (field, key)`` of the cascade's paired gains and limits (``"vel_p.xy" -> ("vel_p", "xy")``).
_CASCADE_PAIRS: dict[str, tuple[str, str]] = {
    f"{f.name}.{k}": (f.name, k) for f in dataclasses.fields(CascadeGains) for k in f.metadata["keys"]
}
_CASCADE_META = {f.name: f.metadata for f in dataclasses.fields(CascadeGains) if f.metadata["keys"]}
#: The cascade's paired gains and limits a study can spread (``controller = "cascade"``), drawn after all others,
#: in the declaration order of :class:`~symquad.control.cascade.CascadeGains`.
CASCADE_QUANTITIES: tuple[str, ...] = tuple(_CASCADE_PAIRS)
_CASCADE_UNITS = tuple(_CASCADE_META[f]["unit"] for f, _ in _CASCADE_PAIRS.values())
#: Every quantity a study can spread, in the order samples draw them.
QUANTITIES: tuple[str, ...] = _PLANT + _STATE0 + DISTURBANCE_LABELS + _GAINS + SENSOR_QUANTITIES + CASCADE_QUANTITIES
#: The unit of each quantity (absolute widths and choice values are in it).
QUANTITY_UNITS: dict[str, str] = dict(
    zip(
        QUANTITIES,
        _PLANT_UNITS + STATE_UNITS + DISTURBANCE_UNITS + ("1/s", "1/s^2", "1/s^3") + _SENSOR_UNITS + _CASCADE_UNITS,
        strict=True,
    )
)
#: The controllers a study flies: the paper's attitude PID or the cascade.
STUDY_CONTROLLERS: tuple[str, ...] = ("pid", "cascade")
#: A cascade flight's largest distance to its reference position [m] for it to succeed, unless the study says.
DEFAULT_MAX_TRACKING_ERROR = 1.0
#: Distribution kinds of a :class:`Spread`.
DISTRIBUTIONS: tuple[str, ...] = ("uniform", "normal", "choice")
#: Whom the controller is designed for.
DESIGNS: tuple[str, ...] = ("nominal", "plant")
_POSITIVE = {"mass", "Ixx", "Iyy", "Izz", "k", "b", "w_max", "arm_length", "gyro_cutoff", "tau_cf"} | {
    q for q, (f, _) in _CASCADE_PAIRS.items() if _CASCADE_META[f]["positive"]
}
_NONNEGATIVE = {"kd", *_GAINS, "gyro_noise", "gyro_bias_walk", "accel_noise", "heading_noise"} | {
    q for q, (f, _) in _CASCADE_PAIRS.items() if not _CASCADE_META[f]["positive"]
}
_TOP_KEYS = {
    "samples",
    "seed",
    "t_final",
    "period",
    "controller_dt",
    "dt",
    "antiwindup",
    "gains",
    "design",
    "kick",
    "x0",
    "vary",
    "success",
    "sensors",
    "controller",
    "cascade",
    "mission",
    "trajectory",
    "hold",
    "outer_ratio",
}
#: Keys that belong to the cascade (refused with ``controller = "pid"``) and to the PID (refused with the cascade).
_CASCADE_KEYS = ("cascade", "mission", "trajectory", "hold", "outer_ratio")
_PID_KEYS = ("gains", "antiwindup")


@dataclass(frozen=True)
class Spread:
    """How one quantity is drawn.

    Parameters
    ----------
    name : str
        One of :data:`QUANTITIES`.
    dist : str
        ``"uniform"`` (``nominal + width * U(-1, 1)``), ``"normal"`` (``nominal + width * N(0, 1)``)
        or ``"choice"`` (one of ``values``, equally likely).
    width : float
        Half-width or standard deviation: a fraction of the nominal value if ``relative``,
        else in the quantity's unit (:data:`QUANTITY_UNITS`).
    relative : bool
    values : tuple of float
        The values of a ``choice`` (in the quantity's unit).

    Examples
    --------
    >>> Spread("mass", "uniform", 0.1).draw(0.5, 1.0)   # the top of +-10 %
    0.55
    """

    name: str
    dist: str
    width: float = 0.0
    relative: bool = True
    values: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        as_choice("quantity", self.name, QUANTITIES)
        as_choice(f"{self.name} distribution", self.dist, DISTRIBUTIONS)
        if self.dist == "choice":
            object.__setattr__(self, "values", _choice_values(self.name, self.values))
        else:
            object.__setattr__(self, "width", as_nonnegative(f"{self.name} width", self.width))
            if not isinstance(self.relative, (bool, np.bool_)):
                raise ParameterError(f"{self.name}: relative must be true or false, got {self.relative!r}")

    def unit_draw(self, rng: np.random.Generator) -> float:
        """The one random number this spread takes from ``rng``."""
        if self.dist == "uniform":
            return float(rng.uniform(-1.0, 1.0))
        if self.dist == "normal":
            return float(rng.standard_normal())
        return float(rng.integers(len(self.values)))

    def draw(self, nominal: float, u: Any) -> Any:
        """The value (before clipping) for the unit draw(s) ``u`` around ``nominal``."""
        if self.dist == "choice":
            return np.asarray(self.values)[np.asarray(u, dtype=int)] if np.ndim(u) else self.values[int(u)]
        return nominal * (1.0 + self.width * u) if self.relative else nominal + self.width * u

    def spec(self) -> str:
        """The ``--vary`` text of this spread (:func:`parse_spread` reads it back).

        Examples
        --------
        >>> Spread("Ki", "choice", values=(5.5, 40.0)).spec()
        'Ki=choice:5.5,40'
        """
        if self.dist == "choice":
            return f"{self.name}=choice:" + ",".join(f"{v:g}" for v in self.values)
        return f"{self.name}={self.dist}:" + (f"{self.width * 100:g}%" if self.relative else f"{self.width:g}")


#: Most values of one ``choice`` spread.
MAX_CHOICES = 10_000


def _choice_values(name: str, values: Any) -> tuple[float, ...]:
    """The values of a choice of ``name``: a list of finite numbers, each a valid value of the quantity.

    A plant quantity that must be positive (mass, inertias, ``k``, ``b``, ``w_max``, the arm) takes
    only positive values, ``kd`` and the gains only values >= 0: a choice lists values as they
    are flown, so a value no plant or controller can have is refused rather than clipped.
    """
    label = f"{name} values"
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, (list, tuple, np.ndarray)):
        raise ParameterError(f"{label} must be a list of numbers (choice:V1,V2,...), got {values!r}")
    if len(values) == 0:
        raise ParameterError(f"{name}: a choice needs at least one value, got none")
    if len(values) > MAX_CHOICES:
        raise ParameterError(f"{label}: a choice lists at most {MAX_CHOICES} values, got {len(values)}")
    vals = tuple(as_float(f"{label}[{i}]", v, QUANTITY_UNITS[name]) for i, v in enumerate(values))
    for i, v in enumerate(vals):
        if name in _POSITIVE and not v > 0:
            raise ParameterError(
                f"{label}[{i}] = {v!r}: {name} must be > 0 [{QUANTITY_UNITS[name]}] (no plant has a {name} of {v!r})"
            )
        if name in _NONNEGATIVE and v < 0:
            raise ParameterError(f"{label}[{i}] = {v!r}: {name} must be >= 0 [{QUANTITY_UNITS[name]}]")
    return vals


def parse_spread(text: str) -> Spread:
    """A spread from ``NAME=DIST:WIDTH`` (``WIDTH`` ending in ``%``: relative) or ``NAME=choice:V1,V2,...``.

    Raises
    ------
    ParameterError
        Naming what is wrong and what is allowed.

    Examples
    --------
    >>> parse_spread("mass=normal:5%")
    Spread(name='mass', dist='normal', width=0.05, relative=True, values=())
    >>> parse_spread("tau_dx=uniform:1e-3").relative
    False
    """
    if not isinstance(text, str) or "=" not in text:
        raise ParameterError(f"a spread must read NAME=DIST:WIDTH (e.g. mass=uniform:10%), got {text!r}")
    name, _, rest = text.partition("=")
    return _spread(name.strip(), rest.strip())


def _spread(name: str, spec: Any) -> Spread:
    as_choice("quantity", name, QUANTITIES)
    if isinstance(spec, Mapping):
        unknown = set(spec) - {"dist", "width", "relative", "values"}
        if unknown:
            raise ParameterError(
                f"{name}: unknown keys {sorted(map(str, unknown))}; allowed: dist, width, relative, values"
            )
        if "dist" not in spec:
            raise ParameterError(f"{name}: give dist = one of {', '.join(DISTRIBUTIONS)}")
        dist = as_choice(f"{name} distribution", spec["dist"], DISTRIBUTIONS)
        if dist == "choice":
            if "values" not in spec:
                raise ParameterError(f"{name}: a choice needs values = [V1, V2, ...]")
            return Spread(name, dist, values=_choice_values(name, spec["values"]))
        if "values" in spec:
            raise ParameterError(f"{name}: values belong to a choice; a {dist} spread takes width (and relative)")
        w = as_nonnegative(f"{name} width", spec.get("width", 0.0), QUANTITY_UNITS[name])
        return Spread(name, dist, w, as_bool(f"{name} relative", spec.get("relative", True)))
    if not isinstance(spec, str) or ":" not in spec:
        raise ParameterError(f"{name}: a spread must read DIST:WIDTH (e.g. uniform:10%) or choice:V1,V2, got {spec!r}")
    dist, _, width = (part.strip() for part in spec.partition(":"))
    as_choice(f"{name} distribution", dist, DISTRIBUTIONS)
    parts = width.split(",") if dist == "choice" else [width.removesuffix("%")]
    if len(parts) > MAX_CHOICES:
        raise ParameterError(f"{name} values: a choice lists at most {MAX_CHOICES} values, got {len(parts)}")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        raise ParameterError(f"{name}: {width!r} is not a number (WIDTH, WIDTH% or V1,V2,...)") from None
    if dist == "choice":
        return Spread(name, dist, values=values)
    relative = width.endswith("%")
    w = as_nonnegative(f"{name} width", values[0], "%" if relative else QUANTITY_UNITS[name])
    return Spread(name, dist, w / 100.0 if relative else w, relative)


@dataclass(frozen=True)
class Criterion:
    """What a successful flight is.

    Parameters
    ----------
    settle_tol : float
        Attitude-error tolerance of the settling time [rad].
    settle_by : float
        Latest settling time [s].
    max_saturation : float
        Longest stretch a motor command may stay clamped [s].
    max_tracking_error : float
        Largest distance to the reference position [m] of a cascade flight (unused by the PID's).

    Examples
    --------
    >>> c = Criterion()
    >>> round(math.degrees(c.settle_tol), 6), c.settle_by, c.max_saturation, c.max_tracking_error
    (1.0, 10.0, 0.5, 1.0)
    """

    settle_tol: float = math.radians(1.0)
    settle_by: float = 10.0
    max_saturation: float = 0.5
    max_tracking_error: float = DEFAULT_MAX_TRACKING_ERROR

    def __post_init__(self) -> None:
        object.__setattr__(self, "settle_tol", as_positive("settle_tol", self.settle_tol, "rad"))
        object.__setattr__(self, "settle_by", as_nonnegative("settle_by", self.settle_by, "s"))
        object.__setattr__(self, "max_saturation", as_nonnegative("max_saturation", self.max_saturation, "s"))
        object.__setattr__(self, "max_tracking_error", as_positive("max_tracking_error", self.max_tracking_error, "m"))

    def success(self, status: np.ndarray, metrics: Mapping[str, np.ndarray]) -> np.ndarray:
        """The success of each flight from its status and :data:`~symquad.sim.batch.METRICS`."""
        return (
            (np.asarray(status) == "ok")
            & (np.asarray(metrics["settling_time"]) <= self.settle_by)
            & (np.asarray(metrics["longest_saturation"]) <= self.max_saturation)
        )

    def tracked(self, max_position_error: Any) -> np.ndarray:
        """Whether each cascade flight stayed within :attr:`max_tracking_error` of its reference
        (a NaN error, a flight that failed numerically, did not).

        Examples
        --------
        >>> Criterion(max_tracking_error=0.5).tracked([0.2, 0.7, float("nan")]).tolist()
        [True, False, False]
        """
        return np.asarray(max_position_error, dtype=float) <= self.max_tracking_error


def _freeze(value: Any) -> Any:
    if isinstance(value, Mapping):
        return tuple((k, _freeze(v)) for k, v in value.items())
    return value


def _freeze_cascade(table: Any, period: float) -> tuple | None:
    """A ``[cascade]`` table (a dict, a CascadeGains, or the frozen form) checked and frozen (hashable, comparable).

    Its keys and values are checked by :func:`~symquad.control.cascade.cascade_from_table` over the
    defaults of a stand-in plant (the limits between fields do not depend on the plant).
    """
    if table is None:
        return None
    if isinstance(table, CascadeGains):
        table = table.to_dict()
    elif isinstance(table, tuple):
        table = _thaw_cascade(table)
    if not isinstance(table, Mapping):
        raise ParameterError(f"cascade must be a [cascade] table of gains and limits, got {table!r}")
    plain = {k: dict(v) if isinstance(v, Mapping) else v for k, v in table.items()}
    cascade_from_table(plain, default_cascade(presets.gibiansky(), period))
    return _freeze(plain)


def _thaw_cascade(frozen: tuple | None) -> dict[str, Any] | None:
    if frozen is None:
        return None
    return {k: dict(v) if isinstance(v, tuple) else v for k, v in frozen}


@functools.lru_cache(maxsize=32)
def _cascade_gains(frozen: tuple | None, nominal: QuadParams, period: float) -> CascadeGains:
    base = default_cascade(nominal, period)
    return base if frozen is None else cascade_from_table(_thaw_cascade(frozen), base)


@functools.lru_cache(maxsize=32)
def _mission_trajectory(mission: WaypointMission) -> MinimumSnap:
    return mission.trajectory()


@dataclass(frozen=True)
class Study:
    """A Monte Carlo study. Build it with :func:`default_study`, :func:`load_study` or directly.

    Attributes
    ----------
    spreads : tuple of Spread
        At most one per quantity, kept in the order of :data:`QUANTITIES`.
    samples : int
    seed : int
    t_final : float
        Flight duration [s].
    period : float
        Controller period: seconds between controller updates [s] (the paper's 5 ms by default;
        ``controller_dt`` is its deprecated alias, read-only).
    dt : float or None
        RK4 step [s] (None: the controller period).
    antiwindup : str
        One of :data:`~symquad.control.pid.ANTIWINDUP` (the paper's ``reset`` by default).
    gains : tuple of 3 floats
        Nominal ``(Kd, Kp, Ki)``.
    design : str
        ``"nominal"`` or ``"plant"`` (see the module docstring).
    x0 : tuple of 12 floats
        Nominal initial state (given as None: level hover at rest, at the cascade's reference start
        (position and heading) or 10 m above the origin).
    success : Criterion
    sensors : SensorChain or None
        The sensor chain every flight flies with (None: the idealised loop).
    controller : str
        One of :data:`STUDY_CONTROLLERS`: ``"pid"`` (the paper's attitude PID) or ``"cascade"``.
    cascade : dict or CascadeGains or None
        The cascade's ``[cascade]`` table over :func:`~symquad.control.cascade.default_cascade` of the
        nominal parameters and the period (None: the defaults); kept as a frozen table (see
        :attr:`cascade_table`, :meth:`cascade_gains`).
    reference : Trajectory or None
        What the cascade flies (:class:`~symquad.control.missions.HoldPoint`,
        :class:`~symquad.control.missions.Circle`, :class:`~symquad.control.missions.FigureEight`);
        None: each flight holds its start (or the ``mission``'s trajectory).
    mission : WaypointMission or None
        A waypoint mission the cascade flies as its minimum-snap trajectory (instead of ``reference``).
    outer_ratio : int
        The cascade's outer loops run every ``outer_ratio`` controller periods.
    """

    spreads: tuple[Spread, ...] = ()
    samples: int = 1000
    seed: int = 0
    t_final: float = 10.0
    period: float = DEFAULT_PERIOD
    dt: float | None = None
    antiwindup: str = DEFAULT_ANTIWINDUP
    gains: tuple[float, float, float] = (PAPER_GAINS.kd, PAPER_GAINS.kp, PAPER_GAINS.ki)
    design: str = "nominal"
    x0: Any = None  # tuple of 12 floats once built (None: the default start, resolved in __post_init__)
    success: Criterion = field(default_factory=Criterion)
    sensors: SensorChain | None = None
    controller: str = "pid"
    cascade: Any = None
    reference: Trajectory | None = None
    mission: WaypointMission | None = None
    outer_ratio: int = 1

    def __post_init__(self) -> None:
        self._check_controller()
        spreads = tuple(self.spreads)
        if not all(isinstance(s, Spread) for s in spreads):
            raise ParameterError("spreads must be Spread objects")
        names = [s.name for s in spreads]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ParameterError(f"each quantity may be spread once, got {dup} more than once")
        object.__setattr__(self, "spreads", tuple(sorted(spreads, key=lambda s: QUANTITIES.index(s.name))))
        object.__setattr__(self, "samples", as_int("samples", self.samples, minimum=1))
        check_count("samples", self.samples, self.samples, MAX_SAMPLES, "MAX_SAMPLES", "run fewer flights")
        object.__setattr__(self, "seed", as_int("seed", self.seed, minimum=0))
        object.__setattr__(self, "t_final", as_positive("t_final", self.t_final, "s"))
        object.__setattr__(self, "period", as_positive("period", self.period, "s"))
        if self.dt is not None:
            object.__setattr__(self, "dt", as_positive("dt", self.dt, "s"))
        as_choice("antiwindup", self.antiwindup, ANTIWINDUP)
        g = as_vector("gains", tuple(self.gains), 3)
        if np.any(g < 0):
            raise ParameterError(f"gains must be >= 0, got {g.tolist()}")
        object.__setattr__(self, "gains", tuple(float(v) for v in g))
        as_choice("design", self.design, DESIGNS)
        x0 = self._start() if self.x0 is None else self.x0
        object.__setattr__(self, "x0", tuple(float(v) for v in as_vector("x0", x0, N_STATES)))
        if not isinstance(self.success, Criterion):
            raise ParameterError(f"success must be a Criterion, got {type(self.success).__name__}")
        if self.sensors is not None:
            if not isinstance(self.sensors, SensorChain):
                raise ParameterError(f"sensors must be a SensorChain or None, got {type(self.sensors).__name__}")
            self.sensors.check_rate(self.period)
        drawn_sensors = [s.name for s in spreads if s.name in SENSOR_QUANTITIES]
        if drawn_sensors and self.sensors is None:
            raise ParameterError(
                f"spreads of {', '.join(drawn_sensors)} need a sensor chain (a [sensors] table or Study(sensors=...))"
            )
        if "gyro_cutoff" in drawn_sensors and self.sensors is not None and self.sensors.gyro_cutoff is None:
            raise ParameterError("a spread of gyro_cutoff needs a chain with a low-pass (gyro_cutoff in [sensors])")
        drawn_cascade = [n for n in names if n in _CASCADE_PAIRS]
        if drawn_cascade and self.controller != "cascade":
            raise ParameterError(
                f'spreads of {", ".join(drawn_cascade)} are the cascade\'s gains: they need controller = "cascade"'
            )
        drawn_pid = [n for n in names if n in _GAINS]
        if drawn_pid and self.controller == "cascade":
            raise ParameterError(
                f"spreads of {', '.join(drawn_pid)} are the PID's gains; a cascade study spreads the cascade's "
                "(CASCADE_QUANTITIES: pos_p.xy, vel_p.z, rate_p.roll_pitch, ...)"
            )

    def _check_controller(self) -> None:
        """The controller and its parts: the cascade's only with ``controller = "cascade"``."""
        as_choice("controller", self.controller, STUDY_CONTROLLERS)
        ratio = as_int("outer_ratio", self.outer_ratio, minimum=1)
        object.__setattr__(self, "outer_ratio", ratio)
        if self.controller != "cascade":
            given = [
                n
                for n, v in (("cascade", self.cascade), ("reference", self.reference), ("mission", self.mission))
                if v is not None
            ] + (["outer_ratio"] if ratio != 1 else [])
            if given:
                raise ParameterError(f'{given[0]} belongs to the cascade: give controller = "cascade" with it')
            return
        if self.reference is not None and not isinstance(self.reference, Trajectory):
            raise ParameterError(
                "reference must be a trajectory of symquad.control.missions (HoldPoint, Circle, FigureEight) "
                f"or None, got {type(self.reference).__name__}"
            )
        if self.mission is not None:
            if not isinstance(self.mission, WaypointMission):
                raise ParameterError(f"mission must be a WaypointMission or None, got {type(self.mission).__name__}")
            if self.reference is not None:
                raise ParameterError("give a reference or a mission (flown as its trajectory), not both")
        object.__setattr__(self, "cascade", _freeze_cascade(self.cascade, self.period))
        if ratio > MAX_OUTER_RATIO:
            raise ParameterError(f"outer_ratio must be at most {MAX_OUTER_RATIO}, got {ratio}")

    def _start(self) -> tuple[float, ...]:
        """The default start: level hover at rest at the reference's start (10 m above the origin without one)."""
        x0 = level_state()
        traj = self.trajectory
        if traj is not None:
            s0 = traj.sample(0.0)
            x0[0:3] = s0["position"][0]
            x0[STATE_LABELS.index("psi")] = float(s0["yaw"][0])
        return tuple(float(v) for v in x0)

    @property
    def trajectory(self) -> Trajectory | None:
        """What the cascade flies: the mission's minimum-snap trajectory, the reference, or None (hold the start)."""
        if self.mission is not None:
            return _mission_trajectory(self.mission)
        return self.reference

    @property
    def cascade_table(self) -> dict[str, Any] | None:
        """The ``[cascade]`` table of a cascade study (None: the defaults, or a PID study)."""
        return _thaw_cascade(self.cascade)

    def cascade_gains(self, nominal: QuadParams) -> CascadeGains:
        """The nominal cascade gains: :func:`~symquad.control.cascade.default_cascade` of ``nominal`` and the
        period, updated by :attr:`cascade_table`.

        Examples
        --------
        >>> s = Study(controller="cascade", cascade={"vel_p": {"z": 2.5}})
        >>> s.cascade_gains(presets.gibiansky()).vel_p.z
        2.5
        """
        if not isinstance(nominal, QuadParams):
            raise ParameterError(f"nominal must be a QuadParams, got {type(nominal).__name__}")
        return _cascade_gains(self.cascade, nominal, self.period)

    @property
    def controller_dt(self) -> float:
        """Deprecated alias of :attr:`period` [s]."""
        warnings.warn("Study.controller_dt is deprecated, use Study.period", DeprecationWarning, stacklevel=2)
        return self.period

    @property
    def drawn(self) -> tuple[str, ...]:
        """The names of the spread quantities, in drawing order."""
        return tuple(s.name for s in self.spreads)

    def with_spreads(self, spreads: Any) -> Study:
        """The study with these spreads replacing those of the same quantities."""
        new = {s.name: s for s in self.spreads}
        new.update({s.name: s for s in spreads})
        return replace(self, spreads=tuple(new.values()))


def _kick(deg_s: float) -> tuple[Spread, ...]:
    amp = math.radians(as_positive("kick", deg_s, "deg/s"))
    return tuple(Spread(f"w{a}0", "uniform", amp, False) for a in "xyz")


def default_study(**changes: Any) -> Study:
    """The paper's kick (body rates uniform in +-300 deg/s) with mass, inertias, ``k`` and ``b`` +-10 %.

    Examples
    --------
    >>> s = default_study(samples=10)
    >>> s.drawn
    ('mass', 'Ixx', 'Iyy', 'Izz', 'k', 'b', 'wx0', 'wy0', 'wz0')
    """
    spreads = tuple(Spread(n, "uniform", 0.1) for n in ("mass", "Ixx", "Iyy", "Izz", "k", "b")) + _kick(300.0)
    return replace(Study(spreads), **_period_change(changes, "default_study"))


def _period_change(changes: Mapping[str, Any], owner: str) -> dict[str, Any]:
    """``changes`` with a deprecated ``controller_dt`` renamed ``period`` (warns; both is an error)."""
    out = dict(changes)
    if "controller_dt" in out:
        if "period" in out:
            raise ParameterError(f"{owner}: give period or its deprecated alias controller_dt, not both")
        warnings.warn(f"{owner}: controller_dt is deprecated, use period", DeprecationWarning, stacklevel=3)
        out["period"] = out.pop("controller_dt")
    return out


def study_from_dict(data: Mapping[str, Any], base: Study | None = None) -> Study:
    """A study from the mapping a TOML file reads into (see the module docstring).

    Raises
    ------
    ParameterError
        On an unknown key or a bad value (naming it).

    Examples
    --------
    >>> study_from_dict({"samples": 20, "vary": {"Ki": "choice:5.5,40"}}).spreads
    (Spread(name='Ki', dist='choice', width=0.0, relative=True, values=(5.5, 40.0)),)
    """
    if not isinstance(data, Mapping):
        raise ParameterError(f"a study must be a table, got {type(data).__name__}")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ParameterError(f"unknown study keys {sorted(map(str, unknown))}; allowed: {', '.join(sorted(_TOP_KEYS))}")
    if base is not None and not isinstance(base, Study):
        raise ParameterError(f"base must be a Study, got {type(base).__name__}")
    study = Study() if base is None else base
    spreads = list(_kick(data["kick"])) if "kick" in data else []
    vary = data.get("vary", {})
    if not isinstance(vary, Mapping):
        raise ParameterError(f"vary must be a table of NAME = SPEC, got {type(vary).__name__}")
    for name in vary:
        if not isinstance(name, str):
            raise ParameterError(f"vary: a quantity's name must be a string, got {name!r}")
    for name, spec in vary.items():
        if name in _CASCADE_META:  # vel_p.xy = ... (a dotted key) or vel_p = {xy = ...}: spreads by the pair's keys
            spreads += _cascade_spreads(name, spec)
        else:
            spreads.append(_spread(name, spec))
    keys = ("samples", "seed", "t_final", "period", "controller_dt", "dt", "antiwindup", "design")
    changes = _period_change({k: data[k] for k in keys if k in data}, "study key")
    changes.update(_controller_changes(data, study))
    if "gains" in data:
        changes["gains"] = tuple(as_vector("gains", data["gains"], 3))
    if "x0" in data:
        changes["x0"] = tuple(as_vector("x0", data["x0"], N_STATES))
    if "sensors" in data:
        changes["sensors"] = sensor_chain_from_table(data["sensors"])
    if "success" in data:
        s = data["success"]
        cascade = changes.get("controller", study.controller) == "cascade"
        allowed = {"max_tracking_error", "max_saturation"}
        if not cascade:
            allowed = {"settle_tol_deg", "settle_by", "max_saturation"}
        if not isinstance(s, Mapping) or set(s) - allowed:
            shown = sorted(map(str, s)) if isinstance(s, Mapping) else type(s).__name__
            judged = " (a cascade flight is judged by its tracking error)" if cascade else ""
            raise ParameterError(f"success must be a table with keys {', '.join(sorted(allowed))}{judged}, got {shown}")
        crit = study.success
        changes["success"] = Criterion(
            math.radians(as_positive("settle_tol_deg", s["settle_tol_deg"], "deg"))
            if "settle_tol_deg" in s
            else crit.settle_tol,
            s.get("settle_by", crit.settle_by),
            s.get("max_saturation", crit.max_saturation),
            as_positive("max_tracking_error", s["max_tracking_error"], "m")
            if "max_tracking_error" in s
            else crit.max_tracking_error,
        )
    return replace(study, **changes).with_spreads(spreads)


def _cascade_spreads(name: str, spec: Any) -> list[Spread]:
    """The spreads of a cascade pair written as a table: ``vel_p = {xy = SPEC, z = SPEC}``."""
    keys = _CASCADE_META[name]["keys"]
    if not isinstance(spec, Mapping):
        raise ParameterError(
            f"vary: {name} is a pair of the cascade ({', '.join(keys)}): spread {name}.{keys[0]} = SPEC, "
            f"or {name} = {{{keys[0]} = SPEC}}, got {spec!r}"
        )
    for key in spec:
        if key not in keys:
            raise ParameterError(f"vary: unknown quantity '{name}.{key}'; {name} has {', '.join(keys)}")
    return [_spread(f"{name}.{key}", sub) for key, sub in spec.items()]


def _controller_changes(data: Mapping[str, Any], study: Study) -> dict[str, Any]:
    """The study's controller and the cascade's parts from a study table (see the module docstring)."""
    out: dict[str, Any] = {}
    if "controller" in data:
        out["controller"] = as_choice("controller", data["controller"], STUDY_CONTROLLERS)
    controller = out.get("controller", study.controller)
    if controller != "cascade":
        for key in _CASCADE_KEYS:
            if key in data:
                raise ParameterError(f'{key} belongs to the cascade: give controller = "cascade" with it')
        return out
    for key in _PID_KEYS:
        if key in data:
            raise ParameterError(
                f"{key} belongs to the attitude PID; a cascade study takes its gains from a [cascade] table"
            )
    refs = [k for k in ("mission", "trajectory", "hold") if k in data]
    if len(refs) > 1:
        raise ParameterError(f"give at most one reference of mission, trajectory and hold, got {', '.join(refs)}")
    if "cascade" in data:
        if not isinstance(data["cascade"], Mapping):
            raise ParameterError(f"[cascade] must be a table of gains and limits, got {data['cascade']!r}")
        out["cascade"] = _freeze_cascade(dict(data["cascade"]), data.get("period", study.period))
    if "outer_ratio" in data:
        out["outer_ratio"] = as_int("outer_ratio", data["outer_ratio"], minimum=1)
    if refs:
        out["reference"], out["mission"] = None, None
        key = refs[0]
        if key == "mission":
            table = data["mission"]
            out["mission"] = mission_from_table(dict(table) if isinstance(table, Mapping) else table, where="[mission]")
        elif key == "trajectory":
            try:
                out["reference"] = trajectory_from_spec(data["trajectory"])
            except ParameterError as exc:
                raise ParameterError(f"trajectory: {exc}") from None
        else:
            out["reference"] = HoldPoint(tuple(as_vector("hold", data["hold"], 3, "m")))
    if "x0" not in data and (refs or "controller" in data):
        out["x0"] = None  # at rest at the reference's start
    return out


def load_study(path: str | os.PathLike, base: Study | None = None) -> Study:
    """Read a study from a TOML file (see the module docstring).

    The file is read as every user file is (:mod:`symquad._userfile`): a regular file of at most
    16 MiB, strict UTF-8, nested at most 64 deep; every value is then checked by the study's
    own rules, the field named in the message.

    Raises
    ------
    ParameterError
        If the file cannot be read, is not a regular file, is not UTF-8 or TOML, or holds a bad
        value (the message names the file and the field).
    """
    data = read_toml(path, what="study file")
    try:
        return study_from_dict(data, base)
    except ParameterError as exc:
        raise ParameterError(f"study file {str(Path(path).expanduser())!r}: {exc}") from None


# ----- drawing -------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Draws:
    """The flights of samples ``start .. stop-1`` of a study, ready for :func:`~symquad.sim.batch.simulate_batch`.

    Attributes
    ----------
    index : numpy.ndarray (m,) of int
    values : dict of str to numpy.ndarray (m,)
        Each drawn quantity as flown (clipped).
    x0 : numpy.ndarray (m, 12)
    params : numpy.ndarray (m, 25)
        Plant parameter vectors.
    controller_params : list of QuadParams or None
        What the controller of each flight is designed for (None: the nominal parameters).
    gains : numpy.ndarray (m, 3)
    disturbances : numpy.ndarray (m, 6)
    sensors : list of SensorChain or None
        Each flight's chain (None: the idealised loop).
    noise_seeds : numpy.ndarray (m,) of uint64 or None
        Each flight's noise seed (with a chain).
    cascade_gains : list of CascadeGains or None
        Each flight's cascade gains (a cascade study): the study's, with the drawn
        :data:`CASCADE_QUANTITIES`.
    """

    index: np.ndarray
    values: dict[str, np.ndarray]
    x0: np.ndarray
    params: np.ndarray
    controller_params: list[QuadParams] | None
    gains: np.ndarray
    disturbances: np.ndarray
    sensors: list[SensorChain] | None = None
    noise_seeds: np.ndarray | None = None
    cascade_gains: list[CascadeGains] | None = None


def _nominal(nominal: QuadParams, study: Study) -> dict[str, float]:
    arm = float(np.mean(np.linalg.norm(np.asarray(nominal.layout.arms, dtype=float), axis=1)))
    out = {n: float(getattr(nominal, n)) for n in _PLANT if n != "arm_length"}
    out["arm_length"] = arm
    out.update(zip(_STATE0, study.x0))
    out.update(dict.fromkeys(DISTURBANCE_LABELS, 0.0))
    out.update(zip(_GAINS, study.gains))
    chain = study.sensors
    if chain is not None:
        out.update({n: float(getattr(chain, n) or 0.0) for n in SENSOR_QUANTITIES})
    if study.controller == "cascade":
        gains = study.cascade_gains(nominal)
        out.update({q: float(getattr(getattr(gains, f), k)) for q, (f, k) in _CASCADE_PAIRS.items()})
    return out


def _flight_gains(
    base: CascadeGains, v: dict[str, np.ndarray], drawn: tuple[str, ...], rows: int
) -> list[CascadeGains]:
    """Each flight's cascade gains: ``base`` with the drawn pairs' values (one object when none is drawn)."""
    names = [q for q in drawn if q in _CASCADE_PAIRS]
    if not names:
        return [base] * rows
    fields: dict[str, list[str]] = {}
    for q in names:
        f, k = _CASCADE_PAIRS[q]
        fields.setdefault(f, []).append(k)
    out = []
    pairs = {f: dict(zip(_CASCADE_META[f]["keys"], getattr(base, f), strict=True)) for f in fields}
    for r in range(rows):
        changes = {f: {**pairs[f], **{k: float(v[f"{f}.{k}"][r]) for k in ks}} for f, ks in fields.items()}
        out.append(base.replace(**changes))
    return out


def _clip(v: dict[str, np.ndarray], nom: dict[str, float], nominal: QuadParams, study: Study) -> None:
    design = study.design
    for name in _POSITIVE:
        if name in v:
            v[name] = np.maximum(v[name], 1e-3 * nom[name])
    for name in _NONNEGATIVE:
        if name in v:
            v[name] = np.maximum(v[name], 0.0)
    if "gyro_cutoff" in v:  # below the gyro's Nyquist frequency
        v["gyro_cutoff"] = np.minimum(v["gyro_cutoff"], 0.5 / study.period * (1.0 - 1e-6))
    v["Ixx"] = np.minimum(v["Ixx"], v["Iyy"] + v["Izz"])
    v["Iyy"] = np.minimum(v["Iyy"], v["Ixx"] + v["Izz"])
    v["Izz"] = np.minimum(v["Izz"], v["Ixx"] + v["Iyy"])
    hover = np.sqrt(v["mass"] * nominal.gravity / (4.0 * v["k"]))
    if design == "nominal":  # the clamp sits in the nominal controller: its hover point must be feasible too
        hover = np.maximum(hover, nominal.hover_speed)
    v["w_max"] = np.maximum(v["w_max"], hover * (1.0 + 1e-9))
    lim = DEFAULT_THETA_LIMIT * (1.0 - 1e-9)
    v["theta0"] = np.clip(v["theta0"], -lim, lim)


#: Largest magnitude a uniform or normal spread may reach (about the largest float, 1.8e308).
MAX_DRAWN = 1e308
#: Standard deviations of a normal spread taken as its reach (numpy never draws beyond about 10).
_NORMAL_REACH = 40.0


def check_spreads(study: Study, nominal: QuadParams) -> None:
    """Refuse spreads whose draws can leave the range of floats, before anything is drawn.

    A uniform spread reaches ``nominal (1 +- width)`` (relative) or ``nominal +- width``; a normal
    one is taken to reach 40 standard deviations. Each reach must be at most :data:`MAX_DRAWN` in
    magnitude: a draw of ``inf`` is no flight. (A choice draws its values, each finite already:
    a choice of 1e308 is flown, and its flights say what became of them.)

    Raises
    ------
    ParameterError
        Naming the quantity, its spread and the reach.

    Examples
    --------
    >>> from symquad import presets
    >>> check_spreads(default_study(), presets.gibiansky())
    >>> check_spreads(Study((parse_spread("mass=normal:1e307"),)), presets.gibiansky())  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    symquad.errors.ParameterError: mass=normal:1e+307: its draws overflow the range of floats ...
    """
    if not isinstance(study, Study):
        raise ParameterError(f"study must be a Study, got {type(study).__name__}")
    if not isinstance(nominal, QuadParams):
        raise ParameterError(f"nominal must be a QuadParams, got {type(nominal).__name__}")
    nom = _nominal(nominal, study)
    for sp in study.spreads:
        base = abs(nom[sp.name])
        if sp.dist == "choice":
            continue
        k = 1.0 if sp.dist == "uniform" else _NORMAL_REACH
        with np.errstate(over="ignore"):
            reach = float(np.float64(base) * (1.0 + k * sp.width) if sp.relative else base + k * np.float64(sp.width))
        if not reach <= MAX_DRAWN:
            how = (
                f"reach about {reach:.3g} {QUANTITY_UNITS[sp.name]}, near the end of"
                if math.isfinite(reach)
                else "overflow"
            )
            raise ParameterError(
                f"{sp.spec()}: its draws {how} the range of floats (at most {MAX_DRAWN:g} is drawn, "
                "MAX_DRAWN): use a narrower spread"
            )


def sample_params(nominal: QuadParams, values: Mapping[str, float]) -> QuadParams:
    """The plant of one flight: ``nominal`` with the drawn plant quantities of ``values``.

    Examples
    --------
    >>> from symquad import presets
    >>> sample_params(presets.gibiansky(), {"mass": 0.6, "arm_length": 0.3}).layout.arms[0]
    (0.0, 0.3, 0.0)
    """
    changes: dict[str, Any] = {n: float(values[n]) for n in _PLANT if n in values and n != "arm_length"}
    if "arm_length" in values:
        arms = np.asarray(nominal.layout.arms, dtype=float)
        scale = float(values["arm_length"]) / float(np.mean(np.linalg.norm(arms, axis=1)))
        changes["layout"] = RotorLayout(
            tuple((float(x), float(y), float(z)) for x, y, z in arms * scale),
            nominal.layout.spins,
            name=nominal.layout.name,
        )
    return nominal.replace(**changes) if changes else nominal


def draw(study: Study, nominal: QuadParams, start: int = 0, stop: int | None = None) -> Draws:
    """Draw samples ``start .. stop-1`` of ``study`` around the parameter set ``nominal``.

    Parameters
    ----------
    study : Study
    nominal : QuadParams
        The nominal plant (and, by default, the controller's design parameters).
    start, stop : int
        The sample indices (default: all of ``study.samples``).

    Returns
    -------
    Draws

    Examples
    --------
    >>> from symquad import presets
    >>> s = default_study(samples=4, seed=7)
    >>> a, b = draw(s, presets.gibiansky()), draw(s, presets.gibiansky(), 2, 4)
    >>> bool(np.array_equal(a.params[2:], b.params))     # a sample is the same in any chunk
    True
    """
    if not isinstance(study, Study):
        raise ParameterError(f"study must be a Study, got {type(study).__name__}")
    if not isinstance(nominal, QuadParams):
        raise ParameterError(f"nominal must be a QuadParams, got {type(nominal).__name__}")
    stop = study.samples if stop is None else stop
    start = as_int("start", start, minimum=0)
    stop = as_int("stop", stop, minimum=start + 1, maximum=study.samples)
    index = np.arange(start, stop)
    units = np.empty((len(index), len(study.spreads)))
    for row, i in enumerate(index):
        rng = np.random.default_rng(np.random.SeedSequence([study.seed, int(i)]))
        units[row] = [s.unit_draw(rng) for s in study.spreads]
    nom = _nominal(nominal, study)
    v = {name: np.full(len(index), value) for name, value in nom.items()}
    for j, s in enumerate(study.spreads):
        v[s.name] = np.asarray(s.draw(nom[s.name], units[:, j]), dtype=float)
    _clip(v, nom, nominal, study)
    values = {name: v[name] for name in study.drawn}

    p = np.tile(nominal.to_vector(), (len(index), 1))
    for name in ("mass", "Ixx", "Iyy", "Izz", "k", "b", "kd"):
        p[:, PARAM_LAYOUT.index(name)] = v[name]
    p[:, PARAM_LAYOUT.slice("arms")] *= (v["arm_length"] / nom["arm_length"])[:, None]
    x0 = np.column_stack([v[n] for n in _STATE0])
    gains = np.column_stack([v[n] for n in _GAINS])
    dist = np.column_stack([v[n] for n in DISTURBANCE_LABELS])
    ctl_params = None
    if study.design == "plant":
        ctl_params = [sample_params(nominal, {n: v[n][r] for n in _PLANT}) for r in range(len(index))]
    elif "w_max" in values or np.any(v["w_max"] != nominal.w_max):
        # the rotor limit sits in the controller: a drawn w_max, or the nominal one raised to what
        # the drawn plant needs to hover (a drawn k or mass), is the limit it clamps at
        ctl_params = [nominal.replace(w_max=float(w)) for w in v["w_max"]]
    chains = None
    if study.sensors is not None:
        base = study.sensors
        sens = [n for n in SENSOR_QUANTITIES if n in values]
        chains = [base.replace(**{n: float(v[n][r]) for n in sens}) if sens else base for r in range(len(index))]
    seeds = None if study.sensors is None else sample_seeds(study.seed, index)
    cascade = None
    if study.controller == "cascade":
        cascade = _flight_gains(study.cascade_gains(nominal), v, study.drawn, len(index))
    return Draws(index, values, x0, p, ctl_params, gains, dist, chains, seeds, cascade)


def sample_values(study: Study, nominal: QuadParams, index: int) -> dict[str, float]:
    """Every quantity of sample ``index`` as flown (drawn or nominal).

    Examples
    --------
    >>> from symquad import presets
    >>> v = sample_values(default_study(samples=3), presets.gibiansky(), 1)
    >>> v["z0"], v["Kd"]
    (10.0, 4.0)
    """
    one = draw(study, nominal, index, index + 1)
    nom = _nominal(nominal, study)
    out = dict(nom)
    out.update({k: float(a[0]) for k, a in one.values.items()})
    if "w_max" not in one.values:  # clipped even when nominal: the limit the batch flew with
        out["w_max"] = float(one.controller_params[0].w_max) if one.controller_params else float(nominal.w_max)
    return out
