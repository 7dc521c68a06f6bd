"""Running the report's plan: every analysis and simulation the report shows, into one ``ReportData``.

:func:`collect_report` orchestrates; the analyses live in :mod:`symquad.analysis` and the
simulations in :mod:`symquad.sim`. The report (:mod:`symquad.report.markdown`) renders the
result; it computes nothing itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._progress import status
from ..analysis.cascade_margins import CascadeMargins, analyze_cascade
from ..analysis.flown import FlightMargins, flight_margins
from ..analysis.hover import HoverAnalysis, analyze_hover, check_linearity
from ..analysis.noise import NoiseAnalysis, noise_analysis
from ..analysis.tradeoff import SensorTradeoff, sensor_tradeoff
from ..control.cascade import CascadeController, cascade_controller
from ..control.gains import paper_gains
from ..control.missions import WaypointMission
from ..control.pid import DEFAULT_PERIOD, pid_controller
from ..errors import ParameterError
from ..model import presets
from ..model.equations import STATE_LABELS, build_model, level_state
from ..sim.metrics import summarize_response
from ..sim.results import SimResult
from ..sim.runner import simulate
from ..sim.scenarios import run_scenario
from .plan import ReportPlan, default_plan

__all__ = ["ReportData", "SensorSection", "CascadeSection", "collect_report", "collect_sensors", "collect_cascade"]


@dataclass(frozen=True, eq=False)
class SensorSection:
    """What the section "The loop with sensors" shows, computed by :func:`collect_sensors`.

    Attributes
    ----------
    chain : SensorChain
        The realistic chain (the plan's ``sensor_chain``).
    period : float
        Its controller period [s].
    idealised, filtered : FlightMargins
        The margins of the paper's PID at that period without and with the chain.
    noise : NoiseAnalysis
        The hover's noise RMS with the chain.
    cutoff : SensorTradeoff
        Margins and rotor noise against the gyro cutoff.
    tau_cf : SensorTradeoff
        The same against the complementary filter's ``tau_cf`` (complementary estimator, the
        plan's accelerometer noise).
    mark : float
        The cutoff marked on the figure [Hz].
    """

    chain: Any
    period: float
    idealised: FlightMargins
    filtered: FlightMargins
    noise: NoiseAnalysis
    cutoff: SensorTradeoff
    tau_cf: SensorTradeoff
    mark: float


def collect_sensors(model, gains, plan: ReportPlan) -> SensorSection:
    """The section "The loop with sensors" of the plan: the paper's gains at the plan's
    ``sensor_period`` with and without its ``sensor_chain``, the noise and both trade-offs."""
    ctl = pid_controller(model.params, gains=gains, period=plan.sensor_period)
    chain = plan.sensor_chain
    cf = chain.replace(estimator="complementary", accel_noise=plan.sensor_accel_noise)
    return SensorSection(
        chain=chain,
        period=plan.sensor_period,
        idealised=flight_margins(model, ctl),
        filtered=flight_margins(model, ctl, sensors=chain),
        noise=noise_analysis(model, ctl, chain),
        cutoff=sensor_tradeoff(model, ctl, chain, "gyro_cutoff", plan.sensor_cutoffs),
        tau_cf=sensor_tradeoff(model, ctl, cf, "tau_cf", plan.sensor_tau_cfs),
        mark=plan.sensor_mark,
    )


@dataclass(frozen=True, eq=False)
class CascadeSection:
    """What the section "The whole flight controller" shows, computed by :func:`collect_cascade`.

    Attributes
    ----------
    mission : WaypointMission
        The plan's ``cascade_mission``.
    controller : CascadeController
        The cascade that flew it (its reference the mission's minimum-snap trajectory).
    flight : SimResult
        The flight from the hover at the first waypoint; ``flight.meta["tracking"]`` has the RMS and
        largest position errors and when each waypoint was reached.
    margins : CascadeMargins
        The cascade's margins at hover at every break point
        (:func:`symquad.analysis.cascade_margins.analyze_cascade`), with the nonlinear validation of
        the plan's ``cascade_validate`` break points (``margins.validation``, None when none).
    default : bool
        Whether the gains are the preset's :func:`~symquad.control.cascade.default_cascade`.
    """

    mission: WaypointMission
    controller: CascadeController
    flight: SimResult
    margins: CascadeMargins
    default: bool

    @property
    def tracking(self) -> dict:
        """The flight's tracking metrics (``flight.meta["tracking"]``)."""
        return self.flight.meta["tracking"]


def collect_cascade(model, plan: ReportPlan, *, backend: str = "auto", cache_dir=None) -> CascadeSection:
    """The section "The whole flight controller" of the plan: its mission flown with its cascade (the
    preset's default cascade at the plan's period unless the plan gives gains), and the cascade's
    margins at hover at every break point, the gain margins at the plan's ``cascade_validate`` break
    points found again on the nonlinear flight."""
    hover = cascade_controller(model.params, plan.cascade_gains, period=plan.period)
    mission = plan.cascade_mission
    ctl = hover.replace(reference=mission.trajectory())
    x0 = level_state()
    x0[:3] = mission.waypoints[0].position
    flight = simulate(model, ctl, x0, plan.cascade_duration, mission=mission, backend=backend, cache_dir=cache_dir)
    validate = list(plan.cascade_validate) or False
    margins = analyze_cascade(model, hover, validate=validate, backend=backend, cache_dir=cache_dir)
    return CascadeSection(
        mission=mission,
        controller=ctl,
        flight=flight,
        margins=margins,
        default=plan.cascade_gains is None,
    )


@dataclass(frozen=True, eq=False)
class ReportData:
    """Everything the full report shows, computed by :func:`collect_report`.

    Attributes
    ----------
    hover : HoverAnalysis
    kick : SimResult
        The paper's scenario: level hover at 10 m, random body rates up to 300 deg/s.
    disturbance : dict of str to SimResult
        A constant roll torque ``disturbance_torque`` on the PD (``Ki = 0``) and on the PID
        with anti-windup ``none``, ``reset`` (the paper's) and ``clamp``.
    disturbance_torque : float
        [N m], chosen so that the PD's predicted offset is 0.1 rad.
    pd_offset : float
        The PD's steady roll offset predicted by hand, ``tau / (Ixx Kp)`` [rad].
    summaries : dict of str to ResponseSummary
        ``"kick"`` (attitude, 1 deg band), ``"disturbance/<label>"`` (roll) and
        ``"antiwindup/<label>"`` (yaw, 2 deg band).
    linearity : list of LinearityCheck
        The closed loop (anti-windup ``none``) against its exact linearisation after kicks of
        1 to 300 deg/s.
    antiwindup : dict of str to SimResult
        A 300 deg/s yaw kick with the rotor limit lowered to 1.095 times the hover speed
        (little yaw authority, so the motors saturate), for each anti-windup strategy.
    seed : int
    backend : str
        The backend the simulations ran on.
    plan : ReportPlan
        What was run (the constants the text describes).
    margins : FlightMargins or None
        The loop analysis as flown: loop at a time at the torques and rotors, multiloop disk
        margins, erosion with period, delay and motor lag, and the nonlinear validation.
    sensors : SensorSection or None
        The loop with sensors (:func:`collect_sensors`; None when the plan leaves it out).
    cascade : CascadeSection or None
        The whole flight controller (:func:`collect_cascade`; None when the plan leaves it out).
    designs : DesignComparison or None
        With tuned gains (``collect_report(gains=...)``): the paper's PID, the tuned PID and LQR
        side by side (:func:`symquad.design.compare.compare_designs`).
    """

    hover: HoverAnalysis
    kick: SimResult
    disturbance: dict
    disturbance_torque: float
    pd_offset: float
    antiwindup: dict
    summaries: dict
    linearity: list
    seed: int
    backend: str
    margins: FlightMargins | None = None
    designs: Any = None
    plan: ReportPlan = field(default_factory=default_plan)
    sensors: SensorSection | None = None
    cascade: CascadeSection | None = None


def collect_report(
    params=None,
    *,
    seed: int = 1,
    backend: str = "auto",
    cache_dir=None,
    period: float = DEFAULT_PERIOD,
    gains=None,
    gains_source: str = "",
    plan: ReportPlan | None = None,
) -> ReportData:
    """Run every analysis of the full report for one parameter set.

    Parameters
    ----------
    params : QuadParams, optional
        The default preset if omitted.
    seed : int
        Seed of the random kick.
    backend : str
        Simulation backend: ``"auto"`` (compiled C, falling back to CasADi with a warning),
        ``"compiled"``, ``"casadi"``.
    cache_dir : path-like, optional
        Where compiled libraries are cached (see :func:`symquad.codegen.generate.resolve_cache_dir`).
    period : float
        Controller period: seconds between controller updates [s] (the paper's 5 ms by default).
    gains : PIDGains or dict of str to PIDGains, optional
        Tuned gains (one set or per axis, e.g. :func:`symquad.design.tuning.load_tuned`): adds the
        design comparison (paper PID, tuned PID, LQR).
    gains_source : str
        Where they came from, for the report.
    plan : ReportPlan, optional
        The experiments (default: :func:`~symquad.report.plan.default_plan` of ``seed`` and
        ``period``; when given, its seed and period are used).

    Returns
    -------
    ReportData
    """
    params = presets.default() if params is None else params
    plan = default_plan(seed, period) if plan is None else plan
    if not isinstance(plan, ReportPlan):
        raise ParameterError(f"plan must be a ReportPlan, got {type(plan).__name__}")
    seed, period = plan.seed, plan.period
    tuned = gains
    gains = paper_gains()
    model = build_model(params)
    paper = pid_controller(params, gains=gains, period=period)
    status("report: hover trim, linear model and loop margins")
    hover = analyze_hover(model, paper)
    status("report: the paper's kick")
    kick = run_scenario("kick", params, seed=seed, backend=backend, cache_dir=cache_dir, gains=gains, period=period)
    x0 = level_state()
    tau = plan.disturbance_offset * params.Ixx * gains.kp
    status("report: constant disturbance torque, PD and PID")
    disturbance = {
        label: simulate(
            model,
            paper.replace(gains=gains if ki_on else gains.replace(ki=0.0), antiwindup=aw),
            x0,
            plan.disturbance_duration,
            torque=(tau, 0.0, 0.0),
            backend=backend,
            cache_dir=cache_dir,
        )
        for label, ki_on, aw in plan.disturbance_runs
    }
    status("report: anti-windup under rotor saturation")
    low = params.replace(w_max=plan.saturation_ratio * params.hover_speed, name=f"{params.name}-low-w_max")
    low_model = build_model(low)
    x_yaw = x0.copy()
    x_yaw[STATE_LABELS.index("wz")] = np.radians(plan.saturation_kick)
    aw = {
        name: simulate(
            low_model,
            paper.replace(params=low, antiwindup=name),
            x_yaw,
            plan.saturation_duration,
            backend=backend,
            cache_dir=cache_dir,
        )
        for name in plan.saturation_strategies
    }
    status("report: nonlinear against linearised closed loop")
    linearity = check_linearity(
        model,
        paper.replace(antiwindup="none"),
        kicks=plan.linearity_kicks,
        t_final=plan.linearity_duration,
        direction=plan.linearity_direction,
        backend=backend,
        cache_dir=cache_dir,
    )
    status("report: loop margins at the torques and rotors, erosion, nonlinear validation")
    margins = flight_margins(model, paper, erosion=True, validate="distinct", backend=backend, cache_dir=cache_dir)
    sensors = None
    if plan.sensors:
        status("report: the loop with sensors (filtered margins, noise, trade-off)")
        sensors = collect_sensors(model, gains, plan)
    cascade = None
    if plan.cascade:
        status("report: the whole flight controller (a waypoint mission, the cascade's margins)")
        cascade = collect_cascade(model, plan, backend=backend, cache_dir=cache_dir)
    designs = None
    if tuned is not None:
        from ..design.compare import compare_designs  # design.py uses summarize from here

        status("report: the paper's PID, the tuned PID and LQR on the kick")
        designs = compare_designs(
            model, tuned, seed=seed, period=period, source=gains_source, backend=backend, cache_dir=cache_dir
        )
    summaries = {"kick": summarize_response(kick, tol_deg=plan.settle_band)}
    summaries.update(
        {f"disturbance/{k}": summarize_response(r, ["phi"], tol_deg=plan.settle_band) for k, r in disturbance.items()}
    )
    summaries.update(
        {f"antiwindup/{k}": summarize_response(r, ["psi"], tol_deg=plan.saturation_settle_band) for k, r in aw.items()}
    )
    return ReportData(
        hover=hover,
        kick=kick,
        disturbance=disturbance,
        disturbance_torque=tau,
        pd_offset=plan.disturbance_offset,
        antiwindup=aw,
        summaries=summaries,
        linearity=linearity,
        seed=seed,
        backend=kick.meta.get("backend", backend),
        margins=margins,
        designs=designs,
        plan=plan,
        sensors=sensors,
        cascade=cascade,
    )
