"""The experiments of the full report, as one frozen plan.

Every constant of the report's experiments lives here, once: the kick sizes and direction of
the linearity check, the disturbance torque's target offset and the runs it is applied to,
the saturation ratio and yaw kick of the anti-windup study, the durations and the settling
bands. :func:`symquad.report.collect.collect_report` runs the plan and
:mod:`symquad.report.markdown` describes it from the same object, so the text cannot drift
from what was computed.
"""

from __future__ import annotations

from dataclasses import dataclass

from .._checks import as_choice, as_int, as_positive, as_vector
from ..analysis.tradeoff import CUTOFFS, REFERENCE_CHAIN, REFERENCE_PERIOD, TAU_CFS
from ..control.cascade import CASCADE_BREAK_POINTS, CascadeGains
from ..control.missions import Waypoint, WaypointMission
from ..control.pid import ANTIWINDUP, DEFAULT_PERIOD
from ..control.sensors import SensorChain
from ..errors import ParameterError

__all__ = ["ReportPlan", "default_plan", "REPORT_MISSION"]

#: The waypoint mission of the section "The whole flight controller": from the hover at 10 m, a
#: 4 m square climbing 2 m on its second side and back to the start, each waypoint reached within
#: 0.5 m, flown at 1 m/s (the minimum-snap trajectory through the waypoints at that average speed).
REPORT_MISSION = WaypointMission(
    tuple(
        Waypoint(p) for p in ((0.0, 0.0, 10.0), (4.0, 0.0, 10.0), (4.0, 4.0, 12.0), (0.0, 4.0, 12.0), (0.0, 0.0, 10.0))
    ),
    acceptance_radius=0.5,
    speed=1.0,
)


@dataclass(frozen=True)
class ReportPlan:
    """What the full report runs.

    Parameters
    ----------
    seed : int
        Seed of the paper's random kick (>= 0).
    period : float
        Controller period [s] (the paper's 5 ms).
    linearity_kicks : tuple of float
        Body-rate kick sizes [deg/s] of the linearity check.
    linearity_direction : tuple of 3 floats
        Direction of those kicks in body rates (largest component 1).
    linearity_duration : float
        [s].
    disturbance_offset : float
        The PD's steady roll offset the constant disturbance torque is sized for [rad]
        (``tau = offset * Ixx * Kp``).
    disturbance_duration : float
        [s].
    disturbance_runs : tuple of (label, ki_on, antiwindup)
        The controllers the torque is applied to: ``ki_on`` False is the PD (``Ki = 0``).
    saturation_ratio : float
        ``w_max`` of the anti-windup study as a multiple of the hover speed (> 1).
    saturation_kick : float
        Its initial yaw rate [deg/s].
    saturation_duration : float
        [s].
    settle_band : float
        Settling band of the kick and disturbance summaries [deg].
    saturation_settle_band : float
        Settling band of the anti-windup summaries [deg].
    sensors : bool
        Whether the report has the section "The loop with sensors".
    sensor_chain : SensorChain
        Its realistic chain (:data:`~symquad.analysis.tradeoff.REFERENCE_CHAIN`: 0.0035
        rad/s/sqrt(Hz), 30 Hz).
    sensor_period : float
        Its controller period [s] (1 ms).
    sensor_cutoffs : tuple of float
        The gyro cutoffs of its trade-off [Hz].
    sensor_mark : float
        The cutoff marked on the trade-off figure [Hz] (PX4's default 30 Hz), one of ``sensor_cutoffs``.
    sensor_tau_cfs : tuple of float
        The complementary filter's time constants of its second sweep [s].
    sensor_accel_noise : float
        Accelerometer noise density of that sweep [m/s^2/sqrt(Hz)] (an MPU-6000's datasheet
        400 ug/sqrt(Hz)).
    cascade : bool
        Whether the report has the section "The whole flight controller".
    cascade_mission : WaypointMission
        The mission it flies (:data:`REPORT_MISSION`), from the hover at its first waypoint.
    cascade_duration : float
        The flight's duration [s] (at least the trajectory's).
    cascade_gains : CascadeGains or None
        The cascade flown and analysed; None: the preset's
        :func:`~symquad.control.cascade.default_cascade` at the plan's ``period``.
    cascade_validate : tuple of str
        The break points (of :data:`~symquad.control.cascade.CASCADE_BREAK_POINTS`) whose gain
        margins are found again by bisection on the nonlinear flight: by default the outer levels',
        the acceleration and velocity setpoints (about 8 s of flights); () for none.

    Raises
    ------
    ParameterError
        On a value out of range.

    Examples
    --------
    >>> plan = default_plan()
    >>> plan.saturation_ratio, plan.linearity_kicks[-1]
    (1.095, 300.0)
    """

    seed: int = 1
    period: float = DEFAULT_PERIOD
    linearity_kicks: tuple[float, ...] = (1.0, 10.0, 30.0, 100.0, 300.0)
    linearity_direction: tuple[float, float, float] = (1.0, -0.7, 0.5)
    linearity_duration: float = 10.0
    disturbance_offset: float = 0.1
    disturbance_duration: float = 30.0
    disturbance_runs: tuple[tuple[str, bool, str], ...] = (
        ("PD", False, "none"),
        ("PID, none", True, "none"),
        ("PID, reset (paper)", True, "reset"),
        ("PID, clamp", True, "clamp"),
    )
    saturation_ratio: float = 1.095
    saturation_kick: float = 300.0
    saturation_duration: float = 30.0
    saturation_strategies: tuple[str, ...] = ANTIWINDUP
    settle_band: float = 1.0
    saturation_settle_band: float = 2.0
    sensors: bool = True
    sensor_chain: SensorChain = REFERENCE_CHAIN
    sensor_period: float = REFERENCE_PERIOD
    sensor_cutoffs: tuple[float, ...] = CUTOFFS
    sensor_mark: float = 30.0
    sensor_tau_cfs: tuple[float, ...] = TAU_CFS
    sensor_accel_noise: float = 400e-6 * 9.80665
    cascade: bool = True
    cascade_mission: WaypointMission = REPORT_MISSION
    cascade_duration: float = 22.0
    cascade_gains: CascadeGains | None = None
    cascade_validate: tuple[str, ...] = tuple(f"{level}_{a}" for level in ("acc_sp", "vel_sp") for a in "xyz")

    def __post_init__(self) -> None:
        set_ = lambda n, v: object.__setattr__(self, n, v)  # noqa: E731
        set_("seed", as_int("seed", self.seed, minimum=0))
        for name, unit in (
            ("period", "s"),
            ("linearity_duration", "s"),
            ("disturbance_offset", "rad"),
            ("disturbance_duration", "s"),
            ("saturation_kick", "deg/s"),
            ("saturation_duration", "s"),
            ("settle_band", "deg"),
            ("saturation_settle_band", "deg"),
        ):
            set_(name, as_positive(name, getattr(self, name), unit))
        kicks = tuple(as_positive("linearity_kicks", k, "deg/s") for k in self.linearity_kicks)
        if not kicks:
            raise ParameterError("linearity_kicks must hold at least one kick size [deg/s]")
        set_("linearity_kicks", kicks)
        set_("linearity_direction", tuple(as_vector("linearity_direction", self.linearity_direction, 3).tolist()))
        ratio = as_positive("saturation_ratio", self.saturation_ratio)
        if ratio <= 1.0:
            raise ParameterError(f"saturation_ratio must be > 1 (w_max above the hover speed), got {ratio!r}")
        set_("saturation_ratio", ratio)
        for s in self.saturation_strategies:
            as_choice("saturation_strategies", s, ANTIWINDUP)
        for label, _, aw in self.disturbance_runs:
            as_choice(f"disturbance_runs[{label!r}]", aw, ANTIWINDUP)
        if not isinstance(self.sensors, bool):
            raise ParameterError(f"sensors must be true or false, got {self.sensors!r}")
        if not isinstance(self.sensor_chain, SensorChain):
            raise ParameterError(f"sensor_chain must be a SensorChain, got {type(self.sensor_chain).__name__}")
        set_("sensor_period", as_positive("sensor_period", self.sensor_period, "s"))
        set_("sensor_accel_noise", as_positive("sensor_accel_noise", self.sensor_accel_noise, "m/s^2/sqrt(Hz)"))
        for name, unit in (("sensor_cutoffs", "Hz"), ("sensor_tau_cfs", "s")):
            vals = tuple(as_positive(name, v, unit) for v in getattr(self, name))
            if len(vals) < 2:
                raise ParameterError(f"{name} must hold at least two values [{unit}], got {vals!r}")
            set_(name, vals)
        set_("sensor_mark", as_positive("sensor_mark", self.sensor_mark, "Hz"))
        if not any(abs(f - self.sensor_mark) <= 1e-9 * f for f in self.sensor_cutoffs):
            raise ParameterError(
                f"sensor_mark must be one of sensor_cutoffs {self.sensor_cutoffs}, got {self.sensor_mark!r}"
            )
        if not isinstance(self.cascade, bool):
            raise ParameterError(f"cascade must be true or false, got {self.cascade!r}")
        if isinstance(self.cascade_validate, str):
            raise ParameterError(f"cascade_validate must be a tuple of break points, got {self.cascade_validate!r}")
        set_(
            "cascade_validate",
            tuple(as_choice("cascade_validate", str(v), CASCADE_BREAK_POINTS) for v in self.cascade_validate),
        )
        if not isinstance(self.cascade_mission, WaypointMission):
            raise ParameterError(
                f"cascade_mission must be a WaypointMission, got {type(self.cascade_mission).__name__}"
            )
        if self.cascade_gains is not None and not isinstance(self.cascade_gains, CascadeGains):
            raise ParameterError(
                f"cascade_gains must be a CascadeGains or None (the preset's default cascade), "
                f"got {type(self.cascade_gains).__name__}"
            )
        duration = as_positive("cascade_duration", self.cascade_duration, "s")
        end = self.cascade_mission.trajectory().duration
        if duration < end:
            raise ParameterError(
                f"cascade_duration must be at least the mission's trajectory ({end:.3g} s), got {duration!r}"
            )
        set_("cascade_duration", duration)


def default_plan(seed: int = 1, period: float = DEFAULT_PERIOD) -> ReportPlan:
    """The report's plan with the paper's constants, for a kick seed and controller period."""
    return ReportPlan(seed=seed, period=period)
