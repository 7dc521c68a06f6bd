"""The cascade's outer loops tuned on its exact linearisation, under margin constraints at their break points.

:func:`tune_cascade` tunes the gains of the position and velocity loops of a
:class:`~symquad.control.cascade.CascadeController` (``pos_p``, ``vel_p``, ``vel_i``, ``vel_d``,
each per axis group ``xy`` and ``z``) with the inner loops (``att_p``, ``rate_*``) and every
limit fixed.

**The model.** The exact linearisation of the one symbolic closed loop
(:func:`symquad.analysis.cascade_margins.period_jacobians` of :func:`symquad.loop.step.period_map`, kind
``"cascade"``: the plant's RK4 step, the zero-order
hold, the cascade with its memory as flown) at hover, where the cascade holds the trim
(:func:`symquad.analysis.cascade_margins.cascade_trim`): ``xa+ = A xa + B_d f`` with ``f`` the
inertial force [N]. With ``outer_ratio = N > 1`` (the outer loops run every ``N`` periods) the map
is that of one outer period, the product of the ``N`` periods' Jacobians (the lifted map), and the
position error counts at every period of it. The margins are those of the loops broken at the
outer break points :data:`CONSTRAINED_POINTS` (``acc_sp_<x|y|z>``: the velocity loops;
``vel_sp_<x|y|z>``: the position loops), sampled (lifted over the outer period for ``N > 1``), as
:func:`symquad.analysis.cascade_margins.cascade_loop` builds them.

**The cost** (:func:`cascade_cost`): the integral of the squared position error [m^2 s] of the
linear closed loop, summed over the three axes, for (a) a unit step of the position reference
(1 m), and (b) a step of the wind force of ``wind_force`` [N] (default a tenth of the weight),
by the discrete Lyapunov equation ``A' P A - P + C_p' C_p = 0``: a reference step is the initial
deviation ``-e_i`` of the position (the law sees ``p_ref - p`` only), a force step the initial
deviation ``-x_ss`` from its steady state ``x_ss = (I - A)^-1 B_d f``; each term is
``T e' P e``, the sampled error summed times the period. (b) rewards integral action: without
it the position keeps an offset and the cost is infinite. (c) An effort term, ``effort_weight``
[s^4] (:data:`CASCADE_EFFORT_WEIGHT`) times the integral of the squared acceleration setpoint over
the same steps (its deviation from the final value), keeps the gains where the linear model is
meaningful: without it the optimum asks for accelerations that the tilt and velocity limits of
the nonlinear flight would clip, and the gains run up to the margin bounds.

**The constraints** (:class:`CascadeBounds`): at each break point of :data:`CONSTRAINED_POINTS`
the sampled loop broken there, analysed by the margin engine
(:func:`symquad.analysis.margins.loop_margins`): the upper gain margin at least ``G`` and the
lower at most ``1 / G`` (``min_gain_margin``, 2 as the PID tuner's), the phase margin at least
``min_phase_margin`` (45 deg), the delay margin at least ``min_delay_margin`` (0.02 s: four
periods of 5 ms), optionally ``max_ms`` and ``min_disk_margin``.

**The optimiser**: scipy's COBYLA (derivative-free, linear models of the cost and the
constraints, bounds) on the logarithms of the positive gains relative to the start and on
``vel_d / D_SCALE``. Derivative-free because the margins are not smooth functions of the gains:
each is a minimum over crossings that appear, vanish and swap as the gains change, so gradients
jump or do not exist; COBYLA's linear interpolation needs none. The iterations are bounded
(``max_iter``), the run deterministic; ``restarts`` further starts drawn around the best point
with ``seed``. The result is the best evaluated point that meets every constraint, recomputed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import as_choice, as_float, as_int, as_nonnegative, as_positive
from .._io import atomic_write, jsonable
from ..analysis.cascade_margins import CASCADE_POINTS, cascade_loop, period_jacobians
from ..analysis.margins import LoopMargins, loop_margins
from ..control.cascade import (
    CASCADE_BREAK_POINTS,
    CascadeController,
    CascadeGains,
)
from ..errors import ParameterError, SymquadError
from ..model.equations import QuadModel
from ..model.operating_point import OperatingPoint, reference_hover

__all__ = [
    "tune_cascade",
    "CascadeTuning",
    "CascadeBounds",
    "cascade_cost",
    "outer_margins",
    "cascade_constraint_values",
    "OUTER_LOOPS",
    "CONSTRAINED_POINTS",
    "CASCADE_TUNING_STATUS",
    "CASCADE_EFFORT_WEIGHT",
]

#: The loops :func:`tune_cascade` can tune, and the gains of each (per axis group ``xy``, ``z``).
OUTER_LOOPS: dict[str, tuple[str, ...]] = {"position": ("pos_p",), "velocity": ("vel_p", "vel_i", "vel_d")}
#: The break points whose loops carry the margin constraints: the velocity loops (acceleration
#: setpoint) and the position loops (velocity setpoint).
CONSTRAINED_POINTS: tuple[str, ...] = ("acc_sp_x", "acc_sp_y", "acc_sp_z", "vel_sp_x", "vel_sp_y", "vel_sp_z")
#: ``vel_d`` is optimised as ``vel_d / D_SCALE`` (a step of COBYLA's radius changes it by about this much).
D_SCALE = 0.2
#: Weight [s^4] of the effort terms of :func:`tune_cascade`'s cost (the squared acceleration setpoint).
CASCADE_EFFORT_WEIGHT = 1e-2
#: Relative slack below which a met constraint counts as active.
ACTIVE_TOL = 1e-3
#: What the final status means.
CASCADE_TUNING_STATUS: dict[str, str] = {
    "converged": "converged: COBYLA's trust region shrank to its tolerance",
    "max_iter": "not converged: COBYLA ran out of evaluations; the best feasible point is reported",
    "stagnated": (
        "stopped on purpose: over the last 50 evaluations the best feasible cost improved by less than 0.2 % "
        "(STAGNATION): the best feasible point is reported"
    ),
    "start": "no evaluated point improved on the starting gains, which meet every constraint: they are reported",
}
#: Stop a start when the best feasible cost improved by less than this (relative) over that many evaluations.
STAGNATION = (2e-3, 50)
_CAP = 5.0  # the normalised constraint slacks COBYLA sees are clipped to [-_CAP, _CAP]
_BAD_COST = 1e12  # the cost COBYLA sees where the closed loop is unstable


# ----- bounds --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CascadeBounds:
    """Margin requirements at every break point of :data:`CONSTRAINED_POINTS` (None: not constrained).

    Parameters
    ----------
    min_gain_margin : float, optional
        ``G > 1``: the upper gain margin at least ``G``, the lower at most ``1 / G`` (2 by default).
    min_phase_margin : float, optional
        Smallest phase margin [deg], in (0, 180) (45 by default).
    min_delay_margin : float, optional
        Smallest delay margin [s], > 0 (0.02 by default).
    max_ms : float, optional
        Largest sensitivity peak ``Ms`` (> 1).
    min_disk_margin : float, optional
        Smallest balanced disk margin ``alpha``, in (0, 2).

    Raises
    ------
    ParameterError
        On a value outside its range, naming it.

    Examples
    --------
    >>> CascadeBounds(min_delay_margin=None).active_names()
    ('upper_gain_margin', 'lower_gain_margin', 'phase_margin')
    """

    min_gain_margin: float | None = 2.0
    min_phase_margin: float | None = 45.0
    min_delay_margin: float | None = 0.02
    max_ms: float | None = None
    min_disk_margin: float | None = None

    def __post_init__(self) -> None:
        ranges = {
            "min_gain_margin": (1.0, math.inf, "a number > 1"),
            "min_phase_margin": (0.0, 180.0, "in (0, 180) [deg]"),
            "min_delay_margin": (0.0, math.inf, "a number > 0 [s]"),
            "max_ms": (1.0, math.inf, "a number > 1"),
            "min_disk_margin": (0.0, 2.0, "in (0, 2)"),
        }
        for name, (lo, hi, text) in ranges.items():
            v = getattr(self, name)
            if v is None:
                continue
            v = as_float(name, v)
            if not lo < v < hi:
                raise ParameterError(f"{name} must be {text} or None, got {v!r}")
            object.__setattr__(self, name, v)

    def constraints(self) -> tuple[tuple[str, float, str], ...]:
        """``(kind, bound, sense)`` of each constraint, sense ``">="`` or ``"<="``."""
        out: list[tuple[str, float, str]] = []
        if self.min_gain_margin is not None:
            out += [
                ("upper_gain_margin", self.min_gain_margin, ">="),
                ("lower_gain_margin", 1 / self.min_gain_margin, "<="),
            ]
        if self.min_phase_margin is not None:
            out.append(("phase_margin", self.min_phase_margin, ">="))
        if self.min_delay_margin is not None:
            out.append(("delay_margin", self.min_delay_margin, ">="))
        if self.max_ms is not None:
            out.append(("ms", self.max_ms, "<="))
        if self.min_disk_margin is not None:
            out.append(("disk_margin", self.min_disk_margin, ">="))
        return tuple(out)

    def active_names(self) -> tuple[str, ...]:
        """The constrained kinds."""
        return tuple(k for k, _, _ in self.constraints())

    def to_dict(self) -> dict[str, float | None]:
        """The bounds by field name."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


# ----- the linearisation ---------------------------------------------------------------------------
def _check_inputs(model: Any, controller: Any, op: Any) -> OperatingPoint:
    if not isinstance(model, QuadModel):
        raise ParameterError(f"model must be a QuadModel, got {type(model).__name__}")
    if not isinstance(controller, CascadeController):
        raise ParameterError(
            f"controller must be a CascadeController (symquad.control.cascade.cascade_controller), "
            f"got {type(controller).__name__}"
        )
    if any(g != 1.0 for g in controller.loop_gains):
        changed = {n: g for n, g in zip(CASCADE_BREAK_POINTS, controller.loop_gains, strict=True) if g != 1.0}
        raise ParameterError(f"controller.loop_gains must all be 1 (the loops as designed) to tune them, got {changed}")
    op = reference_hover(model) if op is None else op
    if not isinstance(op, OperatingPoint) or op.kind != "hover":
        shown = type(op).__name__ if not isinstance(op, OperatingPoint) else f"an OperatingPoint of kind {op.kind!r}"
        raise ParameterError(
            f"op must be a hover OperatingPoint (symquad.model.operating_point.hover_trim), got {shown}"
        )
    return op


def _linear(model, controller, op, n_substeps) -> dict[str, Any]:
    """The closed loop over one outer period at the trim (:func:`symquad.analysis.cascade_margins.cascade_trim`):
    ``A = A_{N-1} .. A_0`` and ``B_d`` (the force held over the ``N = outer_ratio`` periods), the
    acceleration setpoint's rows ``C_a`` (where the outer loops run), and ``Q_p = sum_j M_j' C_p' C_p M_j``
    with ``M_j = A_{j-1} .. A_0``: the squared position error at every period of the outer one."""
    acc = [CASCADE_POINTS.index(f"acc_sp_{a}") for a in "xyz"]
    jacs = [
        period_jacobians(model, controller, op, n_substeps=n_substeps, phase=j) for j in range(controller.outer_ratio)
    ]
    n = len(jacs[0]["xa0"])
    M, B_d, Q_p, C_a = np.eye(n), np.zeros((n, 3)), np.zeros((n, n)), jacs[0]["C"][acc]
    for jac in jacs:
        A_j, B_j = jac["A"], jac["B_d"][:, 0:3]  # the inertial force [N]
        P = M[0:3]
        Q_p += P.T @ P
        M, B_d = A_j @ M, A_j @ B_d + B_j
    return {"A": M, "B_d": B_d, "C_a": C_a, "Q_p": Q_p, "ratio": controller.outer_ratio, "period": controller.period}


def outer_margins(
    model: QuadModel, controller: CascadeController, *, op: OperatingPoint | None = None, n_substeps: int = 1
) -> dict[str, LoopMargins]:
    """The margin engine's :class:`~symquad.analysis.margins.LoopMargins` of the cascade's loops broken at
    :data:`CONSTRAINED_POINTS` (sampled, at hover): what :func:`tune_cascade` constrains.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> m = build_model()
    >>> lm = outer_margins(m, cascade_controller(m.params))
    >>> lm["vel_sp_z"].stable, lm["vel_sp_z"].phase_margin > 45
    (True, True)
    """
    op = _check_inputs(model, controller, op)
    return _outer_margins(model, controller, op, as_int("n_substeps", n_substeps, minimum=1))


def _outer_margins(model, controller, op, n_substeps) -> dict[str, LoopMargins]:
    """The margin engine's figures of the loops broken at :data:`CONSTRAINED_POINTS`
    (:func:`symquad.analysis.cascade_margins.cascade_loop`, sampled)."""
    return {
        p: loop_margins(cascade_loop(model, controller, p, op=op, n_substeps=n_substeps)) for p in CONSTRAINED_POINTS
    }


# ----- cost and constraints ------------------------------------------------------------------------
def _lyapunov_cost(lin: dict[str, Any], wind_force: float, effort_weight: float) -> dict[str, float]:
    """The cost's terms from the linearisation (inf where the loop is unstable or keeps an offset)."""
    import scipy.linalg as sla

    A, B_d, Ca, T = lin["A"], lin["B_d"], lin["C_a"], lin["period"]
    axes = "xyz"
    names = [f"step_{a}" for a in axes]
    names += [f"wind_{a}" for a in axes] if wind_force > 0 else []
    names += [f"effort_{a}" for a in axes] if effort_weight > 0 else []
    terms = dict.fromkeys(names, math.inf)
    if not np.all(np.isfinite(A)) or float(np.max(np.abs(np.linalg.eigvals(A)))) >= 1.0 - 1e-12:
        return terms
    n = A.shape[0]
    P = sla.solve_discrete_lyapunov(A.T, lin["Q_p"])  # A' P A - P + Q_p = 0 (sum over every period)
    # the acceleration setpoint is computed when the outer loops run and held over their period
    Pa = sla.solve_discrete_lyapunov(A.T, lin["ratio"] * Ca.T @ Ca) if effort_weight > 0 else None
    for i, a in enumerate(axes):
        starts = [-np.eye(n)[i]]  # a unit step of the reference: the position 1 m short of it
        terms[f"step_{a}"] = float(T * P[i, i])
        if wind_force > 0:
            xss = np.linalg.solve(np.eye(n) - A, B_d[:, i] * wind_force)
            offset = float(np.max(np.abs(xss[0:3])))
            terms[f"wind_{a}"] = math.inf if offset > 1e-9 else float(T * xss @ P @ xss)
            starts.append(-xss)
        if Pa is not None:
            terms[f"effort_{a}"] = float(effort_weight * T * sum(e @ Pa @ e for e in starts))
    return terms


def cascade_cost(
    model: QuadModel,
    controller: CascadeController,
    *,
    wind_force: float | None = None,
    effort_weight: float = 0.0,
    op: OperatingPoint | None = None,
    n_substeps: int = 1,
) -> dict[str, float]:
    """The tuning cost of a cascade [m^2 s] and its terms (see the module docstring).

    Parameters
    ----------
    wind_force : float, optional
        The wind-force step [N] of the disturbance terms (default a tenth of the weight, ``0.1 m g``;
        0 drops them).
    effort_weight : float
        Weight [s^4] of the effort terms: the integral of the squared acceleration setpoint
        [m^2 / s^3] (its deviation from the final value) over the same steps (0, none, by default
        here; :func:`tune_cascade` uses :data:`CASCADE_EFFORT_WEIGHT`).

    Returns
    -------
    dict
        ``step_x``, ``step_y``, ``step_z`` (unit reference steps), ``wind_x`` .. (force steps),
        ``effort_x`` .. (with an effort weight) and their sum ``total``; inf where the closed loop is unstable
        (or, for a force step, keeps an offset).

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> m = build_model()
    >>> J = cascade_cost(m, cascade_controller(m.params))
    >>> sorted(J), bool(0 < J["step_z"] < J["step_x"])
    (['step_x', 'step_y', 'step_z', 'total', 'wind_x', 'wind_y', 'wind_z'], True)
    """
    wind = _wind(model, wind_force)
    effort_weight = as_nonnegative("effort_weight", effort_weight, "s^4")
    op = _check_inputs(model, controller, op)
    n_substeps = as_int("n_substeps", n_substeps, minimum=1)
    terms = _lyapunov_cost(_linear(model, controller, op, n_substeps), wind, effort_weight)
    terms["total"] = float(sum(terms.values()))
    return terms


def _wind(model: QuadModel, wind_force: float | None) -> float:
    if wind_force is None:
        return 0.1 * model.params.mass * model.params.gravity
    return as_nonnegative("wind_force", wind_force, "N")


def _figures(lm: LoopMargins) -> dict[str, float]:
    lower, upper = lm.gain_margin
    return {
        "upper_gain_margin": float(upper) if lm.stable else 0.0,
        "lower_gain_margin": float(lower) if lm.stable else math.inf,
        "phase_margin": float(lm.phase_margin) if lm.stable else 0.0,
        "delay_margin": float(lm.delay_margin) if lm.stable else 0.0,
        "ms": float(lm.ms) if lm.stable else math.inf,
        "disk_margin": float(lm.disk.alpha) if lm.stable else 0.0,
    }


def cascade_constraint_values(margins: dict[str, LoopMargins], bounds: CascadeBounds) -> dict[str, dict[str, Any]]:
    """Each constraint's value at each break point: ``"<kind>/<point>": {"value", "bound", "sense",
    "active", "satisfied"}`` (a loop whose closed loop is unstable meets none).

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> m = build_model()
    >>> v = cascade_constraint_values(outer_margins(m, cascade_controller(m.params)), CascadeBounds())
    >>> len(v), all(c["satisfied"] for c in v.values())
    (24, True)
    """
    if not isinstance(bounds, CascadeBounds):
        raise ParameterError(f"bounds must be CascadeBounds, got {type(bounds).__name__}")
    out: dict[str, dict[str, Any]] = {}
    for point, lm in margins.items():
        fig = _figures(lm)
        for kind, bound, sense in bounds.constraints():
            value = fig[kind]
            slack = value - bound if sense == ">=" else bound - value
            scale = max(abs(bound), 1e-12)
            out[f"{kind}/{point}"] = {
                "value": value,
                "bound": bound,
                "sense": sense,
                "active": bool(math.isfinite(slack) and abs(slack) <= ACTIVE_TOL * scale),
                "satisfied": bool(slack >= 0.0),
            }
    return out


def _slacks(values: dict[str, dict[str, Any]]) -> np.ndarray:
    """Normalised slacks (>= 0 when met) for COBYLA: logarithmic ratios, the phase margin relative."""
    out = []
    for name, c in values.items():
        v, b = c["value"], c["bound"]
        if name.startswith("phase_margin"):
            s = (v - b) / b
        elif c["sense"] == ">=":
            s = math.log(v / b) if v > 0 else -math.inf
        else:
            s = math.log(b / v) if v > 0 else math.inf
        out.append(float(np.clip(s, -_CAP, _CAP)) if not math.isnan(s) else -_CAP)
    return np.array(out)


# ----- the variables -------------------------------------------------------------------------------
def _variables(loops: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(f"{g}.{a}" for loop in loops for g in OUTER_LOOPS[loop] for a in ("xy", "z"))


def _gains_of(start: CascadeGains, names: tuple[str, ...], values: dict[str, float]) -> CascadeGains:
    changes: dict[str, dict[str, float]] = {}
    for n in names:
        g, a = n.split(".")
        changes.setdefault(g, dict(zip(("xy", "z"), getattr(start, g), strict=True)))[a] = values[n]
    return start.replace(**changes)


def _value_of(gains: CascadeGains, name: str) -> float:
    g, a = name.split(".")
    return float(getattr(getattr(gains, g), a))


# ----- the result ----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CascadeTuning:
    """What :func:`tune_cascade` found.

    Attributes
    ----------
    gains : CascadeGains
        The tuned gains (every field not tuned as the start's).
    start : CascadeGains
        The starting gains.
    tuned : dict of str to float
        The tuned variables by name (``"vel_p.xy"``).
    cost, cost_start : float
        The cost [m^2 s] at the tuned and at the starting gains (:func:`cascade_cost`'s ``total``).
    cost_terms, cost_terms_start : dict
        Its terms at both.
    constraints : dict
        ``"<kind>/<point>": {"value", "bound", "sense", "active", "satisfied"}`` at the tuned gains,
        recomputed by the margin engine (:func:`cascade_constraint_values`).
    constraints_start : dict
        The same at the starting gains.
    history : list of dict
        One entry per evaluation: ``evaluation``, ``cost``, ``feasible``, ``best`` (the best feasible
        cost so far), ``worst_slack`` (the smallest normalised slack), ``seconds``, ``gains``.
    iterations : int
        The evaluations COBYLA asked for, over all starts (the start's own evaluation not counted).
    evaluations : int
        Evaluations of the cost and the constraints (each one linearisation and one margin analysis
        per break point).
    status : str
        One of :data:`CASCADE_TUNING_STATUS`.
    seconds : float
        Wall time [s].
    settings : dict
        What was tuned and how.
    """

    gains: CascadeGains
    start: CascadeGains
    tuned: dict
    cost: float
    cost_start: float
    cost_terms: dict
    cost_terms_start: dict
    constraints: dict
    constraints_start: dict = field(repr=False)
    history: list = field(repr=False)
    iterations: int = 0
    evaluations: int = 0
    status: str = "converged"
    seconds: float = 0.0
    settings: dict = field(default_factory=dict, repr=False)

    def table(self) -> dict[str, Any]:
        """The tuned gains as the ``[cascade]`` table (every field)."""
        return self.gains.to_dict()

    def to_toml(self) -> str:
        """A TOML file with the one ``[cascade]`` table (what ``--cascade FILE`` reads)."""
        import tomli_w

        head = (
            "# symquad tune --controller cascade: the outer loops tuned "
            f"({', '.join(self.settings.get('loops', ()))}), cost {self.cost:.6g} m^2 s "
            f"(start {self.cost_start:.6g})\n"
        )
        return head + tomli_w.dumps({"cascade": self.table()})

    def save_toml(self, path: Any) -> Path:
        """Write :meth:`to_toml` (atomically)."""
        return atomic_write(path, self.to_toml())

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (infinities as None)."""
        return jsonable(
            {
                "gains": self.table(),
                "tuned": self.tuned,
                "start": {n: _value_of(self.start, n) for n in self.tuned},
                "cost": self.cost,
                "cost_start": self.cost_start,
                "cost_terms": self.cost_terms,
                "cost_terms_start": self.cost_terms_start,
                "constraints": self.constraints,
                "constraints_start": self.constraints_start,
                "iterations": self.iterations,
                "evaluations": self.evaluations,
                "status": self.status,
                "status_means": CASCADE_TUNING_STATUS.get(self.status, ""),
                "seconds": self.seconds,
                "settings": self.settings,
                "history": self.history,
            }
        )

    def summary(self) -> str:
        """A text summary (what ``symquad tune --controller cascade`` prints)."""
        lines = [f"tuned the cascade's outer loops ({', '.join(self.settings['loops'])}), inner loops fixed:"]
        for n, v in self.tuned.items():
            lines.append(f"  {n:<10} {v:<12.6g} (start {_value_of(self.start, n):.6g})")
        change = 100.0 * (self.cost / self.cost_start - 1.0) if self.cost_start > 0 else 0.0
        lines.append(f"optimiser: {self.status} ({CASCADE_TUNING_STATUS.get(self.status, '')})")
        lines.append(
            f"cost {self.cost:.6g} m^2 s (start {self.cost_start:.6g}; {change:+.1f} %): squared position error "
            f"of unit reference steps and {self.settings['wind_force']:.3g} N wind-force steps, x, y, z, plus "
            f"{self.settings['effort_weight']:g} s^4 times the squared acceleration setpoint"
        )
        missed = [k for k, c in self.constraints.items() if not c["satisfied"]]
        lines.append(
            f"constraints: all {len(self.constraints)} met"
            if not missed
            else f"constraints: {len(missed)} of {len(self.constraints)} NOT met ({', '.join(missed)})"
        )
        for name, c in self.constraints.items():
            state = "ACTIVE" if c["active"] else ("ok" if c["satisfied"] else "VIOLATED")
            lines.append(f"  {name:<32} {c['value']:<12.6g} {c['sense']} {c['bound']:<8.4g} {state}")
        lines.append(f"iterations {self.iterations}, evaluations {self.evaluations}, {self.seconds:.2f} s")
        return "\n".join(lines)


# ----- tune ----------------------------------------------------------------------------------------
class _Stagnated(Exception):
    pass


class _Problem:
    """The cost and the constraints of the scaled variables, each point evaluated once."""

    def __init__(self, model, controller, names, bounds, wind, effort, op, n_substeps, log_names):
        self.model, self.controller, self.names, self.bounds = model, controller, names, bounds
        self.wind, self.effort, self.op, self.n_substeps, self.log_names = wind, effort, op, n_substeps, log_names
        self.start = controller.gains
        self.cache: dict[bytes, dict[str, Any]] = {}
        self.history: list[dict[str, Any]] = []
        self.t0 = time.perf_counter()
        self.best: dict[str, Any] | None = None
        self.run_start = 0

    def values(self, u: np.ndarray) -> dict[str, float]:
        out = {}
        for n, ui in zip(self.names, u, strict=True):
            out[n] = _value_of(self.start, n) * math.exp(ui) if n in self.log_names else max(D_SCALE * ui, 0.0)
        return out

    def evaluate(self, u: np.ndarray) -> dict[str, Any]:
        key = np.asarray(u, dtype=float).tobytes()
        if key in self.cache:
            return self.cache[key]
        vals = self.values(np.asarray(u, dtype=float))
        gains = _gains_of(self.start, self.names, vals)
        ctl = self.controller.replace(gains=gains)
        lin = _linear(self.model, ctl, self.op, self.n_substeps)
        terms = _lyapunov_cost(lin, self.wind, self.effort)
        total = float(sum(terms.values()))
        terms["total"] = total
        cons = cascade_constraint_values(_outer_margins(self.model, ctl, self.op, self.n_substeps), self.bounds)
        slack = _slacks(cons)
        feasible = math.isfinite(total) and all(c["satisfied"] for c in cons.values())
        entry = {"u": np.array(u, dtype=float), "gains": gains, "terms": terms, "constraints": cons, "slack": slack}
        entry["cost"], entry["feasible"] = total, feasible
        if feasible and (self.best is None or total < self.best["cost"]):
            self.best = entry
        self.cache[key] = entry
        self.history.append(
            {
                "evaluation": len(self.history),
                "cost": total,
                "feasible": feasible,
                "best": None if self.best is None else self.best["cost"],
                "worst_slack": float(slack.min()) if slack.size else 0.0,
                "seconds": time.perf_counter() - self.t0,
                "gains": vals,
            }
        )
        return entry

    def stagnated(self, since: int) -> bool:
        rtol, patience = STAGNATION
        h = self.history[since:]
        if len(h) <= patience or h[-1]["best"] is None:
            return False
        before = h[-1 - patience]["best"]
        return before is not None and before - h[-1]["best"] <= rtol * abs(h[-1]["best"])

    def fun(self, u: np.ndarray) -> float:
        if self.stagnated(self.run_start):
            raise _Stagnated
        c = self.evaluate(u)["cost"]
        return float(math.log(c)) if math.isfinite(c) and c > 0 else math.log(_BAD_COST)

    def cons(self, u: np.ndarray) -> np.ndarray:
        return self.evaluate(u)["slack"]


def tune_cascade(
    model: QuadModel,
    controller: CascadeController,
    *,
    loops: Any = ("position", "velocity"),
    constraints: CascadeBounds | None = None,
    wind_force: float | None = None,
    effort_weight: float | None = None,
    gain_range: float = 20.0,
    max_vel_d: float = 1.0,
    max_iter: int = 300,
    tol: float = 1e-2,
    restarts: int = 0,
    seed: int = 0,
    op: OperatingPoint | None = None,
    n_substeps: int = 1,
) -> CascadeTuning:
    """Tune the cascade's outer loops (position, velocity) with the inner loops fixed, under margins.

    Parameters
    ----------
    model : QuadModel
        The plant.
    controller : CascadeController
        The cascade to start from (loop-gain factors 1; any ``outer_ratio``); its inner gains, limits,
        period and reference are kept.
    loops : sequence of str
        Which of :data:`OUTER_LOOPS` to tune: ``"position"`` (``pos_p``), ``"velocity"`` (``vel_p``,
        ``vel_i``, ``vel_d``), each per axis group ``xy`` and ``z``.
    constraints : CascadeBounds, optional
        Margin requirements at every break point of :data:`CONSTRAINED_POINTS` (``CascadeBounds()``
        by default).
    wind_force : float, optional
        The wind-force step of the cost [N] (:func:`cascade_cost`; default ``0.1 m g``).
    effort_weight : float, optional
        Weight of the acceleration-setpoint terms [s^4] (default :data:`CASCADE_EFFORT_WEIGHT`).
    gain_range : float
        Each positive gain stays within ``[start / gain_range, start * gain_range]`` (> 1).
    max_vel_d : float
        ``vel_d`` stays within ``[0, max_vel_d]``.
    max_iter : int
        COBYLA's evaluation limit per start.
    tol : float
        COBYLA's final trust-region radius in the scaled variables (1e-2: the gains to about 1 %).
    restarts : int
        Further starts, drawn (``seed``) around the best point found.
    seed : int
        Seed of the restarts.
    op : OperatingPoint, optional
        The hover to linearise at.
    n_substeps : int
        RK4 plant steps per period.

    Returns
    -------
    CascadeTuning

    Raises
    ------
    ParameterError
        On a bad argument, naming it.
    SymquadError
        If no evaluated gains meet every constraint.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.cascade import cascade_controller
    >>> m = build_model()
    >>> res = tune_cascade(m, cascade_controller(m.params), loops=["position"], max_iter=20)
    >>> res.cost < res.cost_start, all(c["satisfied"] for c in res.constraints.values())
    (True, True)
    >>> res.gains.att_p == res.start.att_p and res.gains.vel_p == res.start.vel_p
    True
    """
    op = _check_inputs(model, controller, op)
    if isinstance(loops, str):
        loops = (loops,)
    if not isinstance(loops, (list, tuple)) or not loops:
        raise ParameterError(f"loops must name one or more of {', '.join(OUTER_LOOPS)}, got {loops!r}")
    loops = tuple(as_choice("loops", lp, tuple(OUTER_LOOPS)) for lp in loops)
    if len(set(loops)) != len(loops):
        raise ParameterError(f"loops names a loop twice: {list(loops)}")
    loops = tuple(lp for lp in OUTER_LOOPS if lp in loops)
    bounds = CascadeBounds() if constraints is None else constraints
    if not isinstance(bounds, CascadeBounds):
        raise ParameterError(f"constraints must be CascadeBounds, got {type(bounds).__name__}")
    wind = _wind(model, wind_force)
    effort = CASCADE_EFFORT_WEIGHT if effort_weight is None else as_nonnegative("effort_weight", effort_weight, "s^4")
    gain_range = as_float("gain_range", gain_range)
    if not gain_range > 1 or not math.isfinite(gain_range):
        raise ParameterError(f"gain_range must be a finite number > 1, got {gain_range!r}")
    max_vel_d = as_positive("max_vel_d", max_vel_d)
    max_iter = as_int("max_iter", max_iter, minimum=1, maximum=100_000)
    tol = as_positive("tol", tol)
    restarts = as_int("restarts", restarts, minimum=0, maximum=100)
    seed = as_int("seed", seed, minimum=0)
    n_substeps = as_int("n_substeps", n_substeps, minimum=1)
    names = _variables(loops)
    start = controller.gains
    log_names = {n for n in names if not n.startswith("vel_d")}
    for n in names:
        v = _value_of(start, n)
        if n.startswith("vel_d") and v > max_vel_d:
            raise ParameterError(f"the starting {n} = {v:g} exceeds max_vel_d = {max_vel_d:g}")
        if n in log_names and not v > 0:
            raise ParameterError(f"the starting {n} must be > 0 to be tuned, got {v!r}")
    lb = np.array([-math.log(gain_range) if n in log_names else 0.0 for n in names])
    ub = np.array([math.log(gain_range) if n in log_names else max_vel_d / D_SCALE for n in names])
    u0 = np.array([0.0 if n in log_names else _value_of(start, n) / D_SCALE for n in names])
    problem = _Problem(model, controller, names, bounds, wind, effort, op, n_substeps, log_names)
    from scipy.optimize import Bounds, minimize

    t0 = time.perf_counter()
    first = problem.evaluate(u0)
    iterations, statuses = 0, []
    rng = np.random.default_rng(seed)
    starts = [u0]
    for run in range(restarts + 1):
        if run:
            centre = problem.best["u"] if problem.best is not None else u0
            starts.append(np.clip(centre + rng.normal(0.0, 0.5, len(names)), lb, ub))
        problem.run_start = len(problem.history)
        try:
            res = minimize(
                problem.fun,
                starts[-1],
                method="COBYLA",
                bounds=Bounds(lb, ub),
                constraints=[{"type": "ineq", "fun": problem.cons}],
                options={"maxiter": max_iter, "rhobeg": 0.5, "tol": tol},
            )
        except _Stagnated:
            statuses.append("stagnated")
        else:
            statuses.append("converged" if res.success else "max_iter")
            problem.evaluate(np.clip(np.asarray(res.x, dtype=float), lb, ub))
        iterations += len(problem.history) - problem.run_start
    seconds = time.perf_counter() - t0
    best = problem.best
    if best is None:
        worst = sorted(first["constraints"].items(), key=lambda kv: kv[1]["satisfied"])[:3]
        shown = "; ".join(f"{k} = {v['value']:.4g} ({v['sense']} {v['bound']:.4g})" for k, v in worst)
        raise SymquadError(
            f"no outer-loop gains evaluated meet every margin bound (at the start: {shown}); relax the bounds "
            f"(e.g. --min-phase-margin, --min-delay-margin) or widen gain_range"
        )
    status = "start" if best is first else next(s for s in ("converged", "stagnated", "max_iter") if s in statuses)
    tuned = {n: _value_of(best["gains"], n) for n in names}
    settings = {
        "params": model.params.name,
        "loops": list(loops),
        "variables": list(names),
        "points": list(CONSTRAINED_POINTS),
        "bounds": bounds.to_dict(),
        "wind_force": wind,
        "effort_weight": effort,
        "gain_range": gain_range,
        "max_vel_d": max_vel_d,
        "max_iter": max_iter,
        "tol": tol,
        "restarts": restarts,
        "seed": seed,
        "period": controller.period,
        "outer_ratio": controller.outer_ratio,
        "n_substeps": n_substeps,
        "optimiser": "scipy COBYLA",
    }
    return CascadeTuning(
        gains=best["gains"],
        start=start,
        tuned=tuned,
        cost=best["cost"],
        cost_start=first["cost"],
        cost_terms=best["terms"],
        cost_terms_start=first["terms"],
        constraints=best["constraints"],
        constraints_start=first["constraints"],
        history=problem.history,
        iterations=iterations,
        evaluations=len(problem.history),
        status=status,
        seconds=seconds,
        settings=settings,
    )
