"""Physical parameters of a quadcopter: a frozen, validated dataclass and its rotor layout.

Units are SI throughout: kg, m, s, rad, N. Rotor speeds are in rad/s.

The module also holds the paper's constructors for the thrust constant (eq. 11) and the
drag-torque constant (eq. 15), and TOML input and output of parameter sets.

Conventions
-----------
Body frame: rotor axes along +z, arms in the x-y plane. Each rotor has an arm vector ``r_i``
(from the centre of mass to the rotor hub, body frame, m) and a spin direction ``s_i``:
``+1`` for a rotor spinning clockwise seen from above, whose reaction torque on the body is
``+b w_i**2`` about body z, ``-1`` for counter-clockwise. The paper's "+" layout (eq. 18)
is rotor 1 on +y, rotor 2 on -x, rotor 3 on -y, rotor 4 on +x with spins ``(+1, -1, +1, -1)``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._io import atomic_write
from .errors import ParameterError

__all__ = [
    "RotorLayout",
    "QuadParams",
    "plus_layout",
    "x_layout",
    "thrust_constant",
    "drag_torque_constant",
    "PARAM_LABELS",
    "N_ROTORS",
    "params_to_toml",
    "params_from_toml",
    "load_params",
    "save_params",
]

#: Number of rotors of every layout symquad models.
N_ROTORS = 4

#: Names of the entries of the numeric parameter vector ``p`` (see :meth:`QuadParams.to_vector`).
PARAM_LABELS: tuple[str, ...] = (
    ("mass", "gravity", "Ixx", "Iyy", "Izz", "k", "b", "kd", "kv_over_kt")
    + tuple(f"r{i}{c}" for i in range(1, N_ROTORS + 1) for c in "xyz")
    + tuple(f"s{i}" for i in range(1, N_ROTORS + 1))
)


def _real(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise ParameterError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{name} must be a real number, got {value!r}")
    return float(value)


def _positive(name: str, value: Any, unit: str) -> float:
    v = _real(name, value)
    if not math.isfinite(v) or v <= 0.0:
        raise ParameterError(f"{name} must be finite and > 0 {unit}, got {v!r}")
    return v


def _nonnegative(name: str, value: Any, unit: str) -> float:
    v = _real(name, value)
    if not math.isfinite(v) or v < 0.0:
        raise ParameterError(f"{name} must be finite and >= 0 {unit}, got {v!r}")
    return v


@dataclass(frozen=True)
class RotorLayout:
    """Where the rotors sit and which way they spin.

    Parameters
    ----------
    arms : sequence of 4 sequences of 3 floats
        Arm vector of each rotor, from the centre of mass to the rotor hub, in the body
        frame [m]. Must be finite, non-zero and pairwise distinct.
    spins : sequence of 4 ints
        ``+1`` for a rotor spinning clockwise seen from above (reaction torque ``+b w**2``
        about body z), ``-1`` for counter-clockwise.
    name : str
        A label, e.g. ``"plus"`` or ``"x"``.

    Raises
    ------
    ParameterError
        If there are not 4 rotors, an arm is zero, non-finite or repeated, or a spin is not
        ``+1`` or ``-1``.

    Examples
    --------
    >>> RotorLayout(arms=[(0, .2, 0), (-.2, 0, 0), (0, -.2, 0), (.2, 0, 0)],
    ...             spins=(1, -1, 1, -1)).spins
    (1, -1, 1, -1)
    """

    arms: tuple[tuple[float, float, float], ...]
    spins: tuple[int, ...]
    name: str = "custom"

    def __post_init__(self) -> None:
        try:
            arms_in = list(self.arms)
        except TypeError:
            raise ParameterError(f"layout.arms must be a sequence of {N_ROTORS} vectors, got {self.arms!r}") from None
        if len(arms_in) != N_ROTORS:
            raise ParameterError(f"layout.arms must hold {N_ROTORS} arm vectors, got {len(arms_in)}")
        arms: list[tuple[float, float, float]] = []
        for i, a in enumerate(arms_in, start=1):
            try:
                comps = list(a)
            except TypeError:
                raise ParameterError(f"layout.arms[{i}] must be a 3-vector in m, got {a!r}") from None
            if len(comps) != 3:
                raise ParameterError(f"layout.arms[{i}] must be a 3-vector in m, got {a!r}")
            vec = tuple(_real(f"layout.arms[{i}]", c) for c in comps)
            if not all(math.isfinite(c) for c in vec):
                raise ParameterError(f"layout.arms[{i}] must be finite, got {vec!r}")
            if math.hypot(*vec) == 0.0:
                raise ParameterError(f"layout.arms[{i}] must be a non-zero vector in m, got {vec!r}")
            arms.append(vec)  # type: ignore[arg-type]
        for i in range(N_ROTORS):
            for j in range(i + 1, N_ROTORS):
                d = math.dist(arms[i], arms[j])
                scale = max(math.hypot(*arms[i]), math.hypot(*arms[j]))
                if d <= 1e-12 * scale:
                    raise ParameterError(
                        f"layout.arms[{i + 1}] and layout.arms[{j + 1}] are the same vector "
                        f"{arms[i]!r}; every rotor needs its own position"
                    )
        try:
            spins_in = list(self.spins)
        except TypeError:
            raise ParameterError(f"layout.spins must be {N_ROTORS} values of +1 or -1, got {self.spins!r}") from None
        if len(spins_in) != N_ROTORS:
            raise ParameterError(f"layout.spins must hold {N_ROTORS} values of +1 or -1, got {len(spins_in)}")
        spins = []
        for i, s in enumerate(spins_in, start=1):
            if isinstance(s, bool) or s not in (1, -1):
                raise ParameterError(f"layout.spins[{i}] must be +1 or -1, got {s!r}")
            spins.append(int(s))
        object.__setattr__(self, "arms", tuple(arms))
        object.__setattr__(self, "spins", tuple(spins))
        object.__setattr__(self, "name", str(self.name))

    @property
    def arm_matrix(self) -> np.ndarray:
        """Arm vectors as a ``(4, 3)`` array [m]."""
        return np.array(self.arms, dtype=float)


def plus_layout(arm_length: float) -> RotorLayout:
    """The paper's "+" layout, numbered so that eq. (18) holds.

    Rotor 1 on +y, 2 on -x, 3 on -y, 4 on +x; rotors 1 and 3 spin clockwise seen from above.

    Parameters
    ----------
    arm_length : float
        Distance L from the centre of mass to each rotor hub [m].

    Returns
    -------
    RotorLayout

    Raises
    ------
    ParameterError
        If ``arm_length`` is not finite and positive.

    Examples
    --------
    >>> plus_layout(0.25).arms[0]
    (0.0, 0.25, 0.0)
    """
    L = _positive("arm_length", arm_length, "m")
    return RotorLayout(arms=((0.0, L, 0.0), (-L, 0.0, 0.0), (0.0, -L, 0.0), (L, 0.0, 0.0)),
                       spins=(1, -1, 1, -1), name="plus")


def x_layout(arm_length: float) -> RotorLayout:
    """An "x" layout: the "+" layout turned 45 degrees counter-clockwise about body z.

    Rotor 1 at (-L, +L)/sqrt(2), 2 at (-L, -L)/sqrt(2), 3 at (+L, -L)/sqrt(2),
    4 at (+L, +L)/sqrt(2); spins as in the "+" layout.

    Parameters
    ----------
    arm_length : float
        Distance from the centre of mass to each rotor hub [m].

    Returns
    -------
    RotorLayout

    Raises
    ------
    ParameterError
        If ``arm_length`` is not finite and positive.

    Examples
    --------
    >>> round(x_layout(1.0).arms[3][0], 6)
    0.707107
    """
    L = _positive("arm_length", arm_length, "m")
    c = math.cos(math.pi / 4)
    rot = np.array([[c, -c, 0.0], [c, c, 0.0], [0.0, 0.0, 1.0]])
    arms = tuple(tuple(float(v) for v in rot @ np.array(a)) for a in plus_layout(L).arms)
    return RotorLayout(arms=arms, spins=(1, -1, 1, -1), name="x")  # type: ignore[arg-type]


def thrust_constant(kv: float, k_tau: float, kt: float, rho: float, area: float) -> float:
    """Thrust constant ``k`` from motor and propeller constants, the paper's eq. (11).

    ``T = (kv * k_tau * sqrt(2 rho A) / kt * w)**2 = k w**2``.

    Parameters
    ----------
    kv : float
        Back-EMF constant [V s/rad].
    k_tau : float
        Ratio of rotor torque to thrust [m].
    kt : float
        Motor torque constant [N m/A].
    rho : float
        Air density [kg/m^3].
    area : float
        Area swept by the rotor [m^2].

    Returns
    -------
    float
        ``k`` [N s^2/rad^2].

    Raises
    ------
    ParameterError
        If any argument is not finite and positive.

    Examples
    --------
    >>> round(thrust_constant(1.0, 1.0, 1.0, 0.5, 1.0), 12)
    1.0
    """
    kv = _positive("kv", kv, "V s/rad")
    k_tau = _positive("k_tau", k_tau, "m")
    kt = _positive("kt", kt, "N m/A")
    rho = _positive("rho", rho, "kg/m^3")
    area = _positive("area", area, "m^2")
    return (kv * k_tau * math.sqrt(2.0 * rho * area) / kt) ** 2


def drag_torque_constant(radius: float, rho: float, cd: float, area: float) -> float:
    """Drag-torque constant ``b`` from propeller drag, the paper's eq. (15).

    ``tau_D = 0.5 R rho C_D A (w R)**2 = b w**2``, so ``b = 0.5 R**3 rho C_D A``.

    Parameters
    ----------
    radius : float
        Propeller radius R [m].
    rho : float
        Air density [kg/m^3].
    cd : float
        Dimensionless drag coefficient C_D.
    area : float
        Propeller cross-section A [m^2].

    Returns
    -------
    float
        ``b`` [N m s^2/rad^2].

    Raises
    ------
    ParameterError
        If any argument is not finite and positive.

    Examples
    --------
    >>> drag_torque_constant(1.0, 2.0, 1.0, 1.0)
    1.0
    """
    radius = _positive("radius", radius, "m")
    rho = _positive("rho", rho, "kg/m^3")
    cd = _positive("cd", cd, "(dimensionless)")
    area = _positive("area", area, "m^2")
    return 0.5 * radius**3 * rho * cd * area


@dataclass(frozen=True)
class QuadParams:
    """Physical parameters of a quadcopter, validated on construction.

    Parameters
    ----------
    mass : float
        Total mass m [kg], > 0.
    Ixx, Iyy, Izz : float
        Principal moments of inertia about body x, y, z [kg m^2], > 0 and satisfying the
        triangle inequality (each at most the sum of the other two), as any rigid body does.
    k : float
        Thrust constant, ``T_i = k w_i**2`` [N s^2/rad^2], eq. (11), > 0.
    b : float
        Drag-torque constant, ``tau_i = b w_i**2`` [N m s^2/rad^2], eq. (15), > 0.
    w_max : float
        Maximum rotor speed [rad/s]. Must allow hover: ``4 k w_max**2 > m g``.
    layout : RotorLayout
        Arm vectors and spin directions; see :func:`plus_layout`, :func:`x_layout`.
    gravity : float
        Gravitational acceleration g [m/s^2], > 0. Default 9.81.
    kd : float
        Linear drag coefficient, ``F_D = -kd v`` [kg/s], eq. (13), >= 0. Default 0.
    kv_over_kt : float
        Ratio ``K_v / K_t`` of eq. (7), used only for the electrical power output
        ``P_i = (K_v/K_t) tau_i w_i``. In consistent SI units an ideal motor has 1. > 0.
    name : str
        A label for reports.

    Raises
    ------
    ParameterError
        Naming the field, the value and what is allowed.

    Examples
    --------
    >>> p = QuadParams(mass=0.5, Ixx=5e-3, Iyy=5e-3, Izz=1e-2, k=3e-6, b=1e-7,
    ...                w_max=1000.0, layout=plus_layout(0.25), kd=0.25)
    >>> round(p.hover_speed, 1)
    639.3
    """

    mass: float
    Ixx: float
    Iyy: float
    Izz: float
    k: float
    b: float
    w_max: float
    layout: RotorLayout
    gravity: float = 9.81
    kd: float = 0.0
    kv_over_kt: float = 1.0
    name: str = field(default="custom")

    def __post_init__(self) -> None:
        set_ = lambda n, v: object.__setattr__(self, n, v)  # noqa: E731
        set_("mass", _positive("mass", self.mass, "kg"))
        set_("gravity", _positive("gravity", self.gravity, "m/s^2"))
        for n in ("Ixx", "Iyy", "Izz"):
            set_(n, _positive(n, getattr(self, n), "kg m^2"))
        set_("k", _positive("k", self.k, "N s^2/rad^2"))
        set_("b", _positive("b", self.b, "N m s^2/rad^2"))
        set_("kd", _nonnegative("kd", self.kd, "kg/s"))
        set_("kv_over_kt", _positive("kv_over_kt", self.kv_over_kt, "(V s/rad per N m/A)"))
        set_("w_max", _positive("w_max", self.w_max, "rad/s"))
        if not isinstance(self.layout, RotorLayout):
            raise ParameterError(f"layout must be a RotorLayout, got {type(self.layout).__name__}")
        set_("name", str(self.name))
        inertia = {"Ixx": self.Ixx, "Iyy": self.Iyy, "Izz": self.Izz}
        for n, v in inertia.items():
            others = sum(w for m, w in inertia.items() if m != n)
            if v > others * (1.0 + 1e-9):
                raise ParameterError(
                    f"{n} = {v!r} kg m^2 exceeds the sum of the other two principal inertias "
                    f"({others!r}); a rigid body needs each at most the sum of the others"
                )
        weight = self.mass * self.gravity
        max_thrust = N_ROTORS * self.k * self.w_max * self.w_max
        if not math.isfinite(weight):
            raise ParameterError(f"mass * gravity overflows: mass = {self.mass!r}, gravity = {self.gravity!r}")
        if not math.isfinite(max_thrust):
            raise ParameterError(f"w_max = {self.w_max!r} rad/s with k = {self.k!r} gives an infinite thrust")
        if max_thrust <= weight:
            need = math.sqrt(weight / (N_ROTORS * self.k))
            raise ParameterError(
                f"w_max = {self.w_max!r} rad/s is too low to hover: 4 k w_max^2 = {max_thrust:.6g} N "
                f"<= m g = {weight:.6g} N; w_max must exceed {need:.6g} rad/s"
            )

    # ----- derived quantities -----------------------------------------------------------
    @property
    def inertia(self) -> np.ndarray:
        """The diagonal inertia matrix, eq. (21) [kg m^2]."""
        return np.diag([self.Ixx, self.Iyy, self.Izz])

    @property
    def weight(self) -> float:
        """``m g`` [N]."""
        return self.mass * self.gravity

    @property
    def hover_speed(self) -> float:
        """Rotor speed at which four equal rotors carry the weight, ``sqrt(m g / (4 k))`` [rad/s]."""
        return math.sqrt(self.weight / (N_ROTORS * self.k))

    @property
    def max_thrust(self) -> float:
        """Total thrust with every rotor at ``w_max`` [N]."""
        return N_ROTORS * self.k * self.w_max * self.w_max

    @property
    def thrust_to_weight(self) -> float:
        """Ratio of :attr:`max_thrust` to the weight (the total thrust margin)."""
        return self.max_thrust / self.weight

    def to_vector(self) -> np.ndarray:
        """The numeric parameter vector ``p`` in the order of :data:`PARAM_LABELS`.

        Returns
        -------
        numpy.ndarray
            Shape ``(25,)``.
        """
        head = [self.mass, self.gravity, self.Ixx, self.Iyy, self.Izz, self.k, self.b, self.kd, self.kv_over_kt]
        arms = [c for a in self.layout.arms for c in a]
        return np.array(head + arms + [float(s) for s in self.layout.spins], dtype=float)

    def replace(self, **changes: Any) -> "QuadParams":
        """A copy with some fields changed, validated again.

        Examples
        --------
        >>> from symquad import presets
        >>> presets.gibiansky().replace(mass=0.6).mass
        0.6
        """
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ParameterError(f"unknown parameter(s) {sorted(unknown)}; allowed: {[f.name for f in dataclasses.fields(self)]}")
        return dataclasses.replace(self, **changes)


# ----- TOML ----------------------------------------------------------------------------
_REQUIRED = ("mass", "Ixx", "Iyy", "Izz", "k", "b", "w_max", "layout")
_OPTIONAL = ("gravity", "kd", "kv_over_kt", "name")


def _fmt(v: Any) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def params_to_toml(params: QuadParams) -> str:
    """Serialise a parameter set as TOML text.

    Floats are written with ``repr`` so that reading the text back gives equal values.

    Parameters
    ----------
    params : QuadParams

    Returns
    -------
    str

    Examples
    --------
    >>> from symquad import presets
    >>> params_from_toml(params_to_toml(presets.gibiansky())) == presets.gibiansky()
    True
    """
    lines = ["# symquad parameter set (SI units: kg, m, s, rad)"]
    for f in dataclasses.fields(params):
        if f.name != "layout":
            lines.append(f"{f.name} = {_fmt(getattr(params, f.name))}")
    lay = params.layout
    lines += ["", "[layout]", f"name = {_fmt(lay.name)}",
              f"arms = {_fmt([list(a) for a in lay.arms])}", f"spins = {_fmt(list(lay.spins))}", ""]
    return "\n".join(lines)


def _layout_from_table(tab: Any) -> RotorLayout:
    if not isinstance(tab, dict):
        raise ParameterError(f"layout must be a table, got {tab!r}")
    if "arm_length" in tab or "type" in tab:
        unknown = set(tab) - {"type", "arm_length"}
        if unknown:
            raise ParameterError(f"unknown key(s) in [layout]: {sorted(unknown)}; with 'type' allowed: ['type', 'arm_length']")
        for key in ("type", "arm_length"):
            if key not in tab:
                raise ParameterError(f"missing key layout.{key}")
        kind = tab["type"]
        makers = {"plus": plus_layout, "x": x_layout}
        if kind not in makers:
            raise ParameterError(f"layout.type must be one of {sorted(makers)}, got {kind!r}")
        return makers[kind](tab["arm_length"])
    unknown = set(tab) - {"arms", "spins", "name"}
    if unknown:
        raise ParameterError(f"unknown key(s) in [layout]: {sorted(unknown)}; allowed: ['arms', 'spins', 'name'] or ['type', 'arm_length']")
    for key in ("arms", "spins"):
        if key not in tab:
            raise ParameterError(f"missing key layout.{key}")
    return RotorLayout(arms=tab["arms"], spins=tab["spins"], name=tab.get("name", "custom"))


def params_from_toml(text: str) -> QuadParams:
    """Parse TOML text into a :class:`QuadParams`.

    The text is parsed with :mod:`tomllib`, never executed. Required keys: ``mass``,
    ``Ixx``, ``Iyy``, ``Izz``, ``k``, ``b``, ``w_max`` and a ``[layout]`` table holding either
    ``arms`` and ``spins`` or ``type = "plus" | "x"`` and ``arm_length``. Optional keys:
    ``gravity``, ``kd``, ``kv_over_kt``, ``name``.

    Parameters
    ----------
    text : str
        TOML document.

    Returns
    -------
    QuadParams

    Raises
    ------
    ParameterError
        On a syntax error, an unknown key, a missing required key or an invalid value.

    Examples
    --------
    >>> params_from_toml('''mass = 0.5
    ... Ixx = 5e-3
    ... Iyy = 5e-3
    ... Izz = 1e-2
    ... k = 3e-6
    ... b = 1e-7
    ... w_max = 1000.0
    ... [layout]
    ... type = "plus"
    ... arm_length = 0.25''').layout.name
    'plus'
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"parameter file is not valid TOML: {exc}") from None
    unknown = set(data) - set(_REQUIRED) - set(_OPTIONAL)
    if unknown:
        raise ParameterError(f"unknown key(s) {sorted(unknown)}; allowed: {sorted(_REQUIRED + _OPTIONAL)}")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise ParameterError(f"missing required key(s) {missing}")
    kwargs = {k: data[k] for k in _REQUIRED + _OPTIONAL if k in data and k != "layout"}
    return QuadParams(layout=_layout_from_table(data["layout"]), **kwargs)


def load_params(path: str | Path) -> QuadParams:
    """Read a parameter set from a TOML file (see :func:`params_from_toml`).

    Raises
    ------
    ParameterError
        If the file cannot be read or does not hold a valid parameter set.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError(f"params file {str(path)!r} cannot be read: {exc.strerror}") from None
    return params_from_toml(text)


def save_params(params: QuadParams, path: str | Path) -> Path:
    """Write a parameter set to a TOML file, atomically; returns the path."""
    return atomic_write(path, params_to_toml(params))

