"""The cascade flown by simulate (issue 22): backends, sensors, signals, meta, disturbances, tracking.

Independent expectations: the steady position offsets under a wind force and under a payload mass
offset derived by hand from the law of symquad.control.cascade (P-only velocity loop), the circle's
steady tracking error from the linear outer loops (inner loops ideal), the flatness feed-forward's
attitude, the law evaluated again on the signals the result reports.
"""

import json
import math

import numpy as np
import pytest

from symquad import build_model, presets
from symquad.control.cascade import (
    CASCADE_BREAK_POINTS,
    CASCADE_SETPOINT_LAYOUT,
    CASCADE_STATE_LAYOUT,
    cascade_controller,
    default_cascade,
)
from symquad.control.missions import Circle, HoldPoint, flatness_feedforward, mission_from_table
from symquad.control.pid import pid_controller
from symquad.control.sensors import SensorChain
from symquad.errors import ParameterError
from symquad.loop.actuator import Actuator
from symquad.loop.kernels import cached_keys
from symquad.sim.results import load_result
from symquad.sim.runner import ATTITUDE_SETPOINT_LABELS, CASCADE_SIGNALS, closed_loop, simulate

P = presets.gibiansky()
MODEL = build_model(P)
HOVER = np.array([0, 0, 10] + [0] * 9, dtype=float)
WIND = np.array([0.2, -0.1, 0.15])  # N, inertial


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def _p_only():
    return default_cascade(P).replace(vel_i={"xy": 0.0, "z": 0.0})


def _wind_offset(gains, force, mass=P.mass, g=P.gravity):
    """The steady offset p - p_ref under a constant force with a P-only velocity loop, by hand.

    At rest v = 0 (drag kd v = 0), the integrators zero: a_sp = vel_p pos_p e_p (e_p = p_ref - p);
    the thrust vector is F = m (a_z + g) / g (a_x, a_y, g) (b3 = normalize(a_x, a_y, g), T = m (a_z + g) / b3_z);
    the balance F + F_wind = m g e_z gives a_z = -F_z / m and a_xy = -F_xy g / (m g - F_z).
    """
    kxy, kz = gains.vel_p.xy * gains.pos_p.xy, gains.vel_p.z * gains.pos_p.z
    a = np.array([*(-force[:2] * g / (mass * g - force[2])), -force[2] / mass])
    return -a / np.array([kxy, kxy, kz])


@pytest.mark.parametrize("backend", ["compiled", "casadi"])
def test_hover_under_wind_p_only_offset_by_hand_and_integrators_remove_it(backend, cache):
    ctl = cascade_controller(P, _p_only())
    res = simulate(MODEL, ctl, HOVER, 80.0, force=WIND, backend=backend, cache_dir=cache)
    assert res.status == "ok" and res.meta["backend"] == backend
    offset = res.states[-1, 0:3] - HOVER[0:3]
    assert np.allclose(offset, _wind_offset(ctl.gains, WIND), rtol=1e-4, atol=1e-7)
    assert np.allclose(res.stack(["x_ref", "y_ref", "z_ref"])[-1], HOVER[0:3])  # the start held
    # the integrators take the offset out; the velocity integrator holds the force per mass
    full = simulate(MODEL, cascade_controller(P), HOVER, 80.0, force=WIND, backend=backend, cache_dir=cache)
    assert np.abs(full.states[-1, 0:3] - HOVER[0:3]).max() < 1e-5
    mg = P.mass * P.gravity
    want = [-WIND[0] / P.mass * mg / (mg - WIND[2]), -WIND[1] / P.mass * mg / (mg - WIND[2]), -WIND[2] / P.mass]
    assert np.allclose(full.stack(["vel_int_x", "vel_int_y", "vel_int_z"])[-1], want, rtol=1e-4)
    assert full.meta["tracking"]["max_position_error"] > 0.05  # the wind did push it
    assert full.meta["tracking"]["waypoints"] == []


def test_payload_mass_offset_p_only_by_hand_and_integrators_remove_it(cache):
    # the plant 10 % heavier than the controller believes: a_z = g (m_p / m_c - 1) at rest
    heavy = MODEL.with_params(P.replace(mass=1.1 * P.mass))
    ctl = cascade_controller(P, _p_only())
    res = simulate(heavy, ctl, HOVER, 60.0, backend="compiled", cache_dir=cache)
    kz = ctl.gains.vel_p.z * ctl.gains.pos_p.z
    assert res.states[-1, 2] - 10.0 == pytest.approx(-P.gravity * 0.1 / kz, rel=1e-5)
    assert res.meta["plant"] == P.name and res.params().mass == pytest.approx(1.1 * P.mass)
    full = simulate(heavy, cascade_controller(P), HOVER, 60.0, backend="compiled", cache_dir=cache)
    assert abs(full.states[-1, 2] - 10.0) < 1e-6
    assert full["vel_int_z"][-1] == pytest.approx(P.gravity * 0.1, rel=1e-6)


def test_a_gust_is_sampled_at_the_controller_instants_and_ridden_out(cache):
    def gust(t):  # a 1 s sideways gust of 0.5 N from t = 1 s
        return [0.5 if 1.0 <= t < 2.0 else 0.0, 0.0, 0.0]

    res = simulate(MODEL, cascade_controller(P), HOVER, 30.0, force=gust, backend="compiled", cache_dir=cache)
    assert np.array_equal(res["Fx"], [gust(t)[0] for t in res.time])
    peak = np.abs(res["x"]).max()
    assert 0.05 < peak < 1.0 and np.argmax(np.abs(res["x"])) * ctl_period() > 1.0
    assert abs(res["x"][-1]) < 0.01 * peak  # back at the start


def ctl_period():
    return cascade_controller(P).period


def test_cvodes_agrees_with_the_rk4(cache):
    ctl = cascade_controller(P)
    x0 = HOVER.copy()
    x0[9:12] = [0.4, -0.3, 0.2]
    ref = simulate(MODEL, ctl, x0, 2.0, force=WIND, backend="cvodes")
    for k in (1, 4):
        rk4 = simulate(MODEL, ctl, x0, 2.0, force=WIND, dt=ctl.period / k, backend="compiled", cache_dir=cache)
        assert ref.meta["backend"] == "cvodes" and ref.status == rk4.status == "ok"
        assert np.abs(ref.states - rk4.states).max() < 1e-8
        assert np.abs(ref.rotor_speeds - rk4.rotor_speeds).max() < 1e-5
        assert ref.names == rk4.names


def test_signals_are_the_law_evaluated_on_the_samples(cache):
    ctl = cascade_controller(P, reference=Circle(radius=2.0, speed=1.0))
    x0 = HOVER.copy()
    x0[0] = 2.0
    res = simulate(MODEL, ctl, x0, 6.0, backend="compiled", cache_dir=cache)  # 1201 samples: two blocks
    assert res.stack(list(CASCADE_STATE_LAYOUT.labels)).shape == (len(res), len(CASCADE_STATE_LAYOUT))
    assert np.array_equal(res.stack(list(CASCADE_SETPOINT_LAYOUT.labels)), ctl.setpoints(res.time, x0=x0))
    for j in (0, 137, 1023, 1024, 1100, len(res) - 1):
        z = res.stack(list(CASCADE_STATE_LAYOUT.labels))[j]
        r = res.stack(list(CASCADE_SETPOINT_LAYOUT.labels))[j]
        out = ctl.evaluate(res.states[j], r, z)
        assert np.allclose(res.rotor_speeds[j], out["w"], rtol=1e-12, atol=1e-9)
        for key, names, _ in CASCADE_SIGNALS:
            assert np.allclose(res.stack(list(names))[j], out[key], rtol=1e-12, atol=1e-12), key
        R = out["R_sp"].reshape(3, 3, order="F")
        phi, theta, psi = math.atan2(R[2, 1], R[2, 2]), -math.asin(R[2, 0]), math.atan2(R[1, 0], R[0, 0])
        assert np.allclose(res.stack(list(ATTITUDE_SETPOINT_LABELS))[j], [phi, theta, psi], atol=1e-12)
    # the memory's next value is the next sample's memory
    z_next = ctl.evaluate(
        res.states[10],
        res.stack(list(CASCADE_SETPOINT_LAYOUT.labels))[10],
        res.stack(list(CASCADE_STATE_LAYOUT.labels))[10],
    )["z_next"]
    assert np.allclose(res.stack(list(CASCADE_STATE_LAYOUT.labels))[11], z_next, rtol=1e-12, atol=1e-12)
    assert res.unit("vel_sp_x") == "m/s" and res.unit("acc_sp_z") == "m/s^2" and res.unit("rate_sp_yaw") == "rad/s"
    assert res.unit("att_err_roll") == "rad" and res.unit("x_ref") == "m" and res.unit("n_sat") == "-"


def test_the_rate_loop_reads_the_filtered_gyro(cache):
    chain = SensorChain(gyro_cutoff=25.0)
    ctl = cascade_controller(P)
    x0 = HOVER.copy()
    x0[9:12] = [0.6, -0.4, 0.3]
    res = simulate(MODEL, ctl, x0, 4.0, force=WIND, sensors=chain, backend="compiled", cache_dir=cache)
    vm = simulate(MODEL, ctl, x0, 4.0, force=WIND, sensors=chain, backend="casadi")
    assert res.status == "ok" and np.allclose(res.states, vm.states, rtol=0, atol=1e-12)
    assert res.meta["sensors"] == chain.to_dict()
    z = res.stack(list(CASCADE_STATE_LAYOUT.labels))
    r = res.stack(list(CASCADE_SETPOINT_LAYOUT.labels))
    j = 20  # early: the filtered rates lag the true ones
    x_read = res.states[j].copy()
    x_read[9:12] = res.stack(["wx_meas", "wy_meas", "wz_meas"])[j]
    x_read[6:9] = res.stack(["phi_meas", "theta_meas", "psi_meas"])[j]
    assert np.abs(x_read[9:12] - res.states[j, 9:12]).max() > 1e-3
    assert np.allclose(res.rotor_speeds[j], ctl.evaluate(x_read, r[j], z[j])["w"], rtol=1e-12)
    assert not np.allclose(res.rotor_speeds[j], ctl.evaluate(res.states[j], r[j], z[j])["w"], rtol=1e-6)
    assert np.allclose(res.stack(["rate_sp_roll"])[j], ctl.evaluate(x_read, r[j], z[j])["rate_sp"][0], rtol=1e-12)
    # the filter's lag moves the flight; a cutoff nearer Nyquist (less lag) moves it less
    wide = simulate(
        MODEL, ctl, x0, 4.0, force=WIND, sensors=SensorChain(gyro_cutoff=90.0), backend="compiled", cache_dir=cache
    )
    plain = simulate(MODEL, ctl, x0, 4.0, force=WIND, backend="compiled", cache_dir=cache)
    moved = np.abs(res.states[:, 6:9] - plain.states[:, 6:9]).max()
    assert moved > 1e-3 and np.abs(wide.states[:, 6:9] - plain.states[:, 6:9]).max() < 0.1 * moved


def _circle_flight(params, radius, speed, cache):
    circle = Circle(radius=radius, speed=speed)
    ctl = cascade_controller(params, reference=circle)
    s0 = circle.sample(0.0)
    x0 = np.zeros(12)
    x0[0:3], x0[3:6] = s0["position"][0], s0["velocity"][0]
    res = simulate(build_model(params), ctl, x0, 80.0, backend="compiled", cache_dir=cache)
    err = np.linalg.norm(res.stack(["x", "y", "z"]) - res.stack(["x_ref", "y_ref", "z_ref"]), axis=1)
    return ctl, res, err, res.time > 40.0, circle


def _outer_error(g, w, d_amp, drag):
    """Amplitude of the steady error of the linear outer loops at frequency w under an acceleration error d.

    Per horizontal axis, with v_ff, a_ff and the drag along v_ff fed forward (what the plant's drag
    leaves is drag e', drag = kd / m): e'' = -vel_p (pos_p e + e') - I - drag e' + d, I' = vel_i (pos_p e + e'),
    so E / D = s / (s^3 + (vel_p + drag) s^2 + (vel_p pos_p + vel_i) s + vel_i pos_p).
    """
    kv, kp, ki = g.vel_p.xy, g.pos_p.xy, g.vel_i.xy
    s = 1j * w
    return abs(s * d_amp / (s**3 + (kv + drag) * s**2 + (kv * kp + ki) * s + ki * kp))


@pytest.mark.parametrize(("kd", "radius", "speed"), [(P.kd, 2.0, 1.0), (P.kd, 3.0, 2.0), (0.0, 2.0, 1.0)])
def test_a_circle_tracks_within_the_inner_loops_lag_and_flies_the_flatness_attitude(kd, radius, speed, cache):
    params = P.replace(kd=kd)
    ctl, res, err, late, circle = _circle_flight(params, radius, speed, cache)
    assert res.completed
    # with the feed-forward what is left is the inner loops' lag: the acceleration delivered lags the
    # one asked for, about as one first-order lag tau = 1/att_p + 1/rate_p, an error (s tau / (1 + s tau)) a
    g, w, a = ctl.gains, speed / radius, speed**2 / radius
    tau = 1 / g.att_p.roll_pitch + 1 / g.rate_p.roll_pitch
    pred = _outer_error(g, w, abs(1j * w * tau / (1 + 1j * w * tau)) * a, kd / params.mass)
    assert err[late].max() == pytest.approx(pred, rel=0.25)
    assert np.ptp(err[late]) < 0.02 * pred  # a steady circle: the error is constant
    tr = res.meta["tracking"]
    assert tr["max_position_error"] == pytest.approx(err.max(), rel=1e-12)
    assert tr["rms_position_error"] == pytest.approx(math.sqrt(np.mean(err**2)), rel=1e-12)
    # the attitude flown is the differential-flatness attitude of the circle, to the same lag
    ff = flatness_feedforward(circle.sample(res.time), params)
    tilt = np.abs(ff["euler"][late, :2]).max()
    assert tilt > 0.05 and np.abs(res.stack(["phi", "theta", "psi"])[late] - ff["euler"][late]).max() < 0.1 * tilt


def test_a_waypoint_mission_reports_when_each_waypoint_was_reached(tmp_path, cache):
    mission = mission_from_table(
        {
            "speed": 0.5,
            "acceptance_radius": 0.3,
            "waypoints": [{"position": [0, 0, 10]}, {"position": [3, 0, 10]}, {"position": [3, 2, 11]}],
        }
    )
    traj = mission.trajectory()
    ctl = cascade_controller(P, reference=traj)
    res = simulate(MODEL, ctl, HOVER, traj.duration + 10.0, backend="compiled", cache_dir=cache, mission=mission)
    wps = res.meta["tracking"]["waypoints"]
    pos = res.stack(["x", "y", "z"])
    start = 0
    for w, got in zip(mission.waypoints, wps, strict=True):  # the first sample within the radius, in order
        d = np.linalg.norm(pos[start:] - w.position, axis=1)
        k = start + int(np.flatnonzero(d <= 0.3)[0])
        assert got == {"position": list(w.position), "reached_at": float(res.time[k])}
        start = k
    assert wps[0]["reached_at"] == 0.0 and wps[1]["reached_at"] < wps[2]["reached_at"] < traj.duration + 10.0
    path = res.save(tmp_path / "mission.csv")
    side = json.loads(path.with_suffix(".json").read_text())
    assert side["tracking"] == res.meta["tracking"] and "tracking" not in side["meta"]
    assert side["meta"]["reference"]["type"] == "MinimumSnap"
    back = load_result(path)
    assert back.meta == res.meta and np.array_equal(back["vel_sp_x"], res["vel_sp_x"])


def test_meta_names_the_controller_its_gains_reference_loop_gains_and_ratio(cache):
    ctl = cascade_controller(P, reference=HoldPoint((1.0, 2.0, 9.0), yaw=0.3), loop_gains={"acc_sp_x": 1.2})
    res = simulate(MODEL, ctl, HOVER, 0.5, backend="compiled", cache_dir=cache)
    meta = res.meta
    assert meta["controller"] == "cascade" and meta["gains"] == ctl.gains.to_dict()
    assert meta["reference"] == {"type": "HoldPoint", "position": [1.0, 2.0, 9.0], "yaw": 0.3}
    assert meta["loop_gains"] == {b: (1.2 if b == "acc_sp_x" else 1.0) for b in CASCADE_BREAK_POINTS}
    assert meta["outer_ratio"] == 1 and "antiwindup" not in meta
    json.dumps(meta)  # JSON-able
    held = simulate(MODEL, cascade_controller(P), [1, 2, 3] + [0] * 8 + [0.0], 0.1, backend="casadi")
    assert held.meta["reference"] == {"type": "HoldStart", "position": [1.0, 2.0, 3.0], "yaw": 0.0}
    assert simulate(MODEL, pid_controller(P), HOVER, 0.1, backend="casadi").meta["controller"] == "pid"


def test_the_cascade_rollout_is_one_kernel_of_the_one_cache(cache):
    ctl = cascade_controller(P)
    loop = closed_loop(MODEL, ctl, backend="compiled", cache_dir=cache)
    again = closed_loop(MODEL, ctl.replace(gains={"pos_p": {"xy": 0.5}}), backend="compiled", cache_dir=cache)
    assert loop.functions is again.functions  # other gains: the same code
    keys = [k for k in cached_keys() if k.kind == "cascade" and k.what == "rollout"]
    assert keys and keys[-1].library == "closed_loop_cascade_s1_n1000"


def test_multi_rate_outer_loops_hold_under_wind(cache):
    ctl = cascade_controller(P, outer_ratio=4)
    res = simulate(MODEL, ctl, HOVER, 60.0, force=WIND, backend="compiled", cache_dir=cache)
    assert res.status == "ok" and res.meta["outer_ratio"] == 4
    assert np.abs(res.states[-1, 0:3] - HOVER[0:3]).max() < 1e-4


def test_initial_memory_and_bad_arguments(cache):
    ctl = cascade_controller(P)
    x0 = HOVER.copy()
    x0[3:6] = [0.5, 0.0, -0.2]
    res = simulate(MODEL, ctl, x0, 0.1, backend="casadi")
    assert np.array_equal(res.stack(list(CASCADE_STATE_LAYOUT.labels))[0], ctl.initial_memory(x0))
    z0 = ctl.initial_memory(x0)
    z0[CASCADE_STATE_LAYOUT.index("vel_int_x")] = 0.3
    given = simulate(MODEL, ctl, x0, 0.1, xi0=z0, backend="casadi")
    assert given["vel_int_x"][0] == 0.3
    with pytest.raises(ParameterError, match="xi0"):
        simulate(MODEL, ctl, x0, 0.1, xi0=np.zeros(4), backend="casadi")
    with pytest.raises(ParameterError, match="mission"):
        simulate(
            MODEL,
            pid_controller(P),
            x0,
            0.1,
            backend="casadi",
            mission=mission_from_table(
                {
                    "speed": 1.0,
                    "acceptance_radius": 0.3,
                    "waypoints": [{"position": [0, 0, 10]}, {"position": [1, 0, 10]}],
                }
            ),
        )
    with pytest.raises(ParameterError, match="PID only"):
        closed_loop(MODEL, ctl, backend="casadi", actuator=Actuator(motor_tau=0.02))
    with pytest.raises(ParameterError, match="CascadeController"):
        closed_loop(MODEL, object(), backend="casadi")
