"""The sensor chain's parameters, its table, its noise sequence and the complementary filter."""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from symquad.control.sensors import (
    NOISE_LABELS,
    SensorChain,
    SensorLayout,
    complementary_update,
    sensor_chain_from_table,
    sensor_fields,
)
from symquad.errors import ParameterError


def test_default_chain_is_the_idealised_loop():
    chain = SensorChain()
    assert chain.layout() is None and not chain.noisy
    assert chain.estimator == "ideal" and chain.gyro_cutoff is None and chain.gyro_notch is None
    # noise alone needs the error input but no state
    lay = SensorChain(gyro_noise=1e-3).layout()
    assert lay == SensorLayout() and lay.n_states == 0


def test_every_field_has_a_unit_and_label():
    names = [f.name for f in dataclasses.fields(SensorChain)]
    assert [f[0] for f in sensor_fields()] == names
    units = {n: u for n, _, u in sensor_fields()}
    assert units["gyro_noise"] == "rad/s/sqrt(Hz)" and units["gyro_cutoff"] == "Hz" and units["tau_cf"] == "s"
    assert units["accel_noise"] == "m/s^2/sqrt(Hz)"


def test_layout_names_its_states():
    lay = SensorChain(gyro_cutoff=30.0, gyro_notch=(80.0, 5.0), estimator="complementary").layout()
    names = lay.state_labels()
    assert names[:2] == ["gyro_notch_x1_wx", "gyro_notch_x2_wx"]
    assert names[6:8] == ["gyro_lp_x1_wx", "gyro_lp_x2_wx"]
    assert names[-11:-4] == [
        "phi_est",
        "theta_est",
        "psi_est",
        "sin_phi_est",
        "cos_phi_est",
        "sin_theta_est",
        "cos_theta_est",
    ]
    assert names[-4:] == ["acc_thrust", "acc_ex", "acc_ey", "acc_ez"]
    assert lay.n_states == 23 == len(lay.state_units()) and lay.tag == "nlpcf"


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"gyro_noise": -1.0}, "gyro_noise must be >= 0"),
        ({"gyro_noise": "1"}, "gyro_noise must be a real number"),
        ({"gyro_bias": (0, 0)}, "gyro_bias must have 3 entries"),
        ({"gyro_cutoff": 0.0}, "gyro_cutoff must be > 0"),
        ({"gyro_notch": (80.0,)}, "gyro_notch must be"),
        ({"gyro_notch": (80.0, -1.0)}, "gyro_notch Q must be > 0"),
        ({"estimator": "kalman"}, "estimator must be one of ideal, complementary"),
        ({"tau_cf": 0.0}, "tau_cf must be > 0"),
        ({"gyro_rate_multiple": 1.0}, "gyro_rate_multiple must be an integer"),
        ({"accel_bias": [0, 0, math.inf]}, "accel_bias must be finite"),
        ({"heading_noise": True}, "heading_noise must be a real number"),
    ],
)
def test_bad_values_are_refused_naming_the_field(kw, match):
    with pytest.raises(ParameterError, match=match):
        SensorChain(**kw)
    with pytest.raises(ParameterError, match=match):
        sensor_chain_from_table(kw)


def test_table_reads_every_field_and_refuses_unknown_keys():
    tab = {
        "gyro_noise": 0.004,
        "gyro_bias": [0.01, 0, 0],
        "gyro_cutoff": 30,
        "gyro_notch": [80, 5],
        "estimator": "complementary",
        "tau_cf": 0.3,
        "accel_noise": 0.02,
        "heading_noise": 0.001,
    }
    chain = sensor_chain_from_table(tab)
    assert chain.gyro_bias == (0.01, 0.0, 0.0) and chain.gyro_notch == (80.0, 5.0) and chain.tau_cf == 0.3
    with pytest.raises(ParameterError, match=r"\[sensors\]: unknown key 'cutoff'"):
        sensor_chain_from_table({"cutoff": 30})
    with pytest.raises(ParameterError, match="must be a table"):
        sensor_chain_from_table([1, 2])


def test_filters_above_nyquist_are_refused_at_the_loop_rate():
    with pytest.raises(ParameterError, match="gyro_cutoff must be below the gyro's Nyquist frequency 100 Hz"):
        SensorChain(gyro_cutoff=120.0).check_rate(0.005)
    with pytest.raises(ParameterError, match=r"gyro_rate_multiple must be an integer in \[1, 9\], got 10"):
        SensorChain(gyro_rate_multiple=10, accel_bias=(0.1, 0, 0))
    assert SensorChain(gyro_rate_multiple=2, accel_bias=(0.1, 0, 0)).check_rate(0.005) == pytest.approx(400.0)
    assert SensorChain(gyro_cutoff=30.0).check_rate(0.001) == pytest.approx(1000.0)
    assert SensorChain(gyro_cutoff=120.0, gyro_rate_multiple=2).check_rate(0.005) == pytest.approx(400.0)


def test_sensor_vector_holds_the_filters_coefficients_at_the_gyro_rate():
    """``s`` is the coefficients of scipy's filters at ``fs = multiple / period`` and ``T / (tau + T)``;
    with a symbolic cutoff its low-pass entries are expressions with the exact derivative."""
    import scipy.signal as ss

    for multiple, period in ((1, 0.001), (4, 0.004)):
        chain = SensorChain(gyro_cutoff=30.0, gyro_notch=(120.0, 3.0), tau_cf=0.7, gyro_rate_multiple=multiple)
        s = chain.vector(period)
        fs = multiple / period
        b, a = ss.butter(2, 30.0, fs=fs)
        np.testing.assert_allclose(s[:3], [b[0], a[1], a[2]], rtol=1e-13)
        np.testing.assert_allclose([b[1], b[2]], [2 * s[0], s[0]], rtol=1e-13)
        bn, an = ss.iirnotch(120.0, 3.0, fs=fs)
        np.testing.assert_allclose(s[3:6], [bn[0], bn[1], an[2]], rtol=1e-13)
        np.testing.assert_allclose([bn[2], an[1]], [s[3], s[4]], rtol=1e-13)
        assert s[6] == pytest.approx(period / (0.7 + period), rel=1e-15)
    assert SensorChain().vector(0.01)[:6].tolist() == [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]  # identities
    fc = ca.SX.sym("fc")
    f = ca.Function("s", [fc], [SensorChain(gyro_cutoff=30.0).vector(0.001, gyro_cutoff=fc)])
    np.testing.assert_array_equal(np.array(f(30.0)).ravel(), SensorChain(gyro_cutoff=30.0).vector(0.001))
    h = 1e-4
    fd = (np.array(f(30.0 + h)) - np.array(f(30.0 - h))).ravel() / (2 * h)
    jac = np.array(ca.Function("j", [fc], [ca.jacobian(f(fc), fc)])(30.0)).ravel()
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-12)


def test_noise_sequence_statistics_and_seeding():
    chain = SensorChain(gyro_noise=0.002, accel_noise=0.05, heading_noise=0.01, gyro_bias=(0.1, 0, 0))
    period, n = 0.002, 200_000
    e = chain.noise_sequence(n, period, seed=3)
    assert e.shape == (len(NOISE_LABELS), n)
    std = e.std(axis=1)
    expected = np.array([0.002] * 3 + [0.05] * 3 + [0.01]) * math.sqrt(1 / period)
    # the sample std of n normal draws has relative standard error 1/sqrt(2n): 5 of them is a 5 sigma band
    np.testing.assert_allclose(std, expected, rtol=5 / math.sqrt(2 * n))
    assert e[0].mean() == pytest.approx(0.1, abs=5 * expected[0] / math.sqrt(n))
    np.testing.assert_array_equal(e, chain.noise_sequence(n, period, seed=3))
    assert not np.array_equal(e, chain.noise_sequence(n, period, seed=4))


def test_bias_random_walk_variance_grows_linearly():
    chain = SensorChain(gyro_bias_walk=0.01)
    period, n, m = 0.01, 100, 4000
    ends = np.array([chain.noise_sequence(n, period, seed=s)[0, -1] for s in range(m)])
    var = 0.01**2 * n * period  # density^2 * t
    # sample variance of m normal draws: relative standard error sqrt(2/m)
    assert ends.var() == pytest.approx(var, rel=5 * math.sqrt(2 / m))


def _cf(tau, T):
    ang, gyro, f, head = ca.SX.sym("a", 3), ca.SX.sym("g", 3), ca.SX.sym("f", 3), ca.SX.sym("h")
    return ca.Function("cf", [ang, gyro, f, head], [complementary_update(ang, gyro, f, head, tau, T)])


def test_complementary_steady_state_bias_error_is_tau_times_bias():
    tau, T, b = 0.4, 0.002, 0.05
    f = _cf(tau, T)
    for axis in range(3):  # one axis at a time: level, at rest, the gyro reading only its bias
        gyro = np.zeros(3)
        gyro[axis] = b
        ang = ca.DM.zeros(3)
        for _ in range(int(20 * tau / T)):
            ang = f(ang, gyro, [0, 0, 9.81], 0.0)
        # the analytic first-order filter: e = tau s / (tau s + 1) * b / s -> tau b
        np.testing.assert_allclose(np.array(ang).ravel(), gyro * tau, rtol=1e-6, atol=1e-15)


def test_complementary_crossover_matches_the_first_order_filter():
    """Measured angle -> estimate is the low-pass 1 / (tau s + 1), gyro-integrated angle -> estimate
    the high-pass tau s / (tau s + 1); they sum to 1 (the filter is complementary). At the crossover
    w = 1 / tau both have gain 1 / sqrt(2)."""
    tau, T = 0.5, 0.001
    f = _cf(tau, T)
    g = 9.81
    for w in (0.2 / tau, 1 / tau, 5 / tau):
        t = np.arange(int(round(4 * 2 * math.pi / w / T + 10 * tau / T))) * T
        roll = 0.01 * np.sin(w * t)
        run = f.mapaccum(len(t))
        zeros = np.zeros((3, len(t)))
        # case 1: the accelerometer sees the roll, the gyro reads nothing
        acc = np.vstack([0 * t, g * np.sin(roll), g * np.cos(roll)])
        est1 = np.array(run(ca.DM.zeros(3), zeros, acc, 0 * t))[0]
        # case 2: the gyro reads the roll rate, the accelerometer reads level
        gyro = np.vstack([0.01 * w * np.cos(w * t), 0 * t, 0 * t])
        level = np.vstack([0 * t, 0 * t, g + 0 * t])
        est2 = np.array(run(ca.DM.zeros(3), gyro, level, 0 * t))[0]
        keep = t > 10 * tau
        basis = np.column_stack([np.sin(w * t[keep]), np.cos(w * t[keep])])
        # est = 0.01 Im(H e^{jwt}) = 0.01 (Re H sin + Im H cos)
        c1 = np.linalg.lstsq(basis, est1[keep], rcond=None)[0] / 0.01
        c2 = np.linalg.lstsq(basis, est2[keep], rcond=None)[0] / 0.01
        h1, h2 = complex(c1[0], c1[1]), complex(c2[0], c2[1])
        low, high = 1 / (1j * w * tau + 1), 1j * w * tau / (1j * w * tau + 1)
        # discretisation error of order w T and T / tau
        assert abs(h1 - low) < 5 * (w * T + T / tau), (w, h1, low)
        assert abs(h2 - high) < 5 * (w * T + T / tau), (w, h2, high)
        if w == 1 / tau:
            assert abs(h1) == pytest.approx(1 / math.sqrt(2), abs=5e-3)
            assert abs(h2) == pytest.approx(1 / math.sqrt(2), abs=5e-3)


def test_accelerometer_misreads_a_horizontal_acceleration_by_atan_a_over_g():
    tau, T, g, a = 0.2, 0.005, 9.81, 2.0
    f = _cf(tau, T)
    ang = ca.DM.zeros(3)
    for _ in range(int(30 * tau / T)):  # level, accelerating along +x: specific force (a, 0, g)
        ang = f(ang, [0, 0, 0], [a, 0, g], 0.0)
    assert float(ang[1]) == pytest.approx(-math.atan(a / g), rel=1e-9)
    assert float(ang[0]) == 0.0


def test_to_dict_reads_back_as_the_same_chain():
    chain = SensorChain(
        gyro_cutoff=25.0, gyro_notch=(90.0, 4.0), gyro_bias=(0.01, -0.02, 0.0), estimator="complementary"
    )
    assert sensor_chain_from_table(chain.to_dict()) == chain
    assert SensorChain().replace(tau_cf=0.2).tau_cf == 0.2
    with pytest.raises(ParameterError, match="unknown field 'cutoff'"):
        SensorChain().replace(cutoff=1.0)


def test_initial_accelerometer_state_reads_back_the_specific_force():
    """A body specific force f0 kept as (acc_thrust, acc_e): ``acc_thrust e3 + R^T acc_e`` is f0 again,
    with R the rotation of x0 written out here (z-y-x Euler angles)."""
    chain = SensorChain(estimator="complementary")
    lay = chain.layout()
    x0 = np.zeros(12)
    x0[6:9] = [0.3, -0.2, 1.1]
    f0 = np.array([0.4, -0.7, 9.5])
    acc = chain.initial_state(lay, x0, f0, 0.005)[-4:]
    cx, sx, cy, sy, cz, sz = (f(a) for a in x0[6:9] for f in (np.cos, np.sin))
    R = (
        np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    )
    np.testing.assert_allclose(R.T @ acc[1:] + [0, 0, acc[0]], f0, rtol=1e-14, atol=1e-14)
    assert acc[0] == f0[2]
    given = np.array([9.0, 0.1, 0.2, 0.3])  # the four kept values themselves pass through
    assert chain.initial_state(lay, x0, given, 0.005)[-4:].tolist() == given.tolist()
