"""The cascade's command-line options (symquad.cli.cascade_options) and ``symquad simulate --controller cascade``.

Expectations: the trajectory objects the options build equal the ones written by hand; the
gains are the defaults with exactly the keys the files name changed; the start, the duration and
the disturbance force follow their closed forms; and flights through the command line meet the
hand results of the law in :mod:`symquad.control.cascade` at steady state (P-only velocity loop
under wind or payload: offset ``F / (m vel_p pos_p)``; with the integrators: no offset).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest

from symquad.cli.cascade_options import (
    CONTROLLERS,
    GustPulse,
    add_cascade_arguments,
    cascade_from_args,
    cascade_gains_from_args,
    parse_gust,
    parse_trajectory,
    parse_vector,
    plant_from_args,
    reference_duration,
    reference_from_args,
    start_from_args,
    wind_from_args,
)
from symquad.cli.commands import main
from symquad.control.cascade import CascadeController, default_cascade
from symquad.control.missions import Circle, FigureEight, HoldPoint, read_mission
from symquad.errors import ParameterError
from symquad.model import presets
from symquad.model.paramfile import params_to_toml
from symquad.sim.results import load_result

ROOT = Path(__file__).resolve().parents[2]
SAMPLE_MISSION = ROOT / "docs" / "examples" / "mission.toml"
P = presets.gibiansky()
T = 0.005


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SYMQUAD_CACHE_DIR", str(tmp_path / "cache"))


class _Refusing(argparse.ArgumentParser):
    def error(self, message):
        raise ValueError(message)


def parse(argv: list[str], reference: bool = True) -> argparse.Namespace:
    p = _Refusing()
    p.add_argument("--params", default=None)
    add_cascade_arguments(p, reference=reference)
    return p.parse_args(argv)


# ----- the option values ----------------------------------------------------------------------
def test_trajectories_equal_the_objects_written_by_hand():
    assert parse_trajectory("circle:radius=2,speed=1") == Circle(radius=2.0, speed=1.0)
    assert parse_trajectory(" Circle : speed=0.5, radius=3 ,yaw=0.25") == Circle(3.0, 0.5, yaw=0.25)
    assert parse_trajectory("figure8:size=3,speed=2,center=1:-2:5") == FigureEight(3.0, 2.0, center=(1, -2, 5))


@pytest.mark.parametrize(
    ("text", "word"),
    [
        ("spiral:radius=1,speed=1", "circle:radius=..,speed=.. or figure8:size=..,speed=.."),
        ("circle", "circle:radius=..,speed=.."),
        ("circle:radius=1,speed=1,size=2", "unknown key 'size'; allowed: radius, speed, center, yaw"),
        ("figure8:size=1,speed=1,radius=2", "unknown key 'radius'"),
        ("circle:radius=1,radius=2,speed=1", "key 'radius' given twice"),
        ("circle:radius=1", "missing key 'speed'"),
        ("figure8:speed=1", "missing key 'size'"),
        ("circle:radius=-1,speed=1", "radius must be > 0"),
        ("circle:radius=1,speed=0", "speed must be > 0"),
        ("circle:radius=nan,speed=1", "not a finite number"),
        ("circle:radius=one,speed=1", "not a number"),
        ("circle:radius=1,speed=1,center=0:0", "center must be X:Y:Z"),
        ("circle:radius=1,speed=1,center=0:0:inf", "center z='inf' is not a finite number"),
        ("circle:radius=1,speed", "'speed' is not KEY=VALUE"),
    ],
)
def test_a_bad_trajectory_names_what_is_wrong(text, word):
    with pytest.raises(argparse.ArgumentTypeError) as info:
        parse_trajectory(text)
    assert word in str(info.value)


def test_vectors_and_gusts():
    assert parse_vector("1,-2.5,3e2") == (1.0, -2.5, 300.0)
    with pytest.raises(argparse.ArgumentTypeError, match="must be X,Y,Z"):
        parse_vector("1,2")
    with pytest.raises(argparse.ArgumentTypeError, match="Y='nan' is not a finite number"):
        parse_vector("1,nan,2")
    assert parse_gust("0,1,0,2,2.5") == GustPulse((0.0, 1.0, 0.0), 2.0, 2.5)
    with pytest.raises(argparse.ArgumentTypeError, match="must be after"):
        parse_gust("0,1,0,2,2")
    with pytest.raises(argparse.ArgumentTypeError, match="T0 >= 0"):
        parse_gust("0,1,0,-1,2")


def test_the_references_exclude_each_other_and_the_outer_ratio_is_a_whole_number():
    with pytest.raises(ValueError, match="not allowed with argument"):
        parse(["--hold", "0,0,10", "--trajectory", "circle:radius=1,speed=1"])
    with pytest.raises(ValueError, match="integer >= 1"):
        parse(["--outer-ratio", "0"])
    with pytest.raises(ValueError, match="integer >= 1"):
        parse(["--outer-ratio", "2.5"])
    with pytest.raises(ValueError, match="invalid choice"):
        parse(["--controller", "lqr"])
    assert CONTROLLERS == ("pid", "cascade")
    # without reference=True the flight's options are not there
    with pytest.raises(ValueError, match="unrecognized arguments: --hold"):
        parse(["--hold", "0,0,10"], reference=False)


# ----- gains ----------------------------------------------------------------------------------
def test_gains_are_the_defaults_then_the_params_table_then_the_cascade_file(tmp_path):
    base = default_cascade(P, T)
    args = parse(["--controller", "cascade"])
    assert cascade_gains_from_args(args, P, T) == base
    params_file = tmp_path / "quad.toml"
    params_file.write_text(params_to_toml(P) + "\n[cascade]\nvel_p = {z = 2.5}\ntilt_max = 0.4\n")
    gains_file = tmp_path / "gains.toml"
    gains_file.write_text("[cascade]\ntilt_max = 0.3\n[cascade.pos_p]\nxy = 0.8\n")
    g = cascade_gains_from_args(parse(["--params", str(params_file)]), P, T)
    assert g == base.replace(vel_p={"xy": base.vel_p.xy, "z": 2.5}, tilt_max=0.4)
    g = cascade_gains_from_args(parse(["--params", str(params_file), "--cascade", str(gains_file)]), P, T)
    want = base.replace(vel_p={"xy": base.vel_p.xy, "z": 2.5}, tilt_max=0.3, pos_p={"xy": 0.8, "z": base.pos_p.z})
    assert g == want
    # the defaults follow the period they are asked for
    assert cascade_gains_from_args(args, P, 0.02) == default_cascade(P, 0.02) != base


@pytest.mark.parametrize(
    ("text", "word"),
    [
        ("tilt_max = 0.3\n", "unknown key 'tilt_max'; the file holds one [cascade] table"),
        ("[gains]\ntilt_max = 0.3\n", "unknown key 'gains'"),
        ("", "no [cascade] table"),
        ("[cascade]\nvel_q = 1.0\n", "[cascade]: unknown key 'vel_q'"),
        ("[cascade]\nvel_p = {zz = 1.0}\n", "vel_p: unknown key 'zz'"),
        ("[cascade]\ntilt_max = 2.0\n", "tilt_max must be < pi/2"),
        ("[cascade]\npos_p = {xy = -1.0}\n", "pos_p.xy"),
    ],
)
def test_a_bad_cascade_file_names_the_file_and_the_key(text, word, tmp_path):
    f = tmp_path / "g.toml"
    f.write_text(text)
    with pytest.raises(ParameterError) as info:
        cascade_gains_from_args(parse(["--cascade", str(f)]), P, T)
    assert word in str(info.value) and f"--cascade {f}" in str(info.value)


# ----- the controller -------------------------------------------------------------------------
def test_the_controller_carries_the_gains_the_reference_and_the_outer_ratio(tmp_path):
    assert cascade_from_args(parse([]), P, T) is None
    ctl = cascade_from_args(parse(["--controller", "cascade"]), P, T)
    assert isinstance(ctl, CascadeController) and ctl.reference is None and ctl.outer_ratio == 1
    assert ctl.gains == default_cascade(P, T) and ctl.period == T
    ctl = cascade_from_args(parse(["--controller", "cascade", "--hold", "1,2,3", "--outer-ratio", "4"]), P, T)
    assert ctl.reference == HoldPoint((1.0, 2.0, 3.0)) and ctl.outer_ratio == 4
    ctl = cascade_from_args(parse(["--controller", "cascade", "--mission", str(SAMPLE_MISSION)]), P, T)
    want = read_mission(SAMPLE_MISSION).trajectory()
    t = np.linspace(0.0, want.duration, 37)
    np.testing.assert_array_equal(ctl.setpoints(t), want.setpoint(t))
    with pytest.raises(ParameterError, match="--outer-ratio must be at most"):
        cascade_from_args(parse(["--controller", "cascade", "--outer-ratio", "100000"]), P, T)


@pytest.mark.parametrize(
    "argv",
    [
        ["--cascade", "g.toml"],
        ["--outer-ratio", "2"],
        ["--mission", "m.toml"],
        ["--trajectory", "circle:radius=1,speed=1"],
        ["--hold", "0,0,1"],
        ["--start", "0,0,1"],
        ["--wind", "1,0,0"],
        ["--gust", "1,0,0,1,2"],
        ["--payload", "0.1"],
    ],
)
def test_a_cascade_option_with_the_pid_is_an_error_naming_it(argv):
    for prefix in ([], ["--controller", "pid"]):
        with pytest.raises(ParameterError, match=f"^{argv[0]} is an option of the cascade"):
            cascade_from_args(parse(prefix + argv), P, T)


def test_the_reference_from_the_options():
    assert reference_from_args(parse([])) == (None, None)
    ref, mission = reference_from_args(parse(["--trajectory", "figure8:size=2,speed=1"]))
    assert ref == FigureEight(2.0, 1.0) and mission is None
    ref, mission = reference_from_args(parse(["--mission", str(SAMPLE_MISSION)]))
    assert mission == read_mission(SAMPLE_MISSION)
    np.testing.assert_array_equal(ref.points, mission.positions()) and ref.speed == mission.speed


def test_the_start_is_at_rest_at_the_reference_start():
    x0 = start_from_args(parse([]), None)
    np.testing.assert_array_equal(x0, [0, 0, 10] + [0] * 9)
    circle = Circle(radius=2.0, speed=1.0, center=(1.0, 1.0, 5.0), yaw=0.3)
    x0 = start_from_args(parse([]), circle)  # c + R (cos 0, sin 0, 0), heading yaw, at rest
    np.testing.assert_array_equal(x0, [3, 1, 5, 0, 0, 0, 0, 0, 0.3, 0, 0, 0])
    x0 = start_from_args(parse(["--start", "-1,0,2"]), circle)
    np.testing.assert_array_equal(x0, [-1, 0, 2, 0, 0, 0, 0, 0, 0.3, 0, 0, 0])
    # a held point is flown to from the default start, 10 m above the origin
    np.testing.assert_array_equal(start_from_args(parse([]), HoldPoint((5, 0, 10), yaw=1.0)), [0, 0, 10] + [0] * 9)


def test_the_default_duration_is_one_lap_or_the_mission_and_settling():
    assert reference_duration(None) == 10.0 and reference_duration(HoldPoint((0, 0, 1))) == 10.0
    assert reference_duration(Circle(radius=2.0, speed=0.5)) == pytest.approx(2 * math.pi * 2 / 0.5, rel=1e-15)
    fig = FigureEight(size=3.0, speed=2.0)
    lap = reference_duration(fig)
    s0, s1, sh = fig.sample(0.0), fig.sample(lap), fig.sample(lap / 2)
    for key in ("position", "velocity", "acceleration"):  # periodic with this period ...
        np.testing.assert_allclose(s1[key], s0[key], atol=1e-12)
    assert abs(sh["position"][0][0] - s0["position"][0][0]) < 1e-12  # ... crossing the centre at half of it
    assert sh["velocity"][0][0] * s0["velocity"][0][0] < 0  # the other way round: a half lap is not a lap
    mission = read_mission(SAMPLE_MISSION).trajectory()
    assert reference_duration(mission) == mission.duration + 5.0


def test_wind_and_gusts_add_up():
    assert wind_from_args(parse([])) is None
    np.testing.assert_array_equal(wind_from_args(parse(["--wind", "1,-2,0.5"])), [1, -2, 0.5])
    f = wind_from_args(parse(["--wind", "1,0,0", "--gust", "0,2,0,1,2", "--gust", "0,0,3,1.5,3"]))
    np.testing.assert_array_equal(f(0.0), [1, 0, 0])
    np.testing.assert_array_equal(f(1.0), [1, 2, 0])
    np.testing.assert_array_equal(f(1.75), [1, 2, 3])
    np.testing.assert_array_equal(f(2.0), [1, 0, 3])
    np.testing.assert_array_equal(f(3.0), [1, 0, 0])
    g = wind_from_args(parse(["--gust", "0,2,0,1,2"]))
    np.testing.assert_array_equal(g(1.5), [0, 2, 0])
    np.testing.assert_array_equal(g(0.5), [0, 0, 0])


def test_the_payload_adds_to_the_plant_mass_only():
    assert plant_from_args(parse([]), P) is P
    plant = plant_from_args(parse(["--payload", "0.2"]), P)
    assert plant.mass == P.mass + 0.2 and plant.replace(mass=P.mass, name=P.name) == P
    lighter = plant_from_args(parse(["--payload", "-0.1"]), P)
    assert lighter.mass == pytest.approx(P.mass - 0.1, rel=1e-15)
    most = P.max_thrust / P.gravity - P.mass
    with pytest.raises(ParameterError, match="--payload .* too heavy"):
        plant_from_args(parse(["--payload", repr(most * 1.0001)]), P)
    with pytest.raises(ParameterError, match="--payload -1 kg .* must stay > 0"):
        plant_from_args(parse(["--payload", "-1"]), P)


# ----- flights through the command line -------------------------------------------------------
def _flight(tmp_path: Path, name: str, argv: list[str], capsys) -> tuple:
    out = tmp_path / name
    rc = main(["simulate", "--controller", "cascade", *argv, "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    return out, load_result(out / "trajectory.csv"), json.loads((out / "trajectory.json").read_text()), text


def test_the_sample_mission_flies_through_the_command_line(tmp_path, capsys):
    out, res, side, text = _flight(tmp_path, "mission", ["--mission", str(SAMPLE_MISSION)], capsys)
    mission = read_mission(SAMPLE_MISSION)
    t_final = mission.trajectory().duration + 5.0
    assert len(res) == math.ceil(t_final / T) + 1  # whole periods covering the duration
    # at rest at the first waypoint, ending near the last
    np.testing.assert_array_equal(res.states[0], [0, 0, 10] + [0] * 9)
    assert np.linalg.norm(res.states[-1][:3] - mission.positions()[-1]) < mission.acceptance_radius
    tr = side["tracking"]
    assert [w["position"] for w in tr["waypoints"]] == mission.positions().tolist()
    reached = [w["reached_at"] for w in tr["waypoints"]]
    assert None not in reached and reached == sorted(reached) and reached[0] == 0.0
    # the sidecar's metrics are those of the CSV's columns against the reference
    err = np.linalg.norm(res.states[:, :3] - mission.trajectory().sample(res.time)["position"], axis=1)
    assert tr["max_position_error"] == pytest.approx(err.max(), rel=1e-9)
    assert tr["rms_position_error"] == pytest.approx(math.sqrt(np.mean(err**2)), rel=1e-9)
    assert side["meta"]["controller"] == "cascade" and side["meta"]["description"].startswith("mission of 5")
    assert "waypoints reached 5 of 5" in text and "tracking: rms position error" in text
    for name in ("trajectory.csv", "trajectory.npz", "trajectory.json", "position.png", "overview.png"):
        assert (out / name).is_file(), name


def _steady_x(res) -> np.ndarray:
    return res.states[-1][:3]


def test_wind_without_and_with_the_velocity_integrator(tmp_path, capsys):
    """A P-only horizontal velocity loop holds ``x_ref + F / (m vel_p pos_p)`` under a wind force
    ``F`` (at rest the horizontal thrust is ``m a_sp``; it balances ``F``); the integrator removes it."""
    wind, t_final = 0.3, "40"
    gains = tmp_path / "p_only.toml"
    gains.write_text("[cascade]\nvel_i = {xy = 0.0}\n")
    g = default_cascade(P, T)
    argv = ["--hold", "0,0,10", "--wind", f"{wind},0,0", "--t-final", t_final]
    _, res, _, _ = _flight(tmp_path, "p", [*argv, "--cascade", str(gains)], capsys)
    offset = wind / (P.mass * g.vel_p.xy * g.pos_p.xy)
    np.testing.assert_allclose(_steady_x(res), [offset, 0, 10], atol=1e-4 * offset)
    _, res, side, _ = _flight(tmp_path, "pi", argv, capsys)
    np.testing.assert_allclose(_steady_x(res), [0, 0, 10], atol=1e-4 * offset)
    assert side["meta"]["wind"] == [wind, 0.0, 0.0]


def test_a_payload_without_and_with_the_vertical_integrator(tmp_path, capsys):
    """The controller's thrust is ``m (a_sp_z + g)``; a plant heavier by ``dm`` hovers when it equals
    ``(m + dm) g``: ``a_sp_z = dm g / m``, so a P-only vertical loop sags ``dm g / (m vel_p pos_p)``."""
    dm = 0.05
    gains = tmp_path / "p_only.toml"
    gains.write_text("[cascade]\nvel_i = {z = 0.0}\n")
    g = default_cascade(P, T)
    argv = ["--payload", str(dm), "--t-final", "20"]
    _, res, side, _ = _flight(tmp_path, "p", [*argv, "--cascade", str(gains)], capsys)
    sag = dm * P.gravity / (P.mass * g.vel_p.z * g.pos_p.z)
    np.testing.assert_allclose(_steady_x(res), [0, 0, 10 - sag], atol=1e-4 * sag)
    assert side["meta"]["payload"] == dm and side["meta"]["plant"] != side["meta"]["controller_params"]
    _, res, _, _ = _flight(tmp_path, "pi", argv, capsys)
    np.testing.assert_allclose(_steady_x(res), [0, 0, 10], atol=1e-4 * sag)


def test_hold_flies_a_position_step_within_the_velocity_limit(tmp_path, capsys):
    argv = ["--hold", "6,0,10", "--outer-ratio", "2", "--t-final", "40"]
    _, res, side, _ = _flight(tmp_path, "step", argv, capsys)
    g = default_cascade(P, T)
    np.testing.assert_array_equal(res.states[0], [0, 0, 10] + [0] * 9)
    np.testing.assert_allclose(res.states[-1][:3], [6, 0, 10], atol=1e-3)
    # the position loop asks for at most vel_max.xy; the velocity loop's overshoot of it stays small
    assert res["vel_sp_x"].max() <= g.vel_max.xy * (1 + 1e-12)
    assert 0.5 < res["vx"].max() < 1.1 * g.vel_max.xy
    assert side["meta"]["outer_ratio"] == 2 and side["meta"]["reference"]["type"] == "HoldPoint"


def test_a_gust_moves_the_hold_and_the_cascade_brings_it_back(tmp_path, capsys):
    _, res, side, _ = _flight(tmp_path, "g", ["--gust", "0.5,0,0,1,2", "--t-final", "30"], capsys)
    x = res["x"]
    assert np.all(x[res.time <= 1.0] == 0.0)  # nothing before the gust: at rest at the held start
    assert x.max() > 0.05  # pushed along +x ...
    assert abs(x[-1]) < 1e-3  # ... and back
    assert side["meta"]["gusts"] == [{"force": [0.5, 0.0, 0.0], "start": 1.0, "end": 2.0}]


@pytest.mark.parametrize(
    ("argv", "word"),
    [
        (["--scenario", "kick"], "--scenario is an option of --controller pid"),
        (["--kp", "2"], "--gains/--kp/--ki/--kd is an option of --controller pid"),
        (["--antiwindup", "clamp"], "--antiwindup is an option of --controller pid"),
        (["--compare"], "--compare is an option of --controller pid"),
        (["--trajectory", "circle:radius=1,speed=1,radius=2"], "given twice"),
        (["--payload", "100"], "too heavy"),
        (["--outer-ratio", "1000"], "--outer-ratio must be at most"),
    ],
)
def test_bad_cascade_flights_are_one_line_and_leave_nothing(argv, word, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["simulate", "--controller", "cascade", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("symquad: error:") and word in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_pid_flight_is_unchanged_by_the_new_options(tmp_path, capsys):
    argv = ["simulate", "--t-final", "0.5", "--seed", "2"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert (
        main(
            [*argv, "--controller", "pid", "--scenario", "kick", "--antiwindup", "reset", "--out", str(tmp_path / "b")]
        )
        == 0
    )
    a, b = load_result(tmp_path / "a" / "trajectory.csv"), load_result(tmp_path / "b" / "trajectory.csv")
    assert a.equals(b) and a.meta["scenario"] == "kick" and a.meta["antiwindup"] == "reset"
    capsys.readouterr()
