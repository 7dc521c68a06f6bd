"""The gyro sampled at a multiple of the controller rate, with its errors (issue 21).

Each of the ``M`` gyro samples of a period has its own white noise, the bias and the bias walk
(advancing per sample); the loop takes them as entries of ``n`` (``7 + 3 (M - 1)``). Checked against
a loop written out here (RK4 substeps of the plant, the samples with their errors through scipy's
filters at ``M / T``, the PID on what it reads), the Lyapunov RMS against long seeded flights, the
compiled batch against ``simulate`` bit for bit, and the noise stream's shared walks against their
definition.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import scipy.signal as ss
from scipy.linalg import solve_discrete_lyapunov

from symquad import build_model
from symquad.analysis.noise import noise_analysis
from symquad.control.noise_stream import chain_noise_parameters, flight_noise, flight_seeds, normal, walk_links
from symquad.control.pid import N_C, control_law, pid_controller
from symquad.control.sensors import N_NOISE, N_S, SensorChain, SensorLayout, noise_labels
from symquad.errors import ParameterError
from symquad.loop.step import closed_loop_functions, closed_loop_linear, period_map, plant_rhs
from symquad.model import presets
from symquad.model.integrate import rk4
from symquad.model.operating_point import reference_hover
from symquad.sim.batch import simulate_batch
from symquad.sim.runner import simulate

P = presets.gibiansky()


@pytest.fixture(scope="module")
def model():
    return build_model(P)


def _kicked(model):
    x0 = reference_hover(model).x.copy()
    x0[6:12] = [0.1, -0.05, 0.2, 0.3, 0.0, -0.2]
    return x0


# ----- the layout of n --------------------------------------------------------------------------
def test_the_errors_of_a_period_have_three_gyro_channels_per_extra_sample():
    for m in (1, 2, 4, 9):
        chain = SensorChain(gyro_noise=1e-3, gyro_rate_multiple=m)
        assert chain.n_noise == chain.layout().n_noise == 7 + 3 * (m - 1) == len(noise_labels(m))
    assert noise_labels(3)[7:] == ("gyro_x_1", "gyro_y_1", "gyro_z_1", "gyro_x_2", "gyro_y_2", "gyro_z_2")
    assert SensorLayout(gyro_rate_multiple=3).walk_chains == ((0, 7, 10), (1, 8, 11), (2, 9, 12))
    # the most samples: 31 channels and their walks fit the stream's 64 draws a period
    top = SensorChain(gyro_noise=1e-3, gyro_bias_walk=1e-3, gyro_rate_multiple=9)
    assert top.noise_sequence(3, 0.01, seed=1).shape == (31, 3)
    for bad in (0, 10, 2.0):
        with pytest.raises(ParameterError, match="gyro_rate_multiple must be an integer in \\[1, 9\\]"):
            SensorChain(gyro_rate_multiple=bad)
        with pytest.raises(ParameterError, match="gyro_rate_multiple must be an integer in \\[1, 9\\]"):
            SensorLayout(lowpass=True, gyro_rate_multiple=bad)
    lay = SensorChain(gyro_cutoff=40.0, gyro_noise=1e-3, gyro_rate_multiple=2).layout()
    xa, r, d, p, c = (ca.SX.sym(n, k) for n, k in (("xa", 16 + 6), ("r", 4), ("d", 6), ("p", 25), ("c", N_C)))
    with pytest.raises(ParameterError, match="n must have the sensor layout's 10 entries"):
        period_map(
            xa, r, d, p, c, antiwindup="none", n_substeps=2, sensors=lay, s=ca.SX.sym("s", N_S), n=ca.SX.sym("n", 7)
        )


def test_the_discrete_noise_and_walk_follow_the_gyro_rate():
    """White std ``density sqrt(M / T)`` on every gyro sample; the walk's step ``density sqrt(T / M)``,
    so that its variance over one period, ``M`` steps, is ``density^2 T`` whatever ``M``."""
    T, g, a, h, walk = 0.004, 0.003, 0.02, 0.01, 1e-3
    for m in (1, 2, 5):
        chain = SensorChain(
            gyro_noise=g, accel_noise=a, heading_noise=h, gyro_bias=(0.1, 0.2, 0.3), gyro_bias_walk=walk,
            accel_bias=(0.5, 0.0, 0.0), gyro_rate_multiple=m,
        )  # fmt: skip
        n = chain.n_noise
        bias, white, step = np.split(chain_noise_parameters(chain, T), 3)
        gyro = [0, 1, 2, *range(7, n)]
        np.testing.assert_allclose(white[gyro], g * math.sqrt(m / T), rtol=1e-15)
        np.testing.assert_allclose(white[3:7], [a / math.sqrt(T)] * 3 + [h / math.sqrt(T)], rtol=1e-15)
        np.testing.assert_array_equal(bias[gyro], np.tile([0.1, 0.2, 0.3], m))
        np.testing.assert_array_equal(bias[3:7], [0.5, 0.0, 0.0, 0.0])
        assert np.all(step[3:7] == 0)
        np.testing.assert_allclose(m * step[gyro] ** 2, walk**2 * T, rtol=1e-14)
        np.testing.assert_array_equal(chain.noise_std(T), white)


def test_shared_walks_advance_sample_by_sample():
    """The stream's shared walk, written out as its definition: along each chain, in time order,
    one increment per channel and period; the white noise and the bias are per channel."""
    n_ch, chains, n_per, seed = 5, [(0, 2, 3), (1,)], 50, 11
    bias, white, walk = np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([1.0, 0.0, 2.0, 0.5, 3.0]), np.ones(5)
    walk[4] = 0.0
    walk[1] = 0.7
    out = flight_noise(seed, np.concatenate([bias, white, walk]), n_per, walk_chains=chains)
    want = np.zeros((n_per, n_ch))
    state = {0: 0.0, 1: 0.0}
    for k in range(n_per):
        for c in range(n_ch):
            v = bias[c] + (white[c] * normal(seed, k, c) if white[c] else 0.0)
            if walk[c]:
                key = 0 if c in chains[0] else 1
                state[key] += walk[c] * normal(seed, k, n_ch + c)
                v += state[key]
            want[k, c] = v
    np.testing.assert_allclose(out, want, rtol=1e-13, atol=1e-13)
    # without chains each channel keeps its own walk: channel 2 then differs
    alone = flight_noise(seed, np.concatenate([bias, white, walk]), n_per)
    assert not np.allclose(alone[:, 2], out[:, 2])
    np.testing.assert_array_equal(alone[:, 4], out[:, 4])
    assert walk_links(None, 3) is None and walk_links([(0,), (2,)], 3) is None
    for bad in ([(2, 1)], [(0, 1), (1, 2)], [(0, 5)], [()]):
        with pytest.raises(ParameterError):
            walk_links(bad, 5)
    with pytest.raises(ParameterError, match="must all have a walk or none"):
        flight_noise(seed, np.concatenate([bias, white, [1.0, 0.0, 0.0, 1.0, 0.0]]), 3, walk_chains=[(0, 2)])


# ----- the loop against one written out ---------------------------------------------------------
@pytest.mark.parametrize(("multiple", "n_sub"), [(2, 4), (4, 4), (3, 6)])
def test_a_noisy_gyro_at_a_multiple_of_the_rate_against_a_loop_written_out(model, multiple, n_sub):
    """``cl_step`` given errors ``n``: the period's first gyro sample (true rates + ``n[0:3]``) through
    the notch and the low-pass (scipy's coefficients at ``M / T``, direct form II transposed, lfilter's
    states), the PID on the true position and angles and the filtered rates, the plant's RK4 substeps
    under the held command, and the gyro's samples ``i = 1 .. M-1`` after ``i n_sub / M`` substeps with
    ``n[7 + 3 (i - 1) : 7 + 3 i]`` through the same filters."""
    period = 0.004
    ctl = pid_controller(model.params, antiwindup="none", period=period)
    chain = SensorChain(gyro_cutoff=40.0, gyro_notch=(110.0, 2.0), gyro_noise=1e-3, gyro_rate_multiple=multiple)
    lay = chain.layout()
    assert lay.n_noise == 7 + 3 * (multiple - 1)
    step = closed_loop_functions("none", n_sub, 1, sensors=lay)["cl_step"]
    assert step.numel_in(5) == lay.n_noise
    fs = multiple / period
    bl, al = ss.butter(2, 40.0, fs=fs)
    bn, an = ss.iirnotch(110.0, 2.0, fs=fs)
    x0 = _kicked(model)
    zn = [ss.lfilter_zi(bn, an) * x0[9 + i] for i in range(3)]  # at rest at the first rates
    zl = [ss.lfilter_zi(bl, al) * x0[9 + i] for i in range(3)]
    xs0 = chain.initial_state(lay, x0, np.zeros(3), period)
    np.testing.assert_allclose(xs0, np.concatenate([np.concatenate(zn), np.concatenate(zl)]), atol=1e-13)
    xa = np.concatenate([x0, np.zeros(4), xs0])
    c = np.concatenate([ctl.vector(), chain.vector(period)])
    r = ctl.setpoints([0.0], z0=10.0)[0]
    xs, ws = ca.SX.sym("x", 12), ca.SX.sym("w", 4)
    sub = ca.Function("sub", [xs, ws], [rk4(lambda z: plant_rhs(z, ws, model.p0, np.zeros(6)), xs, period / n_sub)])
    xl, il, rl = ca.SX.sym("x", 12), ca.SX.sym("xi", 4), ca.SX.sym("r", 4)
    law = control_law(xl, il, rl, ca.DM(ctl.vector()), "none")
    pid = ca.Function("pid", [xl, il, rl], [law["w"], law["xi_next"]])
    rng = np.random.default_rng(multiple)

    def filt(sample):  # one gyro sample (3) through the notch and the low-pass; the states advance
        out = np.empty(3)
        for i in range(3):
            y, zn[i] = ss.lfilter(bn, an, [sample[i]], zi=zn[i])
            y, zl[i] = ss.lfilter(bl, al, y, zi=zl[i])
            out[i] = y[0]
        return out

    x, xi = x0.copy(), np.zeros(4)
    for _ in range(40):
        e = rng.normal(0.0, 0.05, lay.n_noise)
        nxt, w, _ = (np.array(v).ravel() for v in step(xa, r, np.zeros(6), model.p0, c, e))
        rates = filt(x[9:12] + e[0:3])
        w_ref, xi_next = (np.array(v).ravel() for v in pid(np.concatenate([x[:9], rates]), xi, r))
        np.testing.assert_allclose(w, w_ref, rtol=1e-12)
        for j in range(1, n_sub + 1):
            x = np.array(sub(x, w_ref)).ravel()
            i = j * multiple // n_sub
            if j % (n_sub // multiple) == 0 and i < multiple:  # gyro sample i, with its errors
                filt(x[9:12] + e[N_NOISE + 3 * (i - 1) : N_NOISE + 3 * i])
        xi = xi_next
        np.testing.assert_allclose(nxt[:12], x, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(nxt[12:16], xi, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(nxt[16:], np.concatenate([*zn, *zl]), rtol=1e-10, atol=1e-11)
        xa = nxt
        x = nxt[:12].copy()  # continue from the loop's own numbers (rounding kept out of the comparison)
    # the inside samples' errors reach the loop: their columns of B_n are not zero
    lin = closed_loop_linear(model, ctl, chain, n_substeps=n_sub)
    assert lin["B_n"].shape[1] == lay.n_noise
    assert np.all(np.abs(lin["B_n"][16:, 7:]).max(axis=0) > 1e-3)


# ----- the Lyapunov RMS against long flights ----------------------------------------------------
def _relative_std_of_rms(na, row: int, n: int) -> float:
    """Standard deviation of the sample RMS of output ``row`` over ``n`` samples, relative to the RMS:
    ``sqrt(2 sum_j R(j)^2 / n) / (2 R(0))`` for a Gaussian stationary sequence, its autocovariance
    ``R(0) = C P C' + D W D'``, ``R(j) = C A^j P C' + C A^(j-1) B W D'`` from the linear loop."""
    lin = na.linear
    core = lin["core"]
    A, B = lin["A"][np.ix_(core, core)], lin["B_n"][core]
    c, d = lin["C"][row, core], lin["D"][row]
    P, W = lin["P"], lin["W"]
    r0 = c @ P @ c + d @ W @ d
    total, g, h = r0**2, P @ c, B @ W @ d  # R(j) = c A^j (P c) + c A^(j-1) (B W d)
    for _ in range(20000):
        rj = c @ (A @ g) + c @ h
        g, h = A @ g, A @ h
        total += 2 * rj**2
        if abs(rj) < 1e-9 * r0:
            break
    return math.sqrt(2 * total / n) / (2 * r0)


@pytest.mark.parametrize("multiple", [2, 4])
def test_lyapunov_rms_against_a_long_seeded_flight(model, multiple):
    """At hover with gyro noise only, the rotor speeds' RMS of an 80 s nonlinear flight (20 000
    periods, from the stream the batch draws) is the Lyapunov RMS of the exact linear loop within
    four standard deviations of the sample RMS (from the loop's own autocovariance) plus 1 % for the
    nonlinearity; the extra samples' noise is in it (without it the RMS is far lower)."""
    period, n_sub = 0.004, 4
    ctl = pid_controller(model.params, period=period)
    chain = SensorChain(gyro_cutoff=60.0, gyro_noise=0.003, gyro_rate_multiple=multiple)
    na = noise_analysis(model, ctl, chain, n_substeps=n_sub)
    t_final, skip = 80.0, 500
    res = simulate(model, ctl, reference_hover(model).x, t_final, dt=period / n_sub, sensors=chain, seed=5)
    w = res.rotor_speeds[skip:]
    rms = np.sqrt(np.mean((w - w.mean(axis=0)) ** 2, axis=0))
    for i in range(4):
        tol = 4 * _relative_std_of_rms(na, i, len(w)) + 0.01
        assert tol < 0.05
        assert rms[i] == pytest.approx(na.rotor_speed_rms[i], rel=tol)
    # the same chain with only the period's first sample noisy: the RMS the flight rules out
    W = np.diag(na.noise_std**2)
    W[7:, 7:] = 0.0
    lin = na.linear
    core = lin["core"]
    Bc = lin["B_n"][core]
    Pc = solve_discrete_lyapunov(lin["A"][np.ix_(core, core)], Bc @ W @ Bc.T)
    c0, d0 = lin["C"][0, core], lin["D"][0]
    first_only = math.sqrt(c0 @ Pc @ c0 + d0 @ W @ d0)
    assert first_only < 0.8 * rms[0]


# ----- the batch against simulate ---------------------------------------------------------------
def test_a_noisy_batch_at_a_multiple_of_the_rate_equals_simulate_bit_for_bit(model, tmp_path):
    """Gyro noise, bias and bias walk on three samples a period (the walk shared along them, in the
    driver's C and in numpy): each flight of the compiled batch is ``simulate``'s flight of its seed."""
    ctl = pid_controller(P)
    chain = SensorChain(
        gyro_cutoff=40.0, gyro_notch=(80.0, 3.0), gyro_noise=0.004, gyro_bias=(0.01, -0.02, 0.0),
        gyro_bias_walk=2e-3, gyro_rate_multiple=3,
    )  # fmt: skip
    dt, t_final = ctl.period / 3, 0.6
    rng = np.random.default_rng(3)
    x0 = np.zeros((3, 12))
    x0[:, 2] = 10.0
    x0[:, 6:8] = rng.uniform(-0.2, 0.2, (3, 2))
    x0[:, 9:12] = rng.uniform(-1.0, 1.0, (3, 3))
    kw = dict(sensors=chain, dt=dt, cache_dir=tmp_path)
    res = simulate_batch(model, ctl, x0, t_final, seed=42, outputs="trajectories", backend="compiled", threads=2, **kw)
    assert res.meta["noise"]
    vm = simulate_batch(model, ctl, x0, t_final, seed=42, backend="casadi", **kw)
    assert np.array_equal(res.final_state, vm.final_state)
    seeds = flight_seeds(42, len(x0))
    for i in range(len(x0)):
        one = simulate(model, ctl, x0[i], t_final, seed=int(seeds[i]), backend="compiled", **kw)
        assert np.array_equal(res.trajectories[i][:, :12], one.states)
        assert res.metrics["peak_rotor_speed"][i] == one.rotor_speeds.max()
    # the walk is shared along the samples: the drawn errors are the stream's with the gyro's chains
    lay = chain.layout()
    err = flight_noise(int(seeds[0]), chain_noise_parameters(chain, ctl.period), 4, walk_chains=lay.walk_chains)
    np.testing.assert_array_equal(err, chain.noise_sequence(4, ctl.period, int(seeds[0])).T)
