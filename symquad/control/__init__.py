"""Control laws: the gains, the paper's PID with anti-windup, state feedback.

Modules
-------
gains
    ``PIDGains``, the one gains type.
pid
    The paper's PID as CasADi expressions, anti-windup, the controller period default; the ``c`` layout.
state_feedback
    A state-feedback attitude law (LQR, per-axis PID) through the same allocation and clamp.
sensors
    The sensor chain between plant and controller: gyro, filters, accelerometer, heading, estimate.
filters
    The discretised gyro filters: second-order Butterworth low-pass and notch.
noise_stream
    The counter-based standard-normal stream of the sensor noise, the same in C and numpy.
cascade
    The cascaded flight controller (position, velocity, attitude, rate) in PX4's order; its gains.
missions
    The cascade's references: hold, waypoints, circle, figure-eight, minimum snap, flatness feed-forward.
"""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        **dict.fromkeys(("PIDGains", "paper_gains"), "gains"),
        **dict.fromkeys(
            (
                "PIDController",
                "pid_controller",
                "control_law",
                "ANTIWINDUP",
                "DEFAULT_ANTIWINDUP",
                "DEFAULT_PERIOD",
                "PAPER_GAINS",
            ),
            "pid",
        ),
        **dict.fromkeys(
            ("StateFeedbackController", "state_feedback_controller", "per_axis_pid_controller"), "state_feedback"
        ),
        **dict.fromkeys(("SensorChain", "SensorLayout", "sensor_chain_from_table"), "sensors"),
        **dict.fromkeys(("lowpass2_coefficients", "notch_coefficients"), "filters"),
        **dict.fromkeys(
            (
                "CascadeGains",
                "CascadeController",
                "cascade_controller",
                "cascade_from_table",
                "default_cascade",
                "cascade_law",
            ),
            "cascade",
        ),
        **dict.fromkeys(
            (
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
            ),
            "missions",
        ),
    },
)
