"""The closed loop with the sensor chain: filters and estimate in the one symbolic loop."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import scipy.signal as ss

from symquad import build_model
from symquad.control.pid import pid_controller
from symquad.control.sensors import ACCEL_STATE_LABELS, N_NOISE, N_S, NOISE_LABELS, SensorChain, SensorLayout
from symquad.errors import ParameterError
from symquad.loop.kernels import kernel_key, library_name, prepare
from symquad.loop.step import (
    closed_loop_functions,
    closed_loop_jacobians,
    closed_loop_linear,
    linearize_closed_loop,
    period_map,
    sensor_rest_state,
)
from symquad.model import presets
from symquad.model.operating_point import reference_hover


@pytest.fixture(scope="module")
def model():
    return build_model(presets.gibiansky())


def _fly(model, ctl, chain, n, *, d=None, noise=None, x0=None):
    """``n`` periods of the closed loop with ``chain`` (None: the plain loop): the states (n + 1 columns)."""
    op = reference_hover(model)
    x0 = op.x if x0 is None else x0
    r = np.tile(ctl.setpoints([0.0], z0=float(op.x[2]))[0][:, None], n)
    d = np.zeros((6, n)) if d is None else np.tile(np.asarray(d, float)[:, None], n)
    lay = None if chain is None else chain.layout()
    fns = closed_loop_functions(ctl.antiwindup, 1, n, sensors=lay)
    xa0 = np.concatenate([x0, np.zeros(4)])
    if lay is None:
        out = fns["cl_rollout"](xa0, r, d, model.p0, ctl.vector())
    else:
        xs0 = sensor_rest_state(model, op, chain, ctl.period)
        xa0 = np.concatenate([xa0, xs0])
        e = np.zeros((N_NOISE, n)) if noise is None else noise
        out = fns["cl_rollout"](xa0, r, d, model.p0, np.concatenate([ctl.vector(), chain.vector(ctl.period)]), e)
    return np.hstack([xa0[:, None], np.array(out[0])])


def _kicked(model):
    x0 = reference_hover(model).x.copy()
    x0[6:12] = [0.1, -0.05, 0.2, 0.3, 0.0, -0.2]
    return x0


def test_ideal_chain_is_the_plain_loop(model):
    ctl = pid_controller(model.params, antiwindup="none")
    assert closed_loop_functions("reset", 1, 5)["cl_step"].n_in() == 5
    sys0 = linearize_closed_loop(model, ctl)
    sys1 = linearize_closed_loop(model, ctl, sensors=SensorChain())
    np.testing.assert_array_equal(sys0.A, sys1.A)
    assert sys0.input_labels == sys1.input_labels and sys0.state_labels == sys1.state_labels
    key0 = kernel_key("rollout", "reset", 1, 100, backend="casadi")
    assert kernel_key("rollout", "reset", 1, 100, backend="casadi", sensors=None) == key0
    assert library_name(key0) == "closed_loop_reset_s1_n100"
    lay = SensorLayout(lowpass=True, estimator="complementary")
    assert kernel_key("rollout", "reset", 1, 100, backend="casadi", sensors=lay).library == (
        "closed_loop_reset_senlpcf_s1_n100"
    )


def test_noise_free_raw_gyro_flies_the_plain_loop_bit_for_bit(model):
    """No filter, ideal estimate, zero errors: the loop with the error input is the paper's loop."""
    ctl = pid_controller(model.params, antiwindup="none")
    x0 = _kicked(model)
    plain = _fly(model, ctl, None, 200, x0=x0)
    raw = _fly(model, ctl, SensorChain(gyro_noise=1e-3), 200, x0=x0)
    np.testing.assert_array_equal(plain, raw)


def test_a_very_high_cutoff_tends_to_the_plain_loop(model):
    ctl = pid_controller(model.params, antiwindup="none", period=0.001)
    x0 = _kicked(model)
    plain = _fly(model, ctl, None, 2000, x0=x0)
    errs = []
    for fc in (100.0, 300.0, 490.0, 499.9):
        flown = _fly(model, ctl, SensorChain(gyro_cutoff=fc), 2000, x0=x0)
        errs.append(np.abs(flown[:16] - plain).max())
    assert errs == sorted(errs, reverse=True) and errs[-1] < 1e-3 * errs[0]
    # the closed loop's poles too: the filter's own poles go to z = -1 and cancel there
    p0 = np.sort_complex(np.linalg.eigvals(linearize_closed_loop(model, ctl).A))
    A = closed_loop_linear(model, ctl, SensorChain(gyro_cutoff=499.99))["A"]
    p1 = np.linalg.eigvals(A)
    p1 = np.sort_complex(p1[np.abs(p1 + 1) > 0.05])
    np.testing.assert_allclose(p1, p0, atol=1e-3)


@pytest.mark.parametrize(
    "chain",
    [
        SensorChain(gyro_cutoff=40.0),
        SensorChain(gyro_cutoff=30.0, gyro_notch=(70.0, 3.0), estimator="complementary", tau_cf=0.2),
    ],
    ids=["lowpass", "full"],
)
def test_linearisation_matches_central_differences_of_the_compiled_step(model, chain):
    ctl = pid_controller(model.params, antiwindup="none")
    lin = closed_loop_linear(model, ctl, chain)
    lay = chain.layout()
    fns, _ = prepare(kernel_key("rollout", "none", 1, 1, backend="auto", sensors=lay))
    step = fns["cl_step"]
    op = lin["op"]
    r = ctl.setpoints([0.0], z0=float(op.x[2]))[0]
    c = np.concatenate([ctl.vector(), chain.vector(ctl.period)])
    xa0, n0, d0 = lin["xa0"], np.zeros(N_NOISE), np.zeros(6)

    def f(xa, n):
        return np.array(step(xa, r, d0, model.p0, c, n)[0]).ravel()

    np.testing.assert_allclose(f(xa0, n0), xa0, atol=1e-9)  # the operating point is a fixed point
    h = 1e-6
    A = np.column_stack([(f(xa0 + h * e, n0) - f(xa0 - h * e, n0)) / (2 * h) for e in np.eye(len(xa0))])
    Bn = np.column_stack([(f(xa0, n0 + h * e) - f(xa0, n0 - h * e)) / (2 * h) for e in np.eye(N_NOISE)])
    np.testing.assert_allclose(lin["A"], A, atol=1e-6 * max(1, np.abs(A).max()))
    np.testing.assert_allclose(lin["B_n"], Bn, atol=1e-6 * max(1, np.abs(Bn).max()))
    sys = linearize_closed_loop(model, ctl, sensors=chain)
    assert list(sys.input_labels[6:]) == list(NOISE_LABELS)
    assert sys.state_labels[16:] == lay.state_labels()


def test_filtered_rate_term_is_the_scipy_filter_of_the_gyro(model):
    """With the loop held at hover, a gyro error sequence reaches the roll torque command through
    Kd times the low-pass: compare with scipy's lfilter of the same sequence."""
    ctl = pid_controller(model.params, antiwindup="none")
    chain = SensorChain(gyro_cutoff=20.0)
    lay = chain.layout()
    xa, r, d, p = ca.SX.sym("xa", 22), ca.SX.sym("r", 4), ca.SX.sym("d", 6), ca.SX.sym("p", 25)
    c, s, n = ca.SX.sym("c", ctl.vector().size), ca.SX.sym("s", N_S), ca.SX.sym("n", N_NOISE)
    m = period_map(xa, r, d, p, c, antiwindup="none", sensors=lay, s=s, n=n)
    f = ca.Function("f", [xa, r, d, p, c, s, n], [m["xa_next"][16:], m["v_cmd"][1]])
    op = reference_hover(model)
    xa0 = np.concatenate([op.x, np.zeros(4), np.zeros(6)])
    r0 = ctl.setpoints([0.0], z0=10.0)[0]
    seq = np.random.default_rng(2).standard_normal(300) * 0.01
    xs, tau = np.zeros(6), []
    for v in seq:  # the plant held at hover: only the filter states carried
        xs_next, t = f(
            np.concatenate([xa0[:16], xs]),
            r0,
            np.zeros(6),
            model.p0,
            ctl.vector(),
            chain.vector(ctl.period),
            [v, 0, 0, 0, 0, 0, 0],
        )
        xs = np.array(xs_next).ravel()
        tau.append(float(t))
    b, a = ss.butter(2, 20.0, fs=1 / ctl.period)
    kd = ctl.gains[0]
    np.testing.assert_allclose(tau, -model.params.Ixx * kd * ss.lfilter(b, a, seq), rtol=0, atol=1e-12)


def test_accelerometer_reads_thrust_drag_and_force_over_mass(model):
    mdl = build_model(model.params.replace(kd=0.3))
    ctl = pid_controller(mdl.params, antiwindup="none")
    chain = SensorChain(estimator="complementary", tau_cf=0.1)
    F = np.array([1.5, -0.5, 0.0, 0, 0, 0])
    x0 = _kicked(mdl)
    x0[3:6] = [1.0, 2.0, -0.5]
    flown = _fly(mdl, ctl, chain, 3, d=F, x0=x0)
    fns = closed_loop_functions("none", 1, 1, sensors=chain.layout())
    q = mdl.params
    for k in range(3):
        xk, xnext = flown[:, k], flown[:, k + 1]
        w = np.array(
            fns["cl_step"](
                xk,
                ctl.setpoints([0.0], z0=10.0)[0],
                F,
                mdl.p0,
                np.concatenate([ctl.vector(), chain.vector(ctl.period)]),
                np.zeros(N_NOISE),
            )[1]
        ).ravel()
        phi, th, psi = xnext[6:9]
        cx, sx, cy, sy, cz, sz = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
        R = (
            np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
            @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
            @ (np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))
        )
        expected = np.array([0, 0, q.k * np.sum(w**2) / q.mass]) + R.T @ (F[:3] - q.kd * xnext[3:6]) / q.mass
        acc = xnext[-len(ACCEL_STATE_LABELS) :]  # the sample as kept: acc_thrust e3 + R^T acc_e
        np.testing.assert_allclose(R.T @ acc[1:] + [0, 0, acc[0]], expected, rtol=1e-12, atol=1e-12)


def test_accelerometer_reads_zero_in_free_fall(model):
    from symquad.control.sensors import specific_force
    from symquad.loop.step import plant_rhs

    x = reference_hover(model).x.copy()
    x[6:9] = [0.3, -0.2, 1.0]
    acc = plant_rhs(ca.DM(x), ca.DM.zeros(4), model.p0, ca.DM.zeros(6))
    np.testing.assert_allclose(np.array(ca.evalf(specific_force(ca.DM(x), acc, 9.81))).ravel(), 0, atol=1e-15)


def test_estimate_error_under_a_horizontal_acceleration_is_atan_a_over_g(model):
    """A level vehicle pushed horizontally: the accelerometer reads (a, 0, f_z) and the estimate
    settles to the misreading -atan(a / g).

    The attitude gains are zero, so the vehicle stays level whatever it estimates; the thrust is
    tilt-compensated with the estimate, ``f_z = g / cos(theta_est)``, so the fixed point is
    ``theta_est = -atan(a cos(theta_est) / g)``, which is ``-atan(a / g)`` to second order."""
    mdl = build_model(model.params.replace(kd=0.0))  # no drag: the acceleration stays F / m
    ctl = pid_controller(mdl.params, gains={"kp": 0.0, "ki": 0.0, "kd": 0.0}, antiwindup="none", period=0.002)
    tau = 0.02
    chain = SensorChain(estimator="complementary", tau_cf=tau)
    mass, a, g = mdl.params.mass, 0.5, mdl.params.gravity
    n = int(round(12 * tau / ctl.period))
    flown = _fly(mdl, ctl, chain, n, d=[mass * a, 0, 0, 0, 0, 0])
    assert np.abs(flown[6:12, -1]).max() < 1e-12  # level, not rotating
    est = flown[16 + chain.layout().state_labels().index("theta_est"), -1]  # the true theta is 0
    fixed = -a / g
    for _ in range(50):
        fixed = -math.atan(a * math.cos(fixed) / g)
    # the first-order filter's residue after 12 tau: exp(-12) of the misreading
    assert est == pytest.approx(fixed, rel=2e-5)
    assert est == pytest.approx(-math.atan(a / g), rel=(a / g) ** 2)


def test_bad_sensor_arguments_are_refused(model):
    xa, r, d, p, c = ca.SX.sym("xa", 16), ca.SX.sym("r", 4), ca.SX.sym("d", 6), ca.SX.sym("p", 25), ca.SX.sym("c", 49)
    with pytest.raises(ParameterError, match="together"):
        period_map(xa, r, d, p, c, sensors=SensorLayout())
    with pytest.raises(ParameterError, match="sensors must be a SensorLayout"):
        closed_loop_functions("none", 1, 1, sensors="lp")
    with pytest.raises(ParameterError, match="rollout and batch kernels only"):
        kernel_key("tuning", "none", sensors=SensorLayout(), seeds=np.eye(3))
    with pytest.raises(ParameterError, match="noise=True is for a batch kernel with a sensor chain"):
        kernel_key("batch", "none", noise=True)
    ctl = pid_controller(model.params)
    with pytest.raises(ParameterError, match="Nyquist"):
        closed_loop_linear(model, ctl, SensorChain(gyro_cutoff=150.0))
    with pytest.raises(ParameterError, match="sensors must be a SensorChain"):
        linearize_closed_loop(model, ctl, sensors=SensorLayout())
    assert closed_loop_jacobians(model, ctl)[0].shape == (16, 16)


def test_state_feedback_law_reads_through_the_chain_too(model):
    from symquad.control.state_feedback import per_axis_pid_controller

    base = pid_controller(model.params, antiwindup="none")
    ctl = per_axis_pid_controller(model.params, base.gains, antiwindup="none")
    chain = SensorChain(gyro_cutoff=30.0, gyro_noise=1e-3)
    sys = linearize_closed_loop(model, ctl, sensors=chain)
    assert sys.nstates == 22 and sys.ninputs == 13
    # the per-axis PID with the paper's gains flies as the paper's PID: the same linear loop
    pid = linearize_closed_loop(model, base, sensors=chain)
    np.testing.assert_allclose(sys.A, pid.A, atol=1e-12)
    np.testing.assert_allclose(sys.B, pid.B, atol=1e-12)


def _drift_polynomial_roots(tau, gains, a):
    """Roots of the small-angle continuous drift loop of one tilt axis with the complementary filter.

    An independent model, written out by hand: the attitude PID (``kd, kp, ki``; torque over inertia)
    holds the estimate ``phi_e = (tau s phi + phi_m) / (tau s + 1)`` at zero, the rate term reads the
    true rate; a tilt ``phi`` accelerates the vehicle sideways, ``v' = g phi - a v`` (``a = kd_drag / m``),
    and the accelerometer reads no gravity but the drag of that drift: ``phi_m = a / (s + a) phi``
    (Leishman et al. 2014). ``s phi'' = -(kd s phi + kp phi_e + ki phi_e / s)`` times
    ``s (tau s + 1)(s + a)`` gives
    ``s^3 (tau s + 1)(s + a) + kd s^2 (tau s + 1)(s + a) + (kp s + ki)(tau s (s + a) + a) = 0``.
    """
    kd, kp, ki = gains
    P = np.polynomial.polynomial
    ts1, sa = [1.0, tau], [a, 1.0]
    c = P.polyadd(
        P.polyadd(P.polymul(P.polymul([0, 0, 0, 1.0], ts1), sa), kd * P.polymul(P.polymul([0, 0, 1.0], ts1), sa)),
        P.polymul([ki, kp], P.polyadd(P.polymul([0, tau], sa), [a])),
    )
    return np.roots(c[::-1])


def _drift_pole(lin, period, near):
    """The exact sampled loop's pole nearest ``exp(near T)``, as ``s = log(z) / T``."""
    ev = np.linalg.eigvals(lin["A"])
    z = ev[np.argmin(np.abs(ev - np.exp(near * period)))]
    return np.log(z) / period


def test_complementary_estimate_on_the_attitude_pid_has_a_physical_drift_mode(model):
    """The finding "complementary filter + attitude-only PID unstable at hover for short tau_cf" is
    physics, not a bug: a multirotor's accelerometer reads thrust and drag, not gravity, so the
    correction towards it pulls the estimate towards the drag of the drift the tilt causes. The exact
    linear loop's drift pole equals the hand-written continuous model's for every tau_cf, unstable
    below tau_cf = 0.896 s with the paper's gains (a = kd / m = 0.5 1/s) and stable above."""
    mdl = build_model()
    ctl = pid_controller(mdl.params, period=0.001)
    a = mdl.params.kd / mdl.params.mass
    for tau in (0.05, 0.2, 0.5, 2.0, 5.0):
        lin = closed_loop_linear(mdl, ctl, SensorChain(estimator="complementary", tau_cf=tau))
        roots = _drift_polynomial_roots(tau, ctl.gains, a)
        s_model = roots[np.argmax(roots.real + 1e-9 * roots.imag)]  # the drift pair, upper half
        s_exact = _drift_pole(lin, ctl.period, s_model)
        assert abs(s_exact - s_model) < 2e-3, (tau, s_exact, s_model)  # the sampling's O(T) difference
        assert (s_exact.real > 0) == (tau < 0.896)
        # unstable: it is the loop's largest pole (the x, y, z integrators at z = 1 left out)
        ev = np.linalg.eigvals(lin["A"])
        assert (np.abs(ev[np.abs(ev - 1) > 1e-7]).max() > 1) == (tau < 0.896)
    # the stability boundary of the model (Routh-Hurwitz by bisection) and of the exact loop agree
    lo, hi = 0.5, 2.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _drift_polynomial_roots(mid, ctl.gains, a).real.max() > 0 else (lo, mid)
    assert lo == pytest.approx(0.8958, abs=1e-3)
    for tau, stable in ((0.99 * lo, False), (1.01 * lo, True)):
        lin = closed_loop_linear(mdl, ctl, SensorChain(estimator="complementary", tau_cf=tau))
        roots = _drift_polynomial_roots(tau, ctl.gains, a)
        assert (_drift_pole(lin, ctl.period, roots[np.argmax(roots.real)]).real < 0) == stable


@pytest.mark.parametrize("tau", [0.2, 3.0])
def test_nonlinear_flight_follows_the_drift_mode_of_the_exact_linear_loop(model, tau):
    """A hover with a 5 cm/s sideways drift: the nonlinear flight grows (tau_cf 0.2 s) or decays (3 s)
    as the exact linear loop predicts, at the rate of its drift pole."""
    mdl = build_model()
    ctl = pid_controller(mdl.params, period=0.005, antiwindup="none")  # no anti-windup switching: smooth
    chain = SensorChain(estimator="complementary", tau_cf=tau)
    lin = closed_loop_linear(mdl, ctl, chain)
    x0 = reference_hover(mdl).x.copy()
    x0[4] = 0.05
    n = 3000  # 15 s
    flown = _fly(mdl, ctl, chain, n, x0=x0)
    dev = np.zeros((lin["A"].shape[0], n + 1))
    dev[:, 0] = flown[:, 0] - lin["xa0"]
    for k in range(n):
        dev[:, k + 1] = lin["A"] @ dev[:, k]
    vy_lin, vy = dev[4], flown[4] - lin["xa0"][4]
    scale = np.abs(vy_lin).max()
    assert np.abs(vy - vy_lin).max() < 0.03 * scale
    roots = _drift_polynomial_roots(tau, ctl.gains, mdl.params.kd / mdl.params.mass)
    s = _drift_pole(lin, ctl.period, roots[np.argmax(roots.real)])
    # the flight's drift-mode coordinate (the left eigenvector's projection) grows as exp(Re s t)
    ev, left = np.linalg.eig(lin["A"].T)
    w = left[:, np.argmin(np.abs(ev - np.exp(s * ctl.period)))]
    q = np.abs(w @ (flown - lin["xa0"][:, None]))
    growth = math.log(q[-1] / q[0])
    assert growth == pytest.approx(s.real * n * ctl.period, abs=0.05 * abs(s.real) * n * ctl.period)
    assert (growth > 0) == (tau < 0.896)


@pytest.mark.parametrize(("multiple", "n_sub"), [(4, 4), (2, 4)])
def test_gyro_at_a_multiple_of_the_rate_is_the_scipy_filter_of_the_substep_samples(model, multiple, n_sub):
    """The gyro sampled ``multiple`` times per period on the RK4 substeps: the loop's filter states at
    each period equal scipy's lfilter (direct form II transposed, the same states) run on the true body
    rates at those instants, recomputed here by RK4 substeps of the plant under the held command."""
    from symquad.loop.step import plant_rhs
    from symquad.model.integrate import rk4

    period = 0.004
    ctl = pid_controller(model.params, antiwindup="none", period=period)
    chain = SensorChain(gyro_cutoff=40.0, gyro_rate_multiple=multiple)
    lay = chain.layout()
    assert lay.gyro_rate_multiple == multiple and lay.tag == f"lpg{multiple}"
    fns = closed_loop_functions("none", n_sub, 1, sensors=lay)
    x0 = _kicked(model)
    fs = multiple / period
    b, a = ss.butter(2, 40.0, fs=fs)
    zi = [ss.lfilter_zi(b, a) * x0[9 + i] for i in range(3)]  # at rest at the first rates
    xa = np.concatenate([x0, np.zeros(4), np.concatenate([[z[0], z[1]] for z in zi])])
    np.testing.assert_allclose(xa[16:], chain.initial_state(lay, x0, np.zeros(3), period), atol=1e-14)
    c = np.concatenate([ctl.vector(), chain.vector(period)])
    r = ctl.setpoints([0.0], z0=10.0)[0]
    xs, ws, wv, dv = ca.SX.sym("x", 12), ca.SX.sym("w", 4), ca.SX.sym("p", 25), ca.SX.sym("d", 6)
    sub = ca.Function("sub", [xs, ws, wv, dv], [rk4(lambda z: plant_rhs(z, ws, wv, dv), xs, period / n_sub)])
    e0 = np.zeros(lay.n_noise)  # the errors of the period's samples: none
    for _ in range(60):
        nxt, w, _ = (np.array(v).ravel() for v in fns["cl_step"](xa, r, np.zeros(6), model.p0, c, e0))
        samples, x = [xa[9:12]], xa[:12]
        for j in range(1, n_sub):
            x = np.array(sub(x, w, model.p0, np.zeros(6))).ravel()
            if j % (n_sub // multiple) == 0:
                samples.append(x[9:12])
        assert len(samples) == multiple
        for i in range(3):
            _, zi[i] = ss.lfilter(b, a, [smp[i] for smp in samples], zi=zi[i])
        np.testing.assert_allclose(nxt[16:], np.concatenate(zi), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(nxt[:12], np.array(sub(x, w, model.p0, np.zeros(6))).ravel(), rtol=1e-12, atol=1e-12)
        xa = nxt


def test_a_high_cutoff_at_a_multiple_of_the_rate_tends_to_the_plain_loop(model):
    ctl = pid_controller(model.params, antiwindup="none", period=0.004)
    x0 = _kicked(model)
    n, n_sub = 500, 4
    r = np.tile(ctl.setpoints([0.0], z0=10.0)[0][:, None], n)
    plain = np.array(closed_loop_functions("none", n_sub, n)["cl_rollout"](
        np.concatenate([x0, np.zeros(4)]), r, np.zeros((6, n)), model.p0, ctl.vector())[0])  # fmt: skip
    errs = []
    for fc in (50.0, 200.0, 480.0, 499.9):  # the gyro at 1 kHz, 4 samples a period
        chain = SensorChain(gyro_cutoff=fc, gyro_rate_multiple=4)
        fns = closed_loop_functions("none", n_sub, n, sensors=chain.layout())
        xa0 = np.concatenate([x0, np.zeros(4), chain.initial_state(chain.layout(), x0, np.zeros(3), ctl.period)])
        c = np.concatenate([ctl.vector(), chain.vector(ctl.period)])
        e = np.zeros((chain.layout().n_noise, n))
        flown = np.array(fns["cl_rollout"](xa0, r, np.zeros((6, n)), model.p0, c, e)[0])
        errs.append(np.abs(flown[:16] - plain).max())
    assert errs == sorted(errs, reverse=True) and errs[-1] < 1e-3 * errs[0]


def test_gyro_rate_multiple_needs_whole_substeps_and_at_most_nine_samples(model):
    lay = SensorChain(gyro_cutoff=40.0, gyro_rate_multiple=3).layout()
    with pytest.raises(ParameterError, match="n_substeps must be a multiple of gyro_rate_multiple 3"):
        closed_loop_functions("none", 4, 1, sensors=lay)
    assert closed_loop_functions("none", 6, 1, sensors=lay)["cl_step"].n_in() == 6
    with pytest.raises(ParameterError, match=r"gyro_rate_multiple must be an integer in \[1, 9\], got 10"):
        SensorChain(gyro_cutoff=40.0, gyro_rate_multiple=10, gyro_noise=1e-3)
    with pytest.raises(ParameterError, match=r"gyro_rate_multiple must be an integer in \[1, 9\], got 12"):
        SensorLayout(lowpass=True, gyro_rate_multiple=12)
    assert SensorChain(gyro_cutoff=40.0, gyro_rate_multiple=2, gyro_noise=1e-3).check_rate(0.004) == 500.0
    with pytest.raises(ParameterError, match="Nyquist frequency 250 Hz"):  # 2 samples of 4 ms: fs 500 Hz
        SensorChain(gyro_cutoff=260.0, gyro_rate_multiple=2).check_rate(0.004)
    assert SensorChain(gyro_rate_multiple=4).layout() is None  # unfiltered and exact: the true rates


def test_the_kept_sines_and_cosines_are_those_of_the_estimate(model):
    """The complementary filter keeps sin and cos of its roll and pitch for the next propagation: along a
    noisy flight they are the sine and cosine of the estimated angles (the same numbers, not a model)."""
    ctl = pid_controller(model.params, antiwindup="none")
    chain = SensorChain(estimator="complementary", tau_cf=2.0, gyro_noise=0.01, accel_noise=0.05)
    lay = chain.layout()
    noise = chain.noise_sequence(200, ctl.period, seed=4)
    flown = _fly(model, ctl, chain, 200, noise=noise, x0=_kicked(model))
    names = lay.state_labels()
    row = {name: flown[16 + names.index(name)] for name in names}
    for angle in ("phi", "theta"):
        np.testing.assert_allclose(row[f"sin_{angle}_est"], np.sin(row[f"{angle}_est"]), rtol=0, atol=1e-15)
        np.testing.assert_allclose(row[f"cos_{angle}_est"], np.cos(row[f"{angle}_est"]), rtol=0, atol=1e-15)
    assert np.ptp(row["phi_est"]) > 0.01  # the estimate moved
