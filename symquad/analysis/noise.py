"""What the sensor noise does at hover: RMS of rotor speeds, torques and attitude, by the Lyapunov equation.

The exact linear sampled closed loop with the sensor chain
(:func:`symquad.loop.step.closed_loop_linear`) is driven by the sensor errors ``n``
(:data:`~symquad.control.sensors.NOISE_LABELS`), white from sample to sample with the discrete
standard deviations ``density * sqrt(fs)`` (:meth:`~symquad.control.sensors.SensorChain.noise_std`):

``x+ = A x + B_n n``, ``y = C x + D n``, ``E[n n^T] = W = diag(std^2)``.

The stationary state covariance solves the discrete Lyapunov equation ``P = A P A^T + B_n W B_n^T``
(:func:`scipy.linalg.solve_discrete_lyapunov`) and the outputs' covariance is
``C P C^T + D W D^T`` (the sample's own error reaches the command at once, independent of ``x``).
Only the states the noise reaches and the outputs see are kept (the positions, which integrate,
are neither), so the hover loop's marginal modes do not enter; a loop whose kept part is not
stable has no stationary RMS and is refused.

The outputs: the rotor-speed commands [rad/s] (with the paper's instant motors, the rotor
speeds), the torque commands [N m] and the true attitude ``phi, theta, psi`` [rad].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..control.pid import PIDController
from ..control.sensors import SensorChain
from ..errors import ParameterError
from ..loop.step import closed_loop_linear
from ..model.equations import QuadModel
from ..model.operating_point import OperatingPoint
from .margins import structural_core

__all__ = ["NoiseAnalysis", "noise_analysis", "NOISE_OUTPUTS"]

#: The outputs of the noise analysis: rotor speeds [rad/s], torques [N m], attitude [rad].
NOISE_OUTPUTS: tuple[str, ...] = ("w1", "w2", "w3", "w4", "tau_phi", "tau_theta", "tau_psi", "phi", "theta", "psi")
_ATTITUDE = slice(6, 9)


@dataclass(frozen=True, eq=False)
class NoiseAnalysis:
    """The stationary response of the hover loop to the sensor noise.

    Attributes
    ----------
    rotor_speed_rms : tuple of 4 float
        RMS deviation of each rotor-speed command [rad/s].
    torque_rms : tuple of 3 float
        RMS of the roll, pitch and yaw torque commands [N m].
    attitude_rms : tuple of 3 float
        RMS of the true roll, pitch and yaw [rad].
    covariance : numpy.ndarray
        The outputs' covariance, order :data:`NOISE_OUTPUTS`.
    noise_std : numpy.ndarray
        The discrete standard deviation of each sensor error (:data:`~symquad.control.sensors.NOISE_LABELS`).
    linear : dict
        The linear loop (:func:`symquad.loop.step.closed_loop_linear`) and ``C``, ``D`` of the
        outputs, ``core`` (the states kept) and ``P`` (their covariance).
    sensors : SensorChain
    """

    rotor_speed_rms: tuple[float, ...]
    torque_rms: tuple[float, ...]
    attitude_rms: tuple[float, ...]
    covariance: np.ndarray
    noise_std: np.ndarray
    linear: dict = field(repr=False)
    sensors: SensorChain | None = None

    def to_dict(self) -> dict:
        """The ``"noise"`` object of ``symquad margins --format json``."""
        return {
            "rotor_speed_rms": list(self.rotor_speed_rms),
            "torque_rms": list(self.torque_rms),
            "attitude_rms": list(self.attitude_rms),
        }


def noise_analysis(
    model: QuadModel,
    controller: PIDController,
    sensors: SensorChain,
    op: OperatingPoint | None = None,
    n_substeps: int = 1,
) -> NoiseAnalysis:
    """RMS of rotor speeds, torques and attitude at an operating point caused by the sensor noise.

    Parameters
    ----------
    model : QuadModel
    controller : PIDController or StateFeedbackController
        The controller (its period is the gyro's sample time).
    sensors : SensorChain
        The chain and its noise densities (biases are constant offsets, not noise: they do not
        enter the RMS).
    op : OperatingPoint, optional
        Hover at 10 m by default.
    n_substeps : int
        RK4 plant steps per period.

    Returns
    -------
    NoiseAnalysis

    Raises
    ------
    ParameterError
        On a bad argument, or when the part of the loop the noise reaches is not stable.

    Examples
    --------
    >>> from symquad import build_model
    >>> from symquad.control.pid import pid_controller
    >>> m = build_model()
    >>> na = noise_analysis(m, pid_controller(m.params, period=0.001), SensorChain(gyro_noise=1e-3, gyro_cutoff=30.0))
    >>> [round(v, 3) for v in na.rotor_speed_rms]
    [0.651, 0.651, 0.651, 0.651]
    """
    if not isinstance(sensors, SensorChain):
        raise ParameterError(f"sensors must be a SensorChain, got {type(sensors).__name__}")
    lin = closed_loop_linear(model, controller, sensors, op, n_substeps)
    A, Bn = lin["A"], lin["B_n"]
    # the idealised chain (no layout) has no errors: its loop takes the one sample of the plain layout
    std = sensors.noise_std(controller.period) if sensors.layout() is not None else np.zeros(Bn.shape[1])
    n = A.shape[0]
    sel = np.zeros((3, n))
    sel[:, _ATTITUDE] = np.eye(3)
    C = np.vstack([lin["C_w"], lin["C_v"][1:4], sel])
    D = np.vstack([lin["D_w"], lin["D_v"][1:4], np.zeros((3, Bn.shape[1]))])
    W = np.diag(std**2)
    lin.update(C=C, D=D)
    if not np.any(std):
        core: list[int] = []
    else:
        core = structural_core(A, Bn[:, std > 0], C)
    Ac, Bc, Cc = A[np.ix_(core, core)], Bn[core], C[:, core]
    if core:
        rho = float(np.max(np.abs(np.linalg.eigvals(Ac))))
        if rho >= 1.0 - 1e-12:
            raise ParameterError(
                f"the loop with this sensor chain has no stationary noise response: the part the noise "
                f"reaches has spectral radius {rho:.9g} >= 1 (unstable or marginal)"
            )
        from scipy.linalg import solve_discrete_lyapunov

        P = solve_discrete_lyapunov(Ac, Bc @ W @ Bc.T)
        P = (P + P.T) / 2
    else:
        P = np.zeros((0, 0))
    cov = Cc @ P @ Cc.T + D @ W @ D.T
    rms = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    lin.update(core=core, P=P, W=W)
    return NoiseAnalysis(
        rotor_speed_rms=tuple(float(v) for v in rms[0:4]),
        torque_rms=tuple(float(v) for v in rms[4:7]),
        attitude_rms=tuple(float(v) for v in rms[7:10]),
        covariance=cov,
        noise_std=std,
        linear=lin,
        sensors=sensors,
    )
