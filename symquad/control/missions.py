"""Missions and trajectories for the cascade: hold a point, waypoints, circle, figure-eight, minimum snap.

Every trajectory answers :meth:`~Trajectory.sample` at any times with the position and its
derivatives up to snap [m, m/s, m/s^2, m/s^3, m/s^4] and the yaw [rad], and the
differential-flatness feed-forward (:func:`flatness_feedforward`) turns acceleration and jerk
into the thrust, the attitude and the body rates that fly it.

Minimum snap (:class:`MinimumSnap`) is solved with numpy as the KKT system of an equality
constrained QP per axis (cost ``sum of the integral of snap^2``, degree-7 pieces, positions at the
waypoints, rest at both ends, continuity up to snap at the interior waypoints): the problem is a
small dense linear system (8 unknowns per segment), known before the flight, so numpy's exact
solve is simpler and faster than a CasADi QP and gives the C^6 optimum to rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from math import factorial
from typing import Any

import numpy as np

from .._checks import as_float, as_nonnegative, as_positive, as_vector
from .._userfile import read_toml
from ..errors import ParameterError
from ..model.params import QuadParams

__all__ = [
    "HoldPoint",
    "Waypoint",
    "WaypointMission",
    "Circle",
    "FigureEight",
    "MinimumSnap",
    "Trajectory",
    "mission_from_table",
    "read_mission",
    "flatness_feedforward",
    "waypoints_reached",
    "trajectory_from_spec",
    "TRAJECTORY_SPEC_KEYS",
]

_DERIVS = ("position", "velocity", "acceleration", "jerk", "snap")


def _samples(t: Any) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(t, dtype=float))
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ParameterError(f"t must be finite times [s], got {t!r}")
    return arr


def _out(t: np.ndarray, derivs: list[np.ndarray], yaw: np.ndarray) -> dict[str, np.ndarray]:
    out = dict(zip(_DERIVS, derivs, strict=True))
    out["yaw"] = yaw
    out["t"] = t
    return out


class Trajectory:
    """A reference: position and derivatives up to snap, and yaw, at any time."""

    def sample(self, t: Any) -> dict[str, np.ndarray]:  # pragma: no cover - interface
        """``position``, ``velocity``, ``acceleration``, ``jerk``, ``snap`` (each (N, 3)), ``yaw`` (N,)."""
        raise NotImplementedError

    def setpoint(self, t: Any) -> np.ndarray:
        """The cascade's setpoint vectors (N, 10), order
        :data:`~symquad.control.cascade.CASCADE_SETPOINT_LAYOUT` (position, velocity, acceleration, yaw)."""
        s = self.sample(t)
        return np.column_stack([s["position"], s["velocity"], s["acceleration"], s["yaw"]])


@dataclass(frozen=True)
class HoldPoint(Trajectory):
    """Hold a position [m] with a heading [rad].

    Examples
    --------
    >>> HoldPoint((0, 0, 10)).setpoint([0.0, 1.0])[1].tolist()
    [0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    """

    position: tuple[float, float, float]
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", tuple(float(v) for v in as_vector("position", self.position, 3, "m")))
        object.__setattr__(self, "yaw", as_float("yaw", self.yaw, "rad"))

    def sample(self, t: Any) -> dict[str, np.ndarray]:
        """See :meth:`Trajectory.sample`."""
        ts = _samples(t)
        z = np.zeros((len(ts), 3))
        return _out(
            ts, [np.tile(self.position, (len(ts), 1))] + [z.copy() for _ in range(4)], np.full(len(ts), self.yaw)
        )


@dataclass(frozen=True)
class Circle(Trajectory):
    """A horizontal circle at constant ``speed`` [m/s]: ``c + radius (cos wt, sin wt, 0)``, ``w = speed / radius``.

    Examples
    --------
    >>> Circle(radius=2.0, speed=1.0).sample(0.0)["velocity"].round(12).tolist()
    [[0.0, 1.0, 0.0]]
    """

    radius: float
    speed: float
    center: tuple[float, float, float] = (0.0, 0.0, 10.0)
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", as_positive("radius", self.radius, "m"))
        object.__setattr__(self, "speed", as_positive("speed", self.speed, "m/s"))
        object.__setattr__(self, "center", tuple(float(v) for v in as_vector("center", self.center, 3, "m")))
        object.__setattr__(self, "yaw", as_float("yaw", self.yaw, "rad"))

    def sample(self, t: Any) -> dict[str, np.ndarray]:
        """See :meth:`Trajectory.sample`."""
        ts = _samples(t)
        w = self.speed / self.radius
        derivs = []
        for n in range(5):
            # d^n/dt^n of (cos wt, sin wt) = w^n (cos(wt + n pi/2), sin(wt + n pi/2))
            ph = w * ts + n * math.pi / 2
            d = self.radius * w**n * np.column_stack([np.cos(ph), np.sin(ph), np.zeros_like(ts)])
            derivs.append(d)
        derivs[0] = derivs[0] + np.asarray(self.center)
        return _out(ts, derivs, np.full(len(ts), self.yaw))


@dataclass(frozen=True)
class FigureEight(Trajectory):
    """A horizontal figure-eight ``c + size (sin wt, sin(2 wt) / 2, 0)``, crossing the centre at ``speed``.

    ``size`` [m] is the half-width; the speed at the crossing is ``sqrt(2) size w``, so
    ``w = speed / (sqrt(2) size)``.

    Examples
    --------
    >>> import numpy as np
    >>> v = FigureEight(size=3.0, speed=2.0).sample(0.0)["velocity"][0]
    >>> round(float(np.hypot(*v[:2])), 12)
    2.0
    """

    size: float
    speed: float
    center: tuple[float, float, float] = (0.0, 0.0, 10.0)
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", as_positive("size", self.size, "m"))
        object.__setattr__(self, "speed", as_positive("speed", self.speed, "m/s"))
        object.__setattr__(self, "center", tuple(float(v) for v in as_vector("center", self.center, 3, "m")))
        object.__setattr__(self, "yaw", as_float("yaw", self.yaw, "rad"))

    def sample(self, t: Any) -> dict[str, np.ndarray]:
        """See :meth:`Trajectory.sample`."""
        ts = _samples(t)
        w = self.speed / (math.sqrt(2.0) * self.size)
        derivs = []
        for n in range(5):
            x = w**n * np.sin(w * ts + n * math.pi / 2)
            y = 0.5 * (2 * w) ** n * np.sin(2 * w * ts + n * math.pi / 2)
            derivs.append(self.size * np.column_stack([x, y, np.zeros_like(ts)]))
        derivs[0] = derivs[0] + np.asarray(self.center)
        return _out(ts, derivs, np.full(len(ts), self.yaw))


@dataclass(frozen=True)
class Waypoint:
    """A position [m] and an optional heading [rad] (None: keep the previous one)."""

    position: tuple[float, float, float]
    yaw: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", tuple(float(v) for v in as_vector("position", self.position, 3, "m")))
        if self.yaw is not None:
            object.__setattr__(self, "yaw", as_float("yaw", self.yaw, "rad"))


@dataclass(frozen=True)
class WaypointMission:
    """A sequence of waypoints, each reached within ``acceptance_radius`` [m], flown at ``speed`` [m/s].

    Examples
    --------
    >>> m = mission_from_table({"speed": 2.0, "acceptance_radius": 0.5,
    ...                         "waypoints": [{"position": [0, 0, 10]}, {"position": [4, 0, 10], "yaw": 0.5}]})
    >>> len(m.waypoints), m.yaws()
    (2, [0.0, 0.5])
    """

    waypoints: tuple[Waypoint, ...]
    acceptance_radius: float
    speed: float

    def __post_init__(self) -> None:
        wps = tuple(self.waypoints)
        if len(wps) < 2:
            raise ParameterError(f"waypoints must hold at least 2 waypoints, got {len(wps)}")
        for i, w in enumerate(wps):
            if not isinstance(w, Waypoint):
                raise ParameterError(f"waypoints[{i}] must be a Waypoint, got {w!r}")
        for i in range(1, len(wps)):
            if np.allclose(wps[i].position, wps[i - 1].position, rtol=0, atol=1e-9):
                raise ParameterError(f"waypoints[{i}] repeats waypoints[{i - 1}] {wps[i].position!r}")
        object.__setattr__(self, "waypoints", wps)
        object.__setattr__(self, "acceptance_radius", as_positive("acceptance_radius", self.acceptance_radius, "m"))
        object.__setattr__(self, "speed", as_positive("speed", self.speed, "m/s"))

    def positions(self) -> np.ndarray:
        """The waypoints' positions (N, 3) [m]."""
        return np.array([w.position for w in self.waypoints])

    def yaws(self) -> list[float]:
        """The heading at each waypoint [rad]: its own, else the previous one's (0 at the start)."""
        out, cur = [], 0.0
        for w in self.waypoints:
            cur = cur if w.yaw is None else w.yaw
            out.append(cur)
        return out

    def trajectory(self) -> MinimumSnap:
        """The minimum-snap trajectory through the waypoints at the mission's average speed, turning
        to each waypoint's heading (:meth:`yaws`) on the way."""
        yaws = self.yaws()
        return MinimumSnap(self.positions(), speed=self.speed, yaw=yaws if any(yaws) else 0.0)


def mission_from_table(table: Any, where: str = "mission") -> WaypointMission:
    """A :class:`WaypointMission` from a mission TOML table: ``speed``, ``acceptance_radius`` and a
    ``[[waypoints]]`` array of ``position = [x, y, z]`` with optional ``yaw``.

    Raises
    ------
    ParameterError
        On an unknown or missing key or a bad value, naming it (``waypoints[2].position``).
    """
    if not isinstance(table, dict):
        raise ParameterError(f"{where} must be a table, got {table!r}")
    allowed = ("waypoints", "acceptance_radius", "speed")
    for key in table:
        if key not in allowed:
            raise ParameterError(f"{where}: unknown key {key!r}; allowed: {', '.join(allowed)}")
    for key in allowed:
        if key not in table:
            raise ParameterError(f"{where}: missing key {key!r}")
    raw = table["waypoints"]
    if not isinstance(raw, list):
        raise ParameterError(f"{where} waypoints must be an array of tables ([[waypoints]]), got {raw!r}")
    wps = []
    for i, w in enumerate(raw):
        name = f"waypoints[{i}]"
        if not isinstance(w, dict):
            raise ParameterError(f"{where} {name} must be a table with position and optional yaw, got {w!r}")
        for key in w:
            if key not in ("position", "yaw"):
                raise ParameterError(f"{where} {name}: unknown key {key!r}; allowed: position, yaw")
        if "position" not in w:
            raise ParameterError(f"{where} {name}: missing key 'position'")
        pos = as_vector(f"{name}.position", w["position"], 3, "m")
        yaw = None if "yaw" not in w else as_float(f"{name}.yaw", w["yaw"], "rad")
        wps.append(Waypoint(tuple(pos), yaw))
    return WaypointMission(tuple(wps), table["acceptance_radius"], table["speed"])


def read_mission(path: Any) -> WaypointMission:
    """A :class:`WaypointMission` from a TOML file (read through :func:`symquad._userfile.read_toml`)."""
    return mission_from_table(read_toml(path, what="mission file"), where=f"mission file {path}")


def _basis(n: int, tau: float, deg: int = 7) -> np.ndarray:
    """Row of d^n/dtau^n of (1, tau, ..., tau^deg)."""
    row = np.zeros(deg + 1)
    for i in range(n, deg + 1):
        row[i] = factorial(i) / factorial(i - n) * tau ** (i - n)
    return row


def _snap_cost(deg: int = 7) -> np.ndarray:
    """Hessian of integral_0^1 (d^4/dtau^4 p)^2 dtau over the coefficients."""
    H = np.zeros((deg + 1, deg + 1))
    for i in range(4, deg + 1):
        for j in range(4, deg + 1):
            ci = factorial(i) / factorial(i - 4)
            cj = factorial(j) / factorial(j - 4)
            H[i, j] = ci * cj / (i + j - 7)
    return H


@dataclass(frozen=True)
class MinimumSnap(Trajectory):
    """The minimum-snap trajectory through waypoints, at rest at both ends, heading ``yaw``.

    Parameters
    ----------
    points : array_like (N, 3)
        Waypoints [m], N >= 2.
    speed : float, optional
        Average speed [m/s]; each segment's duration is its length over it.
    durations : array_like (N - 1,), optional
        Segment durations [s] instead of ``speed``.
    yaw : float or array_like (N,)
        Heading [rad]: one, or one per waypoint (then the heading is a minimum-snap polynomial
        through them too, on the same segment durations, at rest at both ends).

    Examples
    --------
    >>> tr = MinimumSnap([[0, 0, 10], [2, 0, 10]], durations=[2.0])
    >>> tr.sample(1.0)["position"].round(12).tolist()
    [[1.0, 0.0, 10.0]]
    """

    points: Any
    speed: float | None = None
    durations: Any = None
    yaw: Any = 0.0
    coefficients: np.ndarray = field(init=False, repr=False, compare=False)
    knots: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float) if not isinstance(self.points, str) else None
        if pts is None or pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2 or not np.all(np.isfinite(pts)):
            raise ParameterError(f"points must be N >= 2 finite positions (N, 3) [m], got {self.points!r}")
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(seg <= 0):
            raise ParameterError("points must not repeat a waypoint")
        if (self.speed is None) == (self.durations is None):
            raise ParameterError("give speed or durations, exactly one")
        if self.durations is not None:
            dur = as_vector("durations", self.durations, len(pts) - 1, "s")
            if np.any(dur <= 0):
                raise ParameterError(f"durations must be > 0 [s], got {dur.tolist()}")
        else:
            dur = seg / as_positive("speed", self.speed, "m/s")
        object.__setattr__(self, "points", pts)
        if np.ndim(self.yaw) == 0:
            object.__setattr__(self, "yaw", as_float("yaw", self.yaw, "rad"))
            axes = [pts[:, a] for a in range(3)]
        else:
            yaws = as_vector("yaw", self.yaw, len(pts), "rad")
            object.__setattr__(self, "yaw", tuple(float(v) for v in yaws))
            axes = [pts[:, a] for a in range(3)] + [yaws]
        object.__setattr__(self, "knots", np.concatenate([[0.0], np.cumsum(dur)]))
        object.__setattr__(self, "coefficients", np.stack([self._solve(p, dur) for p in axes], axis=-1))

    @staticmethod
    def _solve(p: np.ndarray, dur: np.ndarray) -> np.ndarray:
        """Coefficients (M, 8) in the scaled time tau = (t - t_i) / T_i of one axis: KKT of the QP."""
        M, n = len(dur), 8
        H = np.zeros((M * n, M * n))
        Hs = _snap_cost()
        for i, T in enumerate(dur):
            H[i * n : (i + 1) * n, i * n : (i + 1) * n] = Hs / T**7  # integral over t of (d^4 p/dt^4)^2
        rows, rhs = [], []

        def con(parts: list[tuple[int, np.ndarray]], value: float) -> None:
            row = np.zeros(M * n)
            for i, r in parts:
                row[i * n : (i + 1) * n] += r
            rows.append(row)
            rhs.append(value)

        for i in range(M):
            con([(i, _basis(0, 0.0))], p[i])
            con([(i, _basis(0, 1.0))], p[i + 1])
        for k in (1, 2, 3):
            con([(0, _basis(k, 0.0) / dur[0] ** k)], 0.0)
            con([(M - 1, _basis(k, 1.0) / dur[-1] ** k)], 0.0)
        for i in range(M - 1):
            for k in (1, 2, 3, 4):
                con([(i, _basis(k, 1.0) / dur[i] ** k), (i + 1, -_basis(k, 0.0) / dur[i + 1] ** k)], 0.0)
        A, b = np.array(rows), np.array(rhs)
        kkt = np.block([[H, A.T], [A, np.zeros((len(A), len(A)))]])
        sol = np.linalg.solve(kkt, np.concatenate([np.zeros(M * n), b]))
        return sol[: M * n].reshape(M, n)

    @property
    def duration(self) -> float:
        """The trajectory's length in time [s] (at rest at the last waypoint after it)."""
        return float(self.knots[-1])

    def sample(self, t: Any) -> dict[str, np.ndarray]:
        """See :meth:`Trajectory.sample`; before 0 and after :attr:`duration`, at rest at the ends."""
        ts = _samples(t)
        dur = np.diff(self.knots)
        tc = np.clip(ts, 0.0, self.duration)
        seg = np.clip(np.searchsorted(self.knots, tc, side="right") - 1, 0, len(dur) - 1)
        tau = (tc - self.knots[seg]) / dur[seg]
        outside = (ts < 0) | (ts > self.duration)
        derivs = []
        n_axes = self.coefficients.shape[-1]
        for k in range(5):
            vals = np.empty((len(ts), n_axes))
            for j in range(len(ts)):
                row = _basis(k, float(tau[j])) / dur[seg[j]] ** k
                vals[j] = row @ self.coefficients[seg[j]]
            if k > 0:
                vals[outside] = 0.0
            derivs.append(vals)
        yaw = np.full(len(ts), self.yaw) if n_axes == 3 else derivs[0][:, 3]
        return _out(ts, [d[:, :3] for d in derivs], yaw)


def flatness_feedforward(sample: dict[str, np.ndarray], params: QuadParams) -> dict[str, np.ndarray]:
    """Thrust, attitude and body rates that fly a trajectory, from differential flatness.

    With the model's translational dynamics ``m a = -m g e_z + R T e_z - kd v``, the thrust
    vector is ``F = m (a + g e_z) + kd v``: ``T = |F|``, ``b3 = F / T``, and the attitude is
    ``[b1 b2 b3]`` with ``b1 = normalize(y_c x b3)``, ``y_c = (-sin yaw, cos yaw, 0)`` (the
    cascade's :func:`~symquad.control.cascade.thrust_to_attitude`). From the jerk,
    ``F' = m j + kd a`` and ``b3' = (F' - b3 (b3 . F')) / T``; the body rates are
    ``w_x = -b2 . b3'``, ``w_y = b1 . b3'``, ``w_z = b2 . b1'`` (the yaw is constant, so
    ``y_c' = 0``).

    Parameters
    ----------
    sample : dict
        A :meth:`Trajectory.sample` (velocity, acceleration, jerk (N, 3), yaw (N,)).
    params : QuadParams

    Returns
    -------
    dict
        ``thrust`` (N,) [N], ``R`` (N, 3, 3), ``euler`` (N, 3) Z-Y-X angles [rad], ``rates`` (N, 3)
        body rates [rad/s], ``rotor_speed`` (N,) the equal rotor speed giving ``thrust`` [rad/s].

    Examples
    --------
    >>> from symquad import presets
    >>> p = presets.gibiansky()
    >>> ff = flatness_feedforward(HoldPoint((0, 0, 10)).sample(0.0), p)
    >>> bool(abs(ff["rotor_speed"][0] - p.hover_speed) < 1e-9)
    True
    """
    if not isinstance(params, QuadParams):
        raise ParameterError(f"params must be a QuadParams, got {type(params).__name__}")
    m, g, kd = params.mass, params.gravity, params.kd
    v, a, j = (np.asarray(sample[n], dtype=float) for n in ("velocity", "acceleration", "jerk"))
    yaw = np.asarray(sample["yaw"], dtype=float)
    F = m * (a + np.array([0.0, 0.0, g])) + kd * v
    T = np.linalg.norm(F, axis=1)
    b3 = F / T[:, None]
    yc = np.column_stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)])
    u = np.cross(yc, b3)
    un = np.linalg.norm(u, axis=1)
    b1 = u / un[:, None]
    b2 = np.cross(b3, b1)
    Fd = m * j + kd * a
    b3d = (Fd - b3 * np.sum(b3 * Fd, axis=1)[:, None]) / T[:, None]
    ud = np.cross(yc, b3d)
    b1d = (ud - b1 * np.sum(b1 * ud, axis=1)[:, None]) / un[:, None]
    rates = np.column_stack([-np.sum(b2 * b3d, axis=1), np.sum(b1 * b3d, axis=1), np.sum(b2 * b1d, axis=1)])
    R = np.stack([b1, b2, b3], axis=-1)
    euler = np.column_stack(
        [np.arctan2(R[:, 2, 1], R[:, 2, 2]), -np.arcsin(R[:, 2, 0]), np.arctan2(R[:, 1, 0], R[:, 0, 0])]
    )
    return {"thrust": T, "R": R, "euler": euler, "rates": rates, "rotor_speed": np.sqrt(T / (4 * params.k))}


def waypoints_reached(mission: WaypointMission, times: Any, positions: Any) -> list[float | None]:
    """When each waypoint was reached [s], in order: the first time after the last reached one's
    that the flight comes within the acceptance radius (None if never: a missed waypoint does not
    hide the later ones).

    Examples
    --------
    >>> m = mission_from_table({"speed": 1.0, "acceptance_radius": 0.5,
    ...                         "waypoints": [{"position": [0, 0, 0]}, {"position": [2, 0, 0]}]})
    >>> waypoints_reached(m, [0, 1, 2], [[0, 0, 0], [1, 0, 0], [1.8, 0, 0]])
    [0.0, 2.0]
    >>> waypoints_reached(m, [0, 1, 2], [[1, 0, 0], [1.4, 0, 0], [2, 0, 0]])
    [None, 2.0]
    """
    t = _samples(times)
    pos = np.asarray(positions, dtype=float)
    if pos.shape != (len(t), 3):
        raise ParameterError(f"positions must have shape ({len(t)}, 3) [m], got {pos.shape}")
    as_nonnegative("acceptance_radius", mission.acceptance_radius, "m")
    out: list[float | None] = []
    start = 0
    for w in mission.waypoints:
        d = np.linalg.norm(pos[start:] - np.asarray(w.position), axis=1)
        hit = np.nonzero(d <= mission.acceptance_radius)[0]
        if len(hit) == 0:  # missed: the next is looked for after the last one reached
            out.append(None)
            continue
        start += int(hit[0])
        out.append(float(t[start]))
    return out


#: Keys of a trajectory spec (:func:`trajectory_from_spec`), by kind: the required ones, then the optional ones.
TRAJECTORY_SPEC_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "circle": (("radius", "speed"), ("center", "yaw")),
    "figure8": (("size", "speed"), ("center", "yaw")),
}


def _spec_number(name: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ParameterError(f"{name}={text.strip()!r} is not a number") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name}={text.strip()!r} is not a finite number")
    return v


def trajectory_from_spec(text: str) -> Circle | FigureEight:
    """A trajectory from its one-line spec: ``circle:radius=R,speed=V`` or ``figure8:size=S,speed=V``
    [m, m/s], each with the optional keys ``center=X:Y:Z`` [m] (default ``0:0:10``) and ``yaw=RAD``.

    The one parser of the spec (the ``--trajectory`` option and a study file's ``trajectory`` key):
    every key is checked; unknown, repeated, missing or bad values are refused.

    Raises
    ------
    ParameterError
        For an unknown kind, an unknown, repeated or missing key, or a bad value, naming it.

    Examples
    --------
    >>> trajectory_from_spec("circle:radius=2,speed=1")
    Circle(radius=2.0, speed=1.0, center=(0.0, 0.0, 10.0), yaw=0.0)
    >>> trajectory_from_spec("figure8:size=3,speed=2,center=1:0:5,yaw=0.5").center
    (1.0, 0.0, 5.0)
    """
    forms = " or ".join(f"{k}:{','.join(f'{n}=..' for n in req)}" for k, (req, _) in TRAJECTORY_SPEC_KEYS.items())
    if not isinstance(text, str):
        raise ParameterError(f"must be {forms} (optional center=X:Y:Z, yaw=RAD), got {text!r}")
    kind, colon, rest = text.strip().partition(":")
    kind = kind.strip().lower()
    if not colon or kind not in TRAJECTORY_SPEC_KEYS:
        raise ParameterError(f"must be {forms} (optional center=X:Y:Z, yaw=RAD), got {text!r}")
    required, optional = TRAJECTORY_SPEC_KEYS[kind]
    allowed = required + optional
    values: dict[str, Any] = {}
    for part in rest.split(","):
        key, eq, value = part.partition("=")
        key = key.strip().lower()
        if not eq:
            raise ParameterError(f"{kind}: {part.strip()!r} is not KEY=VALUE; keys: {', '.join(allowed)}")
        if key not in allowed:
            raise ParameterError(f"{kind}: unknown key {key!r}; allowed: {', '.join(allowed)}")
        if key in values:
            raise ParameterError(f"{kind}: key {key!r} given twice")
        if key == "center":
            coords = value.split(":")
            if len(coords) != 3:
                raise ParameterError(f"{kind}: center must be X:Y:Z [m], got {value.strip()!r}")
            values[key] = tuple(_spec_number(f"center {n}", c) for n, c in zip("xyz", coords, strict=True))
        else:
            values[key] = _spec_number(key, value)
    missing = [k for k in required if k not in values]
    if missing:
        raise ParameterError(f"{kind}: missing key {missing[0]!r}; {kind} needs {', '.join(required)}")
    try:
        return (Circle if kind == "circle" else FigureEight)(**values)
    except ParameterError as exc:
        raise ParameterError(f"{kind}: {exc}") from None
