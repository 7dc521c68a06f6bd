"""PID gains tuned on the nonlinear flight: IPOPT with the exact gradient under margin constraints,
and the paper's finite-difference gradient descent as the baseline.

:func:`tune` minimises the tuning cost of :mod:`symquad.design.cost` (the mean over
seeded flights of the squared attitude error plus weighted rotor effort, rotor clamp active)
over the gains ``(Kd, Kp, Ki)``, shared by the three axes or one set per axis.

``method="exact"``
    IPOPT (``casadi.nlpsol``, limited-memory Hessian) with the cost's exact gradient
    (forward-mode AD through the flights) and the margin constraints of
    :mod:`symquad.design.constraints` as CasADi expressions of the gains. Gains are bounded
    (``gain_bounds``, positive). The sensitivity and disk-margin constraints are imposed on a
    frequency grid; after each solve the loop analysis recomputes the margins on its own dense
    grid and, where a peak slipped between grid points, its frequency joins the grid and IPOPT
    resumes from the solution (an exchange method) until every margin holds.
``method="finite-difference"``
    The published code's approach: plain gradient descent with central finite-difference
    gradients (``2 n`` cost evaluations each), an Armijo backtracking step, and projection onto
    the gain bounds and (by a small IPOPT solve, no flights) onto the margin constraints.

Both work on the gains scaled by the starting point (the paper's gains by default), so the
two see the same problem. Anti-windup: both differentiate the smooth model ``none``
(:data:`~symquad.design.cost.TUNING_ANTIWINDUP`); the result is also evaluated with the
strategy the design flies (``antiwindup``, default ``clamp``, :data:`EVALUATION_ANTIWINDUP`), on
the tuning flights and on a separate seeded validation set. :meth:`TuningResult.to_dict` is the ``tuned.json`` of
``symquad tune``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .._checks import as_bool, as_choice, as_float, as_int, as_positive
from .._io import atomic_write, jsonable
from .._limits import MAX_GAIN, MAX_SCENARIOS, MAX_STEPS, check_count, check_steps
from .._progress import status
from .._userfile import read_json
from ..analysis.margins import loop_margins
from ..control.gains import PIDGains, paper_gains
from ..control.pid import DEFAULT_PERIOD
from ..control.state_feedback import SF_ANTIWINDUP
from ..errors import ParameterError, SymquadError
from ..model import presets
from ..model.axes import AXIS_NAMES
from ..model.equations import build_model
from ..model.params import QuadParams
from ..sim.scenarios import make_scenario
from .constraints import MarginBounds, margin_constraints, margin_values, nyquist_grid, sampled_attitude_loops
from .cost import (
    DEFAULT_EFFORT_WEIGHT,
    TUNING_ANTIWINDUP,
    TuningCost,
    fly_case,
    gains_from_vector,
    gains_vector,
    scenario_case,
    tuning_cases,
    tuning_cost,
)

__all__ = [
    "tune",
    "explain_status",
    "OPTIMISER_STATUS",
    "TuningResult",
    "load_tuned",
    "compare_flights",
    "format_result",
    "METHODS",
    "DEFAULT_GAIN_BOUNDS",
    "EVALUATION_ANTIWINDUP",
]

#: Optimisers of :func:`tune`.
METHODS: tuple[str, ...] = ("exact", "finite-difference")
#: Default bounds of every gain ``(lo, hi)``.
DEFAULT_GAIN_BOUNDS: tuple[float, float] = (0.01, 100.0)
#: The anti-windup the tuned design is evaluated with (conditional integration: the real
#: strategy closest to the smooth model the tuner differentiates).
EVALUATION_ANTIWINDUP = "clamp"
_FD_STEP = 1e-5  # central-difference step in the scaled gains
_MAX_EXCHANGE = 5
PRINT_LEVEL = 0
#: Stop IPOPT when the best cost improved by less than this (relative) over that many iterations.
STAGNATION = (1e-6, 10)
#: What the optimiser's final status means, in one plain line (IPOPT's return statuses, the
#: stagnation stop of :data:`STAGNATION`, the finite-difference descent's); see :func:`explain_status`.
OPTIMISER_STATUS: dict[str, str] = {
    "Solve_Succeeded": "converged: IPOPT met its optimality and feasibility tolerances",
    "Solved_To_Acceptable_Level": "nearly converged: IPOPT met its looser 'acceptable' tolerances",
    "Stagnated": (
        "stopped on purpose: 10 feasible iterations in a row improved the best cost by less than 1e-6 "
        "(relative); the rotor clamp's kinks keep IPOPT from meeting its tolerance, so the best feasible "
        "iterate is reported: a local optimum to that precision"
    ),
    "User_Requested_Stop": "stopped on purpose (the stagnation stop): the best feasible iterate is reported",
    "Maximum_Iterations_Exceeded": "not converged: IPOPT ran out of iterations; the best feasible iterate is reported",
    "Maximum_CpuTime_Exceeded": "not converged: IPOPT ran out of time; the best feasible iterate is reported",
    "Infeasible_Problem_Detected": "IPOPT found the margin bounds infeasible: no gains meet them all",
    "Search_Direction_Becomes_Too_Small": "converged as far as IPOPT can step: the search direction vanished",
    "Restoration_Failed": "not converged: IPOPT could not restore feasibility; the best feasible iterate is reported",
    "Error_In_Step_Computation": "not converged: IPOPT's step computation failed",
    "Invalid_Number_Detected": "failed: a cost or gradient was not finite (a flight blew up)",
    "converged": "converged: the finite-difference descent's step fell below its tolerance",
    "max_iter": "not converged: the finite-difference descent ran out of iterations",
}


# ----- the objective as the optimisers see it -------------------------------------------------
class _Objective:
    """The cost of the scaled gains ``u = g / scale``, with a cache and a convergence history."""

    def __init__(self, cost: TuningCost, scale: np.ndarray, eager_gradient: bool = False):
        self.cost, self.scale, self.eager = cost, scale, eager_gradient
        self.t0 = time.perf_counter()
        self._cache: dict[bytes, list] = {}
        self.history: list[dict[str, Any]] = []

    def _entry(self, u: np.ndarray) -> list:
        key = np.asarray(u, dtype=float).tobytes()
        if key not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = [None, None]
        return self._cache[key]

    def value(self, u: np.ndarray) -> float:
        e = self._entry(u)
        if e[0] is None and self.eager:  # IPOPT asks for the gradient of almost every point it tries
            self.gradient(u)
        elif e[0] is None:
            e[0] = self.cost.value(u * self.scale)
        return e[0]

    def gradient(self, u: np.ndarray) -> np.ndarray:
        e = self._entry(u)
        if e[1] is None:
            e[0], g = self.cost.value_and_gradient(u * self.scale)
            e[1] = g * self.scale
            self.record(u, e[0])
        return e[1]

    def fd_gradient(self, u: np.ndarray, h: float = _FD_STEP) -> np.ndarray:
        eye = np.eye(len(u))
        return np.array(
            [
                (self.cost.value((u + h * eye[j]) * self.scale) - self.cost.value((u - h * eye[j]) * self.scale))
                / (2 * h)
                for j in range(len(u))
            ]
        )

    def record(self, u: np.ndarray, J: float) -> None:
        best = (
            min([h["best"] for h in self.history] + [J])
            if np.isfinite(J)
            else min([h["best"] for h in self.history], default=math.inf)
        )
        self.history.append(
            {
                "iteration": len(self.history),
                "cost": float(J),
                "best": float(best),
                "flights": self.cost.flights,
                "evaluations": self.cost.evaluations + self.cost.gradient_evaluations,
                "seconds": time.perf_counter() - self.t0,
                "gains": (u * self.scale).tolist(),
            }
        )


class _GradientCallback(ca.Callback):
    def __init__(self, name: str, objective: _Objective, n: int, opts: dict):
        ca.Callback.__init__(self)
        self.objective, self.n = objective, n
        self.construct(name, opts)

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1) if i == 0 else ca.Sparsity.dense(1, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, self.n)

    def eval(self, arg):
        g = self.objective.gradient(np.array(arg[0]).ravel())
        return [ca.DM(g[None, :]) if np.all(np.isfinite(g)) else ca.DM.nan(1, self.n)]


class _Stagnation(ca.Callback):
    """IPOPT's iteration callback: stop once ``patience`` feasible iterates brought no improvement of
    the best feasible objective beyond ``rtol`` (relative). The rotor clamp leaves kinks in the cost
    (derivative jumps of about 1 % some 1e-4 apart in the gains), so near the optimum a smooth
    optimiser dithers instead of meeting its tolerance; :func:`_best_feasible` then returns the best
    iterate, not the last."""

    def __init__(self, nx: int, ng: int, rtol: float, patience: int):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.rtol, self.patience = nx, ng, rtol, patience
        self.seen: list[float] = []
        self.construct("stagnation", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.dense(1)
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        names = ca.nlpsol_out()
        f = float(arg[names.index("f")])
        g = np.array(arg[names.index("g")]).ravel()
        if g.size and float(g.min()) < -1e-9:  # an infeasible iterate says nothing about convergence
            return [0]
        self.seen.append(f)
        if len(self.seen) <= self.patience:
            return [0]
        best_before, best = min(self.seen[: -self.patience]), min(self.seen)
        return [1 if best_before - best <= self.rtol * abs(best) else 0]


class _CostCallback(ca.Callback):
    """The cost as a CasADi Function of the scaled gains, its Jacobian the exact gradient."""

    def __init__(self, objective: _Objective, n: int):
        ca.Callback.__init__(self)
        self.objective, self.n = objective, n
        self.construct("tuning_cost", {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def eval(self, arg):
        return [self.objective.value(np.array(arg[0]).ravel())]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _GradientCallback(name, self.objective, self.n, opts)  # CasADi keeps no reference
        return self._jac


# ----- constraints -----------------------------------------------------------------------------
def _axis_gains(u, scale: np.ndarray, shared: bool) -> dict[str, Any]:
    if isinstance(u, (ca.SX, ca.MX)):
        g = u * ca.DM(scale)
        return {a: g[0:3] if shared else g[3 * i : 3 * i + 3] for i, a in enumerate(AXIS_NAMES)}
    g = np.asarray(u, dtype=float) * scale  # the packed vector (kd, kp, ki per axis) as named gains
    return {a: PIDGains.from_vector(g[0:3] if shared else g[3 * i : 3 * i + 3]) for i, a in enumerate(AXIS_NAMES)}


def _distinct_axes(loops: dict, shared: bool) -> list[str]:
    """With shared gains, axes whose sampled loops coincide give identical constraints: keep one."""
    if not shared:
        return list(AXIS_NAMES)
    keep: list[str] = []
    for a in AXIS_NAMES:
        la = loops[a]
        if not any(
            np.allclose(la.Ad, loops[b].Ad, rtol=1e-12, atol=0)
            and np.allclose(la.inertia * la.Bd, loops[b].inertia * loops[b].Bd, rtol=1e-12, atol=0)
            for b in keep
        ):
            keep.append(a)
    return keep


def _constraint_function(
    loops, bounds: MarginBounds, scale: np.ndarray, shared: bool, axes: list[str], omega: np.ndarray
) -> ca.Function:
    u = ca.SX.sym("u", len(scale))
    gains = _axis_gains(u, scale, shared)
    cons = margin_constraints(loops, bounds, {a: gains[a] for a in axes}, omega)
    return ca.Function("margins", [u], [ca.vertcat(*[c.expr for c in cons]) if cons else ca.DM.zeros(0, 1)])


def _missed_peaks(loops, bounds: MarginBounds, gains: dict[str, Any], axes: list[str]) -> list[float]:
    """Frequencies where the loop analysis finds a grid constraint violated (peaks between grid points)."""
    out = []
    for a in axes:
        lm = loop_margins(loops[a].loop(gains[a]))
        if bounds.max_ms is not None and lm.ms > bounds.max_ms * (1 + 1e-9):
            out.append(lm.w_ms)
        if bounds.min_disk_margin is not None and lm.disk.alpha < bounds.min_disk_margin * (1 - 1e-9):
            out.append(lm.disk.omega)
    return [w for w in out if np.isfinite(w) and w > 0]


# ----- the two optimisers ------------------------------------------------------------------------
def _solve_exact(objective: _Objective, loops, bounds, scale, shared, axes, lbx, ubx, u0, tol, max_iter):
    omega = nyquist_grid(loops[AXIS_NAMES[0]].period)
    f = _CostCallback(objective, len(u0))
    x = ca.MX.sym("u", len(u0))
    opts = {
        "ipopt.hessian_approximation": "limited-memory",
        "ipopt.tol": tol,
        "ipopt.max_iter": max_iter,
        "ipopt.constr_viol_tol": 1e-10,
        "ipopt.print_level": PRINT_LEVEL,
        "ipopt.sb": "yes",
        "print_time": False,
        "iteration_callback_ignore_errors": False,
    }
    u, iterations, statuses = np.array(u0, dtype=float), 0, []
    for _ in range(_MAX_EXCHANGE):
        cfun = _constraint_function(loops, bounds, scale, shared, axes, omega)
        stop = _Stagnation(len(u0), cfun.numel_out(0), STAGNATION[0], STAGNATION[1])
        solver = ca.nlpsol("tune", "ipopt", {"x": x, "f": f(x), "g": cfun(x)}, {**opts, "iteration_callback": stop})
        first = len(objective.history)
        sol = solver(x0=u, lbx=lbx, ubx=ubx, lbg=0, ubg=np.inf)
        st = solver.stats()
        iterations += int(st.get("iter_count", 0))
        statuses.append(
            "Stagnated" if st.get("return_status") == "User_Requested_Stop" else st.get("return_status", "unknown")
        )
        u = _best_feasible(objective, cfun, np.array(sol["x"]).ravel(), objective.history[first:], lbx, ubx)
        missed = _missed_peaks(loops, bounds, _axis_gains(u, scale, shared), axes)
        if not missed:
            break
        omega = np.unique(np.concatenate([omega, missed]))
    return u, iterations, statuses[-1]


def _best_feasible(objective: _Objective, cfun: ca.Function, u_last: np.ndarray, history: list, lbx, ubx):
    """The lowest-cost point among IPOPT's final one and its iterates that meets every constraint."""
    best, J_best = u_last, objective.value(u_last)
    for h in history:
        u = np.asarray(h["gains"]) / objective.scale
        ok = (
            np.all(u >= lbx - 1e-12)
            and np.all(u <= ubx + 1e-12)
            and (cfun.numel_out(0) == 0 or float(np.min(np.array(cfun(u)))) >= -1e-12)
        )
        if ok and np.isfinite(h["cost"]) and h["cost"] < J_best:
            best, J_best = u, h["cost"]
    return best


def _projector(loops, bounds, scale, shared, axes, lbx, ubx):
    """Projection onto the gain bounds and the margin constraints (IPOPT on a tiny NLP, no flights)."""
    cfun = _constraint_function(loops, bounds, scale, shared, axes, nyquist_grid(loops[AXIS_NAMES[0]].period))
    u, y = ca.SX.sym("u", len(scale)), ca.SX.sym("y", len(scale))
    solver = ca.nlpsol(
        "project",
        "ipopt",
        {"x": u, "p": y, "f": ca.sumsqr(u - y), "g": cfun(u)},
        {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "ipopt.tol": 1e-12,
            "ipopt.constr_viol_tol": 1e-12,
        },
    )

    def project(v: np.ndarray) -> np.ndarray:
        w = np.clip(v, lbx, ubx)
        if cfun.numel_out(0) == 0 or float(np.min(np.array(cfun(w)))) >= 0:
            return w
        return np.clip(np.array(solver(x0=w, p=v, lbx=lbx, ubx=ubx, lbg=0, ubg=np.inf)["x"]).ravel(), lbx, ubx)

    return project


def _descend_fd(objective: _Objective, project, u0, max_iter: int, tol: float):
    """Projected gradient descent with central differences and Armijo backtracking."""
    u = project(np.array(u0, dtype=float))
    J = objective.value(u)
    objective.record(u, J)
    step, iterations = None, 0
    while iterations < max_iter:
        iterations += 1
        g = objective.fd_gradient(u)
        if step is None:
            step = 0.1 / max(float(np.max(np.abs(g))), 1e-12)
        alpha, moved = 2.0 * step, False
        for _ in range(40):
            v = project(u - alpha * g)
            Jv = objective.value(v)
            if np.isfinite(Jv) and Jv <= J + 1e-4 * float(g @ (v - u)):
                moved = True
                break
            alpha *= 0.5
        if not moved:
            break
        du = float(np.max(np.abs(v - u)))
        dJ = J - Jv
        u, J, step = v, Jv, alpha
        objective.record(u, J)
        if du <= tol or dJ <= 1e-12 * abs(J):
            break
    return u, iterations, "converged" if iterations < max_iter else "max_iter"


# ----- the result ----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TuningResult:
    """What :func:`tune` found.

    Attributes
    ----------
    gains : PIDGains or dict of str to PIDGains
        The tuned gains: one set (``shared``) or ``{"roll", "pitch", "yaw"}``.
    shared : bool
    method : str
    cost, cost_paper_gains : float
        The tuning cost [rad^2 s] (smooth model) at the tuned and at the paper's gains.
    constraints : dict
        ``"<kind>/<axis>": {"value", "bound", "active", "satisfied"}``, recomputed by the loop
        analysis (:func:`symquad.design.constraints.margin_values`).
    iterations : int
        Optimiser iterations.
    evaluations : int
        Cost evaluations (each flies every case once; a cost-and-gradient evaluation counts once).
    flights : int
        Flights simulated by the optimiser (cases times evaluations).
    gradient_flights : int
        Of those, flights that carried the sensitivities (``exact`` only).
    seconds : float
        Wall time of the optimisation [s].
    gradient_check : dict
        ``max_rel_error`` of the exact gradient against central differences of the cost at
        the starting gains (largest component error over the largest component).
    evaluation : dict
        The tuned and the paper's gains flown with the design's anti-windup: cost on the tuning
        and the validation flights, and the validation cost of the smooth model.
    history : list of dict
        One entry per iteration: ``cost``, ``best``, ``flights``, ``evaluations``, ``seconds``, ``gains``.
    status : str
        The optimiser's final status.
    settings : dict
        What was tuned on (preset, cases, weights, bounds).
    """

    gains: Any
    shared: bool
    method: str
    cost: float
    cost_paper_gains: float
    constraints: dict
    iterations: int
    evaluations: int
    flights: int
    gradient_flights: int
    seconds: float
    gradient_check: dict
    evaluation: dict
    history: list = field(repr=False)
    status: str
    settings: dict = field(repr=False)

    def gains_dict(self) -> dict:
        """The gains in the JSON form: ``{"kd", "kp", "ki"}`` or per axis."""
        if self.shared:
            return self.gains.as_dict()
        return {a: g.as_dict() for a, g in self.gains.items()}

    def to_dict(self) -> dict:
        """The ``tuned.json`` form."""
        cons = {
            k: {"value": v["value"], "bound": v["bound"], "active": v["active"], "satisfied": v["satisfied"]}
            for k, v in self.constraints.items()
        }
        return {
            "gains": self.gains_dict(),
            "shared_gains": self.shared,
            "method": self.method,
            "cost": self.cost,
            "cost_paper_gains": self.cost_paper_gains,
            "constraints": cons,
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "flights": self.flights,
            "gradient_flights": self.gradient_flights,
            "seconds": self.seconds,
            "gradient_check": self.gradient_check,
            "evaluation": self.evaluation,
            "status": self.status,
            "status_means": OPTIMISER_STATUS.get(self.status, ""),
            "settings": self.settings,
            "history": self.history,
        }

    def save_json(self, path) -> Path:
        """Write :meth:`to_dict` as JSON (atomically)."""
        return atomic_write(path, json.dumps(jsonable(self.to_dict()), indent=2) + "\n")


def load_tuned(path) -> tuple[Any, bool]:
    """The gains of a ``tuned.json``: ``(gains, shared)``, gains a PIDGains or a per-axis dict.

    The file is read as every user file is (:mod:`symquad._userfile`: a regular file of at most
    16 MiB, strict UTF-8, JSON nested at most 64 deep, no key twice); each gain must be a finite
    number in ``[0, MAX_GAIN]`` (:mod:`symquad._limits`), named in the message (``gains.roll.kd``).

    Raises
    ------
    ParameterError
        If the file cannot be read or parsed, or has no valid ``gains`` entry.
    """
    data = read_json(path, what="gains file")
    label = f"gains file {str(Path(path).expanduser())!r}"
    g = data.get("gains") if isinstance(data, dict) else None
    if isinstance(g, dict) and set(g) == set(AXIS_NAMES):
        return {a: _tuned_gains(g[a], f"gains.{a}", label) for a in AXIS_NAMES}, False
    if isinstance(g, dict):
        return _tuned_gains(g, "gains", label), True
    shown = type(g).__name__ if not isinstance(g, (int, float, str, type(None))) else repr(g)[:80]
    raise ParameterError(f'{label} needs "gains": {{"kd", "kp", "ki"}} or one per axis (roll, pitch, yaw), got {shown}')


def _tuned_gains(value: Any, name: str, label: str) -> PIDGains:
    """One set of gains of a tuned file: the keys kd, kp, ki, each a number in [0, MAX_GAIN]."""
    if not isinstance(value, dict):
        raise ParameterError(f"{label}: {name} must be an object with kd, kp, ki, got {type(value).__name__}")
    if set(value) != {"kd", "kp", "ki"}:
        raise ParameterError(f"{label}: {name} must have the keys kd, kp, ki, got {sorted(map(str, value))}")
    vals = {}
    for key in ("kd", "kp", "ki"):
        try:
            v = as_float(f"{name}.{key}", value[key])
        except ParameterError as exc:
            raise ParameterError(f"{label}: {exc}") from None
        if not 0.0 <= v <= MAX_GAIN:
            raise ParameterError(f"{label}: {name}.{key} must be in [0, {MAX_GAIN:g}] (MAX_GAIN), got {v!r}")
        vals[key] = v
    try:
        return PIDGains(**vals)
    except ParameterError as exc:
        raise ParameterError(f"{label}: {name}: {exc}") from None


# ----- what the constraints allow, before any flight ---------------------------------------------
#: Points per gain of the logarithmic grid of the gain box that :func:`reachable_gain_margin` searches.
REACH_GRID = 13
#: A bound is refused before IPOPT runs when it exceeds the grid's best by more than this factor.
REACH_SLACK = 1.1


def reachable_gain_margin(loop, gain_bounds: tuple[float, float], min_decay_rate: float | None = None) -> float:
    """The largest gain margin ``G`` of any gains on a logarithmic grid of the gain box (one axis).

    For each of :data:`REACH_GRID` ``**3`` gains ``g`` (log-spaced in ``gain_bounds``) whose
    sampled closed loop ``A - B C(g)`` is stable (with every pole inside ``exp(-sigma T)`` if a
    decay rate ``sigma`` is required), the stable factors ``k`` of ``A - k B C(g)`` (one interval,
    found by bisection on the exact sampled loop) give ``min(k_max, 1 / k_min)``; the largest over
    the grid is returned (0 if no grid point is stable). It estimates from below what the tuner can
    reach, without a single flight.

    Examples
    --------
    >>> from symquad import build_model
    >>> loops = sampled_attitude_loops(build_model())
    >>> 30 < reachable_gain_margin(loops["roll"], DEFAULT_GAIN_BOUNDS, 0.2) < 100
    True
    """
    lo, hi = gain_bounds
    v = np.geomspace(lo, hi, REACH_GRID)
    g = np.stack(np.meshgrid(v, v, v, indexing="ij"), -1).reshape(-1, 3)  # kd, kp, ki
    BC = loop.B[None, :, None] * (loop.inertia * g[:, [1, 0, 2]])[:, None, :]  # C = I [kp, kd, ki]
    A = loop.A[None]

    def radius(k: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            return np.max(np.abs(np.linalg.eigvals(A - k[:, None, None] * BC)), axis=1)

    ones = np.ones(len(g))
    limit = 1.0 if min_decay_rate is None else math.exp(-min_decay_rate * loop.period)
    ok = radius(ones) < min(limit, 1.0 - 1e-12)
    if not ok.any():
        return 0.0
    exps = []
    for sign in (1.0, -1.0):  # log10 of the largest and of 1 / the smallest stable factor
        a, b = np.zeros(len(g)), np.full(len(g), 12.0)
        for _ in range(36):
            mid = (a + b) / 2
            stable = radius(10.0 ** (sign * mid)) < 1.0
            a, b = np.where(stable, mid, a), np.where(stable, b, mid)
        exps.append(a)
    return float(np.max(np.where(ok, 10.0 ** np.minimum(*exps), 0.0)))


def _check_reachable(loops, bounds: MarginBounds, axes: list[str], start: dict, gain_bounds) -> None:
    """Refuse gain-margin and decay-rate bounds the gain box cannot meet, before IPOPT runs.

    The criterion: the starting gains miss the bound on some axis, and no gains on the grid of
    :func:`reachable_gain_margin` come within :data:`REACH_SLACK` of it (with the decay rate
    required as well). Bounds that pass may still prove infeasible: :func:`tune` then raises
    after the optimisation rather than report gains that miss them.
    """
    if bounds.min_gain_margin is None and bounds.min_decay_rate is None:
        return
    relevant = MarginBounds(
        max_ms=None, min_disk_margin=None, min_gain_margin=bounds.min_gain_margin, min_decay_rate=bounds.min_decay_rate
    )
    at_start = margin_values(
        loops, {a: PIDGains.from_vector(np.asarray(start[a], dtype=float)) for a in axes}, relevant
    )
    if all(v["satisfied"] for v in at_start.values()):
        return
    for a in axes:
        best = reachable_gain_margin(loops[a], gain_bounds, bounds.min_decay_rate)
        need = 1.0 if bounds.min_gain_margin is None else bounds.min_gain_margin
        if best == 0.0 or need > REACH_SLACK * best:
            decay = (
                "" if bounds.min_decay_rate is None else f" with a decay rate of at least {bounds.min_decay_rate:g} 1/s"
            )
            reach = (
                f"no gains in the box reach a stable loop{decay}"
                if best == 0.0
                else f"the largest gain margin any gains in the box reach{decay} is about {best:.3g}"
            )
            raise ParameterError(
                f"min_gain_margin = {need:g} cannot be met on the {a} axis: {reach} (searched on a "
                f"{REACH_GRID}^3 logarithmic grid of the gain box {gain_bounds[0]:g} .. {gain_bounds[1]:g}), "
                f"and the starting gains miss it; ask for at most {best:.3g}"
            )


# ----- tune --------------------------------------------------------------------------------------
def tune(
    params: QuadParams | None = None,
    *,
    n_kicks: int = 16,
    seed: int = 0,
    t_final: float = 10.0,
    period: float = DEFAULT_PERIOD,
    bounds: MarginBounds | None = None,
    shared: bool = False,
    method: str = "exact",
    effort_weight: float = DEFAULT_EFFORT_WEIGHT,
    gain_bounds: tuple[float, float] = DEFAULT_GAIN_BOUNDS,
    antiwindup: str = EVALUATION_ANTIWINDUP,
    x0: Any = None,
    validation_seed: int | None = None,
    tol: float = 1e-8,
    max_iter: int | None = None,
    backend: str = "auto",
    cache_dir: Any = None,
) -> TuningResult:
    """Tune the attitude PID on the nonlinear flight.

    Parameters
    ----------
    params : QuadParams, optional
        The quadcopter (default preset by default).
    n_kicks, seed, t_final, period
        The tuning flights (:func:`symquad.design.cost.tuning_cases`: ``n_kicks`` kicks, a step
        and a constant torque, ``t_final`` seconds each, controller period ``period`` [s]).
    bounds : MarginBounds, optional
        Margin requirements (default ``MarginBounds()``: gain margin 2, decay rate 0.2 1/s).
    shared : bool
        One gain set for all axes (3 gains) or one per axis (9, the default).
    method : str
        ``"exact"`` (IPOPT with the exact gradient) or ``"finite-difference"`` (the baseline).
    effort_weight : float
        Weight of the rotor-effort term.
    gain_bounds : (float, float)
        Bounds of every gain, ``0 < lo < hi``.
    antiwindup : str
        The anti-windup the tuned design flies with, for :attr:`TuningResult.evaluation`: one of
        :data:`~symquad.control.state_feedback.SF_ANTIWINDUP` (``clamp``, :data:`EVALUATION_ANTIWINDUP`,
        by default).
    x0 : gains, optional
        Starting gains (the paper's by default); also the scale of the optimisation variables.
    validation_seed : int, optional
        Seed of the validation flights (default ``seed + 1``).
    tol : float
        IPOPT's tolerance; for the baseline the step size [scaled gains] at which it stops.
    max_iter : int, optional
        Iteration limit (default 200 exact, 2000 finite-difference).
    backend, cache_dir
        As for :func:`symquad.design.cost.tuning_cost`.

    Returns
    -------
    TuningResult

    Raises
    ------
    ParameterError
        On a bad argument.

    Examples
    --------
    >>> res = tune(n_kicks=1, t_final=1.0, shared=True, backend="casadi")
    >>> res.cost < res.cost_paper_gains, all(c["satisfied"] for c in res.constraints.values())
    (True, True)
    """
    params = presets.get(presets.DEFAULT) if params is None else params
    if not isinstance(params, QuadParams):
        raise ParameterError(f"params must be a QuadParams, got {type(params).__name__}")
    n_kicks = as_int("n_kicks", n_kicks, minimum=0)
    check_count("n_kicks", n_kicks, n_kicks + 2, MAX_SCENARIOS, "MAX_SCENARIOS", "tune on fewer flights")
    t_final = as_positive("t_final", t_final, "s")
    period = as_positive("period", period, "s")
    check_steps("t_final", t_final, math.ceil(t_final / period), "shorten the tuning flights", MAX_STEPS)
    method = as_choice("method", method, METHODS)
    shared = as_bool("shared", shared)
    bounds = MarginBounds() if bounds is None else bounds
    if not isinstance(bounds, MarginBounds):
        raise ParameterError(f"bounds must be MarginBounds, got {type(bounds).__name__}")
    lo, hi = (as_positive("gain_bounds[0]", gain_bounds[0]), as_float("gain_bounds[1]", gain_bounds[1]))
    if not hi > lo or hi > MAX_GAIN:
        raise ParameterError(
            f"gain_bounds must be (lo, hi) with 0 < lo < hi <= {MAX_GAIN:g} (MAX_GAIN), got {tuple(gain_bounds)!r}"
        )
    as_choice("antiwindup", antiwindup, SF_ANTIWINDUP)
    tol = as_positive("tol", tol)
    max_iter = (200 if method == "exact" else 2000) if max_iter is None else as_int("max_iter", max_iter, minimum=1)
    seed = as_int("seed", seed, minimum=0)
    validation_seed = seed + 1 if validation_seed is None else as_int("validation_seed", validation_seed, minimum=0)
    g_start = gains_vector(paper_gains() if x0 is None else x0, shared)
    if np.any(g_start < lo) or np.any(g_start > hi):
        raise ParameterError(f"x0 must lie within gain_bounds {lo:g} .. {hi:g}, got {g_start.tolist()}")
    loops = sampled_attitude_loops(build_model(params), period=period)
    axes = _distinct_axes(loops, shared)
    _check_reachable(loops, bounds, axes, _axis_gains(g_start, np.ones_like(g_start), shared), (lo, hi))
    cases = tuning_cases(params, n_kicks=n_kicks, seed=seed, t_final=t_final, period=period)
    cost = tuning_cost(
        params,
        cases,
        shared=shared,
        antiwindup=TUNING_ANTIWINDUP,
        effort_weight=effort_weight,
        backend=backend,
        cache_dir=cache_dir,
    )
    scale = np.maximum(np.abs(g_start), 0.1)
    u0 = g_start / scale
    lbx, ubx = lo / scale, hi / scale
    objective = _Objective(cost, scale, eager_gradient=method == "exact")
    status(f"tuning {cost.n_gains} gains on {len(cases)} flights of {t_final:g} s ({method}, {cost.backend})")
    t0 = time.perf_counter()
    if method == "exact":
        u, iterations, solver_status = _solve_exact(
            objective, loops, bounds, scale, shared, axes, lbx, ubx, u0, tol, max_iter
        )
    else:
        project = _projector(loops, bounds, scale, shared, axes, lbx, ubx)
        u, iterations, solver_status = _descend_fd(objective, project, u0, max_iter, tol)
    seconds = time.perf_counter() - t0
    stats = (cost.evaluations + cost.gradient_evaluations, cost.flights, cost.gradient_flights)
    tuned = u * scale
    if not np.all(np.isfinite(tuned)):
        raise SymquadError(
            f"the {method} optimiser ended with gains that are not finite ({tuned.tolist()}, status "
            f"{solver_status}): nothing was tuned"
        )
    J_tuned, J_paper = cost.value(tuned), cost.value(g_start)
    if not math.isfinite(J_tuned):
        raise SymquadError(
            f"the {method} optimiser ended at gains {tuned.tolist()} whose cost is {J_tuned!r} (status "
            f"{solver_status}): nothing was tuned"
        )
    g_ad = cost.value_and_gradient(g_start)[1] * scale
    g_fd = objective.fd_gradient(u0)
    check = {
        "max_rel_error": float(np.max(np.abs(g_ad - g_fd)) / max(float(np.max(np.abs(g_fd))), 1e-300)),
        "at": g_start.tolist(),
        "step": _FD_STEP,
        "gradient": (g_ad / scale).tolist(),
    }
    gains = gains_from_vector(tuned, shared)
    per_axis = _axis_gains(tuned, np.ones_like(tuned), shared)
    constraints = margin_values(loops, {a: per_axis[a] for a in AXIS_NAMES}, bounds)
    missed = {k: v for k, v in constraints.items() if not v["satisfied"]}
    if missed:
        shown = "; ".join(f"{k} = {v['value']:.4g} (bound {v['bound']:g})" for k, v in missed.items())
        raise SymquadError(
            f"the {method} optimiser found no gains that meet every margin bound (status {solver_status}): "
            f"{shown}; relax the bounds (e.g. --min-gain-margin) or widen the gain bounds"
        )
    evaluation = _evaluate(
        params,
        cases,
        shared,
        antiwindup,
        effort_weight,
        validation_seed,
        n_kicks,
        t_final,
        period,
        tuned,
        g_start,
        backend,
        cache_dir,
    )
    settings = {
        "params": params.name,
        "n_kicks": n_kicks,
        "seed": seed,
        "t_final": t_final,
        "period": period,
        "cases": [c.name for c in cases],
        "effort_weight": effort_weight,
        "tuning_antiwindup": TUNING_ANTIWINDUP,
        "gain_bounds": [lo, hi],
        "x0": g_start.tolist(),
        "bounds": {n: getattr(bounds, n) for n in ("max_ms", "min_disk_margin", "min_gain_margin", "min_decay_rate")},
        "backend": cost.backend,
        "tol": tol,
        "max_iter": max_iter,
    }
    return TuningResult(
        gains=gains,
        shared=shared,
        method=method,
        cost=J_tuned,
        cost_paper_gains=J_paper,
        constraints=constraints,
        iterations=iterations,
        evaluations=stats[0],
        flights=stats[1],
        gradient_flights=stats[2],
        seconds=seconds,
        gradient_check=check,
        evaluation=evaluation,
        history=objective.history,
        status=solver_status,
        settings=settings,
    )


def _evaluate(
    params,
    cases,
    shared,
    antiwindup,
    effort_weight,
    validation_seed,
    n_kicks,
    t_final,
    period,
    tuned,
    paper,
    backend,
    cache_dir,
) -> dict:
    """The tuned and the paper's gains on the tuning and the validation flights, as flown."""
    validation = tuning_cases(params, n_kicks=n_kicks, seed=validation_seed, t_final=t_final, period=period)
    out: dict[str, Any] = {"antiwindup": antiwindup, "validation_seed": validation_seed}
    for label, cs in (("tuning", cases), ("validation", validation)):
        flown = tuning_cost(
            params,
            cs,
            shared=shared,
            antiwindup=antiwindup,
            effort_weight=effort_weight,
            backend=backend,
            cache_dir=cache_dir,
        )
        out[label] = {"tuned": flown.value(tuned), "paper": flown.value(paper)}
    smooth = tuning_cost(
        params,
        validation,
        shared=shared,
        antiwindup=TUNING_ANTIWINDUP,
        effort_weight=effort_weight,
        backend=backend,
        cache_dir=cache_dir,
    )
    out["validation_smooth"] = {"tuned": smooth.value(tuned), "paper": smooth.value(paper)}
    return out


def compare_flights(
    result: TuningResult,
    params: QuadParams | None = None,
    *,
    seed: int | None = None,
    backend: str = "auto",
    cache_dir: Any = None,
) -> dict[str, dict[str, Any]]:
    """The paper's kick, the tuning step and the tuning torque case flown with the paper's and the tuned gains.

    Both fly with the anti-windup the result was evaluated with (``result.evaluation["antiwindup"]``),
    so the gains are the only difference.

    Parameters
    ----------
    result : TuningResult
    params : QuadParams, optional
        The quadcopter (the default preset by default; give the one tuned on).
    seed : int, optional
        Seed of the paper's kick (default: the tuning seed).

    Returns
    -------
    dict
        ``{"kick": {"paper gains": SimResult, "tuned": SimResult}, "step": ..., "torque": ...}``.
    """
    if not isinstance(result, TuningResult):
        raise ParameterError(f"result must be a TuningResult, got {type(result).__name__}")
    params = presets.get(presets.DEFAULT) if params is None else params
    st = result.settings
    seed = st["seed"] if seed is None else as_int("seed", seed, minimum=0)
    cases = {
        "kick": scenario_case(make_scenario("kick", params, seed=seed, t_final=st["t_final"], period=st["period"]))
    }
    for c in tuning_cases(params, n_kicks=0, seed=st["seed"], t_final=st["t_final"], period=st["period"]):
        cases[c.name] = c
    aw = result.evaluation["antiwindup"]
    cost = tuning_cost(
        params, [cases["kick"]], shared=result.shared, antiwindup=aw, backend=backend, cache_dir=cache_dir
    )
    designs = {"paper gains": cost.controller(paper_gains()), "tuned": cost.controller(result.gains)}
    return {
        name: {label: fly_case(ctl, case, backend=backend, cache_dir=cache_dir) for label, ctl in designs.items()}
        for name, case in cases.items()
    }


def explain_status(status: str) -> str:
    """``"STATUS: what it means"`` for an optimiser's final status (:data:`OPTIMISER_STATUS`).

    Examples
    --------
    >>> explain_status("Solve_Succeeded")
    'Solve_Succeeded: converged: IPOPT met its optimality and feasibility tolerances'
    """
    return f"{status}: {OPTIMISER_STATUS.get(status, 'an optimiser status symquad does not know (see IPOPT docs)')}"


def format_result(result: TuningResult) -> str:
    """A text summary of a tuning result (what ``symquad tune`` prints): the gains, what the optimiser's
    status means, the cost before and after, and whether every margin constraint is met."""
    st = result.settings
    lines = [
        f"tuned {'shared' if result.shared else 'per-axis'} gains ({result.method}, {len(st['cases'])} flights "
        f"of {st['t_final']:g} s, seed {st['seed']}):"
    ]
    gains = {"all axes": result.gains} if result.shared else result.gains
    lines += [f"  {axis:<9} kd = {g.kd:.4g}  kp = {g.kp:.4g}  ki = {g.ki:.4g}" for axis, g in gains.items()]
    change = 100.0 * (result.cost / result.cost_paper_gains - 1.0)
    lines.append(f"optimiser: {explain_status(result.status)}")
    lines.append(f"cost {result.cost:.6g} rad^2 s (the paper's gains: {result.cost_paper_gains:.6g}; {change:+.1f} %)")
    missed = [name for name, c in result.constraints.items() if not c["satisfied"]]
    lines.append(
        f"constraints: all {len(result.constraints)} met"
        if not missed
        else f"constraints: {len(missed)} of {len(result.constraints)} NOT met ({', '.join(missed)})"
    )
    lines.append("margin constraints, recomputed by the loop analysis:")
    for name, c in result.constraints.items():
        state = "ACTIVE" if c["active"] else ("ok" if c["satisfied"] else "VIOLATED")
        lines.append(f"  {name:<24} value {c['value']:<12.6g} bound {c['bound']:<8g} {state}")
    lines.append(
        f"iterations {result.iterations}, cost evaluations {result.evaluations}, flights {result.flights}, "
        f"{result.seconds:.2f} s; gradient check: max relative error "
        f"{result.gradient_check['max_rel_error']:.2g} against central differences"
    )
    ev = result.evaluation
    lines.append(
        f"flown with anti-windup {ev['antiwindup']}: tuning flights {ev['tuning']['tuned']:.6g} "
        f"(paper {ev['tuning']['paper']:.6g}); validation flights, seed {ev['validation_seed']}: "
        f"{ev['validation']['tuned']:.6g} (paper {ev['validation']['paper']:.6g})"
    )
    return "\n".join(lines)


def __getattr__(name: str) -> Any:
    # ``DEFAULT_ANTIWINDUP`` was this module's name for :data:`EVALUATION_ANTIWINDUP` (the
    # controller's default, the paper's ``reset``, is :data:`symquad.control.pid.DEFAULT_ANTIWINDUP`).
    if name == "DEFAULT_ANTIWINDUP":
        import warnings

        warnings.warn(
            "symquad.design.tuning.DEFAULT_ANTIWINDUP is deprecated, use EVALUATION_ANTIWINDUP",
            DeprecationWarning,
            stacklevel=2,
        )
        return EVALUATION_ANTIWINDUP
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
