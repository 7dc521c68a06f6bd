"""The report's section "The whole flight controller": the cascade, a waypoint mission flown, its margins.

It formats what :func:`symquad.report.collect.collect_cascade` computed (the flight's tracking
metrics, the cascade's gains, the margins at every break point); it computes nothing itself.
"""

from __future__ import annotations

import math

from ..analysis.cascade_margins import LOOP_LEVELS, CascadeMargins, CascadePointMargins
from ..control.cascade import CASCADE_BREAK_POINTS, CASCADE_BREAK_UNITS, LOOP_SEPARATION, cascade_fields
from ..errors import ParameterError
from .collect import CascadeSection

__all__ = ["cascade_section", "CASCADE_FIGURES"]

#: The section's figures: key (the file ``figures/<key>.png``), short name and caption.
CASCADE_FIGURES: tuple[tuple[str, str, str], ...] = (
    (
        "cascade_path",
        "Mission path",
        "the flown 3-D path against the reference, the waypoints marked with when each was reached",
    ),
    ("cascade_error", "Tracking error", "the 3-D position error |p - p_ref| over time, the waypoints' times marked"),
)

_UNITS = dict(zip(CASCADE_BREAK_POINTS, CASCADE_BREAK_UNITS, strict=True))
_UNITS.update({f"tau_{a}": "N m" for a in ("phi", "theta", "psi")})
_UNITS.update({f"w{i}": "rad/s" for i in range(1, 5)})


def _f(v: float | None, fmt: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "none"
    return "inf" if math.isinf(v) else format(v, fmt)


def _xyz(p) -> str:
    return "(" + ", ".join(f"{float(v):g}" for v in p) + ")"


def _gain_rows(ctl) -> list[str]:
    table = ctl.gains.to_dict()
    lines = ["| `[cascade]` key | quantity | value | unit |", "| --- | --- | --- | --- |"]
    for name, label, unit in cascade_fields():
        v = table[name]
        text = ", ".join(f"{k} {x:.4g}" for k, x in v.items()) if isinstance(v, dict) else f"{v:.4g}"
        lines.append(f"| `{name}` | {label} | {text} | {unit} |")
    return lines


def _mission_lines(data: CascadeSection, backend: str) -> list[str]:
    mission, flight, tr = data.mission, data.flight, data.tracking
    traj = data.controller.reference
    wps = tr["waypoints"]
    reached = sum(w["reached_at"] is not None for w in wps)
    status = flight.status if flight.completed else f"{flight.status} at {flight.t_diverged:.2f} s"
    lines = [
        "### A waypoint mission",
        "",
        f"{len(mission.waypoints)} waypoints, each to be reached within {mission.acceptance_radius:g} m, flown at "
        f"{mission.speed:g} m/s: the reference is the minimum-snap trajectory through them (at rest at both ends, "
        f"{traj.duration:.2f} s long), its velocity and acceleration fed forward. The flight starts at rest in "
        f"hover at the first waypoint and lasts {flight.time[-1]:g} s (backend {backend}); status: {status}. "
        "A waypoint counts as reached the first time, after the last waypoint reached, that the flight "
        "comes within the acceptance radius (a missed one does not hide the later ones). The flight, every "
        "signal between the levels included: `mission.csv`.",
        "",
        "| waypoint | position [m] | reached at [s] |",
        "| ---: | --- | ---: |",
    ]
    for i, w in enumerate(wps, start=1):
        at = "not reached" if w["reached_at"] is None else f"{w['reached_at']:.2f}"
        lines.append(f"| {i} | {_xyz(w['position'])} | {at} |")
    lines += [
        "",
        "Position error, the 3-D distance to the reference position of the same instant: "
        f"RMS {tr['rms_position_error']:.3f} m, largest {tr['max_position_error']:.3f} m; "
        f"{reached} of {len(wps)} waypoints reached.",
        "",
    ]
    return lines


_LOOP_NAMES = {"rate": "rate", "att": "attitude", "vel": "velocity", "pos": "position"}
#: The loop each break point opens (``{at: "attitude (roll)"}``), from :data:`LOOP_LEVELS`.
_OPENS = {at: f"{_LOOP_NAMES[name]} ({axis})" for name, axes in LOOP_LEVELS.items() for axis, at in axes.items()}


def _interval(lo: float, hi: float) -> str:
    return f"[{lo:.4g}, {_f(hi, '.4g')}]"


def _margin_row(pm: CascadePointMargins) -> str:
    unit = _UNITS.get(pm.at, "-")
    head = f"| {pm.at} | {_OPENS.get(pm.at, '-')} | {unit} |"
    lm = pm.sampled
    if not pm.loop or lm is None:
        return head + " not a loop (no feedback passes this signal) | | | | |"
    if not lm.stable:
        return head + " unstable | | | | |"
    d = lm.disk
    return (
        f"{head} {_interval(*lm.gain_margin)} | {_f(lm.phase_margin, '.2f')} | {_f(lm.delay_margin, '.4f')} | "
        f"[{d.gain[0]:.3f}, {_f(d.gain[1], '.3f')}], {d.phase:.1f} | {_f(pm.bandwidth['sampled'], '.4g')} |"
    )


def _nonlinear(found: float | None, searched: bool) -> str:
    if found is not None:
        return f"{found:.4g}"
    return "no boundary found" if searched else "not searched"


def _validation_lines(m: CascadeMargins) -> list[str]:
    if not m.validation:
        return [
            "The margins were not flown: the report plan validates none of them (`cascade_validate` is empty).",
            "",
        ]
    names = ", ".join(f"`{v.at}`" for v in m.validation)
    lines = [
        f"The gain margins at {names} found again on the nonlinear flight: the cascade's loop-gain factor at the "
        "break point (the same compiled closed loop, only its vector changes) bisected for the boundary where a "
        "small kick from hover stops decaying. A factor is not searched where the linear margin is 0 (no gain "
        "reduction destabilises the loop) or infinite. The other break points are not flown; nor are the delay "
        "margins.",
        "",
        "| break point | lower gain factor: linear | nonlinear | upper gain factor: linear | nonlinear | flights |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for v in m.validation:
        (lo, lo_nl), (hi, hi_nl) = v.lower, v.upper
        # searched where the linear factor is a finite reduction below 1 or increase above 1
        lines.append(
            f"| {v.at} | {lo:.4g} | {_nonlinear(lo_nl, 0 < lo < 1)} | {_f(hi, '.4g')} | "
            f"{_nonlinear(hi_nl, 1 < hi < math.inf)} | {v.runs} |"
        )
    return lines + [""]


def _margin_lines(data: CascadeSection) -> list[str]:
    m = data.margins
    dts = sorted({pm.dt for pm in m.loops})
    lines = [
        "### The cascade's margins at hover, at every level",
        "",
        "The whole cascade linearised exactly at hover (the sampled closed loop over "
        + ", ".join(f"{1e3 * dt:g} ms" for dt in dts)
        + ", the zero-order hold included), the loop broken at one signal at a time, the others closed: the "
        "signals between the levels (`<level>_<axis>`: rate setpoint, attitude setpoint, acceleration setpoint, "
        "velocity setpoint; the collective thrust), the torques and the rotors. Broken at a level's output, the "
        "loop is that level's (the rate setpoint is the attitude loop's output, the acceleration setpoint the "
        "velocity loop's, the velocity setpoint the position loop's, the torques the rate loop's). Gain interval: "
        "the factors at the break point for which the loop stays stable; delay margin: the smallest extra delay "
        "that destabilises it; disk margin: the gain range and the phase it tolerates at the same time; "
        "bandwidth: where |T| = |L / (1 + L)| falls 3 dB below its low-frequency value.",
        "",
        "| break point | loop opened | signal unit | gain interval [-] | phase margin [deg] | delay margin [s] | "
        "disk margin: gain range [-], phase [deg] | bandwidth [rad/s] |",
        "| --- | --- | --- | --- | ---: | ---: | --- | ---: |",
    ]
    lines += [_margin_row(pm) for pm in m.loops]
    for ml in m.multiloop:
        d = ml.sampled
        lines.append(
            f"| all of {', '.join(ml.at)} at once | | | | | | [{d.gain[0]:.3f}, {_f(d.gain[1], '.3f')}], "
            f"{d.phase:.1f} | |"
        )
    lines += [
        "",
        "The bandwidths of the loops level by level (each measured at the break point the column "
        '"loop opened" names it at) and the separations between consecutive levels (the inner loop\'s '
        "bandwidth over the outer's; the horizontal velocity loop acts through the attitude, x through pitch "
        "and y through roll)"
        + (
            f"; the default cascade is designed for {LOOP_SEPARATION:g} between consecutive levels:"
            if data.default
            else ":"
        ),
        "",
        "| loop | bandwidth [rad/s] by axis |",
        "| --- | --- |",
    ]
    for name, by_axis in m.bandwidths.items():
        text = ", ".join(f"{axis} {_f(w, '.4g')}" for axis, w in by_axis.items())
        lines.append(f"| {_LOOP_NAMES.get(name, name)} | {text} |")
    lines += ["", "| separation | ratio [-] by axis |", "| --- | --- |"]
    for name, by_axis in m.separations.items():
        inner, outer = name.split("/")
        text = ", ".join(f"{axis} {_f(r, '.3g')}" for axis, r in by_axis.items())
        lines.append(f"| {_LOOP_NAMES.get(inner, inner)} / {_LOOP_NAMES.get(outer, outer)} | {text} |")
    lines += [""]
    return lines + _validation_lines(m)


def cascade_section(
    data: CascadeSection, figures: dict[str, str], number: int, *, first_figure: int = 1, backend: str = ""
) -> list[str]:
    """The section's Markdown lines.

    Parameters
    ----------
    data : CascadeSection
        From :func:`symquad.report.collect.collect_cascade`.
    figures : dict of str to str
        File names of the figures :data:`CASCADE_FIGURES` by key.
    number : int
        The section's number.
    first_figure : int
        The number of its first figure (the report's figures before it, plus one).
    backend : str
        The backend the flight ran on.

    Raises
    ------
    ParameterError
        If ``data`` is not a CascadeSection or a figure is missing.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.report.collect import collect_cascade
    >>> from symquad.report.plan import ReportPlan
    >>> sec = collect_cascade(build_model(), ReportPlan(cascade_validate=()), backend="casadi")
    >>> lines = cascade_section(sec, {key: f"{key}.png" for key, _, _ in CASCADE_FIGURES}, 6)
    >>> lines[0], sum(line.startswith("| vel_sp_") for line in lines)
    ('## 6. The whole flight controller', 3)
    """
    if not isinstance(data, CascadeSection):
        raise ParameterError(f"data must be a CascadeSection, got {type(data).__name__}")
    try:
        files = {key: figures[key] for key, _, _ in CASCADE_FIGURES}
    except KeyError as exc:
        needs = ", ".join(k for k, _, _ in CASCADE_FIGURES)
        raise ParameterError(f"figures has no file for {exc.args[0]!r} (needs {needs})") from None
    ctl = data.controller
    ms = 1e3 * ctl.period
    rate = (
        f"every level at the controller period of {ms:g} ms"
        if ctl.outer_ratio == 1
        else f"the rate and attitude loops every {ms:g} ms, the outer levels every {ctl.outer_ratio} periods"
    )
    lines = [
        f"## {number}. The whole flight controller",
        "",
        "The sections above stabilise the attitude only; position and velocity drift wherever the kick leaves "
        "them. Here a flight stack's cascade, in PX4's order, flies a waypoint mission: position P, velocity "
        "PID, the acceleration setpoint turned into a thrust vector and an attitude setpoint (tilt limit, "
        "vertical priority when the thrust saturates), attitude P on the rotation error (no Euler angle), rate "
        f"PID, torques and the allocation to the rotors, {rate}. The cascade is one symbolic CasADi closed loop "
        "with the plant, flown nonlinearly and linearised exactly for its margins.",
        "",
        "Its gains and limits (the `[cascade]` table of a `--params` or `--cascade` file; here "
        + (
            f"the preset's default cascade, each loop {LOOP_SEPARATION:g} times slower than the one inside it):"
            if data.default
            else "the report plan's):"
        ),
        "",
    ]
    lines += _gain_rows(ctl)
    lines += [""]
    lines += _mission_lines(data, backend)
    for i, (key, name, caption) in enumerate(CASCADE_FIGURES):
        lines += [f"![{name}]({files[key]})", "", f"*Figure {first_figure + i}: {caption}.*", ""]
    lines += _margin_lines(data)
    return lines
