"""The report's sections on the loop as it flies: renders a FlightMargins as Markdown (computes nothing).

:func:`render_margins` formats what :func:`symquad.analysis.flown.flight_margins`
found: the loop-at-a-time margins at each torque and rotor, continuous and sampled; the
multiloop disk margins; the erosion tables; the nonlinear validation beside each linear figure.
"""

from __future__ import annotations

import math

from ..analysis.flown import FlightMargins
from ..analysis.margins import LoopMargins
from ..errors import ParameterError

__all__ = ["render_margins", "margin_row", "margins_text", "cascade_margins_text", "render_cascade_margins"]


def _f(v: float | None, fmt: str = ".4g") -> str:
    if isinstance(v, float) and math.isinf(v):
        return "inf"  # an infinite margin (JSON writes null for it)
    return "none" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def _list(vals, fmt: str = ".4g", most: int = 4) -> str:
    vals = list(vals)
    text = ", ".join(format(v, fmt) for v in vals[:most])
    return (text + f" (+{len(vals) - most} more)") if len(vals) > most else (text or "none")


def margin_row(name: str, m: LoopMargins) -> str:
    """One table row of a loop's margins (columns of :func:`render_margins`' loop table).

    Examples
    --------
    >>> import control
    >>> s = control.tf("s")
    >>> from symquad.analysis.margins import loop_margins
    >>> margin_row("roll", loop_margins((4 * s**2 + 3 * s + 5.5) / s**3))[:40]
    '| roll | 0.4583 | inf | 77.25 | 3.686 | '
    """
    lo, hi = m.gain_margin
    d = m.disk
    return (
        f"| {name} | {_f(lo if lo > 0 else None)} | {_f(hi)} | {m.phase_margin:.2f} | {_list(m.w_gc)} | "
        f"{_list(m.w_pc)} | {_f(1e3 * m.delay_margin, '.1f')} | {m.ms:.3f} | {m.mt:.3f} | "
        f"{d.alpha:.4f}: [{d.gain[0]:.3f}, {_f(d.gain[1], '.3f')}], {d.phase:.1f} |"
    )


_HEAD = (
    "| loop | GM lower | GM upper | PM [deg] | w_gc [rad/s] | w_pc [rad/s] | delay margin [ms] | Ms | Mt | "
    "disk: alpha: gain range, phase [deg] |",
    "| --- | ---: | ---: | ---: | --- | --- | ---: | ---: | ---: | --- |",
)


def _erosion_table(curves, variable: str, label: str) -> list[str]:
    lines = [
        f"| {label} | loop | GM lower, sampled | PM [deg], sampled | delay margin [ms], sampled | "
        "GM lower, continuous | PM [deg], continuous | disk alpha, sampled |",
        "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for curve in curves.get(variable, []):
        for v, ms, mc in zip(curve.values, curve.sampled, curve.continuous):
            lines.append(
                f"| {1e3 * v:g} | {curve.at} | {ms.gain_margin[0]:.4f} | {ms.phase_margin:.2f} | "
                f"{1e3 * ms.delay_margin:.1f} | {mc.gain_margin[0]:.4f} | {mc.phase_margin:.2f} | "
                f"{ms.disk.alpha:.4f} |"
            )
    return lines


def render_margins(fm: FlightMargins, figures: dict[str, str]) -> list[str]:
    """Markdown lines of the loop-analysis sections; ``figures`` maps keys to file names
    (``bode``, ``nyquist``, ``root_locus``, ``sensitivity`` and, with erosion, ``erosion``)."""
    if not isinstance(fm, FlightMargins):
        raise ParameterError(f"fm must be a FlightMargins, got {type(fm).__name__}")
    T = 1e3 * fm.period
    groups = [g for g in fm.identical if len(g) > 1]
    same = "; ".join(f"the loops at {', '.join(g)} are identical (drawn once, as {g[0]})" for g in groups)
    lines = [
        "### The loop as it flies: margins at the torques and at each rotor",
        "",
        "The one symbolic closed loop (plant, zero-order hold, the control law with its integrator update as "
        f"implemented, the {T:g} ms period) is broken at one signal at a time, all other loops closed: a body-"
        "torque command between the control law and the mixer, or a rotor-speed command. `L = -C (zI - A)^-1 B` "
        "from its exact Jacobians; the continuous loop is the same controller with the sampling removed. Every "
        "crossing was found on a dense grid, refined, and checked (`|L| = 1`, `angle L = -180 deg` to 1e-6). "
        "GM lower is the gain-reduction factor below which the loop goes unstable, GM upper the gain-increase "
        "factor; the delay margin is `min PM_i / w_gc_i`."
        + (f" Delay in every loop: {1e3 * fm.delay:g} ms." if fm.delay else "")
        + (f" Motor lag tau_m = {1e3 * fm.motor_tau:g} ms." if fm.motor_tau else ""),
        "",
    ]
    if same:
        lines += [f"At hover {same}: the paper's controller scales each torque by the axis inertia.", ""]
    lines += list(_HEAD)
    for pm in fm.loops:
        lines.append(margin_row(f"{pm.at} continuous", pm.continuous))
        lines.append(margin_row(f"{pm.at} sampled {T:g} ms", pm.sampled))
    roll = fm.loop("tau_phi")
    lines += [
        "",
        f"The gain-reduction margin of the loop that flies at {T:g} ms is {roll.sampled.gain_margin[0]:.4f}; "
        f"{roll.continuous.gain_margin[0]:.4f} is the continuous figure. Sampling costs "
        f"{roll.continuous.phase_margin - roll.sampled.phase_margin:.2f} deg of phase margin and "
        f"{1e3 * (roll.continuous.delay_margin - roll.sampled.delay_margin):.1f} ms of delay margin.",
        "",
        "### Multiloop (simultaneous) disk margins",
        "",
        "The loop opened at several signals at once; the disk margin guarantees stability for simultaneous, "
        "independent gain and phase changes inside the disk in every channel (structured singular value "
        "bound, python-control `disk_margins` with slycot).",
        "",
        "| opened at | continuous: alpha, gain range, phase [deg] | sampled: alpha, gain range, phase [deg] |",
        "| --- | --- | --- |",
    ]
    for ml in fm.multiloop:
        c, s = ml.continuous, ml.sampled
        lines.append(
            f"| {', '.join(ml.at)} | {c.alpha:.4f}, [{c.gain[0]:.3f}, {_f(c.gain[1], '.3f')}], {c.phase:.1f} | "
            f"{s.alpha:.4f}, [{s.gain[0]:.3f}, {_f(s.gain[1], '.3f')}], {s.phase:.1f} |"
        )
    lines += [
        "",
        "Bode: the frequency axis runs past the Nyquist frequency `pi/T` (dotted line), where the sampled "
        "loop crosses -180 deg again (its upper gain margin); the bars are the gain margins (from 0 dB to "
        "`|L|` at the phase crossings) and the phase margins (from -180 deg to the phase at the gain crossover).",
        "",
        f"![Bode]({figures['bode']})",
        "",
        "Nyquist: the full contours (the arcs of the poles at `s = 0`, `z = 1` clipped to a circle), and a zoom "
        "on -1 with the disk margin's disk, which the curve touches at the worst frequency.",
        "",
        f"![Nyquist]({figures['nyquist']})",
        "",
        "Root locus: repeated open-loop poles carry their multiplicity (`x3`: a triple pole, such as the "
        "double integrator with the integral term at the origin), on the damping-ratio / natural-frequency grid.",
        "",
        f"![Root locus]({figures['root_locus']})",
        "",
        f"![Sensitivity]({figures['sensitivity']})",
        "",
    ]
    if fm.erosion:
        lines += [
            "### Margin erosion",
            "",
            "The sampled margins as the controller period grows, as a pure delay is put on the rotor commands, "
            f"and as a first-order motor lag `w' = (w_cmd - w) / tau_m` is added (each at the {T:g} ms period "
            "where it applies, the others nominal). The phase margin falls by about `w_gc * delay` and "
            "`atan(w_gc * tau_m)`. In the figure the disk margin is drawn as what it guarantees, the "
            "gain-reduction factor `(1 - alpha/2) / (1 + alpha/2)` and the phase `2 atan(alpha/2)`, beside the "
            "loop-at-a-time margins; the arrows mark the direction of less margin (a rising gain-reduction "
            "factor is less margin).",
            "",
        ]
        lines += _erosion_table(fm.erosion, "period", "period [ms]") + [""]
        lines += _erosion_table(fm.erosion, "delay", "delay [ms]") + [""]
        lines += _erosion_table(fm.erosion, "motor_tau", "tau_m [ms]") + [""]
        lines += [f"![Erosion]({figures['erosion']})", ""]
    if fm.validation:
        lines += [
            "### Nonlinear validation of the margins",
            "",
            "Each figure found again on the nonlinear flight: symquad's compiled closed loop from a 1 deg/s "
            "body-rate kick on the axis at hover, anti-windup `none`; bisection on the loop-gain factor of that "
            "torque and on a pure input delay (whole plant steps) for where the envelope's growth rate crosses "
            "zero." + (" Identical loops are validated once." if groups else ""),
            "",
            "| loop | gain reduction: linear | nonlinear | ratio | delay margin [ms]: linear | nonlinear | ratio |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for v in fm.validation:
            g_nl, d_nl = v.gain_reduction[1], v.delay_margin[1]
            lines.append(
                f"| {v.at} ({v.axis}) | {v.gain_reduction[0]:.4f} | {_f(g_nl, '.4f')} | "
                f"{_f(v.gain_ratio, '.4f')} | {1e3 * v.delay_margin[0]:.1f} | "
                f"{_f(None if d_nl is None else 1e3 * d_nl, '.1f')} | {_f(v.delay_ratio, '.4f')} |"
            )
        amps = [v for v in fm.validation if v.reset_amplitude is not None]
        if amps:
            v = amps[0]
            lines += [
                "",
                f"With the paper's default `reset` anti-windup the same loop at 0.9 times the gain-reduction "
                f"factor does not diverge: the integrators are reset whenever one exceeds the threshold, so the "
                f"flight settles into a bounded limit cycle of {v.reset_amplitude:.4f} rad ({v.at}) instead.",
            ]
        lines += [""]
    return lines


def margins_text(fm: FlightMargins) -> str:
    """The plain-text form of ``symquad margins --format text``: one line per loop, then the
    multiloop disk margins and (if run) the validation."""
    if not isinstance(fm, FlightMargins):
        raise ParameterError(f"fm must be a FlightMargins, got {type(fm).__name__}")
    g = fm.gains
    out = [
        f"margins of {fm.params.name!r}: gains kd {g.kd:g} kp {g.kp:g} ki {g.ki:g}, controller period "
        f"{1e3 * fm.period:g} ms, input delay {1e3 * fm.delay:g} ms, motor tau {1e3 * fm.motor_tau:g} ms",
        "",
        f"  {'loop':<22}{'GM lower':>10}{'GM upper':>10}{'PM deg':>9}{'w_gc':>9}{'DM ms':>9}{'Ms':>8}{'Mt':>8}"
        f"{'disk':>8}",
    ]
    for pm in fm.loops:
        for kind, m in (("continuous", pm.continuous), ("sampled", pm.sampled)):
            lo, hi = m.gain_margin
            out.append(
                f"  {pm.at + ' ' + kind:<22}{_f(lo if lo > 0 else None):>10}{_f(hi):>10}"
                f"{m.phase_margin:>9.2f}{_list(m.w_gc, '.3f', 1):>9}{1e3 * m.delay_margin:>9.1f}"
                f"{m.ms:>8.3f}{m.mt:>8.3f}{m.disk.alpha:>8.4f}"
            )
    out += ["", "  multiloop disk margins (alpha, gain range, phase deg):"]
    for ml in fm.multiloop:
        for kind, d in (("continuous", ml.continuous), ("sampled", ml.sampled)):
            out.append(
                f"    {','.join(ml.at):<28}{kind:<12}{d.alpha:.4f}  [{d.gain[0]:.3f}, {_f(d.gain[1], '.3f')}]"
                f"  {d.phase:.1f}"
            )
    if fm.identical:
        same = [" = ".join(grp) for grp in fm.identical if len(grp) > 1]
        if same:
            out += ["", "  identical loops: " + "; ".join(same)]
    if fm.validation:
        out += ["", "  nonlinear validation (linear -> nonlinear, ratio):"]
        for v in fm.validation:
            out.append(
                f"    {v.at:<10} gain reduction {v.gain_reduction[0]:.4f} -> {_f(v.gain_reduction[1], '.4f')}"
                f" ({_f(v.gain_ratio, '.4f')}); delay margin {1e3 * v.delay_margin[0]:.1f} ms -> "
                f"{_f(None if v.delay_margin[1] is None else 1e3 * v.delay_margin[1], '.1f')} ms "
                f"({_f(v.delay_ratio, '.4f')})"
            )
    return "\n".join(out)


def cascade_margins_text(cm) -> str:
    """The plain-text form of ``symquad margins --controller cascade``: a table of every break point
    (sampled loop: gain margins, phase margin, crossover, delay margin, disk margin, bandwidth of ``T``),
    the bandwidths and separations per level and axis, the multiloop disk margins and (if run) the
    nonlinear validation. ``cm`` is a :class:`~symquad.analysis.cascade_margins.CascadeMargins`."""
    from ..analysis.cascade_margins import CascadeMargins

    if not isinstance(cm, CascadeMargins):
        raise ParameterError(f"cm must be a CascadeMargins, got {type(cm).__name__}")
    op = cm.operating_point
    where = "hover" if op.kind == "hover" else f"steady flight at {', '.join(f'{v:g}' for v in op.velocity)} m/s"
    rate = "" if cm.outer_ratio == 1 else f", outer loops every {cm.outer_ratio} periods (lifted loops)"
    out = [
        f"cascade margins of {cm.params.name!r} at {where}: controller period {1e3 * cm.period:g} ms{rate}",
        "",
        f"  {'loop':<15}{'GM lower':>10}{'GM upper':>10}{'PM deg':>9}{'w_gc':>9}{'DM ms':>9}{'disk':>8}"
        f"{'bw rad/s':>10}{'bw cont.':>10}",
    ]
    for pm in cm.loops:
        m = pm.sampled
        if not pm.loop or m is None:
            out.append(f"  {pm.at:<15}  not a loop (no feedback passes this signal)")
            continue
        if not m.stable:
            out.append(f"  {pm.at:<15}  unstable ({len(m.unstable_poles)} closed-loop poles outside the unit circle)")
            continue
        lo, hi = m.gain_margin
        out.append(
            f"  {pm.at:<15}{_f(lo if lo > 0 else None):>10}{_f(hi):>10}{m.phase_margin:>9.2f}"
            f"{_list(m.w_gc, '.3f', 1):>9}{1e3 * m.delay_margin:>9.1f}{m.disk.alpha:>8.4f}"
            f"{_f(pm.bandwidth['sampled'], '.4g'):>10}{_f(pm.bandwidth['continuous'], '.4g'):>10}"
        )
    out += ["", "  closed-loop bandwidths [rad/s] (-3 dB of T = L / (1 + L), sampled loops):"]
    for level, row in cm.bandwidths.items():
        out.append(f"    {level:<5}" + "  ".join(f"{axis} {_f(v, '.4g')}" for axis, v in row.items()))
    out += ["", "  separations (ratio of bandwidths):"]
    for name, row in cm.separations.items():
        out.append(f"    {name:<9}" + "  ".join(f"{axis} {_f(v, '.3g')}" for axis, v in row.items()))
    if cm.multiloop:
        out += ["", "  multiloop disk margins (alpha, gain range, phase deg):"]
        for ml in cm.multiloop:
            for kind, d in (("continuous", ml.continuous), ("sampled", ml.sampled)):
                out.append(
                    f"    {','.join(ml.at):<28}{kind:<12}{d.alpha:.4f}  [{d.gain[0]:.3f}, {_f(d.gain[1], '.3f')}]"
                    f"  {d.phase:.1f}"
                )
    if cm.validation:
        out += ["", "  nonlinear validation of the gain margins (linear -> nonlinear):"]
        for v in cm.validation:
            out.append(
                f"    {v.at:<15} lower {_f(v.lower[0] if v.lower[0] > 0 else None, '.4f')} -> {_f(v.lower[1], '.4f')}"
                f"; upper {_f(v.upper[0], '.4f')} -> {_f(v.upper[1], '.4f')} ({v.runs} flights"
                + ("" if v.factor_on == "deviation" else "; the factor scales the whole signal, its trim too")
                + ")"
            )
    return "\n".join(out)


def render_cascade_margins(cm) -> list[str]:
    """Markdown lines of the cascade's margins table (a
    :class:`~symquad.analysis.cascade_margins.CascadeMargins`): every break point's sampled loop with
    its bandwidth, then the bandwidths and separations per level, and the validation if it was run."""
    from ..analysis.cascade_margins import CascadeMargins

    if not isinstance(cm, CascadeMargins):
        raise ParameterError(f"cm must be a CascadeMargins, got {type(cm).__name__}")
    lines = [
        "| break point | GM lower | GM upper | PM [deg] | w_gc [rad/s] | delay margin [ms] | disk alpha | "
        "bandwidth of T [rad/s] |",
        "| --- | ---: | ---: | ---: | --- | ---: | ---: | ---: |",
    ]
    for pm in cm.loops:
        m = pm.sampled
        if not pm.loop or m is None:
            lines.append(f"| {pm.at} | not a loop | | | | | | |")
        elif not m.stable:
            lines.append(f"| {pm.at} | unstable | | | | | | |")
        else:
            lo, hi = m.gain_margin
            lines.append(
                f"| {pm.at} | {_f(lo if lo > 0 else None)} | {_f(hi)} | {m.phase_margin:.2f} | {_list(m.w_gc)} | "
                f"{1e3 * m.delay_margin:.1f} | {m.disk.alpha:.4f} | {_f(pm.bandwidth['sampled'])} |"
            )
    lines += ["", "| loops | bandwidth ratio, by axis |", "| --- | --- |"]
    for name, row in cm.separations.items():
        lines.append(f"| {name} | " + ", ".join(f"{axis} {_f(v, '.3g')}" for axis, v in row.items()) + " |")
    if cm.validation:
        lines += [
            "",
            "| validated at | GM lower: linear | nonlinear | GM upper: linear | nonlinear | flights |",
            "| --- | ---: | ---: | ---: | ---: | ---: |",
        ]
        for v in cm.validation:
            lines.append(
                f"| {v.at} | {_f(v.lower[0] if v.lower[0] > 0 else None)} | {_f(v.lower[1])} | {_f(v.upper[0])} | "
                f"{_f(v.upper[1])} | {v.runs} |"
            )
    return lines
