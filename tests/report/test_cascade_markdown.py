"""The section "The whole flight controller": every number it prints is the flight's or the analysis's."""

import dataclasses
import json
import re

import numpy as np
import pytest

from symquad import build_model, presets
from symquad.analysis.cascade_margins import LOOP_LEVELS
from symquad.control.cascade import default_cascade
from symquad.control.missions import mission_from_table
from symquad.errors import ParameterError
from symquad.report.cascade_markdown import CASCADE_FIGURES, cascade_section
from symquad.report.collect import collect_cascade, collect_report
from symquad.report.markdown import write_report
from symquad.report.plan import REPORT_MISSION, ReportPlan

FIGS = {key: f"figures/{key}.png" for key, _, _ in CASCADE_FIGURES}


@pytest.fixture(scope="module")
def section():
    return collect_cascade(build_model(), ReportPlan(), backend="casadi")


@pytest.fixture(scope="module")
def text(section):
    return "\n".join(cascade_section(section, FIGS, 7, first_figure=12, backend="casadi"))


def _reached_by_hand(t, pos, mission):
    out, k = [], 0
    for w in mission.waypoints:
        while k < len(t) and np.sqrt(np.sum((pos[k] - np.array(w.position)) ** 2)) > mission.acceptance_radius:
            k += 1
        if k == len(t):
            return out + [None] * (len(mission.waypoints) - len(out))
        out.append(float(t[k]))
    return out


def test_the_mission_is_the_plans_and_flies_it(section):
    assert section.mission == REPORT_MISSION and section.default
    f = section.flight
    assert f.ok and f.time[-1] == pytest.approx(ReportPlan().cascade_duration)
    assert np.allclose([f["x"][0], f["y"][0], f["z"][0]], REPORT_MISSION.waypoints[0].position)
    # the flight is the default cascade of the preset at the plan's period, flying the minimum-snap reference
    assert section.controller.gains == default_cascade(presets.default(), ReportPlan().period)
    ref = section.controller.reference.sample(f.time)["position"]
    np.testing.assert_allclose(f.stack(["x_ref", "y_ref", "z_ref"]), ref, rtol=0, atol=1e-12)


def test_tracking_numbers_are_recomputed_from_the_signals(section, text):
    f = section.flight
    pos, ref = f.stack(["x", "y", "z"]), f.stack(["x_ref", "y_ref", "z_ref"])
    d = np.sqrt(((pos - ref) ** 2).sum(axis=1))
    rms, peak = float(np.sqrt(np.mean(d**2))), float(d.max())
    assert f"RMS {rms:.3f} m, largest {peak:.3f} m" in text
    reached = _reached_by_hand(f.time, pos, REPORT_MISSION)
    for i, (w, t) in enumerate(zip(REPORT_MISSION.waypoints, reached), start=1):
        x, y, z = w.position
        at = "not reached" if t is None else f"{t:.2f}"
        assert f"| {i} | ({x:g}, {y:g}, {z:g}) | {at} |" in text
    n = sum(t is not None for t in reached)
    assert f"{n} of {len(reached)} waypoints reached" in text
    assert n == len(reached)  # the default cascade flies the report's mission to every waypoint
    assert "each to be reached within 0.5 m, flown at 1 m/s" in text and "lasts 22 s (backend casadi)" in text
    assert f"{section.controller.reference.duration:.2f} s long" in text


def test_gains_table_is_the_controllers(section, text):
    g = section.controller.gains
    assert f"| `pos_p` | position P | xy {g.pos_p.xy:.4g}, z {g.pos_p.z:.4g} | 1/s |" in text
    assert f"| `rate_p` | rate P | roll_pitch {g.rate_p.roll_pitch:.4g}, yaw {g.rate_p.yaw:.4g} | 1/s |" in text
    assert f"| `tilt_max` | tilt limit | {g.tilt_max:.4g} | rad |" in text
    assert "each loop 4.5 times slower than the one inside it" in text


def _row(pm):
    m = pm.sampled
    lo, hi = m.gain_margin
    hi_s = "inf" if np.isinf(hi) else f"{hi:.4g}"
    d = m.disk
    return (
        f"[{lo:.4g}, {hi_s}] | {m.phase_margin:.2f} | {m.delay_margin:.4f} | "
        f"[{d.gain[0]:.3f}, {d.gain[1]:.3f}], {d.phase:.1f} | {pm.bandwidth['sampled']:.4g} |"
    )


def test_margins_table_is_the_analysis(section, text):
    cm = section.margins
    units = {"rate_sp": "rad/s", "att_sp": "rad", "acc_sp": "m/s^2", "vel_sp": "m/s", "tau": "N m", "w": "rad/s"}
    rows = [ln for ln in text.splitlines() if ln.startswith("| ") and "]" in ln and "disk" not in ln]
    for pm in cm.loops:
        (row,) = [r for r in rows if r.startswith(f"| {pm.at} |")] or [
            ln for ln in text.splitlines() if ln.startswith(f"| {pm.at} |")
        ]
        unit = "N" if pm.at == "thrust" else next(u for k, u in units.items() if pm.at.startswith(k))
        assert f"| {unit} |" in row
        if pm.loop:
            assert row.endswith(_row(pm)), (row, _row(pm))
        else:
            assert pm.at == "att_sp_yaw" and "not a loop" in row  # the heading setpoint is the reference's
    assert "| vel_sp_x | position (x) | m/s |" in text and "| tau_phi | rate (roll) | N m |" in text
    # the separations are the ratios of the bandwidths at the break points that open each loop
    band = {name: {a: cm.loop(at).bandwidth["sampled"] for a, at in axes.items()} for name, axes in LOOP_LEVELS.items()}
    rate_att = band["rate"]["roll"] / band["att"]["roll"]
    att_vel = band["att"]["pitch"] / band["vel"]["x"]
    vel_pos = band["vel"]["z"] / band["pos"]["z"]
    sep = next(ln for ln in text.splitlines() if ln.startswith("| rate / attitude |"))
    assert f"roll {rate_att:.3g}," in sep
    assert f"x {att_vel:.3g}," in next(ln for ln in text.splitlines() if ln.startswith("| attitude / velocity |"))
    assert f"z {vel_pos:.3g} |" in next(ln for ln in text.splitlines() if ln.startswith("| velocity / position |"))
    assert f"| rate | roll {band['rate']['roll']:.4g}, pitch {band['rate']['pitch']:.4g}," in text
    # the nonlinear validation of the outer levels' gain margins, as found
    assert [v.at for v in cm.validation] == list(ReportPlan().cascade_validate)
    for v in cm.validation:
        (lo, lo_nl), (hi, hi_nl) = v.lower, v.upper
        assert lo == cm.loop(v.at).sampled.gain_margin[0] and hi == cm.loop(v.at).sampled.gain_margin[1]
        lo_s = "not searched" if lo == 0 else f"{lo_nl:.4g}"
        hi_s = "no boundary found" if hi_nl is None else f"{hi_nl:.4g}"
        assert f"| {v.at} | {lo:.4g} | {lo_s} | {hi:.4g} | {hi_s} | {v.runs} |" in text


def test_figures_are_numbered_and_the_section_refuses_bad_input(section, text):
    assert text.startswith("## 7. The whole flight controller")
    assert "![Mission path](figures/cascade_path.png)" in text and "*Figure 12: the flown 3-D path" in text
    assert "![Tracking error](figures/cascade_error.png)" in text and "*Figure 13: the 3-D position error" in text
    with pytest.raises(ParameterError, match="cascade_error"):
        cascade_section(section, {"cascade_path": "p.png"}, 7)
    with pytest.raises(ParameterError, match="CascadeSection"):
        cascade_section({"flight": None}, FIGS, 7)
    bare = dataclasses.replace(section, margins=dataclasses.replace(section.margins, validation=None))
    assert "validates none of them" in "\n".join(cascade_section(bare, FIGS, 7))


@pytest.mark.parametrize(
    "kw, word",
    [
        ({"cascade_duration": 5.0}, "cascade_duration must be at least the mission's trajectory"),
        ({"cascade_validate": ("acc_sp_q",)}, "cascade_validate"),
        ({"cascade_validate": "acc_sp_x"}, "cascade_validate must be a tuple"),
        ({"cascade_mission": {"waypoints": []}}, "cascade_mission must be a WaypointMission"),
        ({"cascade_gains": {"pos_p": 1.0}}, "cascade_gains must be a CascadeGains"),
        ({"cascade": 1}, "cascade must be true or false"),
    ],
)
def test_plan_checks_the_cascade_fields(kw, word):
    with pytest.raises(ParameterError, match=re.escape(word)):
        ReportPlan(**kw)


def test_short_report_has_the_section_with_its_figures(tmp_path):
    mission = mission_from_table(
        {"speed": 2.0, "acceptance_radius": 0.6, "waypoints": [{"position": [0, 0, 10]}, {"position": [2, 0, 10]}]}
    )
    plan = ReportPlan(
        linearity_kicks=(1.0,),
        linearity_duration=1.0,
        disturbance_duration=1.0,
        disturbance_runs=(("PD", False, "none"),),
        saturation_duration=1.0,
        saturation_strategies=("none",),
        sensors=False,
        cascade_mission=mission,
        cascade_duration=3.0,
        cascade_validate=("acc_sp_x",),
    )
    data = collect_report(presets.gibiansky(), backend="casadi", plan=plan)
    path = write_report(data, tmp_path / "rep")
    text = path.read_text()
    figures = re.findall(r"\]\((figures/[^)]+)\)", text)
    assert figures[-2:] == ["figures/cascade_path.png", "figures/cascade_error.png"]
    for fig in figures:
        assert (path.parent / fig).stat().st_size > 5000, fig
    assert "## 5. The whole flight controller" in text  # after the nonlinear checks (no sensor section)
    assert f"*Figure {len(figures) - 1}: the flown 3-D path" in text and f"*Figure {len(figures)}: the 3-D" in text
    # the flight as CSV with its sidecar: the tracking metrics the text prints
    side = json.loads((path.parent / "mission.json").read_text())
    rms = side["tracking"]["rms_position_error"]
    assert f"RMS {rms:.3f} m" in text and "| acc_sp_x |" in text
    assert (path.parent / "mission.csv").read_text().splitlines()[0].startswith("time,x,y,z")
