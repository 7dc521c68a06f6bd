"""The Lyapunov noise analysis against long seeded simulations: the linear loop and the nonlinear flight."""

from __future__ import annotations

import math

import numpy as np
import pytest

from symquad import build_model
from symquad.analysis.noise import NOISE_OUTPUTS, noise_analysis
from symquad.control.pid import pid_controller
from symquad.control.sensors import N_NOISE, SensorChain
from symquad.errors import ParameterError
from symquad.loop.kernels import kernel_key, prepare
from symquad.loop.step import sensor_rest_state
from symquad.model.operating_point import reference_hover

CHAIN = SensorChain(gyro_noise=2e-3, gyro_cutoff=20.0, gyro_notch=(60.0, 2.0), accel_noise=0.0)
PERIOD = 0.005


@pytest.fixture(scope="module")
def model():
    return build_model()


@pytest.fixture(scope="module")
def analysis(model):
    return noise_analysis(model, pid_controller(model.params, antiwindup="none", period=PERIOD), CHAIN)


def _rms_sigma(na, n_samples: int) -> np.ndarray:
    """The standard deviation of the sample RMS of each output over ``n_samples`` periods.

    For a zero-mean stationary Gaussian sequence with autocovariance ``R(k)`` the sample mean
    square ``m`` has variance ``(2 / N) sum_k R(k)^2`` (k over all integers, N large), and the RMS
    ``sqrt(m)`` the standard deviation ``sd(m) / (2 rms)``. ``R(k)`` follows from the linear model:
    ``R(0) = C P C^T + D W D^T``, ``R(k) = C A^k P C^T + C A^(k-1) B W D^T`` for k >= 1."""
    lin = na.linear
    core = lin["core"]
    A, B = lin["A"][np.ix_(core, core)], lin["B_n"][core]
    C, D, P, W = lin["C"][:, core], lin["D"], lin["P"], lin["W"]
    R0 = np.diag(na.covariance)
    acc = R0**2
    Ak = np.eye(len(core))
    for _ in range(20_000):
        Rk = np.einsum("ij,ij->i", C @ (A @ Ak) @ P, C) + np.einsum("ij,ij->i", C @ Ak @ B @ W, D)
        Ak = A @ Ak
        acc = acc + 2 * Rk**2
        if np.all(np.abs(Rk) < 1e-9 * R0 + 1e-300):
            break
    var_m = 2 * acc / n_samples
    return np.sqrt(var_m) / (2 * np.sqrt(R0))


def test_lyapunov_rms_equals_a_long_simulated_linear_loop(analysis):
    lin = analysis.linear
    A, Bn, C, D = lin["A"], lin["B_n"], lin["C"], lin["D"]
    n_samples = 200_000
    noise = CHAIN.noise_sequence(n_samples + 2000, PERIOD, seed=11)
    x = np.zeros(A.shape[0])
    ys = np.empty((len(NOISE_OUTPUTS), n_samples))
    for k in range(n_samples + 2000):  # the whole state (positions included: they reach no output)
        nk = noise[:, k]
        if k >= 2000:
            ys[:, k - 2000] = C @ x + D @ nk
        x = A @ x + Bn @ nk
    rms = np.sqrt(np.mean(ys**2, axis=1))
    expected = np.sqrt(np.diag(analysis.covariance))
    sigma = _rms_sigma(analysis, n_samples)
    assert np.all(sigma < 0.05 * expected)  # the test has power: a few per cent at most
    np.testing.assert_array_less(np.abs(rms - expected), 5 * sigma)
    assert analysis.rotor_speed_rms == pytest.approx(tuple(expected[:4]))
    assert analysis.attitude_rms == pytest.approx(tuple(expected[7:]))


def test_noisy_nonlinear_flight_matches_the_lyapunov_rms(model, analysis):
    ctl = pid_controller(model.params, antiwindup="none", period=PERIOD)
    lay = CHAIN.layout()
    chunk, n_chunks, skip = 5000, 24, 1
    fns, _ = prepare(kernel_key("rollout", "none", 1, chunk, backend="auto", sensors=lay))
    op = reference_hover(model)
    xa = np.concatenate([op.x, np.zeros(4), sensor_rest_state(model, op, CHAIN, PERIOD)])
    r = np.tile(ctl.setpoints([0.0], z0=10.0)[0][:, None], chunk)
    d = np.zeros((6, chunk))
    c = np.concatenate([ctl.vector(), CHAIN.vector(PERIOD)])
    noise = CHAIN.noise_sequence(chunk * n_chunks, PERIOD, seed=5)
    ws, angles = [], []
    for i in range(n_chunks):
        out = fns["cl_rollout"](xa, r, d, model.p0, c, noise[:, i * chunk : (i + 1) * chunk])
        xs, w = np.array(out[0]), np.array(out[1])
        xa = xs[:, -1]
        if i >= skip:  # the first chunk (25 s, tens of the loop's time constants) settles
            ws.append(w)
            angles.append(xs[6:9])
    w = np.hstack(ws) - op.u[:, None]
    att = np.hstack(angles) - op.x[6:9, None]
    rms_w = np.sqrt(np.mean(w**2, axis=1))
    rms_att = np.sqrt(np.mean(att**2, axis=1))
    n_samples = chunk * (n_chunks - skip)
    sigma = _rms_sigma(analysis, n_samples)
    expected = np.sqrt(np.diag(analysis.covariance))
    # the statistical band plus 1 % for what the linearisation leaves out at these amplitudes
    np.testing.assert_array_less(np.abs(rms_w - expected[:4]), 5 * sigma[:4] + 0.01 * expected[:4])
    np.testing.assert_array_less(np.abs(rms_att - expected[7:]), 5 * sigma[7:] + 0.01 * expected[7:])


def test_lower_cutoff_means_less_rotor_noise(model):
    ctl = pid_controller(model.params, period=0.001)
    rms = [
        noise_analysis(model, ctl, SensorChain(gyro_noise=1e-3, gyro_cutoff=fc)).rotor_speed_rms[0]
        for fc in (200.0, 60.0, 20.0, 5.0)
    ]
    assert rms == sorted(rms, reverse=True)
    # RMS scales with the noise density (a linear loop)
    a = noise_analysis(model, ctl, SensorChain(gyro_noise=1e-3, gyro_cutoff=30.0)).rotor_speed_rms[0]
    b = noise_analysis(model, ctl, SensorChain(gyro_noise=3e-3, gyro_cutoff=30.0)).rotor_speed_rms[0]
    assert b == pytest.approx(3 * a, rel=1e-9)


def test_unfiltered_gyro_noise_reaches_the_rotors_through_kd_at_once(model):
    """Without a filter the sample's gyro error e moves the roll torque by -Ixx Kd e at once; the
    white part of the rotor command has this floor: rms >= the direct term's."""
    ctl = pid_controller(model.params, period=0.001)
    na = noise_analysis(model, ctl, SensorChain(gyro_noise=1e-3))
    std = 1e-3 * math.sqrt(1000.0)
    kd = ctl.gains[0]
    direct = model.params.Ixx * kd * std
    assert na.torque_rms[0] >= direct
    assert na.torque_rms[0] == pytest.approx(direct, rel=0.05)  # the loop's own response is slow


def test_noise_free_chain_has_zero_rms_and_bad_input_is_refused(model):
    ctl = pid_controller(model.params)
    na = noise_analysis(model, ctl, SensorChain(gyro_cutoff=30.0))
    assert na.rotor_speed_rms == (0.0,) * 4 and na.to_dict()["attitude_rms"] == [0.0] * 3
    with pytest.raises(ParameterError, match="sensors must be a SensorChain"):
        noise_analysis(model, ctl, None)
    with pytest.raises(ParameterError, match="no stationary noise response"):
        noise_analysis(
            model, ctl, SensorChain(estimator="complementary", tau_cf=0.2, accel_noise=0.05, gyro_noise=1e-3)
        )
    assert N_NOISE == 7
