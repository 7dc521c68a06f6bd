"""Analysis: margins of any loop, the paper's PID loops, the loop as it flies and its validation, hover.

Modules
-------
margins
    The margin engine for any loop: stability first; gain intervals, every crossing verified, delay
    margin, Ms, Mt, disk margins; stability with a delay, loop at a time, frequency-response data.
pid_loops
    The continuous PID on one channel: margins, poles, root locus.
loop_breaking
    The loop as it flies, broken at a named signal: exact loop transfer functions.
flown
    Every break point, multiloop margins, erosion: ``flight_margins``.
cascade_margins
    The cascade's loops at every level: exact linearisation, margins, bandwidths, separations,
    validation on the nonlinear flight: ``analyze_cascade``.
validation
    Where the nonlinear flight stops decaying (bisection).
hover
    The hover analysis of the report and the linearity check.
noise
    What the sensor noise does at hover (the Lyapunov equation): RMS of rotor speeds, torques, attitude.
"""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        **dict.fromkeys(
            (
                "LoopMargins",
                "DiskMargin",
                "loop_margins",
                "disk_margin",
                "stable_with_delay",
                "loop_at_a_time",
                "frd_margins",
            ),
            "margins",
        ),
        **dict.fromkeys(("LoopAnalysis", "analyze_loop", "root_locus"), "pid_loops"),
        **dict.fromkeys(("broken_loop",), "loop_breaking"),
        **dict.fromkeys(("FlightMargins", "flight_margins"), "flown"),
        **dict.fromkeys(("CascadeMargins", "analyze_cascade", "cascade_loop", "linearize_cascade"), "cascade_margins"),
        **dict.fromkeys(("ValidationResult", "validate_margins"), "validation"),
        **dict.fromkeys(("HoverAnalysis", "analyze_hover", "LinearityCheck", "check_linearity"), "hover"),
        **dict.fromkeys(("NoiseAnalysis", "noise_analysis"), "noise"),
    },
)
