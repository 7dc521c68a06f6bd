"""Monte Carlo studies of the cascade: its gains as spreads, references, tracking metrics, success."""

import json
import math

import numpy as np
import pytest

from symquad import build_model
from symquad._limits import MAX_STUDY_STEPS
from symquad.control.cascade import cascade_controller, cascade_from_table, default_cascade
from symquad.control.missions import Circle, HoldPoint, trajectory_from_spec
from symquad.control.noise_stream import sample_seeds
from symquad.errors import ParameterError
from symquad.model import presets
from symquad.sim.metrics import tracking_metrics
from symquad.sim.runner import simulate
from symquad.studies.montecarlo import (
    check_study_size,
    column_units,
    resimulate,
    run_study,
    save_samples_csv,
    save_summary_json,
    summarize_study,
)
from symquad.studies.study import (
    CASCADE_QUANTITIES,
    QUANTITIES,
    QUANTITY_UNITS,
    Spread,
    Study,
    draw,
    load_study,
    parse_spread,
    sample_params,
    sample_values,
    study_from_dict,
)

P = presets.gibiansky()
MODEL = build_model(P)
SPREAD = {
    "mass": "uniform:10%",
    "Fx": "normal:0.3",  # N: a wind force per flight
    "vel_p.xy": "uniform:20%",
    "pos_p": {"z": "normal:10%"},
    "rate_p.roll_pitch": "uniform:10%",
}


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def _alone(study, i):
    """Sample ``i`` flown by itself with simulate, its plant, cascade and wind built here from its values."""
    v = sample_values(study, P, i)
    plant = sample_params(P, v)
    design = plant if study.design == "plant" else (P.replace(w_max=v["w_max"]) if v["w_max"] != P.w_max else P)
    table = default_cascade(P, study.period).to_dict()
    for name in CASCADE_QUANTITIES:  # every pair as flown (drawn or nominal)
        field, key = name.split(".")
        table[field][key] = v[name]
    gains = cascade_from_table(table)
    ctl = cascade_controller(design, gains, period=study.period, reference=study.trajectory)
    x0 = [v[f"{s}0"] for s in ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "wx", "wy", "wz")]
    force = [v["Fx"], v["Fy"], v["Fz"]]
    kw = {}
    if study.sensors is not None:  # the chain with its drawn cutoff, the noise of the sample's own seed
        kw = {
            "sensors": study.sensors.replace(gyro_cutoff=v["gyro_cutoff"]),
            "seed": int(sample_seeds(study.seed, [i])[0]),
        }
    return simulate(MODEL.with_params(plant), ctl, x0, study.t_final, force=force, backend="compiled", **kw)


SENSORS = {"sensors": {"gyro_cutoff": 40.0, "gyro_noise": 0.004}}


@pytest.mark.parametrize(
    "reference",
    [
        {"hold": [0.5, -0.5, 10.0]},
        {"trajectory": "circle:radius=2,speed=1.5"},
        {"hold": [0.5, -0.5, 10.0], **SENSORS},
        {"trajectory": "circle:radius=2,speed=1.5", **SENSORS},
        {"hold": [0.5, -0.5, 10.0], "design": "plant"},
    ],
    ids=["hold", "circle", "hold-sensors", "circle-sensors", "hold-plant"],
)
def test_a_cascade_study_is_its_flights_flown_one_by_one(reference, cache):
    vary = {**SPREAD, "gyro_cutoff": "uniform:20%"} if "sensors" in reference else SPREAD
    study = study_from_dict(
        {"controller": "cascade", "samples": 3, "seed": 5, "t_final": 2.0, "vary": vary, **reference}
    )
    res = run_study(study, P, threads=1, chunk=2, backend="compiled", cache_dir=cache)
    for i in range(study.samples):
        alone = _alone(study, i)
        track = tracking_metrics(alone)
        for name in ("rms_position_error", "max_position_error"):
            assert res.columns[name][i] == pytest.approx(track[name], rel=1e-12, abs=1e-12), name
        assert res.columns["peak_rotor_speed"][i] == pytest.approx(alone.rotor_speeds.max(), rel=1e-12)
        np.testing.assert_allclose(
            [res.columns[f"final_{s}"][i] for s in ("x", "y", "z", "vx", "theta")],
            alone.stack(["x", "y", "z", "vx", "theta"])[-1],
            rtol=1e-12,
            atol=1e-12,
        )
        assert res.columns["status"][i] == "ok" and res.columns["tracked"][i]
    # the wind pushed the flights apart: the spread is really flown (a force per flight)
    assert len(set(np.round(res.columns["max_position_error"], 9))) == 3


def test_spreads_of_cascade_gains_draw_what_they_say():
    n = 4000
    study = study_from_dict(
        {
            "controller": "cascade",
            "samples": n,
            "seed": 2,
            "vary": {
                "vel_p": {"xy": "uniform:20%"},
                "rate_p.roll_pitch": {"dist": "normal", "width": 3.0, "relative": False},
                "att_p.yaw": "choice:1,2,4",
            },
        }
    )
    nominal = default_cascade(P, study.period)
    d = draw(study, P)
    vxy, rp, ay = d.values["vel_p.xy"], d.values["rate_p.roll_pitch"], d.values["att_p.yaw"]
    # uniform on +-20 %: mean nominal, sd 0.2 nom / sqrt(3); the mean's sd is sd / sqrt(n), the sd's
    # relative sd sqrt((kurtosis - 1) / (4 n)) with kurtosis 9/5: bounds at 5 of each
    sd = 0.2 * nominal.vel_p.xy / math.sqrt(3)
    assert vxy.min() >= 0.8 * nominal.vel_p.xy and vxy.max() <= 1.2 * nominal.vel_p.xy
    assert abs(vxy.mean() - nominal.vel_p.xy) < 5 * sd / math.sqrt(n)
    assert abs(vxy.std() / sd - 1) < 5 * math.sqrt((1.8 - 1) / (4 * n))
    # normal, absolute 3 1/s: the sd's relative sd is 1 / sqrt(2 n)
    assert abs(rp.mean() - nominal.rate_p.roll_pitch) < 5 * 3.0 / math.sqrt(n)
    assert abs(rp.std() / 3.0 - 1) < 5 / math.sqrt(2 * n)
    counts = np.array([np.sum(ay == v) for v in (1.0, 2.0, 4.0)])
    assert counts.sum() == n and np.all(np.abs(counts - n / 3) < 5 * math.sqrt(n * (1 / 3) * (2 / 3)))
    # each flight's gains are what was drawn; what was not drawn stays the nominal
    for i in (0, 1, n - 1):
        g = d.cascade_gains[i]
        assert (g.vel_p.xy, g.rate_p.roll_pitch, g.att_p.yaw) == (vxy[i], rp[i], ay[i])
        assert (g.vel_p.z, g.rate_p.yaw, g.att_p.roll_pitch, g.pos_p) == (
            nominal.vel_p.z,
            nominal.rate_p.yaw,
            nominal.att_p.roll_pitch,
            nominal.pos_p,
        )
    assert QUANTITY_UNITS["vel_p.xy"] == "1/s" and QUANTITY_UNITS["rate_max.yaw"] == "rad/s"


def test_cascade_draws_follow_the_documented_rule_and_leave_the_others_alone():
    study = study_from_dict({"controller": "cascade", "samples": 20, "seed": 9, "vary": SPREAD})
    d = draw(study, P)
    for i in (0, 7, 19):  # one number per spread in the order of QUANTITIES: the cascade's come last
        rng = np.random.default_rng(np.random.SeedSequence([9, i]))
        u = {s.name: s.unit_draw(rng) for s in study.spreads}
        assert list(u) == ["mass", "Fx", "pos_p.z", "vel_p.xy", "rate_p.roll_pitch"]
        assert d.values["vel_p.xy"][i] == default_cascade(P).vel_p.xy * (1 + 0.2 * u["vel_p.xy"])
    # without the cascade's spreads, the plant and the wind draw as before (a PID study of the same spreads)
    pid = Study((parse_spread("mass=uniform:10%"), parse_spread("Fx=normal:0.3")), samples=20, seed=9)
    p = draw(pid, P)
    assert np.array_equal(p.values["mass"], d.values["mass"]) and np.array_equal(p.values["Fx"], d.values["Fx"])
    assert QUANTITIES.index("vel_p.xy") > QUANTITIES.index("tau_cf") and p.cascade_gains is None
    # chunks do not matter
    part = draw(study, P, 7, 20)
    assert part.cascade_gains == d.cascade_gains[7:]


def test_a_cascade_study_file_with_a_mission_and_its_outputs(tmp_path, cache):
    path = tmp_path / "study.toml"
    path.write_text(
        """
controller = "cascade"
samples = 3
seed = 1
t_final = 3.0

[cascade]
vel_p = {z = 6.0}

[mission]
speed = 1.0
acceptance_radius = 0.3
[[mission.waypoints]]
position = [0, 0, 10]
[[mission.waypoints]]
position = [1, 0, 10]

[vary]
vel_p.xy = "uniform:10%"
Fy = "normal:0.1"

[success]
max_tracking_error = 0.4
"""
    )
    study = load_study(path)
    assert study.x0[:3] == (0.0, 0.0, 10.0) and study.cascade_table == {"vel_p": {"z": 6.0}}
    assert study.cascade_gains(P).vel_p.z == 6.0 and study.drawn == ("Fy", "vel_p.xy")
    res = run_study(study, P, threads=1, backend="compiled", cache_dir=cache)
    units = column_units(study)
    assert units["rms_position_error"] == units["max_position_error"] == "m" and "tracked" in units
    assert list(res.columns) == list(units)
    ok = res.columns["max_position_error"] <= 0.4
    assert np.array_equal(res.columns["tracked"], ok)
    assert np.array_equal(res.columns["success"], ok & (res.columns["status"] == "ok"))
    summary = json.loads(save_summary_json(summarize_study(res), tmp_path / "summary.json").read_text())
    assert summary["study"]["controller"] == "cascade" and summary["study"]["cascade"]["vel_p"]["z"] == 6.0
    assert summary["study"]["reference"]["type"] == "MinimumSnap"
    assert summary["tracking"] == {
        "max_tracking_error": 0.4,
        "unit": "m",
        "tracked": int(ok.sum()),
        "off_track": int((~ok).sum()),
    }
    assert summary["metrics"]["max_position_error"]["unit"] == "m"
    header = save_samples_csv(res, tmp_path / "samples.csv").read_text().splitlines()[0].split(",")
    assert header == list(units)
    again = resimulate(res, 2, backend="compiled", cache_dir=cache)
    assert again.meta["tracking"]["max_position_error"] == pytest.approx(
        res.columns["max_position_error"][2], rel=1e-12
    )
    assert [w["position"] for w in again.meta["tracking"]["waypoints"]] == [[0.0, 0.0, 10.0], [1.0, 0.0, 10.0]]


def test_design_plant_builds_each_flights_cascade_for_its_plant():
    study = study_from_dict({"controller": "cascade", "samples": 3, "design": "plant", "vary": {"mass": "uniform:20%"}})
    d = draw(study, P)
    assert [c.mass for c in d.controller_params] == d.values["mass"].tolist()
    assert all(g == study.cascade_gains(P) for g in d.cascade_gains)  # the study's gains, whatever the plant


def test_a_study_of_ten_thousand_twenty_second_missions_passes_the_size_checks():
    study = Study(controller="cascade", samples=10_000, t_final=20.0, reference=Circle(radius=2.0, speed=1.0))
    check_study_size(study)
    assert 10_000 * round(20.0 / study.period) <= MAX_STUDY_STEPS


@pytest.mark.parametrize(
    "data, match",
    [
        ({"cascade": {"vel_p": {"xy": 1.0}}}, 'cascade belongs to the cascade: give controller = "cascade"'),
        ({"trajectory": "circle:radius=1,speed=1"}, "trajectory belongs to the cascade"),
        ({"vary": {"vel_p.xy": "uniform:10%"}}, r"vel_p\.xy are the cascade's gains"),
        ({"controller": "cascadé"}, "controller"),
        ({"controller": "cascade", "cascade": {"vel_p": {"zz": 1}}}, "vel_p: unknown key 'zz'"),
        ({"controller": "cascade", "cascade": {"vel_p": {"xy": -1.0}}}, r"vel_p\.xy must be > 0"),
        ({"controller": "cascade", "cascade": {"speed": 1}}, "unknown key 'speed'"),
        ({"controller": "cascade", "gains": [4, 3, 5.5]}, "gains belongs to the attitude PID"),
        ({"controller": "cascade", "antiwindup": "none"}, "antiwindup belongs to the attitude PID"),
        ({"controller": "cascade", "vary": {"Kp": "uniform:10%"}}, "Kp are the PID's gains"),
        ({"controller": "cascade", "vary": {"vel_p.q": "uniform:10%"}}, "vel_p.q"),
        ({"controller": "cascade", "vary": {"vel_p": {"q": "uniform:10%"}}}, r"unknown quantity 'vel_p\.q'"),
        ({"controller": "cascade", "vary": {"vel_p": "uniform:10%"}}, r"spread vel_p\.xy = SPEC"),
        ({"controller": "cascade", "vary": {"vel_p.xy": "choice:-1"}}, r"vel_p\.xy values\[0\]"),
        ({"controller": "cascade", "trajectory": "circle:radius=2"}, "missing key 'speed'"),
        ({"controller": "cascade", "hold": [1.0, 2.0]}, "hold"),
        ({"controller": "cascade", "hold": [0, 0, 1], "trajectory": "circle:radius=1,speed=1"}, "at most one"),
        ({"controller": "cascade", "mission": {"speed": 1.0}}, r"\[mission\]: unknown key|missing key"),
        ({"controller": "cascade", "outer_ratio": 0}, "outer_ratio"),
        ({"controller": "cascade", "outer_ratio": 1000}, "outer_ratio must be at most"),
        ({"controller": "cascade", "success": {"settle_by": 1.0}}, "max_tracking_error"),
        ({"controller": "cascade", "success": {"max_tracking_error": 0.0}}, "max_tracking_error must be > 0"),
    ],
)
def test_bad_cascade_studies_are_one_error_naming_the_key(data, match):
    with pytest.raises(ParameterError, match=match):
        study_from_dict(data)


def test_a_bad_cascade_study_file_names_the_file_and_the_key(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('controller = "cascade"\n[cascade]\nrate_p = {roll_pitch = "fast"}\n')
    with pytest.raises(ParameterError, match=r"bad\.toml.*rate_p\.roll_pitch"):
        load_study(f)


def test_a_study_object_refuses_the_cascades_parts_without_it():
    with pytest.raises(ParameterError, match="reference belongs to the cascade"):
        Study(reference=HoldPoint((0, 0, 10)))
    with pytest.raises(ParameterError, match=r"vel_p\.xy are the cascade's gains"):
        Study((Spread("vel_p.xy", "uniform", 0.1),))
    s = Study(controller="cascade", reference=HoldPoint((1, 2, 3), yaw=0.5))
    assert s.x0[:3] == (1.0, 2.0, 3.0) and s.x0[8] == 0.5  # at rest at the reference's start


def test_a_trajectory_spec_is_read_by_the_one_parser_and_the_flights_start_on_it():
    s = study_from_dict({"controller": "cascade", "trajectory": "figure8:size=3,speed=2,center=1:0:5,yaw=0.5"})
    assert s.reference == trajectory_from_spec("figure8:size=3,speed=2,center=1:0:5,yaw=0.5")
    # the figure-eight c + size (sin wt, sin 2wt / 2, 0) starts at its centre, heading yaw
    assert s.x0[:3] == (1.0, 0.0, 5.0) and s.x0[8] == 0.5 and not any(s.x0[3:8]) and not any(s.x0[9:])
    assert hash(s) == hash(
        study_from_dict({"controller": "cascade", "trajectory": "figure8:size=3,speed=2,center=1:0:5,yaw=0.5"})
    )
    with pytest.raises(ParameterError, match="trajectory: figure8: unknown key 'radius'"):
        study_from_dict({"controller": "cascade", "trajectory": "figure8:radius=3,speed=2"})
