"""The cascade in the one symbolic closed loop: hold under a constant wind force (integral action)."""

import numpy as np
import pytest

from symquad import presets
from symquad.control.cascade import CASCADE_STATE_LAYOUT, cascade_controller, default_cascade
from symquad.loop.step import closed_loop_functions

P = presets.gibiansky()
HOVER = np.array([0, 0, 10] + [0] * 9, dtype=float)
R0 = np.array([0, 0, 10] + [0] * 7, dtype=float)
WIND = np.array([0.2, -0.1, 0.15])  # N, inertial: the loop's disturbance d[0:3]


@pytest.mark.parametrize("n_substeps", [1, 3])
def test_cl_step_of_the_cascade_has_its_sizes(n_substeps):
    step = closed_loop_functions("none", n_substeps, 10, kind="cascade")["cl_step"]
    assert step.size_in("xa") == (12 + len(CASCADE_STATE_LAYOUT), 1) and step.size_in("r") == (10, 1)
    ctl = cascade_controller(P)
    xa = np.concatenate([HOVER, ctl.initial_memory(HOVER)])
    out = step(xa, R0, np.zeros(6), P.to_vector(), ctl.vector())
    # hover with zero error: the hover speeds exactly, and the state stays (to the RK4's rounding)
    assert np.allclose(np.array(out[1]).ravel(), P.hover_speed, rtol=1e-12)
    assert np.allclose(np.array(out[0]).ravel(), xa, atol=1e-9)


def _fly(gains, seconds, period=0.005):
    ctl = cascade_controller(P, gains, period=period)
    n = round(seconds / period)
    roll = closed_loop_functions("none", 2, n, kind="cascade")["cl_rollout"]
    xa0 = np.concatenate([HOVER, ctl.initial_memory(HOVER)])
    d = np.tile(np.concatenate([WIND, np.zeros(3)])[:, None], (1, n))
    out = roll(xa0, np.tile(R0[:, None], (1, n)), d, P.to_vector(), ctl.vector())
    return np.array(out[0]).T


def test_hold_under_wind_in_the_closed_loop():
    base = default_cascade(P)
    p_only = base.replace(vel_i={"xy": 0.0, "z": 0.0})
    kxy, kz = p_only.vel_p.xy * p_only.pos_p.xy, p_only.vel_p.z * p_only.pos_p.z
    mg = P.mass * P.gravity
    # by hand (see tests/control/test_cascade.py): the offsets that balance the force with P only
    expect = np.array([*(WIND[:2] * P.gravity / ((mg - WIND[2]) * kxy)), WIND[2] / (P.mass * kz)])
    tr = _fly(p_only, 80.0)
    assert np.allclose(tr[-1, 0:3] - HOVER[0:3], expect, rtol=1e-4, atol=1e-6)
    tr = _fly(base, 80.0)
    assert np.abs(tr[-1, 0:3] - HOVER[0:3]).max() < 1e-5
    sl = CASCADE_STATE_LAYOUT.slice("vel_int")
    assert np.allclose(
        tr[-1, 12 + sl.start : 12 + sl.stop],
        [-WIND[0] / P.mass * mg / (mg - WIND[2]), -WIND[1] / P.mass * mg / (mg - WIND[2]), -WIND[2] / P.mass],
        rtol=1e-4,
    )


def test_period_map_opens_the_cascade_at_its_break_points_and_refuses_unknown_ones():
    import casadi as ca

    from symquad.control.cascade import CASCADE_BREAK_POINTS, CASCADE_VECTOR_LAYOUT
    from symquad.errors import ParameterError
    from symquad.loop.step import period_map

    n_z = len(CASCADE_STATE_LAYOUT)
    xa, r, d, p = ca.SX.sym("xa", 12 + n_z), ca.SX.sym("r", 10), ca.SX.sym("d", 6), ca.SX.sym("p", 25)
    c, u = ca.SX.sym("c", len(CASCADE_VECTOR_LAYOUT)), ca.SX.sym("u")
    m = period_map(xa, r, d, p, c, kind="cascade", perturb={"vel_sp_x": u})
    assert set(CASCADE_BREAK_POINTS) <= set(m["taps"])
    # closing the break (u = 0) gives the plain step
    f = ca.Function("f", [xa, r, d, p, c, u], [m["xa_next"]])
    plain = closed_loop_functions("none", 1, 1, kind="cascade")["cl_step"]
    ctl = cascade_controller(P)
    xa0 = np.concatenate([HOVER + 0.01, ctl.initial_memory(HOVER + 0.01)])
    args = (xa0, R0, np.zeros(6), P.to_vector(), ctl.vector())
    assert np.allclose(np.array(f(*args, 0.0)).ravel(), np.array(plain(*args)[0]).ravel(), rtol=1e-14, atol=1e-14)
    with pytest.raises(ParameterError, match="vel_x"):
        period_map(xa, r, d, p, c, kind="cascade", perturb={"vel_x": u})
    with pytest.raises(ParameterError, match="acc_sp_x"):
        period_map(ca.SX.sym("xa", 16), ca.SX.sym("r", 4), d, p, ca.SX.sym("c", 60), perturb={"acc_sp_x": u})


def test_linearize_closed_loop_points_the_cascade_to_its_own_linearisation():
    from symquad import build_model
    from symquad.control.sensors import SensorChain
    from symquad.errors import ParameterError
    from symquad.loop.step import closed_loop_linear, linearize_closed_loop

    m = build_model(P)
    ctl = cascade_controller(P)
    with pytest.raises(ParameterError, match="linearize_cascade"):
        linearize_closed_loop(m, ctl)
    with pytest.raises(ParameterError, match="linearize_cascade"):
        closed_loop_linear(m, ctl, SensorChain(gyro_cutoff=30.0))
