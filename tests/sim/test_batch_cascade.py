"""simulate_batch with the cascade: a batch is its single flights bit for bit (gains, wind, seeds per flight)."""

import math

import numpy as np
import pytest

from symquad import build_model, presets
from symquad.control.cascade import CASCADE_STATE_LAYOUT, cascade_controller, default_cascade
from symquad.control.missions import Circle, HoldPoint, MinimumSnap
from symquad.control.noise_stream import flight_seeds
from symquad.control.sensors import SensorChain
from symquad.errors import ParameterError
from symquad.loop.kernels import cached_keys
from symquad.sim.batch import CASCADE_METRICS, METRICS, simulate_batch
from symquad.sim.outcomes import classify, default_settle_by
from symquad.sim.runner import simulate

P = presets.gibiansky()
MODEL = build_model(P)
N = 5
T_FINAL = 3.0


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def _flights():
    rng = np.random.default_rng(7)
    x0 = np.zeros((N, 12))
    x0[:, 0:3] = rng.uniform(-1, 1, (N, 3)) + [0, 0, 10]
    x0[:, 3:6] = rng.uniform(-0.5, 0.5, (N, 3))
    x0[:, 6:9] = rng.uniform(-0.1, 0.1, (N, 3))
    x0[:, 9:12] = rng.uniform(-1.0, 1.0, (N, 3))
    wind = np.zeros((N, 6))
    wind[:, 0:3] = rng.normal(0, 0.2, (N, 3))
    base = default_cascade(P)
    gains = [
        {"pos_p": {"xy": base.pos_p.xy * (0.8 + 0.1 * i)}, "vel_p": {"z": base.vel_p.z * (1.1 - 0.05 * i)}}
        for i in range(N)
    ]
    params = [P.replace(mass=P.mass * (1 + 0.04 * i), kd=P.kd * (1 - 0.1 * i)) for i in range(N)]
    return x0, wind, gains, params


def _lean_errors(one):
    """The lean monitor's attitude error of a single flight, from its trajectory, written independently:
    the angle between the body z axis (Z-Y-X angles) and the commanded thrust (atan2 of the cross and dot
    products), and the yaw error to the reference (wrapped by a complex exponential)."""
    phi, theta, psi = one.states[:, 6], one.states[:, 7], one.states[:, 8]
    b = np.column_stack(
        [
            np.cos(phi) * np.sin(theta) * np.cos(psi) + np.sin(phi) * np.sin(psi),
            np.cos(phi) * np.sin(theta) * np.sin(psi) - np.sin(phi) * np.cos(psi),
            np.cos(phi) * np.cos(theta),
        ]
    )
    F = one.stack(["thrust_sp_x", "thrust_sp_y", "thrust_sp_z"])
    tilt = np.arctan2(np.linalg.norm(np.cross(b, F), axis=1), np.sum(b * F, axis=1))
    yaw = np.abs(np.angle(np.exp(1j * (psi - one.stack(["yaw_ref"])[:, 0]))))
    return tilt, yaw


def _check(res, singles, x0):
    assert res.meta["controller"] == "cascade"
    assert res.state_labels[12 : 12 + len(CASCADE_STATE_LAYOUT)] == CASCADE_STATE_LAYOUT.labels
    finals = [name for name in res.columns() if name.startswith("final_")]
    assert finals[12 : 12 + len(CASCADE_STATE_LAYOUT)] == [f"final_{n}" for n in CASCADE_STATE_LAYOUT.labels]
    assert len(finals) == res.final_state.shape[1] and not any(n.startswith("final_xa") for n in finals)
    tol, n_per = res.meta["settle_tol"], res.n_periods
    for i, one in enumerate(singles):
        xa = np.column_stack([one.states, one.stack(list(CASCADE_STATE_LAYOUT.labels))])
        assert np.array_equal(res.final_state[i, : xa.shape[1]], xa[-1]), i  # the same bits
        if res.trajectories is not None:
            assert np.array_equal(res.trajectories[i][:, : xa.shape[1]], xa), i
        tilt, yaw = _lean_errors(one)
        err = np.maximum(tilt, yaw)
        assert res.metrics["peak_attitude_error"][i] == pytest.approx(err.max(), rel=1e-9, abs=1e-12), i
        out = np.flatnonzero(err > tol)
        settle = 0.0 if not len(out) else (math.inf if out[-1] == n_per else (out[-1] + 1) * res.period)
        assert res.metrics["settling_time"][i] == pytest.approx(settle, abs=1e-12), i
        status = classify(
            "",
            err.max(),
            settle,
            res.metrics["longest_saturation"][i],
            settle_by=default_settle_by(0.0, n_per * res.period),
        )
        assert res.status[i] == status, i
        assert res.metrics["peak_rotor_speed"][i] == one.rotor_speeds.max()
        tr = one.meta["tracking"]
        for name in CASCADE_METRICS:
            assert res.metrics[name][i] == pytest.approx(tr[name], rel=1e-12), (i, name)


@pytest.mark.parametrize("backend", ["compiled", "casadi"])
def test_a_cascade_batch_equals_its_single_flights(backend, cache):
    x0, wind, gains, params = _flights()
    ctl = cascade_controller(P)
    res = simulate_batch(
        MODEL,
        ctl,
        x0,
        T_FINAL,
        params=params,
        gains=gains,
        disturbances=wind,
        outputs="trajectories",
        backend=backend,
        cache_dir=cache,
    )
    assert res.meta["backend"] == backend and set(METRICS + CASCADE_METRICS) == set(res.metrics)
    singles = [
        simulate(
            MODEL.with_params(params[i]),
            ctl.replace(gains=gains[i]),
            x0[i],
            T_FINAL,
            force=wind[i, :3],
            backend=backend,
            cache_dir=cache,
        )
        for i in range(N)
    ]
    _check(res, singles, x0)
    assert len({round(float(v), 9) for v in res.metrics["rms_position_error"]}) == N  # the flights differ


def test_one_cascade_per_flight_designed_for_other_parameters(cache):
    x0, wind, _, params = _flights()
    ctls = [
        cascade_controller(P, reference=HoldPoint((0.0, 0.0, 10.0), yaw=0.1), loop_gains={"acc_sp_x": 1.3}),
        cascade_controller(P, outer_ratio=2),
        cascade_controller(P, {"vel_i": {"xy": 0.0}}),
        cascade_controller(P),
        cascade_controller(P, reference=HoldPoint((1.0, -1.0, 9.0))),
    ]
    res = simulate_batch(
        MODEL, ctls, x0, T_FINAL, controller_params=params, disturbances=wind, backend="compiled", cache_dir=cache
    )
    singles = [
        simulate(
            MODEL,
            ctls[i].replace(params=params[i]),
            x0[i],
            T_FINAL,
            force=wind[i, :3],
            backend="compiled",
            cache_dir=cache,
        )
        for i in range(N)
    ]
    _check(res, singles, x0)
    assert any(k.what == "batch" and k.kind == "cascade" and k.library == "batch_cascade_s1" for k in cached_keys())


def test_a_noisy_cascade_batch_equals_the_same_flights_through_simulate(cache):
    x0, wind, _, _ = _flights()
    chain = SensorChain(gyro_cutoff=40.0, gyro_noise=0.004, gyro_bias_walk=2e-3)
    ctl = cascade_controller(P)
    res = simulate_batch(
        MODEL,
        ctl,
        x0,
        1.0,
        disturbances=wind,
        sensors=chain,
        seed=11,
        backend="compiled",
        cache_dir=cache,
        threads=2,
    )
    singles = _noisy_singles(ctl, x0, wind, chain, 11, cache)
    assert res.meta["noise"] is True
    _check(res, singles, x0)


def _noisy_singles(ctl, x0, wind, chain, seed, cache):
    """The batch's flights flown one by one by simulate, each with its flight seed (the second path)."""
    seeds = flight_seeds(seed, len(x0))
    return [
        simulate(
            MODEL,
            ctl,
            x0[i],
            1.0,
            force=wind[i, :3],
            sensors=chain,
            seed=int(seeds[i]),
            backend="compiled",
            cache_dir=cache,
        )
        for i in range(len(x0))
    ]


def test_bad_cascade_batches_are_refused(cache):
    x0 = np.tile([0, 0, 10] + [0] * 9, (2, 1)).astype(float)
    moving = cascade_controller(P, reference=Circle(radius=2.0, speed=1.0))
    other = cascade_controller(P, reference=Circle(radius=3.0, speed=1.0))
    with pytest.raises(ParameterError, match="share one moving reference"):
        simulate_batch(MODEL, [moving, other], x0, 1.0, backend="casadi")
    with pytest.raises(ParameterError, match="share one moving reference"):
        simulate_batch(MODEL, [moving, cascade_controller(P)], x0, 1.0, backend="casadi")
    with pytest.raises(ParameterError, match="t_final"):
        simulate_batch(MODEL, moving, x0, 1e12, backend="casadi")
    # the same trajectory built twice is the same reference (its setpoints are)
    snap = ((0.0, 0.0, 10.0), (2.0, 1.0, 11.0))
    twice = [cascade_controller(P, reference=MinimumSnap(snap, speed=1.0)) for _ in range(2)]
    assert simulate_batch(MODEL, twice, x0, 0.05, backend="casadi").meta["reference"]["type"] == "MinimumSnap"
    slower = cascade_controller(P, reference=MinimumSnap(snap, speed=0.5))
    with pytest.raises(ParameterError, match="share one moving reference"):
        simulate_batch(MODEL, [twice[0], slower], x0, 0.05, backend="casadi")
    with pytest.raises(ParameterError, match="one period"):
        simulate_batch(MODEL, [cascade_controller(P), cascade_controller(P, period=0.01)], x0, 1.0, backend="casadi")
    with pytest.raises(ParameterError, match="one per flight"):
        simulate_batch(MODEL, [cascade_controller(P)] * 3, x0, 1.0, backend="casadi")
    with pytest.raises(ParameterError, match="gains"):
        simulate_batch(MODEL, cascade_controller(P), x0, 1.0, gains=[[1, 2, 3]] * 2, backend="casadi")
    with pytest.raises(ParameterError, match="vel_p"):
        simulate_batch(MODEL, cascade_controller(P), x0, 1.0, gains={"vel_p": {"q": 1}}, backend="casadi")
    with pytest.raises(ParameterError, match="controller"):
        simulate_batch(MODEL, "cascade", x0, 1.0, backend="casadi")


def _mission_flights(n):
    rng = np.random.default_rng(3)
    x0 = np.zeros((n, 12))
    x0[:, 0:3] = [2.0, 0.0, 10.0] + rng.normal(0, 0.2, (n, 3))  # about the circle's start
    wind = np.zeros((n, 6))
    wind[:, 0:2] = rng.normal(0, 0.3, (n, 2))
    params = [P.replace(mass=P.mass * (1 + 0.05 * (i - 1))) for i in range(n)]
    return x0, wind, params


MISSIONS = {
    "circle": Circle(radius=2.0, speed=1.5, center=(0.0, 0.0, 10.0)),
    "minimum_snap": MinimumSnap(((0.0, 0.0, 10.0), (2.0, 1.0, 11.0), (3.0, -1.0, 10.0)), speed=1.0),
}


@pytest.mark.parametrize("mission", sorted(MISSIONS))
@pytest.mark.parametrize("backend", ["compiled", "casadi"])
def test_a_batch_of_a_mission_equals_its_single_flights(mission, backend, cache):
    n, t_final = 3, 2.5
    x0, wind, params = _mission_flights(n)
    ref = MISSIONS[mission]
    ctls = [cascade_controller(P, reference=ref), cascade_controller(P, reference=ref, outer_ratio=2)]
    ctls.append(ctls[0].replace(gains={"pos_p": {"xy": 0.7}}))
    res = simulate_batch(
        MODEL,
        ctls,
        x0,
        t_final,
        params=params,
        disturbances=wind,
        outputs="trajectories",
        backend=backend,
        cache_dir=cache,
    )
    singles = [
        simulate(
            MODEL.with_params(params[i]), ctls[i], x0[i], t_final, force=wind[i, :3], backend=backend, cache_dir=cache
        )
        for i in range(n)
    ]
    _check(res, singles, x0)
    assert res.meta["reference"]["type"] == type(ref).__name__
    # the flights followed the moving reference: their position errors are against the mission's setpoints
    times = res.period * np.arange(res.n_periods + 1)
    pos = ctls[0].setpoints(times)[:, :3]
    err = np.linalg.norm(res.trajectories[0][:, :3] - pos, axis=1)
    assert res.metrics["max_position_error"][0] == pytest.approx(err.max(), rel=1e-12)
    assert res.metrics["rms_position_error"][0] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-12)


def test_a_noisy_mission_batch_equals_simulate(cache):
    n = 2
    x0, wind, _ = _mission_flights(n)
    chain = SensorChain(gyro_cutoff=40.0, gyro_noise=0.004)
    ctl = cascade_controller(P, reference=MISSIONS["circle"])
    res = simulate_batch(
        MODEL, ctl, x0, 1.0, disturbances=wind, sensors=chain, seed=5, backend="compiled", cache_dir=cache
    )
    singles = _noisy_singles(ctl, x0, wind, chain, 5, cache)
    assert res.meta["noise"] is True
    _check(res, singles, x0)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_driver_reads_a_table_by_period_and_shows_its_monitor_the_next_state(compiled, cache):
    import casadi as ca

    from symquad.codegen.batch_loop import batch_in_process, compile_batch

    x, a, b, m, q, out = (ca.SX.sym(s) for s in ("x", "a", "b", "m", "q", "out"))
    xn = ca.SX.sym("x_next")
    step = ca.Function("walk", [x, a, b], [b * x + a, 2 * x])  # x_(k+1) = b x_k + a_k
    mon = ca.Function("moved", [m, x, xn, a, b, out, q], [m + (xn - x) * q])  # sums x_(k+1) - x_k, k = 0..n
    kernel = (
        compile_batch(step, mon, name="table_walk", cache_dir=cache, table_input=1)
        if compiled
        else batch_in_process(step, mon, table_input=1)
    )
    n = 6
    table = np.arange(1.0, n + 2)[:, None]  # a_k = k + 1 at periods 0 .. n
    job = kernel.job([[0.0], [10.0]], [None, [[1.0], [1.0]]], [0.0], [1.0], n, table=table)
    kernel.run(job)
    assert job.x_final.ravel().tolist() == [21.0, 31.0]  # x_0 + a_0 + ... + a_(n-1)
    assert job.m_final.ravel().tolist() == [28.0, 28.0]  # the monitor saw x_(n+1) - x_n = a_n too
    held = kernel.run(kernel.job([[0.0]], [[2.0], [1.0]], [0.0], [1.0], n))  # without a table: held
    assert held.x_final.ravel().tolist() == [2.0 * n]
    with pytest.raises(ParameterError, match="must be None"):
        kernel.job([[0.0]], [[2.0], [1.0]], [0.0], [1.0], n, table=table)
    with pytest.raises(ParameterError, match="table"):
        kernel.job([[0.0]], [None, [1.0]], [0.0], [1.0], n, table=table[:-1])
