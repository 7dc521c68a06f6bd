"""Tests of symquad.analysis.cascade_margins: the cascade's loops at every level against hand-written loops,
its linearisation against central differences of the compiled step, its margins against nonlinear flights,
and the CLI's JSON against the API."""

import contextlib
import io
import json
import math

import numpy as np
import pytest

from symquad import build_model
from symquad.analysis.cascade_margins import (
    CASCADE_POINTS,
    analyze_cascade,
    cascade_loop,
    cascade_trim,
    linearize_cascade,
    loop_bandwidth,
    point_level,
)
from symquad.analysis.margins import frequency_response, loop_margins
from symquad.analysis.validation import growth_rate
from symquad.cli.commands import main
from symquad.control.cascade import CASCADE_STATE_LAYOUT, OUTER_BREAK_POINTS, cascade_controller, default_cascade
from symquad.errors import ParameterError
from symquad.loop.kernels import kernel_key, prepare
from symquad.model import presets
from symquad.model.equations import N_STATES
from symquad.model.operating_point import trim
from symquad.sim.runner import closed_loop

P = presets.gibiansky()
MODEL = build_model(P)
T = 0.005
TINY = 1e-9  # an outer loop this weak leaves the inner loop alone to ~1e-9


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.getbasetemp() / "symquad-margins-cache"


def _isolated(**changes):
    """The default cascade with every loop outside the ones named in ``changes`` made negligible."""
    weak = {
        "pos_p": {"xy": TINY, "z": TINY},
        "vel_p": {"xy": TINY, "z": TINY},
        "vel_i": {"xy": 0.0, "z": 0.0},
        "att_p": {"roll_pitch": TINY, "yaw": TINY},
        "rate_i": {"roll_pitch": 0.0, "yaw": 0.0},
    }
    weak.update(changes)
    return cascade_controller(P, default_cascade(P).replace(**weak), period=T)


def _discrete_first_order_bandwidth(a: float) -> float:
    """-3 dB frequency of T(z) = a / (z - 1 + a): |T(e^{j th})|^2 = 1/2 solved for th."""
    c = (1 + (1 - a) ** 2 - 2 * a**2) / (2 * (1 - a))
    return math.acos(c) / T


def test_rate_loop_is_the_sampled_first_order_loop():
    # alpha = rate_p (w_sp - w), w' = alpha held over the period: L(z) = rate_p T / (z - 1), T = a / (z - 1 + a)
    kp = 31.0
    ctl = _isolated(rate_p={"roll_pitch": kp, "yaw": 4.0})
    L = cascade_loop(MODEL, ctl, "tau_phi")
    w = np.logspace(-1, math.log10(0.9 * math.pi / T), 40)
    expected = kp * T / (np.exp(1j * w * T) - 1)
    assert np.allclose(frequency_response(L, w), expected, rtol=1e-6)
    assert loop_bandwidth(L) == pytest.approx(_discrete_first_order_bandwidth(kp * T), rel=1e-7)
    # the same law acting continuously: L = rate_p / s, bandwidth rate_p
    assert loop_bandwidth(cascade_loop(MODEL, ctl, "tau_phi", sampled=False)) == pytest.approx(kp, rel=1e-6)
    m = loop_margins(L)
    assert m.w_gc[-1] == pytest.approx(2 / T * math.asin(kp * T / 2), rel=1e-6)  # |a / (e^{jwT} - 1)| = 1


def test_attitude_loop_around_a_fast_rate_loop():
    # phi+ = phi + T p + T^2/2 alpha, p+ = p + T alpha, alpha = b (u - p); the cascade's value y = -a phi
    a, b = 5.0, 60.0
    ctl = _isolated(att_p={"roll_pitch": a, "yaw": TINY}, rate_p={"roll_pitch": b, "yaw": 4.0})
    A = np.array([[1.0, T - b * T**2 / 2], [0.0, 1 - b * T]])
    B = np.array([b * T**2 / 2, b * T])
    w = np.logspace(-1, math.log10(0.9 * math.pi / T), 40)
    hand = np.array([a * np.linalg.solve(np.exp(1j * wk * T) * np.eye(2) - A, B)[0] for wk in w])
    L = cascade_loop(MODEL, ctl, "rate_sp_roll")
    assert np.allclose(frequency_response(L, w), hand, rtol=1e-6)
    # continuous: T = a b / (s^2 + b s + a b); its -3 dB point from |T|^2 = 1/2, and near att_p, off by the separation
    x = (-(b**2 - 2 * a * b) + math.sqrt((b**2 - 2 * a * b) ** 2 + 4 * (a * b) ** 2)) / 2
    bw = loop_bandwidth(cascade_loop(MODEL, ctl, "rate_sp_roll", sampled=False))
    assert bw == pytest.approx(math.sqrt(x), rel=1e-6)
    assert abs(bw / a - 1) < 2 * a / b


def test_default_cascade_levels_are_separated():
    cm = analyze_cascade(MODEL, cascade_controller(P), points=[p for p in CASCADE_POINTS if not p.startswith("w")])
    bw = cm.bandwidths
    g = cm.gains
    # each loop's bandwidth near its proportional gain (loose: the neighbouring levels shift it)
    assert 0.8 < bw["rate"]["roll"] / g.rate_p.roll_pitch < 2.0
    assert 0.8 < bw["att"]["roll"] / g.att_p.roll_pitch < 2.5
    assert 0.8 < bw["pos"]["x"] / g.pos_p.xy < 2.0
    for name, row in cm.separations.items():
        assert all(v is not None and v > 2.5 for v in row.values()), (name, row)
    assert cm.separations["rate/att"]["roll"] == pytest.approx(bw["rate"]["roll"] / bw["att"]["roll"])
    assert cm.separations["att/vel"]["x"] == pytest.approx(bw["att"]["pitch"] / bw["vel"]["x"])
    yaw = cm.loop("att_sp_yaw")  # the heading comes from the reference: no loop
    assert not yaw.loop and yaw.sampled is None and yaw.to_dict()["sampled"] is None
    assert all(pm.sampled.stable for pm in cm.loops if pm.loop)


@pytest.mark.parametrize("velocity", [None, (3.0, 1.0, 0.5)])
def test_linearisation_is_the_compiled_step_differentiated(velocity, cache):
    ctl = cascade_controller(P)
    op = None if velocity is None else trim(MODEL, velocity=velocity, position=(0, 0, 10))
    sys = linearize_cascade(MODEL, ctl, op)
    fns, _ = prepare(kernel_key("rollout", "none", 1, 1, kind="cascade", backend="auto", cache_dir=cache))
    step = fns["cl_step"]
    xa0 = sys.xa0
    r0 = cascade_trim(MODEL, ctl, op)[1]
    d0 = np.zeros(6)

    def f(xa):
        return np.array(step(xa, r0, d0, MODEL.p0, ctl.vector())[0]).ravel()

    nxt = f(xa0)
    moved = xa0.copy()
    moved[:3] += T * xa0[3:6]  # a trim moves at its velocity: constant speed, the position advances
    assert np.allclose(nxt, moved, rtol=0, atol=1e-9)
    A = np.asarray(sys.A)
    for i in range(len(xa0)):
        h = 1e-6 * max(1.0, abs(xa0[i]))
        e = np.zeros(len(xa0))
        e[i] = h
        fd = (f(xa0 + e) - f(xa0 - e)) / (2 * h)
        assert np.allclose(A[:, i], fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(fd).max())), sys.state_labels[i]


def _grow(ctl, x0, t_final, name, cache):
    res = closed_loop(MODEL, ctl, backend="auto", cache_dir=cache).run(x0, t_final)
    return growth_rate(res.time, np.asarray(res[name]), t_start=0.25 * t_final)


def test_gain_margin_at_the_acceleration_setpoint_is_the_velocity_gains_scaled(cache):
    # a_sp = vel_p e_v + I_v - vel_d dv/dt: scaling vel_p, vel_i, vel_d scales its feedback part
    g = default_cascade(P).replace(vel_d={"xy": 0.02, "z": 0.0})
    ctl = cascade_controller(P, g)
    m = loop_margins(cascade_loop(MODEL, ctl, "acc_sp_x"))
    assert m.gain_margin[0] == 0.0 and loop_margins(cascade_loop(MODEL, ctl, "acc_sp_y")).gain_margin == m.gain_margin
    k = m.gain_margin[1]
    x0 = np.array([0, 0, 10, 1e-4] + [0.0] * 8)
    rates = []
    for factor in (0.97 * k, 1.03 * k):
        scaled = g.replace(
            **{n: {"xy": getattr(g, n).xy * factor, "z": getattr(g, n).z} for n in ("vel_p", "vel_i", "vel_d")}
        )
        rates.append(_grow(cascade_controller(P, scaled), x0, 10.0, "vx", cache))
    assert rates[0] < 0 < rates[1]


def test_validation_finds_the_margins_in_flight(cache):
    # hover, the lifted loop of a multi-rate cascade, and a constant-velocity trim (the factor on the deviation)
    ctl = cascade_controller(P, outer_ratio=3)
    cm = analyze_cascade(MODEL, ctl, points=["acc_sp_z"], validate=True, cache_dir=cache)
    v = cm.validation[0]
    assert v.lower[1] == pytest.approx(v.lower[0], rel=1e-3) and v.upper[1] == pytest.approx(v.upper[0], rel=1e-3)
    assert cm.loop("acc_sp_z").dt == pytest.approx(3 * T)
    op = trim(MODEL, velocity=(3.0, 1.0, 0.5), position=(0, 0, 10))
    cm = analyze_cascade(
        MODEL, cascade_controller(P), op=op, points=["vel_sp_x"], validate=["vel_sp_x"], cache_dir=cache
    )
    v = cm.validation[0]
    assert v.factor_on == "deviation" and v.trim_value == pytest.approx(3.0)
    assert v.lower == (0.0, None) and v.upper[1] == pytest.approx(v.upper[0], rel=1e-3)
    assert v.to_dict()["gain_margin"]["upper"]["linear"] == v.upper[0]


def test_the_trim_memory_holds_the_drag():
    op = trim(MODEL, velocity=(2.0, 0.0, 0.0), position=(0, 0, 10))
    xa0, r0 = cascade_trim(MODEL, cascade_controller(P), op)
    z = CASCADE_STATE_LAYOUT.unpack(xa0[N_STATES:])
    # zero errors: the thrust balances weight and drag, F = m g e_z + kd v, and the acceleration setpoint
    # asks for its direction, a_x = g F_x / F_z (feed-forward and integrator together)
    F = np.asarray(z["thrust_held"], float)
    assert F[0] == pytest.approx(P.kd * 2.0, rel=1e-9) and F[2] == pytest.approx(P.mass * P.gravity, rel=1e-9)
    out = cascade_controller(P).evaluate(xa0[:N_STATES], r0, xa0[N_STATES:])
    assert out["acc_sp"][0] == pytest.approx(P.gravity * F[0] / F[2], rel=1e-9)
    assert np.allclose(out["z_next"], xa0[N_STATES:], rtol=1e-12, atol=1e-12)
    assert r0[3:6].tolist() == [2.0, 0.0, 0.0]
    with pytest.raises(ParameterError, match="cannot hold"):
        cascade_trim(MODEL, cascade_controller(P), trim(MODEL, velocity=(6.0, 0.0, 0.0), position=(0, 0, 10)))


def test_bad_inputs():
    ctl = cascade_controller(P, outer_ratio=2)
    with pytest.raises(ParameterError, match="inner break point"):
        cascade_loop(MODEL, ctl, "rate_sp_roll")
    assert cascade_loop(MODEL, ctl, "acc_sp_x").dt == pytest.approx(2 * T)
    assert [pm.at for pm in analyze_cascade(MODEL, ctl).loops] == list(OUTER_BREAK_POINTS)
    with pytest.raises(ParameterError, match="CascadeController"):
        cascade_loop(MODEL, object(), "acc_sp_x")
    with pytest.raises(ParameterError, match="at must be one of"):
        cascade_loop(MODEL, cascade_controller(P), "acc_sp_w")
    with pytest.raises(ParameterError, match="validate"):
        analyze_cascade(MODEL, cascade_controller(P), points=["tau_phi"], validate=["tau_phi"])
    with pytest.raises(ParameterError, match="multi-rate"):
        linearize_cascade(MODEL, ctl)
    assert point_level("vel_sp_z") == ("vel_sp", "z")


def _cli(*argv) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(list(argv)) == 0
    return out.getvalue()


def test_cli_json_is_the_api():
    data = json.loads(_cli("margins", "--controller", "cascade", "--format", "json"))
    api = json.loads(json.dumps(analyze_cascade(MODEL, cascade_controller(P)).to_dict(), allow_nan=False))
    assert data == api
    assert [e["at"] for e in data["loops"]] == list(CASCADE_POINTS)
    assert set(data["loops"][0]) >= {"at", "axis", "continuous", "sampled"}
    steady = json.loads(_cli("margins", "--controller", "cascade", "--velocity", "2,0,0", "--format", "json"))
    assert steady["operating_point"]["velocity"] == [2.0, 0.0, 0.0]
    text = _cli("margins", "--controller", "cascade")
    assert "att_sp_yaw       not a loop" in text and "separations" in text


@pytest.mark.parametrize(
    "argv, word",
    [
        (["--velocity", "1,0,0"], "--velocity"),
        (["--controller", "cascade", "--delay", "0.01"], "--delay"),
        (["--controller", "cascade", "--kp", "2"], "--cascade FILE"),
        (["--controller", "cascade", "--velocity", "6,0,0"], "cannot hold"),
        (["--controller", "cascade", "--velocity", "1,0"], "VX,VY,VZ"),
        (["--outer-ratio", "2"], "--outer-ratio"),
    ],
)
def test_cli_bad_cascade_margins_are_one_line_exit_2(argv, word, tmp_path, capsys):
    out = tmp_path / "m.json"
    with contextlib.suppress(SystemExit):
        status = main(["margins", *argv, "--out", str(out)])
        assert status == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("symquad: error:") and word in err[0], err
    assert not out.exists()


def test_the_sensor_chain_is_in_the_sampled_loops():
    from symquad.control.sensors import SensorChain

    chain = SensorChain(gyro_cutoff=30.0)
    cm = analyze_cascade(MODEL, cascade_controller(P), points=["tau_phi"], sensors=chain)
    pm = cm.loop("tau_phi")
    assert any(s.startswith("gyro") for s in pm.loop_sampled.state_labels)
    assert not any(s.startswith("gyro") for s in pm.loop_continuous.state_labels)
    bare = analyze_cascade(MODEL, cascade_controller(P), points=["tau_phi"]).loop("tau_phi")
    assert pm.sampled.phase_margin < bare.sampled.phase_margin  # the filter's lag costs phase
    assert cm.to_dict()["sensors"] == chain.to_dict()


def test_the_report_table_has_a_row_per_break_point():
    from symquad.report.margins_markdown import cascade_margins_text, render_cascade_margins

    cm = analyze_cascade(MODEL, cascade_controller(P), points=["tau_phi", "att_sp_yaw", "acc_sp_x"])
    lines = render_cascade_margins(cm)
    rows = [ln for ln in lines[2:] if ln.startswith("| ") and ln.split(" | ")[0][2:] in CASCADE_POINTS]
    assert [r.split(" | ")[0][2:] for r in rows] == ["att_sp_yaw", "acc_sp_x", "tau_phi"]
    assert "not a loop" in rows[0] and f"{cm.loop('tau_phi').sampled.phase_margin:.2f}" in rows[2]
    assert cascade_margins_text(cm).count("\n") > 10
    with pytest.raises(ParameterError, match="CascadeMargins"):
        render_cascade_margins(object())
