"""The cascade's gains table and law against independent expectations (hand computations, analytic loops)."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from symquad import presets
from symquad.control.cascade import (
    CASCADE_SETPOINT_LAYOUT,
    CASCADE_STATE_LAYOUT,
    CASCADE_VECTOR_LAYOUT,
    acceleration_to_thrust,
    attitude_error,
    cascade_controller,
    cascade_from_table,
    cascade_law,
    default_cascade,
    thrust_to_attitude,
)
from symquad.errors import ParameterError
from symquad.model.frames import rotation_matrix

P = presets.gibiansky()
HOVER = np.array([0, 0, 10] + [0] * 9, dtype=float)
R0 = np.array([0, 0, 10] + [0] * 7, dtype=float)


def test_table_round_trip_and_errors():
    g = default_cascade(P)
    assert cascade_from_table(g.to_dict()) == g
    with pytest.raises(ParameterError, match="unknown key 'pos_pp'"):
        cascade_from_table({"pos_pp": {"xy": 1, "z": 1}}, g)
    with pytest.raises(ParameterError, match=r"vel_p\.xy must be > 0"):
        cascade_from_table({"vel_p": {"xy": -1.0}}, g)
    with pytest.raises(ParameterError, match="tilt_max must be a real number"):
        cascade_from_table({"tilt_max": "0.5"}, g)
    with pytest.raises(ParameterError, match="missing key 'pos_p'"):
        cascade_from_table({})
    with pytest.raises(ParameterError, match="thrust_min must be below thrust_max"):
        cascade_from_table({"thrust_min": 0.95}, g)


@pytest.mark.parametrize("name", presets.names())
def test_defaults_are_separated_and_respect_sampling(name):
    p = presets.get(name)
    g = default_cascade(p)
    assert g.rate_p.roll_pitch <= math.pi / (10 * 0.005) + 1e-12
    assert g.rate_p.roll_pitch / g.att_p.roll_pitch == pytest.approx(4.5)
    assert g.att_p.roll_pitch / g.vel_p.xy == pytest.approx(4.5)
    assert g.vel_p.xy / g.pos_p.xy == pytest.approx(4.5)


@pytest.mark.parametrize("name", presets.names())
def test_hover_with_zero_error_commands_hover_speeds(name):
    p = presets.get(name)
    ctl = cascade_controller(p)
    out = ctl.evaluate(HOVER, R0)
    # independent: 4 k w^2 = m g with equal rotors
    assert np.allclose(out["w"], math.sqrt(p.mass * p.gravity / (4 * p.k)), rtol=1e-12)
    z = CASCADE_STATE_LAYOUT.unpack(out["z_next"])
    for group in ("vel_int", "rate_int", "vel_prev", "rate_prev"):
        assert np.allclose(z[group], 0.0, atol=1e-12)
    # the thrust vector the outer loops hold: m g straight up; the phase back at 0
    assert np.allclose(z["thrust_held"], [0.0, 0.0, p.mass * p.gravity], rtol=1e-12, atol=1e-12)
    assert z["outer_phase"] == 0.0


def test_attitude_error_small_angles_is_euler_error():
    rng = np.random.default_rng(3)
    for _ in range(20):
        ang = rng.normal(scale=1e-3, size=3)
        ref = rng.normal(scale=1e-3, size=3)
        e = np.array(attitude_error(rotation_matrix(*ang), rotation_matrix(*ref))).ravel()
        assert np.allclose(e, ref - ang, atol=5e-6)  # second order in the angles


def test_attitude_error_against_scipy_rotation_vector_at_pitch_90():
    for ang, ref in [((0.0, math.pi / 2, 0.0), (0.0, 0.0, 0.0)), ((0.3, math.pi / 2, -1.0), (0.1, 0.2, 0.3))]:
        R = rotation_matrix(*ang).full()
        Rs = rotation_matrix(*ref).full()
        rotvec = Rotation.from_matrix(R.T @ Rs).as_rotvec()
        angle = np.linalg.norm(rotvec)
        expect = 2 * math.sin(angle / 2) * rotvec / angle
        e = np.array(attitude_error(R, Rs)).ravel()
        assert np.all(np.isfinite(e))
        assert np.allclose(e, expect, atol=1e-12)
    # and its derivative is defined there (no Euler singularity)
    x = ca.SX.sym("x", 3)
    J = ca.Function("J", [x], [ca.jacobian(attitude_error(rotation_matrix(x[0], x[1], x[2]), ca.DM.eye(3)), x)])
    assert np.all(np.isfinite(J([0.0, math.pi / 2, 0.0]).full()))


def _thrust(a_sp, vz=0.0, **changes):
    ctl = cascade_controller(P, default_cascade(P).replace(**changes))
    q = CASCADE_VECTOR_LAYOUT.unpack(ctl.vector())
    out = acceleration_to_thrust(ca.DM(a_sp), vz, q)
    return {k: np.array(ca.evalf(v)).ravel() for k, v in out.items()}


def test_tilt_limit_by_hand():
    g, m = P.gravity, P.mass
    tilt = 0.3
    out = _thrust([20.0, 0.0, 0.0], tilt_max=tilt, thrust_max=1.0, thrust_xy_margin=0.0)
    # tilted exactly by the limit in the x-z plane, vertical thrust m g (no vertical demand)
    T = m * g / math.cos(tilt)
    assert np.allclose(out["F"], [T * math.sin(tilt), 0.0, m * g], rtol=1e-12)
    # below the limit: the direction of (ax, ay, g), vertical thrust m (az + g)
    out = _thrust([1.0, 2.0, 0.5])
    d = np.array([1.0, 2.0, g]) / np.linalg.norm([1.0, 2.0, g])
    assert np.allclose(out["F"], m * (0.5 + g) / d[2] * d, rtol=1e-12)


def test_vertical_priority_by_hand():
    g, m = P.gravity, P.mass
    tmax = P.max_thrust
    # a climb demand beyond the limit with a horizontal demand: the vertical gets what is left after
    # the margin, the horizontal gets the rest
    frac, margin, tilt = 0.9, 0.3, 0.6
    out = _thrust([3.0, 0.0, 100.0], tilt_max=tilt, thrust_max=frac, thrust_xy_margin=margin)
    tm = frac * tmax
    d = np.array([3.0, 0.0, g]) / np.linalg.norm([3.0, 0.0, g])  # tilt atan(3/g) < 0.6
    T = m * (100.0 + g) / d[2]
    fxy = T * d[0]
    fz = min(T * d[2], math.sqrt(tm**2 - min(fxy, margin * tm) ** 2))
    fx = min(fxy, math.sqrt(tm**2 - fz**2))
    assert np.allclose(out["F"], [fx, 0.0, fz], rtol=1e-12)
    assert np.linalg.norm(out["F"]) == pytest.approx(tm, rel=1e-12)


def _bandwidth(num, den):
    """-3 dB frequency of num(s)/den(s) (polynomials, highest power first) by bisection."""
    mag = lambda w: abs(np.polyval(num, 1j * w) / np.polyval(den, 1j * w))  # noqa: E731
    lo, hi = 1e-6, 1e6
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if mag(mid) > 1 / math.sqrt(2) else (lo, mid)
    return lo


def _law_jacobians():
    """Jacobians of the law's angular acceleration and rate setpoint at hover, with I = D = 0."""
    g = default_cascade(P).replace(rate_i={"roll_pitch": 0.0, "yaw": 0.0}, vel_i={"xy": 0.0, "z": 0.0})
    ctl = cascade_controller(P, g)
    x = ca.SX.sym("x", 12)
    r = ca.SX.sym("r", len(CASCADE_SETPOINT_LAYOUT))
    z = ca.DM(ctl.initial_memory(HOVER))
    out = ctl.function(x=x, z=z, r=r, k=ctl.vector())
    f = ca.Function("j", [x, r], [ca.jacobian(out["alpha"], x), ca.jacobian(out["rate_sp"], x)])
    ja, jr = (v.full() for v in f(HOVER, R0))
    return g, ja, jr


def test_rate_and_attitude_loop_bandwidths_against_analytic():
    g, ja, jr = _law_jacobians()
    kr = -ja[0, 9]  # d alpha_x / d w_x: the rate P the linearised law applies
    assert kr == pytest.approx(g.rate_p.roll_pitch, rel=1e-12)
    # rate loop on 1/s: kr / (s + kr), bandwidth kr exactly
    assert _bandwidth([kr], [1, kr]) == pytest.approx(g.rate_p.roll_pitch, rel=1e-9)
    # attitude loop around it (roll: phi' = w_x): ka kr / (s^2 + kr s + ka kr), analytic bandwidth of
    # the second-order system with wn^2 = ka kr and 2 zeta wn = kr
    ka = -jr[0, 6]  # d w_sp / d phi = -att_p at hover (setpoint level)
    assert ka == pytest.approx(g.att_p.roll_pitch, rel=1e-9)
    wn = math.sqrt(ka * kr)
    zeta = kr / (2 * wn)
    c = 1 - 2 * zeta**2
    analytic = wn * math.sqrt(c + math.sqrt(c * c + 1))
    assert _bandwidth([ka * kr], [1, kr, ka * kr]) == pytest.approx(analytic, rel=1e-9)
    # with the separation 4.5 the attitude loop's bandwidth is near att_p (within 30 %)
    assert analytic == pytest.approx(g.att_p.roll_pitch, rel=0.3)
    # yaw the same way
    assert -ja[2, 11] == pytest.approx(g.rate_p.yaw, rel=1e-12)
    assert -jr[2, 8] == pytest.approx(g.att_p.yaw, rel=1e-9)


def test_velocity_and_position_gains_at_hover():
    g = _law_jacobians()[0]
    ctl = cascade_controller(P, g)
    x = ca.SX.sym("x", 12)
    out = ctl.function(x=x, z=ctl.initial_memory(HOVER), r=R0, k=ctl.vector())
    J = ca.Function("a", [x], [ca.jacobian(out["acc_sp"], x)])(HOVER).full()
    # a_sp = vel_p (pos_p (p_ref - p) - v): d a/dv = -vel_p, d a/dp = -vel_p pos_p per axis group
    assert np.allclose(np.diag(J[:, 3:6]), [-g.vel_p.xy, -g.vel_p.xy, -g.vel_p.z], rtol=1e-12)
    assert np.allclose(np.diag(J[:, 0:3]), [-g.vel_p.xy * g.pos_p.xy] * 2 + [-g.vel_p.z * g.pos_p.z], rtol=1e-12)


def test_integrators_are_limited():
    ctl = cascade_controller(P)
    g = ctl.gains
    z = ctl.initial_memory(HOVER)
    r = R0.copy()
    r[3] = 100.0  # a large velocity feed-forward: the velocity error saturates the integrator over time
    for _ in range(2000):
        z = ctl.evaluate(HOVER, r, z)["z_next"]
    lay = CASCADE_STATE_LAYOUT
    assert abs(z[lay.index("vel_int_x")]) == pytest.approx(g.vel_int_max.xy, rel=1e-12)


def _fly_hold(gains, wind, seconds, period=0.005, substeps=2):
    """Fly a hold at (0, 0, 10) under a constant inertial force: the law sampled every period, the model's
    dynamics plus the force integrated by RK4 (written here, not through symquad's loop)."""
    from symquad.model.equations import dynamics
    from symquad.model.integrate import rk4

    ctl = cascade_controller(P, gains, period=period)
    x, z = ca.SX.sym("x", 12), ca.SX.sym("z", len(CASCADE_STATE_LAYOUT))
    k = ca.DM(ctl.vector())
    out = ctl.function(x=x, z=z, r=R0, k=k)
    force = ca.DM(wind)

    def f(xx):
        xd = dynamics(xx, out["w"], P.to_vector())["xdot"]
        return xd + ca.vertcat(ca.DM.zeros(3), force / P.mass, ca.DM.zeros(6))

    xn = rk4(f, x, period / substeps, substeps)
    step = ca.Function("step", [ca.vertcat(x, z)], [ca.vertcat(xn, out["z_next"])])
    n = round(seconds / period)
    traj = step.mapaccum(n)(ca.DM(np.concatenate([HOVER, ctl.initial_memory(HOVER)])))
    return np.array(traj).T


def test_hold_under_wind_integral_action_removes_the_offset():
    wind = np.array([0.2, -0.1, 0.15])  # N, inertial
    base = default_cascade(P)
    p_only = base.replace(vel_i={"xy": 0.0, "z": 0.0})
    # P only, at rest: a_sp = -vel_p pos_p (p - p_ref) per axis group. Vertically the thrust's vertical
    # part m (g + a_z) balances m g - F_z: dz = F_z / (m k_z). Horizontally the thrust direction is
    # normalize(a_x, a_y, g) scaled to that vertical part, so its horizontal part is (m g - F_z) a_xy / g,
    # which balances -F_xy: dxy = F_xy g / ((m g - F_z) k_xy)
    kxy, kz = p_only.vel_p.xy * p_only.pos_p.xy, p_only.vel_p.z * p_only.pos_p.z
    mg = P.mass * P.gravity
    expect = np.array([*(wind[:2] * P.gravity / ((mg - wind[2]) * kxy)), wind[2] / (P.mass * kz)])
    tr = _fly_hold(p_only, wind, 80.0)
    assert np.allclose(tr[-1, 0:3] - HOVER[0:3], expect, rtol=1e-4, atol=1e-6)
    assert np.abs(tr[-400:, 0:3] - tr[-1, 0:3]).max() < 1e-5  # settled
    # with the integrators: the offset vanishes, the integrators hold the force as an acceleration
    tr = _fly_hold(base, wind, 80.0)
    assert np.abs(tr[-1, 0:3] - HOVER[0:3]).max() < 1e-5
    vel_int = tr[-1, 12 + CASCADE_STATE_LAYOUT.slice("vel_int").start : 12 + CASCADE_STATE_LAYOUT.slice("vel_int").stop]
    a_hold = np.array([*(-wind[:2] * P.gravity / (mg - wind[2])), -wind[2] / P.mass])  # as above, at p = p_ref
    assert np.allclose(vel_int, a_hold, rtol=1e-4, atol=1e-6)


# --- break points, loop-gain factors, multi-rate -------------------------------------------

STATE = np.array([0.3, -0.2, 9.6, 0.4, -0.3, 0.1, 0.05, -0.04, 0.2, 0.3, -0.2, 0.1])
REF = np.array([1.0, 0.5, 10.0, 0.2, 0.1, 0.0, 0.1, -0.1, 0.0, 0.3])


def test_the_attitude_setpoint_through_its_break_point_is_the_thrust_direction_at_the_heading():
    ctl = cascade_controller(P)
    out = ctl.evaluate(STATE, REF)
    F = out["thrust_sp"]
    expect = np.array(ca.evalf(thrust_to_attitude(ca.DM(F / np.linalg.norm(F)), REF[9]))).ravel(order="F")
    assert np.allclose(out["R_sp"], expect, atol=1e-14)


@pytest.mark.parametrize(
    ("point", "signal", "index"),
    [("acc_sp_x", "acc_sp", 0), ("vel_sp_z", "vel_sp", 2), ("rate_sp_pitch", "rate_sp", 1)],
)
def test_a_loop_gain_factor_scales_its_signal_only(point, signal, index):
    base = cascade_controller(P).evaluate(STATE, REF)
    out = cascade_controller(P, loop_gains={point: 1.7}).evaluate(STATE, REF)
    assert out[signal][index] == pytest.approx(1.7 * base[signal][index], rel=1e-12)
    others = [i for i in range(3) if i != index]
    assert np.allclose(out[signal][others], base[signal][others], rtol=1e-12)


def test_the_thrust_factor_scales_the_collective_command():
    base = cascade_controller(P).evaluate(STATE, REF)
    out = cascade_controller(P, loop_gains={"thrust": 0.8}).evaluate(STATE, REF)
    hover = P.mass * P.gravity  # the factor scales the deviation from the hover thrust
    assert out["v_cmd"][0] - hover == pytest.approx(0.8 * (base["v_cmd"][0] - hover), rel=1e-12)


def test_a_perturbation_enters_after_the_factor_and_the_tap_is_the_signal_before_it():
    ctl = cascade_controller(P, loop_gains={"acc_sp_y": 2.0})
    x, z, r, k, u = (
        ca.SX.sym(n, m)
        for n, m in (
            ("x", 12),
            ("z", len(CASCADE_STATE_LAYOUT)),
            ("r", 10),
            ("k", len(CASCADE_VECTOR_LAYOUT)),
            ("u", 1),
        )
    )
    law = cascade_law(x, z, r, k, perturb={"acc_sp_y": u})
    f = ca.Function("f", [x, z, r, k, u], [law["acc_sp"], law["taps"]["acc_sp_y"]])
    args = (STATE, ctl.initial_memory(STATE), REF, ctl.vector())
    a0, tap0 = (np.array(v).ravel() for v in f(*args, 0.0))
    a1, tap1 = (np.array(v).ravel() for v in f(*args, 0.25))
    assert a1[1] - a0[1] == pytest.approx(0.25, rel=1e-12)
    assert tap1 == pytest.approx(tap0, rel=1e-15) and a0[1] == pytest.approx(2.0 * tap0[0], rel=1e-12)
    with pytest.raises(ParameterError, match="acc_sp_w"):
        cascade_law(x, z, r, k, perturb={"acc_sp_w": u})


def test_multi_rate_outer_loops_run_every_n_samples_with_the_outer_period():
    n = 4
    ctl = cascade_controller(P, outer_ratio=n, period=0.005)
    lay = CASCADE_STATE_LAYOUT
    g = ctl.gains
    z = ctl.initial_memory(STATE)
    thrust, ints = [], []
    for _ in range(2 * n):
        out = ctl.evaluate(STATE, REF, z)
        thrust.append(out["thrust_sp"])
        ints.append(out["z_next"][lay.slice("vel_int")])
        z = out["z_next"]
    # the thrust vector is held over each outer period
    assert all(np.array_equal(thrust[i], thrust[0]) for i in range(n))
    # the integrator moves only when the outer loops run, by vel_i e_v (n period)
    e_v = out["vel_sp"] - STATE[3:6]
    step = np.array([g.vel_i.xy, g.vel_i.xy, g.vel_i.z]) * e_v * n * 0.005
    assert np.allclose(ints[0], step, rtol=1e-12)
    assert all(np.array_equal(ints[i], ints[0]) for i in range(n))
    assert np.allclose(ints[n], 2 * step, rtol=1e-12)
    assert [float(v) for v in (z[lay.index("outer_phase")],)] == [0.0]


def test_outer_ratio_one_is_the_single_rate_law():
    """At outer_ratio 1 every sample runs the outer loops: the integrator moves by vel_i e_v period each
    sample (the closed form of the module docstring), the held thrust is nothing but the last one, and the
    thrust vector follows the state at once, whatever the memory held (a held value never leaks in)."""
    ctl = cascade_controller(P, period=0.005)
    g, lay = ctl.gains, CASCADE_STATE_LAYOUT
    z = ctl.initial_memory(STATE)
    z[lay.slice("thrust_held")] = [5.0, -3.0, 1.0]  # nonsense the single-rate law must ignore
    x = STATE.copy()
    for _ in range(3):
        out = ctl.evaluate(x, REF, z)
        e_v = out["vel_sp"] - x[3:6]
        step = np.array([g.vel_i.xy, g.vel_i.xy, g.vel_i.z]) * e_v * 0.005
        assert np.allclose(out["z_next"][lay.slice("vel_int")] - z[lay.slice("vel_int")], step, rtol=1e-12)
        assert np.allclose(out["z_next"][lay.slice("vel_prev")], x[3:6], rtol=0, atol=0)
        assert out["z_next"][lay.index("outer_phase")] == 0.0
        # the same state with a fresh memory (nothing held) gives the same thrust vector
        fresh = z.copy()
        fresh[lay.slice("thrust_held")] = [0.0, 0.0, P.mass * P.gravity]
        assert np.array_equal(ctl.evaluate(x, REF, fresh)["thrust_sp"], out["thrust_sp"])
        z = out["z_next"]
        x = x + np.r_[0.05, -0.02, 0.03, 0.1, 0.05, -0.04, np.zeros(6)]  # the state moves: the thrust follows


def test_bad_loop_gains_and_outer_ratio_are_refused():
    with pytest.raises(ParameterError, match="loop_gains"):
        cascade_controller(P, loop_gains={"acc_x": 1.0})
    with pytest.raises(ParameterError, match="outer_ratio"):
        cascade_controller(P, outer_ratio=0)
    with pytest.raises(ParameterError, match="reference"):
        cascade_controller(P, reference=(0, 0, 10))
