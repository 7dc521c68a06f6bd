"""Tests of the full report: collect_report's physics, the rendered files, and `symquad report`."""

import json
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose

from symquad.cli.commands import main
from symquad.errors import ParameterError
from symquad.linear.formats import linear_from_json
from symquad.model import presets
from symquad.model.equations import build_model
from symquad.report.collect import collect_report
from symquad.report.markdown import write_report


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return collect_report(presets.gibiansky(), seed=1, backend="auto", cache_dir=tmp_path_factory.mktemp("cache"))


def test_report_data_physics(data):
    p = presets.gibiansky()
    # PD under a constant torque: tau / (Ixx Kp), by hand; a working integrator removes it.
    assert data.disturbance_torque / (p.Ixx * 3.0) == pytest.approx(data.pd_offset)
    assert data.disturbance["PD"]["phi"][-1] == pytest.approx(data.pd_offset, rel=2e-3)
    assert abs(data.disturbance["PID, none"]["phi"][-1]) < 0.01 * data.pd_offset
    assert abs(data.disturbance["PID, clamp"]["phi"][-1]) < 0.01 * data.pd_offset
    # The paper's reset keeps the integrator near zero: most of the PD's offset stays.
    assert data.disturbance["PID, reset (paper)"]["phi"][-1] > 0.5 * data.pd_offset
    # The kick settles and every run stayed finite.
    assert data.kick.ok and np.abs(data.kick.stack(["phi", "theta"])[-1]).max() < 1e-2
    for r in (*data.disturbance.values(), *data.antiwindup.values()):
        assert r.ok and np.all(np.isfinite(r.states))
    # Linearity: the linear model holds for small kicks and fails for the paper's; the gap grows with the kick.
    errors = [c.error for c in data.linearity]
    assert errors[0] < 0.01 and errors[-1] > 0.1 and errors == sorted(errors)

    # Saturation: clamping the integrator reduces the overshoot of the unprotected PID.
    def overshoot(r):
        psi = r["psi"]
        i0 = np.argmax(np.abs(psi))
        return -psi[i0:].min() if psi[i0] > 0 else psi[i0:].max()

    assert overshoot(data.antiwindup["clamp"]) < 0.9 * overshoot(data.antiwindup["none"])


def test_written_report(data, tmp_path):
    path = write_report(data, tmp_path / "out")
    text = path.read_text()
    for fig in re.findall(r"\]\((figures/[^)]+)\)", text):
        assert (path.parent / fig).stat().st_size > 5000, fig
    assert len(re.findall(r"\]\((figures/[^)]+)\)", text)) == 12  # with the sensor trade-off and the cascade's two
    # the loop as flown: rotor-level and multiloop margins, erosion and the nonlinear validation
    fm = data.margins
    roll = fm.loop("tau_phi").sampled
    assert f"| tau_phi sampled 5 ms | {roll.gain_margin[0]:.4g} | {roll.gain_margin[1]:.4g} |" in text
    assert "| w4 continuous |" in text and "| w1, w2, w3, w4 |" in text and "### Margin erosion" in text
    (v,) = fm.validation  # the three torque loops are one loop at hover: validated once
    assert f"| tau_phi (roll) | {v.gain_reduction[0]:.4f} | {v.gain_reduction[1]:.4f} |" in text
    assert v.gain_ratio == pytest.approx(1, abs=0.01) and v.delay_ratio == pytest.approx(1, abs=0.02)
    la = data.hover.loops["roll"]
    assert f"| roll | {la.gain_reduction_margin:.3f} | {la.phase_margin:.1f} |" in text
    assert "639.34" in text
    sys = linear_from_json((path.parent / "hover_linear.json").read_text())
    assert_allclose(sys.A, data.hover.linear.A, rtol=0, atol=0)
    header = (path.parent / "kick.csv").read_text().splitlines()[0].split(",")  # plain CSV, units beside it
    units = {c["name"]: c["unit"] for c in json.loads((path.parent / "kick.json").read_text())["columns"]}
    assert header[0] == "time" and "phi" in header and units["phi"] == "rad"
    with pytest.raises(ParameterError, match="ReportData"):
        write_report({"hover": None}, tmp_path)


def test_report_with_tuned_gains_compares_the_designs(data):
    import collections
    import dataclasses

    from symquad.design.compare import compare_designs
    from symquad.report.markdown import render_markdown

    tuned = {
        "roll": {"kd": 10.1, "kp": 52.9, "ki": 16.4},
        "pitch": {"kd": 10.3, "kp": 44.8, "ki": 12.0},
        "yaw": {"kd": 3.4, "kp": 5.1, "ki": 0.9},
    }
    designs = compare_designs(
        build_model(presets.gibiansky()), tuned, t_final=1.0, margin_kinds=("torque",), backend="casadi"
    )
    text = render_markdown(dataclasses.replace(data, designs=designs), collections.defaultdict(lambda: "f.png"))
    assert "## 5. The loop with sensors" in text  # the designs follow it
    assert "## 6. Designs: the paper's PID, the tuned PID and LQR" in text
    for name, d in designs.designs.items():
        assert f"| {name} | {d.description} | {d.kick_cost:.4g} |" in text


def test_cli_report(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", "--preset", "x450", "--out", str(out), "--backend", "casadi"]) == 0
    assert "x450" in (out / "report.md").read_text()
    assert "report.md" in capsys.readouterr().out
    assert main(["report", "--out", str(out), "--params", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("symquad: error:") and err.count("\n") == 1


def test_text_describes_the_plan_that_ran(data):
    # The anti-windup study really ran at the plan's saturation ratio (w_max / hover speed) and kick...
    low = data.antiwindup["none"].meta
    assert data.plan.saturation_ratio == pytest.approx(1.095)
    assert np.degrees(data.antiwindup["none"]["wz"][0]) == pytest.approx(data.plan.saturation_kick)
    assert [c.kick for c in data.linearity] == list(data.plan.linearity_kicks)
    assert low["plant"].endswith("-low-w_max")
    # ... and the text takes its numbers from the plan, not from literals of its own.
    import dataclasses

    from symquad.report.markdown import render_markdown
    from symquad.report.plan import ReportPlan

    figs = {
        k: f"figures/{k}.png"
        for k in (
            "bode",
            "nyquist",
            "root_locus",
            "kick",
            "disturbance",
            "antiwindup",
            "linearity",
            "sensitivity",
            "erosion",
            "designs",
            "tradeoff",
            "cascade_path",
            "cascade_error",
        )
    }
    other = dataclasses.replace(
        data,
        plan=ReportPlan(
            saturation_ratio=1.25,
            saturation_kick=123.0,
            linearity_direction=(1.0, 0.25, -0.5),
            saturation_settle_band=3.0,
        ),
    )
    text = render_markdown(other, figs)
    assert "123 deg/s yaw kick" in text and "1.25 times the hover speed" in text
    assert "direction (1, 0.25, -0.5)" in text and "within 3 deg after" in text


def test_disturbance_table_is_in_the_figure_unit(data):
    # The constant-torque figure draws roll in degrees (sim_figures.plot_comparison): the table does too.
    import collections

    from symquad.report.markdown import render_markdown

    text = render_markdown(data, collections.defaultdict(lambda: "f.png"))
    assert "| controller | final roll [deg] | final / PD prediction |" in text
    assert "final roll [rad]" not in text
    for label, r in data.disturbance.items():
        final = r["phi"][-1]  # [rad], from the flight itself
        assert f"| {label} | {np.degrees(final):.3f} | {final / data.pd_offset:.3f} |" in text
    assert f"= {np.degrees(data.pd_offset):.2f} deg" in text
