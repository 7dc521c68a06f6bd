"""Tuning the cascade's outer loops: every margin re-derived by a second path, the cost lower on the nonlinear
flight, the inner loops untouched, one margin flown, the CLI's table read back, bad input refused."""

import json
import math

import casadi as ca
import numpy as np
import pytest

from symquad import build_model, presets
from symquad.cli.commands import main
from symquad.control.cascade import (
    CASCADE_SETPOINT_LAYOUT,
    CASCADE_STATE_LAYOUT,
    CASCADE_VECTOR_LAYOUT,
    cascade_controller,
    cascade_from_table,
)
from symquad.control.pid import pid_controller
from symquad.design.cascade_tuning import CONSTRAINED_POINTS, CascadeBounds, cascade_cost, tune_cascade
from symquad.errors import ParameterError
from symquad.loop.step import closed_loop_functions, period_map
from symquad.model.equations import N_PARAMS, N_STATES

P = presets.gibiansky()
M = build_model(P)
HOVER = np.array([0, 0, 10] + [0] * 9, dtype=float)
#: Bounds with a delay margin that is not a whole number of periods, so that a delay of whole
#: periods below it is a clean test; a phase margin the tuning reaches.
BOUNDS = CascadeBounds(min_gain_margin=2.0, min_phase_margin=50.0, min_delay_margin=0.022)
TUNED_FIELDS = {"pos_p", "vel_p", "vel_i", "vel_d"}


@pytest.fixture(scope="module")
def result():
    return tune_cascade(M, cascade_controller(P), constraints=BOUNDS, effort_weight=1e-3, max_iter=60)


# ----- a second linearisation, written out here: period_map's Jacobians at hover --------------------
def _loop(ctl, point, phase=0):
    """``(A_open, B, C)`` of the loop broken at ``point``: L(z) = -C (zI - A_open)^-1 B (the outer loops
    at ``phase``)."""
    nz = len(CASCADE_STATE_LAYOUT)
    xa, u = ca.SX.sym("xa", N_STATES + nz), ca.SX.sym("u")
    r, p = ca.SX.sym("r", len(CASCADE_SETPOINT_LAYOUT)), ca.SX.sym("p", N_PARAMS)
    k = ca.SX.sym("k", len(CASCADE_VECTOR_LAYOUT))
    m = period_map(xa, r, ca.DM.zeros(6), p, k, kind="cascade", perturb={point: u})
    f = ca.Function("f", [xa, u, r, p, k], [ca.jacobian(m["xa_next"], xa), ca.jacobian(m["xa_next"], u)])
    c = ca.Function("c", [xa, r, k], [ca.jacobian(m["taps"][point], xa)])
    xa0 = np.concatenate([HOVER, ctl.initial_memory(HOVER)])
    xa0[N_STATES + CASCADE_STATE_LAYOUT.index("outer_phase")] = phase
    r0 = np.r_[HOVER[0:3], np.zeros(7)]
    A, B = (np.array(v) for v in f(xa0, 0.0, r0, M.p0, ctl.vector()))
    C = np.array(c(xa0, r0, ctl.vector()))
    return A - B @ C, B, C


def _radius(A):
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _phase_margin(Ao, B, C, T):
    """Smallest phase margin [deg] over the gain crossovers of L on a dense grid (linear interpolation)."""
    w = np.geomspace(1e-3, math.pi / T, 20000)
    z = np.exp(1j * w * T)
    n = len(Ao)
    L = np.array([-(C @ np.linalg.solve(zi * np.eye(n) - Ao, B))[0, 0] for zi in z])
    mag = np.abs(L)
    idx = np.where(np.diff(np.sign(mag - 1.0)) != 0)[0]
    pms = [180.0 + math.degrees(np.angle(L[i])) for i in idx]
    return min(((p + 180.0) % 360.0) - 180.0 for p in pms) if pms else math.inf


def test_every_margin_holds_on_an_independently_built_loop(result):
    ctl = cascade_controller(P, result.gains)
    T = ctl.period
    G = BOUNDS.min_gain_margin
    for point in CONSTRAINED_POINTS:
        Ao, B, C = _loop(ctl, point)
        # the closed loop with the loop gain scaled by any k in [1/G, G] is stable (both gain margins)
        for kf in np.geomspace(1 / G, G, 61):
            assert _radius(Ao + kf * B @ C) < 1.0, (point, kf)
        # phase margin, from the frequency response of this loop
        pm = _phase_margin(Ao, B, C, T)
        assert pm >= BOUNDS.min_phase_margin * (1 - 1e-3), (point, pm)
        reported = result.constraints[f"phase_margin/{point}"]["value"]
        assert pm == pytest.approx(reported, abs=0.05) or (math.isinf(pm) and math.isinf(reported))
        # delay margin above 0.022 s: four whole periods of delay (0.02 s) in the loop keep it stable
        q = 4
        n, Z = len(Ao), np.zeros
        Aq = np.block(
            [
                [Ao, Z((n, q - 1)), B],  # the plant side receives the signal delayed by q samples
                [C, Z((1, q))],
                [Z((q - 1, n)), np.eye(q - 1), Z((q - 1, 1))],
            ]
        )
        assert _radius(Aq) < 1.0, point
    # and the reported values are those the margin engine gives (every one met)
    assert all(c["satisfied"] for c in result.constraints.values())
    near = [k for k, c in result.constraints.items() if c["sense"] == ">=" and c["value"] < 1.05 * c["bound"]]
    assert near, "no constraint shaped the result"


def test_the_gain_margin_at_the_acceleration_setpoint_holds_on_the_nonlinear_flight(result):
    """Flights with the loop-gain factor at acc_sp_x just inside and just outside the upper gain margin."""
    ctl = cascade_controller(P, result.gains)
    upper = result.constraints["upper_gain_margin/acc_sp_x"]["value"]
    assert upper >= BOUNDS.min_gain_margin
    n = round(6.0 / ctl.period)
    roll = closed_loop_functions("none", 1, n, kind="cascade")["cl_rollout"]
    x0 = HOVER.copy()
    x0[3] = 2e-3  # a small kick of the velocity
    r = np.tile(np.r_[HOVER[0:3], np.zeros(7)][:, None], (1, n))

    def envelope(factor):
        c = ctl.replace(loop_gains={"acc_sp_x": factor})
        out = np.array(
            roll(np.concatenate([x0, c.initial_memory(x0)]), r, np.zeros((6, n)), P.to_vector(), c.vector())[0]
        )
        vx = np.abs(out[3])
        third = n // 3
        return float(vx[:third].max()), float(vx[-third:].max())

    early, late = envelope(0.9 * upper)
    assert late < early  # inside the margin: the kick decays
    early, late = envelope(1.1 * upper)
    assert late > 2 * early  # outside: it grows


def test_the_cost_decreases_and_is_what_the_nonlinear_flight_gives(result):
    assert result.cost < 0.5 * result.cost_start
    assert result.cost == pytest.approx(sum(v for k, v in result.cost_terms.items() if k != "total"), rel=1e-12)
    # the step term against a small reference step flown on the nonlinear loop (the cost is per 1 m^2;
    # the flight's samples start after the first period, the cost's at the step: + T (1 m)^2)
    for gains, terms in ((result.start, result.cost_terms_start), (result.gains, result.cost_terms)):
        ctl = cascade_controller(P, gains)
        flown = _flown_ise(ctl, 40.0, step=0.01) / 0.01**2 + ctl.period
        assert flown == pytest.approx(terms["step_x"], rel=1e-4)  # nonlinear: O(step) relative
    assert result.cost_terms["step_x"] < result.cost_terms_start["step_x"]
    # and cascade_cost recomputes the same totals
    assert cascade_cost(M, cascade_controller(P, result.gains), effort_weight=1e-3)["total"] == pytest.approx(
        result.cost, rel=1e-9
    )


def _flown_ise(ctl, seconds, step=0.0, force=0.0, axis=0):
    """Integral of the squared position error of one axis on the nonlinear closed loop (cl_rollout)."""
    n = round(seconds / ctl.period)
    roll = closed_loop_functions("none", 1, n, kind="cascade")["cl_rollout"]
    r0 = np.r_[HOVER[0:3], np.zeros(7)]
    r0[axis] += step
    d = np.zeros((6, n))
    d[axis] = force
    xa0 = np.concatenate([HOVER, ctl.initial_memory(HOVER)])
    out = np.array(roll(xa0, np.tile(r0[:, None], (1, n)), d, P.to_vector(), ctl.vector())[0])
    return float(np.sum((out[axis] - r0[axis]) ** 2) * ctl.period)


@pytest.mark.parametrize("ratio", [1, 3])
def test_the_lifted_cost_of_a_multirate_cascade_is_what_it_flies(ratio):
    """The step and wind terms against small steps flown on the nonlinear loop, the outer loops every
    ``ratio`` periods (the cost counts the error at every period of the outer one)."""
    ctl = cascade_controller(P, outer_ratio=ratio)
    J = cascade_cost(M, ctl)
    wind = 0.1 * P.mass * P.gravity
    for axis, name in ((0, "x"), (2, "z")):
        # the flight's samples start after the first period; the cost's at the step (error 1 m there)
        flown = _flown_ise(ctl, 40.0, step=0.01, axis=axis) / 0.01**2 + ctl.period
        assert flown == pytest.approx(J[f"step_{name}"], rel=1e-6)
        f = 0.01 * wind  # the wind step starts at the trim: no error at the first sample
        assert _flown_ise(ctl, 40.0, force=f, axis=axis) / 0.01**2 == pytest.approx(J[f"wind_{name}"], rel=1e-6)


def test_a_multirate_cascade_is_tuned_on_its_lifted_loops():
    ctl = cascade_controller(P, outer_ratio=2)
    res = tune_cascade(M, ctl, loops="velocity", max_iter=15)
    assert res.cost < res.cost_start and res.settings["outer_ratio"] == 2
    assert all(c["satisfied"] for c in res.constraints.values())
    # the tuned cascade with the loop gain at acc_sp_x scaled by any k in [1/2, 2] at every period (what
    # the flight with that loop-gain factor does): the two periods' maps written out here, multiplied
    tuned = cascade_controller(P, res.gains, outer_ratio=2)
    A0, B0, C0 = _loop(tuned, "acc_sp_x", phase=0)
    A1, B1, C1 = _loop(tuned, "acc_sp_x", phase=1)
    for kf in np.geomspace(0.5, 2.0, 9):
        assert _radius((A1 + kf * B1 @ C1) @ (A0 + kf * B0 @ C0)) < 1.0, kf


def test_inner_gains_and_limits_are_untouched(result):
    for name, value in result.gains.to_dict().items():
        if name not in TUNED_FIELDS:
            assert value == result.start.to_dict()[name], name
    assert set(result.tuned) == {f"{g}.{a}" for g in TUNED_FIELDS for a in ("xy", "z")}
    only = tune_cascade(M, cascade_controller(P), loops="position", max_iter=15)
    assert set(only.tuned) == {"pos_p.xy", "pos_p.z"}
    assert only.gains.vel_p == only.start.vel_p and only.gains.vel_i == only.start.vel_i
    assert only.cost < only.cost_start


def test_result_to_dict_is_json_and_history_is_recorded(result):
    d = result.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text)["tuned"] == pytest.approx(result.tuned)
    assert len(result.history) == result.evaluations and result.evaluations <= 60 + 2
    bests = [h["best"] for h in result.history if h["best"] is not None]
    assert bests == sorted(bests, reverse=True) and bests[-1] == pytest.approx(result.cost)
    assert cascade_from_table(d["gains"]) == result.gains


def test_cli_writes_the_table_that_cascade_reads(tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    argv = ["tune", "--controller", "cascade", "--loops", "position", "--max-iter", "15", "--min-phase-margin", "50"]
    rc = main([*argv, "--out", str(out), "--format", "json", "-q"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["settings"]["bounds"]["min_phase_margin"] == 50.0
    # the file is a [cascade] table: fed back with --cascade, the tuned gains are used
    import argparse

    from symquad.cli.cascade_options import add_cascade_arguments, cascade_gains_from_args

    parser = argparse.ArgumentParser()
    add_cascade_arguments(parser)
    gains = cascade_gains_from_args(parser.parse_args(["--controller", "cascade", "--cascade", str(out)]), P, 0.005)
    assert gains.pos_p.xy == pytest.approx(printed["tuned"]["pos_p.xy"], rel=1e-15)
    assert gains.to_dict() == printed["gains"]
    # text summary without a file
    assert main([*argv, "-q"]) == 0
    text = capsys.readouterr().out
    assert "constraints: all 24 met" in text and "pos_p.xy" in text


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--controller", "cascade", "--out", "{T}/t.json"], "must end in one of .toml"),
        (["--controller", "cascade", "--scenarios", "4"], "--scenarios is an option of the PID tuner"),
        (["--min-delay-margin", "0.1", "--out", "{T}/d"], "give --controller cascade"),
        (["--controller", "cascade", "--loops", "attitude"], "unknown loop 'attitude'"),
        (["--controller", "cascade", "--min-phase-margin", "200"], "min_phase_margin"),
        ([], "--out DIR is required"),
    ],
)
def test_cli_bad_input_is_one_line_and_leaves_nothing(tmp_path, capsys, argv, message):
    rc = main(["tune", *[a.replace("{T}", str(tmp_path)) for a in argv]])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("symquad: error:") and "\n" not in err and message in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(model="quad"), "model must be a QuadModel"),
        (dict(controller=pid_controller(P)), "controller must be a CascadeController"),
        (dict(controller=cascade_controller(P, loop_gains={"acc_sp_x": 1.5})), "loop_gains must all be 1"),
        (dict(loops=("attitude",)), "loops"),
        (dict(loops=("position", "position")), "twice"),
        (dict(loops=()), "loops must name"),
        (dict(constraints=BOUNDS.to_dict()), "constraints must be CascadeBounds"),
        (dict(gain_range=1.0), "gain_range"),
        (dict(max_iter=0), "max_iter"),
        (dict(wind_force=-1.0), "wind_force"),
        (dict(effort_weight=float("nan")), "effort_weight"),
        (dict(op="hover"), "op must be a hover OperatingPoint"),
    ],
)
def test_bad_arguments_raise_parameter_error(change, message):
    kw = dict(model=M, controller=cascade_controller(P), max_iter=1)
    kw.update(change)
    with pytest.raises(ParameterError, match=message):
        tune_cascade(kw.pop("model"), kw.pop("controller"), **kw)


@pytest.mark.parametrize(
    "field, value", [("min_gain_margin", 1.0), ("min_phase_margin", 0.0), ("min_delay_margin", -1.0), ("max_ms", 0.5)]
)
def test_bounds_are_validated(field, value):
    with pytest.raises(ParameterError, match=field):
        CascadeBounds(**{field: value})
