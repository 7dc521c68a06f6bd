"""simulate_batch with a sensor chain: the driver draws each flight's noise; a batch is its single flights."""

import math

import casadi as ca
import numpy as np
import pytest

from symquad import build_model
from symquad.control.noise_stream import chain_noise_parameters, flight_noise, flight_seeds
from symquad.control.pid import pid_controller
from symquad.control.sensors import SensorChain
from symquad.errors import ParameterError
from symquad.loop.kernels import cached_keys
from symquad.loop.step import closed_loop_functions
from symquad.model import presets
from symquad.model.frames import rotation_matrix
from symquad.sim.batch import simulate_batch
from symquad.sim.runner import simulate

P = presets.gibiansky()
MODEL = build_model(P)
CHAIN = SensorChain(
    gyro_cutoff=40.0, gyro_notch=(80.0, 3.0), gyro_noise=0.004, gyro_bias=(0.01, -0.02, 0.0), gyro_bias_walk=2e-3
)
N_PER = 200  # 1 s at the preset's 5 ms period


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def _x0(n=5):
    rng = np.random.default_rng(3)
    x0 = np.zeros((n, 12))
    x0[:, 2] = 10.0
    x0[:, 6:8] = rng.uniform(-0.2, 0.2, (n, 2))
    x0[:, 9:12] = rng.uniform(-1.0, 1.0, (n, 3))
    return x0


def _single_flight(ctl, chain, x0, seed, n_per):
    """One flight as a Python loop over the in-process cl_step, its errors from the numpy stream."""
    lay = chain.layout()
    step = closed_loop_functions(ctl.antiwindup, 1, 1, sensors=lay)["cl_step"]
    period = ctl.period
    R = np.array(ca.evalf(ca.DM(_rot(x0))))
    xs0 = chain.initial_state(lay, x0, R.T @ [0.0, 0.0, P.gravity], period)
    xa = np.concatenate([x0, np.zeros(4), xs0])
    c = np.concatenate([ctl.vector(), chain.vector(period)])
    r = ctl.setpoints([0.0], z0=x0[2])[0]
    err = flight_noise(seed, chain_noise_parameters(chain, period), n_per + 1)
    states, w_peak = [xa], -math.inf
    for k in range(n_per + 1):
        nxt, w, _ = step(xa, r, np.zeros(6), MODEL.p0, c, err[k])
        w_peak = max(w_peak, float(np.max(np.array(w))))
        if k < n_per:
            xa = np.array(nxt).ravel()
            states.append(xa)
    return np.array(states), w_peak


def _rot(x):
    return ca.evalf(rotation_matrix(float(x[6]), float(x[7]), float(x[8])))


def test_a_noisy_batch_equals_its_single_flights_bit_for_bit(cache):
    ctl = pid_controller(P)
    x0 = _x0()
    res = simulate_batch(
        MODEL,
        ctl,
        x0,
        N_PER * ctl.period,
        sensors=CHAIN,
        seed=42,
        outputs="trajectories",
        backend="compiled",
        cache_dir=cache,
        threads=2,
    )
    assert res.meta["noise"]
    assert set(res.status) <= {"ok", "not_settled"}
    seeds = flight_seeds(42, len(x0))
    for i in (0, 3):
        states, w_peak = _single_flight(ctl, CHAIN, x0[i], int(seeds[i]), N_PER)
        assert np.array_equal(res.trajectories[i], states)  # every state of the flight, the same bits
        assert res.metrics["peak_rotor_speed"][i] == w_peak
    # the noise reaches the loop: the filtered-gyro states differ from a noise-free flight's
    quiet = simulate_batch(
        MODEL,
        ctl,
        x0,
        N_PER * ctl.period,
        sensors=CHAIN.replace(gyro_noise=0.0, gyro_bias_walk=0.0),
        backend="compiled",
        cache_dir=cache,
    )
    assert not quiet.meta["noise"]
    assert np.all(np.abs(res.final_state[:, 16:] - quiet.final_state[:, 16:]).max(axis=1) > 1e-4)


def test_noise_does_not_depend_on_threads_blocks_backend_or_the_other_flights(cache):
    ctl = pid_controller(P)
    x0 = _x0(6)
    kw = dict(sensors=CHAIN, seed=7, cache_dir=cache)
    one = simulate_batch(MODEL, ctl, x0, 0.5, backend="compiled", threads=1, **kw)
    two = simulate_batch(MODEL, ctl, x0, 0.5, backend="compiled", threads=2, **kw)
    vm = simulate_batch(MODEL, ctl, x0, 0.5, backend="casadi", **kw)
    assert np.array_equal(one.final_state, two.final_state)
    assert np.array_equal(one.final_state, vm.final_state)
    for name in one.metrics:
        assert np.array_equal(one.metrics[name], vm.metrics[name])
    # flights 2 and 4 alone, with their seeds in the batch: the same flights
    seeds = flight_seeds(7, 6)
    part = simulate_batch(
        MODEL, ctl, x0[[2, 4]], 0.5, sensors=CHAIN, seed=seeds[[2, 4]].tolist(), cache_dir=cache, backend="compiled"
    )
    assert np.array_equal(part.final_state, one.final_state[[2, 4]])
    other = simulate_batch(MODEL, ctl, x0, 0.5, backend="compiled", sensors=CHAIN, seed=8, cache_dir=cache)
    assert not np.any(np.all(other.final_state == one.final_state, axis=1))


def test_gyro_noise_raises_the_attitude_jitter_as_its_density():
    # hover with white gyro noise through a 40 Hz low-pass only: the rate error scales with the density
    ctl = pid_controller(P)
    x0 = np.zeros((2, 12))
    x0[:, 2] = 10.0
    lo, hi = (SensorChain(gyro_cutoff=40.0, gyro_noise=g) for g in (0.002, 0.008))
    runs = [
        simulate_batch(MODEL, ctl, x0, 2.0, sensors=ch, seed=1, backend="casadi", outputs="trajectories")
        for ch in (lo, hi)
    ]
    rms = [float(np.sqrt(np.mean(r.trajectories[:, 100:, 9] ** 2))) for r in runs]
    assert 3.0 < rms[1] / rms[0] < 5.0  # linear in the noise: x4 (within the sample's scatter)


def test_kernel_keys_say_whether_the_driver_draws_noise(cache):
    ctl = pid_controller(P)
    x0 = _x0(2)
    simulate_batch(MODEL, ctl, x0, 0.1, backend="compiled", cache_dir=cache)
    simulate_batch(MODEL, ctl, x0, 0.1, sensors=CHAIN, backend="compiled", cache_dir=cache)
    simulate_batch(MODEL, ctl, x0, 0.1, sensors=SensorChain(gyro_cutoff=40.0), backend="compiled", cache_dir=cache)
    names = {k.library for k in cached_keys() if k.what == "batch"}
    assert {"batch_reset_s1", "batch_reset_sennlp_noise_s1", "batch_reset_senlp_s1"} <= names
    # the idealised chain is the paper's loop: the plain kernel
    a = simulate_batch(MODEL, ctl, x0, 0.1, sensors=SensorChain(), backend="compiled", cache_dir=cache)
    b = simulate_batch(MODEL, ctl, x0, 0.1, backend="compiled", cache_dir=cache)
    assert np.array_equal(a.final_state, b.final_state)


def test_bad_sensor_arguments_are_refused():
    ctl = pid_controller(P)
    x0 = _x0(2)
    with pytest.raises(ParameterError, match="one structure"):
        simulate_batch(MODEL, ctl, x0, 0.1, sensors=[CHAIN, SensorChain(gyro_cutoff=30.0)], backend="casadi")
    with pytest.raises(ParameterError, match="one per flight"):
        simulate_batch(MODEL, ctl, x0, 0.1, sensors=[CHAIN], backend="casadi")
    with pytest.raises(ParameterError, match="seed must be integers"):
        simulate_batch(MODEL, ctl, x0, 0.1, sensors=CHAIN, seed=-1, backend="casadi")
    with pytest.raises(ParameterError, match="Nyquist"):
        simulate_batch(MODEL, ctl, x0, 0.1, sensors=SensorChain(gyro_cutoff=150.0), backend="casadi")


def test_a_chain_with_a_bias_only_holds_its_errors_and_equals_its_single_flights(cache):
    ctl = pid_controller(P)
    x0 = _x0(3)
    chain = SensorChain(gyro_cutoff=40.0, gyro_bias=(0.02, 0.0, -0.01), accel_bias=(0.0, 0.1, 0.0))
    res = simulate_batch(MODEL, ctl, x0, 0.5, sensors=chain, outputs="trajectories", backend="compiled",
                         cache_dir=cache)  # fmt: skip
    assert not res.meta["noise"]
    states, _ = _single_flight(ctl, chain, x0[1], 0, 100)
    assert np.array_equal(res.trajectories[1], states)


def test_a_noise_free_chain_with_the_estimator_flies_as_simulate_flies_it(cache):
    from symquad.sim.runner import simulate

    ctl = pid_controller(P)
    x0 = _x0(3)
    chain = SensorChain(gyro_cutoff=40.0, gyro_notch=(80.0, 3.0), estimator="complementary", tau_cf=5.0)
    res = simulate_batch(MODEL, ctl, x0, 1.0, sensors=chain, backend="compiled", cache_dir=cache)
    for i in range(3):
        single = simulate(MODEL, ctl, x0[i], 1.0, sensors=chain, backend="compiled", cache_dir=cache)
        assert np.array_equal(res.final_state[i, :12], single.states[-1])


def test_a_noisy_batch_flight_equals_the_same_flight_through_simulate(cache):
    # simulate draws its sensor errors from the same counter-based stream as the batch driver
    # (SensorChain.noise_sequence): flight i of a batch seeded s is simulate(..., seed=flight_seeds(s, N)[i]).
    ctl = pid_controller(P)
    x0 = _x0(3)
    res = simulate_batch(
        MODEL,
        ctl,
        x0,
        N_PER * ctl.period,
        sensors=CHAIN,
        seed=11,
        outputs="trajectories",
        backend="compiled",
        cache_dir=cache,
    )
    seeds = flight_seeds(11, len(x0))
    for i in range(len(x0)):
        one = simulate(
            MODEL,
            ctl,
            x0[i],
            N_PER * ctl.period,
            sensors=CHAIN,
            seed=int(seeds[i]),
            backend="compiled",
            cache_dir=cache,
        )
        assert np.array_equal(res.trajectories[i][:, :12], one.states)
