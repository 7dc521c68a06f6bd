"""The sampled closed loop linearised: exact Jacobians of the one-period closed-loop map.

The closed loop of :mod:`symquad.simulate` is one symbolic map per controller period,
``xa[k+1] = cl_step(xa[k], r, d[k], p, c)``, of the augmented state ``xa = [x, xi]`` (plant
and integrators). Its exact Jacobians at an operating point give a discrete linear model
with the controller period as sample time: the model the nonlinear simulation is checked
against, including the zero-order hold and the RK4 substeps exactly as simulated.
"""

from __future__ import annotations

import casadi as ca
import control
import numpy as np

from .controller import CONTROLLER_STATE_LABELS, PIDController
from .errors import ParameterError
from .model import STATE_LABELS, QuadModel
from .simulate import DISTURBANCE_LABELS, closed_loop_functions
from .trim import OperatingPoint, hover_trim

__all__ = ["linearize_closed_loop", "CLOSED_LOOP_STATE_LABELS"]

#: States of the closed-loop model: the plant's, then the controller's integrators.
CLOSED_LOOP_STATE_LABELS: tuple[str, ...] = STATE_LABELS + CONTROLLER_STATE_LABELS


def linearize_closed_loop(model: QuadModel, controller: PIDController, op: OperatingPoint | None = None,
                          n_substeps: int = 1) -> control.StateSpace:
    """The discrete closed loop about an operating point, from exact Jacobians.

    Parameters
    ----------
    model : QuadModel
        The plant.
    controller : PIDController
        The sampled controller (its period is the sample time). Its setpoint is taken as
        constant, the value at ``t = 0``.
    op : OperatingPoint, optional
        Where to linearise: the plant state and zero integrators. Hover at 10 m by default.
    n_substeps : int
        RK4 steps per controller period, as in the simulation.

    Returns
    -------
    control.StateSpace
        Discrete (``dt = controller.period``); states :data:`CLOSED_LOOP_STATE_LABELS` as
        deviations from the operating point; inputs the disturbance
        :data:`~symquad.simulate.DISTURBANCE_LABELS` (force N, torque N m), held over each
        period; outputs the states. ``sys.x0`` holds the operating point's augmented state.

    Raises
    ------
    ParameterError
        On arguments of the wrong type.

    Examples
    --------
    >>> from symquad import build_model, presets
    >>> from symquad.controller import pid_controller
    >>> m = build_model(presets.gibiansky())
    >>> sys = linearize_closed_loop(m, pid_controller(m.params, antiwindup="none"))
    >>> sys.dt, int(sum(abs(sys.poles()) < 1 - 1e-9))  # all but x, y, z and the idle xi_z decay
    (0.005, 12)
    """
    if not isinstance(model, QuadModel):
        raise ParameterError(f"model must be a QuadModel, got {type(model).__name__}")
    if not isinstance(controller, PIDController):
        raise ParameterError(f"controller must be a PIDController, got {type(controller).__name__}")
    op = hover_trim(model, position=(0.0, 0.0, 10.0)) if op is None else op
    if not isinstance(op, OperatingPoint):
        raise ParameterError(f"op must be an OperatingPoint, got {type(op).__name__}")
    step = closed_loop_functions(controller.antiwindup, n_substeps, 1)["cl_step"]
    xa = ca.SX.sym("xa", step.size1_in(0))
    d = ca.SX.sym("d", len(DISTURBANCE_LABELS))
    r = controller.setpoints([0.0], z0=float(op.x[2]))[0]
    nxt = step(xa, r, d, model.p0, controller.vector())[0]
    jac = ca.Function("cl_jacobians", [xa, d], [ca.jacobian(nxt, xa), ca.jacobian(nxt, d)])
    xa0 = np.concatenate([op.x, np.zeros(len(CONTROLLER_STATE_LABELS))])
    A, B = (np.array(v) for v in jac(xa0, np.zeros(len(DISTURBANCE_LABELS))))
    n = len(CLOSED_LOOP_STATE_LABELS)
    sys = control.ss(A, B, np.eye(n), np.zeros((n, B.shape[1])), controller.period,
                     states=list(CLOSED_LOOP_STATE_LABELS), inputs=list(DISTURBANCE_LABELS),
                     outputs=list(CLOSED_LOOP_STATE_LABELS), name="closed_loop")
    sys.x0 = xa0
    sys.operating_point = op
    return sys

