"""Rotor noise as a design quantity: its RMS as a CasADi function of the gains and the gyro cutoff, and a tuner.

The sensor noise's RMS at the rotors (:func:`symquad.analysis.noise.noise_analysis`) is the
stationary solution of the discrete Lyapunov equation of the exact linear sampled loop with the
chain (:func:`symquad.loop.step.closed_loop_linear`). Here the same loop is built with the PID
gains ``(Kd, Kp, Ki)`` and the gyro low-pass cutoff as symbols (the runtime sensor part ``s`` of the
controller vector is built from the symbolic cutoff), and the Lyapunov equation is written as a linear
solve in CasADi,

``vec(P) = (I - A kron A)^-1 vec(B_n W B_n^T)``,   ``cov(w) = C_w P C_w^T + D_w W D_w^T``,

on the states the noise (and the torque disturbance of the cost) reaches and the outputs see
(:func:`~symquad.analysis.margins.structural_core`, about 15 states at hover: the positions and
velocities, which integrate, are dropped), so that the RMS has the exact gradient by CasADi's AD
through the solve (:class:`NoiseRms`).

:func:`tune_noise_bounded` is a small tuner on top: it chooses the gains and the cutoff that
minimise the attitude RMS under a white torque disturbance (the loop's stiffness; from the same
Lyapunov machinery with the disturbance input) subject to a bound on every rotor's noise RMS,
by IPOPT with these exact gradients. Higher gains and a higher cutoff stiffen the loop and
pass more noise to the rotors: the bound decides the trade-off.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .._checks import as_positive, as_vector
from ..analysis.margins import structural_core
from ..control.pid import CONTROL_LAYOUT, PIDController
from ..control.sensors import SensorChain
from ..errors import ParameterError
from ..loop.kernels import kernel_key, prepare
from ..loop.step import DISTURBANCE_LABELS, closed_loop_linear
from ..model.equations import QuadModel
from ..model.operating_point import OperatingPoint, reference_hover

__all__ = ["NoiseRms", "noise_rms", "NoiseTuning", "tune_noise_bounded", "TUNED"]

#: What :class:`NoiseRms` takes as symbols: the attitude PID gains and the gyro cutoff [Hz].
TUNED: tuple[str, ...] = ("Kd", "Kp", "Ki", "gyro_cutoff")
_GAINS = CONTROL_LAYOUT.slice("gains")
_TORQUES = slice(3, 6)


@dataclass(frozen=True, eq=False)
class NoiseRms:
    """Rotor-noise RMS and disturbance-response RMS as CasADi functions of ``theta = (Kd, Kp, Ki, gyro_cutoff)``.

    Attributes
    ----------
    rotor_rms : casadi.Function
        ``theta -> (4,)``: each rotor-speed command's RMS deviation caused by the sensor noise [rad/s].
    attitude_rms : casadi.Function
        ``theta -> (3,)``: RMS of the true roll, pitch and yaw [rad] under white torque
        disturbances of standard deviation ``torque_std`` per period and axis [N m].
    theta0 : numpy.ndarray (4,)
        The controller's gains and the chain's cutoff.
    core : list of str
        The states kept in the Lyapunov solve.
    loop_matrix : casadi.Function or None
        ``theta -> A`` of the kept states (the RMS figures hold while its spectral radius is below 1).
    """

    rotor_rms: ca.Function
    attitude_rms: ca.Function
    theta0: np.ndarray
    core: list[str] = field(default_factory=list)
    loop_matrix: ca.Function | None = None

    def spectral_radius(self, theta: Any) -> float:
        """The largest eigenvalue magnitude of the kept loop at ``theta``."""
        if self.loop_matrix is None:
            raise ParameterError("this NoiseRms has no loop matrix")
        return float(np.max(np.abs(np.linalg.eigvals(np.array(self.loop_matrix(theta))))))


def noise_rms(
    model: QuadModel,
    controller: PIDController,
    sensors: SensorChain,
    *,
    torque_std: float = 1e-3,
    op: OperatingPoint | None = None,
    n_substeps: int = 1,
) -> NoiseRms:
    """The rotor-noise and disturbance RMS of the hover loop with ``sensors`` as functions of gains and cutoff.

    Parameters
    ----------
    model : QuadModel
    controller : PIDController
        Its gains are ``theta0``'s; its period is the gyro's sample time.
    sensors : SensorChain
        A chain with a gyro low-pass (its cutoff is tuned) and noise.
    torque_std : float
        Standard deviation of the white torque disturbance of :attr:`NoiseRms.attitude_rms` [N m].
    op : OperatingPoint, optional
        Hover at 10 m by default.
    n_substeps : int
        RK4 plant steps per period.

    Returns
    -------
    NoiseRms

    Raises
    ------
    ParameterError
        If the chain has no low-pass or no noise, or on a bad argument.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.pid import pid_controller
    >>> m = build_model()
    >>> nr = noise_rms(m, pid_controller(m.params, period=0.001), SensorChain(gyro_noise=1e-3, gyro_cutoff=30.0))
    >>> [round(float(v), 3) for v in np.array(nr.rotor_rms(nr.theta0)).ravel()]
    [0.651, 0.651, 0.651, 0.651]
    """
    if not isinstance(model, QuadModel):
        raise ParameterError(f"model must be a QuadModel, got {type(model).__name__}")
    if not isinstance(controller, PIDController):
        raise ParameterError(f"controller must be a PIDController, got {type(controller).__name__}")
    if not isinstance(sensors, SensorChain):
        raise ParameterError(f"sensors must be a SensorChain, got {type(sensors).__name__}")
    if sensors.gyro_cutoff is None:
        raise ParameterError("sensors must have a gyro low-pass (gyro_cutoff) to tune its cutoff")
    std = sensors.noise_std(controller.period)
    if not np.any(std):
        raise ParameterError("sensors must have noise (gyro_noise, accel_noise or heading_noise > 0)")
    torque_std = as_positive("torque_std", torque_std, "N m")
    op = reference_hover(model) if op is None else op
    lin = closed_loop_linear(model, controller, sensors, op, n_substeps)  # the numbers, for the core
    lay = lin["layout"]
    fns, _ = prepare(kernel_key("rollout", controller.antiwindup, n_substeps, 1, backend="casadi", sensors=lay))
    step = fns["cl_step"]  # the loop's one cl_step, from the one cache of prepared code
    theta = ca.SX.sym("theta", len(TUNED))
    # the sensor vector's low-pass coefficients built from the symbolic cutoff (exact derivatives)
    c = ca.vertcat(ca.SX(controller.vector()), sensors.vector(controller.period, gyro_cutoff=theta[3]))
    c[_GAINS.start : _GAINS.stop] = theta[0:3]
    xa, d, nv = ca.SX.sym("xa", step.size1_in(0)), ca.SX.sym("d", len(DISTURBANCE_LABELS)), ca.SX.sym("n", lay.n_noise)
    r = controller.setpoints([0.0], z0=float(op.x[2]))[0]
    nxt, w, _ = step(xa, r, d, model.p0, c, nv)
    jac = ca.Function(
        "cl_linear_theta",
        [theta, xa, d, nv],
        [ca.jacobian(nxt, xa), ca.jacobian(nxt, nv), ca.jacobian(nxt, d)[:, _TORQUES]]
        + [ca.jacobian(w, xa), ca.jacobian(w, nv)],
    )
    mats = jac(theta, lin["xa0"], np.zeros(d.numel()), np.zeros(lay.n_noise))  # SX in theta alone
    # the states the noise or a torque reaches and the rotors or the attitude see (at the nominal point)
    n = lin["A"].shape[0]
    sel = np.zeros((3, n))
    sel[:, 6:9] = np.eye(3)
    core = structural_core(lin["A"], np.hstack([lin["B_n"][:, std > 0], lin["B_d"][:, _TORQUES]]),
                           np.vstack([lin["C_w"], sel]))  # fmt: skip
    sA, sBn, sBd, sCw, sDw = mats
    # the matrices as an SX Function of theta; the Lyapunov solves in MX (a numeric linear solve at
    # run time, differentiated by CasADi through the solve), not as a symbolic factorisation
    mat_fn = ca.Function(
        "noise_loop_matrices", [theta], [sA[core, core], sBn[core, :], sBd[core, :], sCw[:, core], sDw]
    )
    th = ca.MX.sym("theta", len(TUNED))
    A, Bn, Bd, Cw, Dw = (ca.MX(v) for v in mat_fn(th))
    a_fn = ca.Function("noise_loop_A", [th], [A], ["theta"], ["A"])
    W = ca.diag(ca.DM(std**2))
    k = len(core)

    def lyap(Q: Any) -> Any:
        vec_p = ca.solve(ca.MX.eye(k * k) - ca.kron(A, A), ca.vec(Q))
        return ca.reshape(vec_p, k, k)

    P = lyap(ca.mtimes([Bn, W, Bn.T]))
    var_w = ca.diag(ca.mtimes([Cw, P, Cw.T]) + ca.mtimes([Dw, W, Dw.T]))
    Pd = lyap(torque_std**2 * ca.mtimes(Bd, Bd.T))
    pick = np.zeros((3, k))
    for row, state in enumerate((6, 7, 8)):
        pick[row, core.index(state)] = 1.0
    var_a = ca.diag(ca.mtimes([ca.DM(pick), Pd, ca.DM(pick).T]))
    rotor = ca.Function("rotor_noise_rms", [th], [ca.sqrt(var_w)], ["theta"], ["rms"])
    att = ca.Function("attitude_rms", [th], [ca.sqrt(var_a)], ["theta"], ["rms"])
    theta0 = np.array([*np.asarray(controller.vector())[_GAINS], sensors.gyro_cutoff])
    return NoiseRms(rotor, att, theta0, [lin["states"][i] for i in core], a_fn)


@dataclass(frozen=True, eq=False)
class NoiseTuning:
    """The outcome of :func:`tune_noise_bounded`.

    Attributes
    ----------
    gains : tuple of 3 float
        ``(Kd, Kp, Ki)``.
    gyro_cutoff : float
        [Hz].
    rotor_rms : numpy.ndarray (4,)
        Rotor noise RMS at the result [rad/s].
    attitude_rms : numpy.ndarray (3,)
        Attitude RMS under the torque disturbance [rad].
    status : str
        IPOPT's return status.
    spectral_radius : float
        Of the kept part of the linear loop at the result (below 1: the RMS figures are stationary).
    """

    gains: tuple[float, float, float]
    gyro_cutoff: float
    rotor_rms: np.ndarray
    attitude_rms: np.ndarray
    status: str
    spectral_radius: float


def tune_noise_bounded(
    model: QuadModel,
    controller: PIDController,
    sensors: SensorChain,
    max_rotor_rms: float,
    *,
    gain_bounds: Any = ((0.5, 20.0), (0.5, 40.0), (0.5, 20.0)),
    cutoff_bounds: Any = (5.0, None),
    torque_std: float = 1e-3,
    max_iter: int = 100,
) -> NoiseTuning:
    """Gains and gyro cutoff minimising the attitude RMS under a torque disturbance, rotor noise RMS bounded.

    ``min sum(attitude_rms^2)`` subject to ``rotor_rms_i <= max_rotor_rms`` for every rotor, the
    gains within ``gain_bounds`` and the cutoff within ``cutoff_bounds`` (None as the upper one:
    0.45 of the sample rate), by IPOPT with the exact gradients of :func:`noise_rms`.

    Parameters
    ----------
    model, controller, sensors
        As for :func:`noise_rms` (the controller's gains and the chain's cutoff are the start).
    max_rotor_rms : float
        Bound of every rotor's noise RMS [rad/s].
    gain_bounds : 3 pairs
        ``(low, high)`` of ``Kd, Kp, Ki``.
    cutoff_bounds : pair
        ``(low, high)`` of the cutoff [Hz].
    torque_std : float
        As for :func:`noise_rms` [N m].
    max_iter : int
        IPOPT iterations.

    Returns
    -------
    NoiseTuning
        Check ``spectral_radius < 1`` (stability is not a constraint of this small problem: the
        bounds keep it in the usual cases).

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.pid import pid_controller
    >>> m = build_model()
    >>> res = tune_noise_bounded(m, pid_controller(m.params, period=0.001), SensorChain(gyro_noise=1e-3,
    ...                          gyro_cutoff=30.0), 1.0)
    >>> bool(max(res.rotor_rms) <= 1.0 + 1e-6), res.spectral_radius < 1
    (True, True)
    """
    bound = as_positive("max_rotor_rms", max_rotor_rms, "rad/s")
    gb = np.array(gain_bounds, dtype=float)
    if gb.shape != (3, 2) or np.any(gb[:, 0] > gb[:, 1]) or np.any(gb < 0):
        raise ParameterError(f"gain_bounds must be 3 (low, high) pairs with 0 <= low <= high, got {gain_bounds!r}")
    lo_c, hi_c = cutoff_bounds
    hi_c = 0.45 / controller.period if hi_c is None else hi_c
    lo_c, hi_c = as_vector("cutoff_bounds", (lo_c, hi_c), 2, "Hz")
    if not 0 < lo_c <= hi_c < 0.5 / controller.period:
        raise ParameterError(f"cutoff_bounds must satisfy 0 < low <= high < Nyquist, got ({lo_c}, {hi_c})")
    nr = noise_rms(model, controller, sensors, torque_std=torque_std)
    x = ca.MX.sym("x", len(TUNED))
    scale = np.maximum(np.abs(nr.theta0), 1.0)
    theta = x * scale
    f = ca.sumsqr(nr.attitude_rms(theta)) / torque_std**2
    g = (nr.rotor_rms(theta) / bound) ** 2
    lbx = np.r_[gb[:, 0], lo_c] / scale
    ubx = np.r_[gb[:, 1], hi_c] / scale
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": max_iter,
        "ipopt.hessian_approximation": "limited-memory",  # second derivatives through the solve: too costly
    }
    nlp: dict[str, Any] = {"x": x, "f": f, "g": g}
    solver = ca.nlpsol("noise_tune", "ipopt", nlp, opts)
    x0 = np.clip(nr.theta0 / scale, lbx, ubx)
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=-np.inf, ubg=1.0)
    th = np.clip(np.array(sol["x"]).ravel(), lbx, ubx) * scale  # IPOPT may step a hair outside a bound
    return NoiseTuning(
        gains=(float(th[0]), float(th[1]), float(th[2])),
        gyro_cutoff=float(th[3]),
        rotor_rms=np.array(nr.rotor_rms(th)).ravel(),
        attitude_rms=np.array(nr.attitude_rms(th)).ravel(),
        status=str(solver.stats()["return_status"]),
        spectral_radius=nr.spectral_radius(th),
    )
