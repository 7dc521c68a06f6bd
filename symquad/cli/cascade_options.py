"""The command-line options of the cascaded flight controller: the controller, its gains, the reference, disturbances.

Every command that can run the cascade (:mod:`symquad.control.cascade`) adds these options with
:func:`add_cascade_arguments` and reads them with :func:`cascade_from_args` (and, for a flight,
:func:`wind_from_args` and :func:`plant_from_args`), so the options mean the same everywhere:

``--controller {pid,cascade}``
    The paper's attitude PID (the default) or the whole flight controller (:data:`CONTROLLERS`).
``--cascade FILE.toml``
    Gains and limits: a file holding one ``[cascade]`` table, the same table a ``--params`` file
    may hold (so a table can be copied between them). The gains are :func:`default_cascade` of
    the parameter set and period, updated by the ``[cascade]`` table of ``--params``, then by
    this file; a paired gain (``vel_p = {z = 2.5}``) replaces only the keys it names.
``--outer-ratio N``
    The outer loops (position, velocity) run once every ``N`` controller periods (integer >= 1;
    the ``outer_ratio`` of :class:`~symquad.control.cascade.CascadeController`).

With ``reference=True`` (a flight) also the reference, at most one of

``--mission FILE.toml``
    A waypoint mission (:func:`symquad.control.missions.read_mission`): ``speed``,
    ``acceptance_radius`` and a ``[[waypoints]]`` array of ``position = [x, y, z]`` with optional
    ``yaw``; flown as its minimum-snap trajectory. ``docs/examples/mission.toml`` is one to copy.
``--trajectory KIND:KEY=VALUE,...``
    ``circle:radius=R,speed=V`` or ``figure8:size=S,speed=V`` [m, m/s], each with the optional
    keys ``center=X:Y:Z`` [m] (the three coordinates joined by colons, so that no shell quoting
    is needed; default ``0:0:10``) and ``yaw=RAD``; every key is checked (unknown, repeated,
    missing or bad values are refused).
``--hold X,Y,Z``
    Hold a point [m] (heading 0).

(none of them: hold the start position and heading), ``--start X,Y,Z`` (start at rest at that
point [m]; by default at rest at the start of a mission or trajectory, else level 10 m above the
origin, so that ``--hold`` flies from there to its point),
and the disturbances ``--wind FX,FY,FZ`` (a constant force [N] in the inertial frame),
``--gust FX,FY,FZ,T0,T1`` (a force pulse [N] from ``T0`` to ``T1`` [s] on top of the wind;
repeatable) and ``--payload KG`` (the plant's mass is the parameter set's plus ``KG``, the
controller's is not: a mass offset, negative for a lighter plant).

Every option but ``--controller`` belongs to the cascade: given with ``--controller pid`` it is
an error naming the option (exit status 2, one line).

Examples
--------
>>> import argparse
>>> from symquad import presets
>>> p = argparse.ArgumentParser()
>>> add_cascade_arguments(p, reference=True)
>>> args = p.parse_args(["--controller", "cascade", "--trajectory", "circle:radius=2,speed=1,center=0:0:5"])
>>> ctl = cascade_from_args(args, presets.gibiansky(), 0.005)
>>> type(ctl).__name__, args.trajectory.center
('CascadeController', (0.0, 0.0, 5.0))
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._userfile import read_toml
from ..errors import ParameterError
from ..model.paramfile import load_params_and_tables
from ..model.params import QuadParams
from .support import argument_type, finite_float, nonempty_path

__all__ = [
    "CONTROLLERS",
    "DEFAULT_CONTROLLER",
    "TRAJECTORY_KEYS",
    "add_cascade_arguments",
    "cascade_from_args",
    "cascade_gains_from_args",
    "reference_from_args",
    "start_from_args",
    "wind_from_args",
    "plant_from_args",
    "reference_duration",
    "reference_text",
    "parse_trajectory",
    "parse_vector",
    "parse_gust",
    "check_controller_options",
    "GustPulse",
]

#: The controllers a command line can choose with ``--controller`` (the one list of them).
CONTROLLERS: tuple[str, ...] = ("pid", "cascade")
#: The controller when ``--controller`` is not given: the paper's PID.
DEFAULT_CONTROLLER = "pid"
#: Keys of ``--trajectory``, by kind: the required ones first, then the optional ones.
TRAJECTORY_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "circle": (("radius", "speed"), ("center", "yaw")),
    "figure8": (("size", "speed"), ("center", "yaw")),
}
#: Duration of a cascade flight [s] without ``--t-final`` when the reference has no length of its own.
HOLD_DURATION = 10.0
#: Seconds a mission flight goes on after the trajectory's end, to settle at the last waypoint.
MISSION_SETTLE = 5.0

#: ``(dest, option)`` of every option that belongs to the cascade (refused with ``--controller pid``).
_CASCADE_ONLY: tuple[tuple[str, str], ...] = (
    ("cascade", "--cascade"),
    ("outer_ratio", "--outer-ratio"),
    ("mission", "--mission"),
    ("trajectory", "--trajectory"),
    ("hold", "--hold"),
    ("start", "--start"),
    ("wind", "--wind"),
    ("gust", "--gust"),
    ("payload", "--payload"),
)


# ----- argparse types -------------------------------------------------------------------------
def _finite(name: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}={text.strip()!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{name}={text.strip()!r} is not a finite number")
    return v


def parse_vector(text: str, names: tuple[str, ...] = ("X", "Y", "Z")) -> tuple[float, ...]:
    """``"X,Y,Z"`` as finite floats (as many as ``names``, which name them in messages).

    Raises
    ------
    argparse.ArgumentTypeError
        For another count or a value that is not a finite number.

    Examples
    --------
    >>> parse_vector("1, -2, 3e-1")
    (1.0, -2.0, 0.3)
    """
    parts = text.split(",")
    if len(parts) != len(names):
        raise argparse.ArgumentTypeError(f"must be {','.join(names)} ({len(names)} numbers), got {text!r}")
    return tuple(_finite(n, p) for n, p in zip(names, parts, strict=True))


def _vector_type(names: tuple[str, ...]) -> Callable[[str], tuple[float, ...]]:
    def parse(text: str) -> tuple[float, ...]:
        return parse_vector(text, names)

    parse.__name__ = ",".join(names)
    return parse


def _positive_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise ValueError("")
    return v


#: argparse ``type`` for an integer >= 1.
positive_int = argument_type("an integer >= 1", _positive_int)


def parse_trajectory(text: str):
    """``--trajectory``: ``circle:radius=R,speed=V`` or ``figure8:size=S,speed=V``, optional keys
    ``center=X:Y:Z`` [m] and ``yaw=RAD``.

    Returns
    -------
    symquad.control.missions.Circle or symquad.control.missions.FigureEight

    Raises
    ------
    argparse.ArgumentTypeError
        For an unknown kind, an unknown, repeated or missing key, or a bad value, naming it.

    Examples
    --------
    >>> parse_trajectory("circle:radius=2,speed=1")
    Circle(radius=2.0, speed=1.0, center=(0.0, 0.0, 10.0), yaw=0.0)
    >>> parse_trajectory("figure8:size=3,speed=2,center=1:0:5,yaw=0.5").center
    (1.0, 0.0, 5.0)
    """
    from ..control.missions import trajectory_from_spec  # the one parser of the spec (a study file's too)

    try:
        return trajectory_from_spec(text)
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


@dataclass(frozen=True)
class GustPulse:
    """A force pulse ``force`` [N] (inertial) from ``start`` to ``end`` [s] (``start <= t < end``)."""

    force: tuple[float, float, float]
    start: float
    end: float


def parse_gust(text: str) -> GustPulse:
    """``--gust FX,FY,FZ,T0,T1``: a force [N] from ``T0`` to ``T1`` [s], ``0 <= T0 < T1``.

    Examples
    --------
    >>> parse_gust("0.5,0,0,1,1.5")
    GustPulse(force=(0.5, 0.0, 0.0), start=1.0, end=1.5)
    """
    fx, fy, fz, t0, t1 = parse_vector(text, ("FX", "FY", "FZ", "T0", "T1"))
    if t0 < 0:
        raise argparse.ArgumentTypeError(f"T0={t0:g} s is negative: a gust starts at T0 >= 0")
    if t1 <= t0:
        raise argparse.ArgumentTypeError(f"T1={t1:g} s must be after T0={t0:g} s")
    return GustPulse((fx, fy, fz), t0, t1)


# ----- the options ----------------------------------------------------------------------------
def add_cascade_arguments(
    parser: argparse.ArgumentParser, *, reference: bool = False, default_help: str | None = None
) -> None:
    """Add ``--controller``, ``--cascade``, ``--outer-ratio`` and, with ``reference``, the reference,
    the start and the disturbances (see the module docstring); read them with :func:`cascade_from_args`.
    ``default_help`` says what happens without ``--controller`` where that is not the PID's flight.

    A value that starts with a minus and a digit (``--wind -1,0,0``) is taken as a value, not as an
    option, as Python 3.13's argparse does (3.11's takes only a lone negative number so).
    """
    # argparse 3.11 reads "-1,0,0" as an unknown option: match what 3.13 counts as a negative number
    parser._negative_number_matcher = re.compile(r"^-\.?\d")
    parser.add_argument(
        "--controller",
        choices=CONTROLLERS,
        default=DEFAULT_CONTROLLER,
        help=f"the paper's attitude PID or the whole flight controller, a PX4-style cascade "
        f"({default_help or f'default {DEFAULT_CONTROLLER}'})",
    )
    g = parser.add_argument_group("the cascade (with --controller cascade)")
    g.add_argument(
        "--cascade",
        metavar="FILE",
        type=nonempty_path,
        default=None,
        help="cascade gains and limits: a TOML file with one [cascade] table, over the defaults "
        "and the [cascade] table of --params",
    )
    g.add_argument(
        "--outer-ratio",
        type=positive_int,
        default=None,
        metavar="N",
        help="run the position and velocity loops once every N controller periods (default 1)",
    )
    if not reference:
        return
    ref = g.add_mutually_exclusive_group()
    ref.add_argument(
        "--mission",
        metavar="FILE",
        type=nonempty_path,
        default=None,
        help="waypoint mission (TOML: speed, acceptance_radius, [[waypoints]] position = [x, y, z], "
        "optional yaw), flown as its minimum-snap trajectory",
    )
    ref.add_argument(
        "--trajectory",
        type=parse_trajectory,
        default=None,
        metavar="SPEC",
        help="circle:radius=R,speed=V or figure8:size=S,speed=V [m, m/s], optional center=X:Y:Z [m] "
        "(default 0:0:10) and yaw=RAD",
    )
    ref.add_argument(
        "--hold",
        type=_vector_type(("X", "Y", "Z")),
        default=None,
        metavar="X,Y,Z",
        help="hold this point [m] (default without a reference: hold the start point)",
    )
    g.add_argument(
        "--start",
        type=_vector_type(("X", "Y", "Z")),
        default=None,
        metavar="X,Y,Z",
        help="start at rest at this point [m] (default: at the start of the mission or trajectory, "
        "else 10 m above the origin)",
    )
    g.add_argument(
        "--wind",
        type=_vector_type(("FX", "FY", "FZ")),
        default=None,
        metavar="FX,FY,FZ",
        help="constant wind force on the body [N], inertial frame (z up)",
    )
    g.add_argument(
        "--gust",
        type=parse_gust,
        action="append",
        default=None,
        metavar="FX,FY,FZ,T0,T1",
        help="a force pulse [N], inertial, from T0 to T1 [s], on top of the wind (repeatable)",
    )
    g.add_argument(
        "--payload",
        type=finite_float,
        default=None,
        metavar="KG",
        help="payload mass [kg]: the plant is this much heavier than the controller assumes (negative: lighter)",
    )


def check_controller_options(args: argparse.Namespace) -> str:
    """The controller ``--controller`` chose; with ``pid``, a cascade option given is an error.

    Raises
    ------
    ParameterError
        Naming the first cascade option given with ``--controller pid``.
    """
    controller = getattr(args, "controller", DEFAULT_CONTROLLER)
    if controller not in CONTROLLERS:
        raise ParameterError(f"--controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    if controller == "pid":
        for dest, option in _CASCADE_ONLY:
            if getattr(args, dest, None) is not None:
                raise ParameterError(f"{option} is an option of the cascade: give --controller cascade with it")
    return controller


def cascade_gains_from_args(args: argparse.Namespace, params: QuadParams, period: float):
    """:class:`~symquad.control.cascade.CascadeGains`: the defaults for ``params`` and ``period``, updated
    by the ``[cascade]`` table of ``--params``, then by the ``[cascade]`` table of ``--cascade FILE``.

    Raises
    ------
    ParameterError
        Naming the file and the key (unknown keys, bad values, a ``--cascade`` file with anything
        but one ``[cascade]`` table).
    """
    from ..control.cascade import cascade_from_table, default_cascade

    gains = default_cascade(params, period)
    if getattr(args, "params", None):
        table = load_params_and_tables(args.params)[1].get("cascade")
        if table is not None:
            gains = cascade_from_table(table, gains, where=f"--params {args.params}: [cascade]")
    path = getattr(args, "cascade", None)
    if path:
        data = read_toml(path, what="cascade file")
        where = f"--cascade {path}"
        for key in data:
            if key != "cascade":
                raise ParameterError(
                    f"{where}: unknown key {key!r}; the file holds one [cascade] table (gains and limits)"
                )
        if "cascade" not in data:
            raise ParameterError(f"{where}: no [cascade] table; write the gains and limits under [cascade]")
        gains = cascade_from_table(data["cascade"], gains, where=f"{where}: [cascade]")
    return gains


def reference_from_args(args: argparse.Namespace):
    """``(reference, mission)``: the trajectory the cascade flies (None: hold the start) and the
    :class:`~symquad.control.missions.WaypointMission` of ``--mission`` (else None).

    Raises
    ------
    ParameterError
        For a mission file that cannot be read or holds a bad mission (naming the file and key).
    """
    from ..control.missions import HoldPoint, read_mission

    if getattr(args, "mission", None):
        mission = read_mission(args.mission)
        return mission.trajectory(), mission
    if getattr(args, "trajectory", None) is not None:
        return args.trajectory, None
    if getattr(args, "hold", None) is not None:
        return HoldPoint(args.hold), None
    return None, None


def cascade_from_args(args: argparse.Namespace, params: QuadParams, period: float):
    """The :class:`~symquad.control.cascade.CascadeController` the options choose, or None for ``--controller pid``.

    Gains from :func:`cascade_gains_from_args`, the reference from :func:`reference_from_args`
    (none of ``--mission``, ``--trajectory``, ``--hold``: hold the start position and heading),
    the outer loops' rate divider from ``--outer-ratio`` (1 by default).

    Raises
    ------
    ParameterError
        A cascade option with ``--controller pid`` (naming it), or a bad gains or mission file.
    """
    if check_controller_options(args) == "pid":
        return None
    from ..control.cascade import cascade_controller

    gains = cascade_gains_from_args(args, params, period)
    reference, _ = reference_from_args(args)
    ratio = getattr(args, "outer_ratio", None)
    try:
        return cascade_controller(params, gains, period=period, reference=reference, outer_ratio=ratio or 1)
    except ParameterError as exc:  # named as the option that was given
        msg = str(exc)
        if ratio is not None and msg.startswith("outer_ratio"):
            raise ParameterError("--outer-ratio" + msg[len("outer_ratio") :]) from None
        raise


def start_from_args(args: argparse.Namespace, reference: Any) -> np.ndarray:
    """The initial state of a cascade flight (12,): at rest and level, at ``--start`` if given, else
    at the start of a moving reference (its position and heading), else 10 m above the origin (so
    ``--hold X,Y,Z`` flies from there to the point, and no reference holds that start).

    Examples
    --------
    >>> from symquad.control.missions import Circle, HoldPoint
    >>> ns = argparse.Namespace(start=None)
    >>> start_from_args(ns, Circle(radius=2.0, speed=1.0))[:3].tolist()
    [2.0, 0.0, 10.0]
    >>> start_from_args(ns, HoldPoint((5.0, 0.0, 10.0)))[:3].tolist()
    [0.0, 0.0, 10.0]
    """
    from ..control.missions import HoldPoint
    from ..model.equations import STATE_LABELS, level_state

    x0 = level_state()
    start = getattr(args, "start", None)
    if reference is not None and not isinstance(reference, HoldPoint):
        s = reference.sample(0.0)
        x0[0:3] = s["position"][0]
        x0[STATE_LABELS.index("psi")] = float(s["yaw"][0])
    if start is not None:
        x0[0:3] = start
    return x0


def _gust_force(wind: np.ndarray, gusts: tuple[GustPulse, ...]) -> Callable[[float], np.ndarray]:
    def force(t: float) -> np.ndarray:
        f = wind.copy()
        for g in gusts:
            if g.start <= t < g.end:
                f += g.force
        return f

    return force


def wind_from_args(args: argparse.Namespace):
    """The external inertial force [N] of ``--wind`` and ``--gust``: None without either, the 3
    floats of the wind without gusts, else a function of time (the wind plus the gusts acting then).

    Examples
    --------
    >>> ns = argparse.Namespace(wind=(1.0, 0.0, 0.0), gust=[GustPulse((0.0, 2.0, 0.0), 1.0, 2.0)])
    >>> f = wind_from_args(ns)
    >>> f(0.5).tolist(), f(1.5).tolist()
    ([1.0, 0.0, 0.0], [1.0, 2.0, 0.0])
    """
    wind = getattr(args, "wind", None)
    gusts = tuple(getattr(args, "gust", None) or ())
    if wind is None and not gusts:
        return None
    base = np.zeros(3) if wind is None else np.array(wind, dtype=float)
    if not gusts:
        return base
    return _gust_force(base, gusts)


def plant_from_args(args: argparse.Namespace, params: QuadParams) -> QuadParams:
    """The plant's parameters: ``params`` with ``--payload`` added to the mass (``params`` without it).

    Raises
    ------
    ParameterError
        If the plant's mass would not be > 0 or its weight not below the maximum thrust.
    """
    payload = getattr(args, "payload", None)
    if payload is None or payload == 0:
        return params
    mass = params.mass + payload
    if mass <= 0:
        raise ParameterError(
            f"--payload {payload:g} kg leaves the plant a mass of {mass:g} kg: it must stay > 0 "
            f"(the parameter set's mass is {params.mass:g} kg)"
        )
    if mass * params.gravity >= params.max_thrust:
        most = params.max_thrust / params.gravity - params.mass
        raise ParameterError(
            f"--payload {payload:g} kg is too heavy: the rotors lift at most {params.max_thrust:g} N, "
            f"a payload below {most:.4g} kg"
        )
    return params.replace(mass=mass, name=f"{params.name}+payload{payload:g}kg")


def reference_duration(reference: Any) -> float:
    """A flight's default duration [s] for a reference: a mission's trajectory plus
    :data:`MISSION_SETTLE`, one lap of a circle or figure-eight, else :data:`HOLD_DURATION`.

    Examples
    --------
    >>> from symquad.control.missions import Circle
    >>> round(reference_duration(Circle(radius=1.0, speed=1.0)), 6)
    6.283185
    """
    from ..control.missions import Circle, FigureEight, MinimumSnap

    if isinstance(reference, MinimumSnap):
        return float(reference.duration) + MISSION_SETTLE
    if isinstance(reference, Circle):
        return 2 * math.pi * reference.radius / reference.speed
    if isinstance(reference, FigureEight):
        return 2 * math.pi * math.sqrt(2.0) * reference.size / reference.speed
    return HOLD_DURATION


def reference_text(reference: Any, mission: Any = None) -> str:
    """One line saying what the cascade flies.

    Examples
    --------
    >>> from symquad.control.missions import Circle
    >>> reference_text(Circle(radius=2.0, speed=1.0))
    'circle of radius 2 m at 1 m/s about (0, 0, 10) m'
    """
    from ..control.missions import Circle, FigureEight, HoldPoint

    def xyz(v: Any) -> str:
        return "(" + ", ".join(f"{float(c):g}" for c in v) + ") m"

    if mission is not None:
        n = len(mission.waypoints)
        return f"mission of {n} waypoints at {mission.speed:g} m/s (acceptance radius {mission.acceptance_radius:g} m)"
    if isinstance(reference, Circle):
        return f"circle of radius {reference.radius:g} m at {reference.speed:g} m/s about {xyz(reference.center)}"
    if isinstance(reference, FigureEight):
        return f"figure-eight of size {reference.size:g} m at {reference.speed:g} m/s about {xyz(reference.center)}"
    if isinstance(reference, HoldPoint):
        return f"hold {xyz(reference.position)}"
    if reference is None:
        return "hold the start point"
    return type(reference).__name__
