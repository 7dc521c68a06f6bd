"""The sensor chain between the plant and the controller: gyro, filters, accelerometer, heading, estimate.

The paper's controller reads the true angles and body rates. A :class:`SensorChain` describes
what a flight stack reads instead, all parameters with units (field metadata, :func:`sensor_fields`):

* a **gyro** sampled at the controller rate or ``gyro_rate_multiple`` times per period (at most
  :data:`MAX_GYRO_RATE_MULTIPLE`, on the plant's RK4 substeps: the filters run at that rate and the
  controller reads the newest filtered sample), white noise of density ``gyro_noise``
  [rad/s/sqrt(Hz)] (discrete standard deviation ``gyro_noise * sqrt(fs)`` at the gyro's rate
  ``fs``), a constant bias and a bias random walk per axis (advancing per gyro sample);
* its **pipeline** as PX4 applies it: an optional notch ``(f0 [Hz], Q)``, then an optional
  second-order Butterworth low-pass of cutoff ``gyro_cutoff`` [Hz]
  (:mod:`symquad.control.filters`); the PID's rate term reads the filtered rate;
* an **accelerometer** reading the specific force in the body frame (thrust and drag and any
  external force over the mass: zero in free fall), noise density and bias;
* a **heading** sensor for yaw (noise density [rad/sqrt(Hz)]);
* the **attitude estimate**: ``"ideal"`` (the true angles, the paper's loop) or
  ``"complementary"`` (gyro integration corrected towards the accelerometer's roll and pitch and
  the heading's yaw with time constant ``tau_cf``, :func:`complementary_update`).

``SensorChain()`` is the idealised loop: no filter, no noise, the ideal estimator; its
:meth:`SensorChain.layout` is None and the closed loop is exactly the paper's.

What changes the generated code is the :class:`SensorLayout` (which filters, which estimator);
the numbers are the runtime vector ``s`` (:data:`SENSOR_VECTOR_LABELS`): the filters' coefficients
and the complementary filter's gain, computed once per flight from the cutoff, the notch and
``tau_cf`` at the gyro's sample rate (:meth:`SensorChain.vector`; with a symbolic cutoff for the
tuner), so that a step does no trigonometry for them. The sensor errors per sample are the input
``n`` (:data:`NOISE_LABELS`: bias plus noise, drawn in Python by :meth:`SensorChain.noise_sequence`;
with ``gyro_rate_multiple = M > 1`` followed by three gyro channels for each of the samples
``1 .. M-1`` inside the period, :func:`noise_labels`, :attr:`SensorLayout.n_noise` entries).
:func:`measure` is the controller side of the chain as expressions, for any control law (the PID
here; a cascade reads ``rates`` and ``angles``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .._checks import as_choice, as_int, as_nonnegative, as_positive, as_vector, check_keys
from ..errors import ParameterError
from ..model.frames import euler_rate_matrix_inv, rotation_matrix
from .filters import N_BIQUAD_STATES, biquad_rest, biquad_step, lowpass2_coefficients, notch_coefficients

__all__ = [
    "SensorChain",
    "SensorLayout",
    "ESTIMATORS",
    "DEFAULT_TAU_CF",
    "NOISE_LABELS",
    "NOISE_UNITS",
    "N_NOISE",
    "MAX_GYRO_RATE_MULTIPLE",
    "noise_labels",
    "SENSOR_VECTOR_LABELS",
    "N_S",
    "ACCEL_STATE_LABELS",
    "ESTIMATE_LABELS",
    "sensor_chain_from_table",
    "sensor_fields",
    "measure",
    "gyro_filters",
    "filter_states",
    "complementary_update",
    "specific_force",
]

#: The attitude estimators: the true angles, or the complementary filter.
ESTIMATORS: tuple[str, ...] = ("ideal", "complementary")
_AXES = ("wx", "wy", "wz")
_TWO_PI = 2 * math.pi
#: The sensor errors of one sample (the input ``n`` of the loop with sensors): gyro [rad/s],
#: accelerometer [m/s^2] (body axes), heading [rad]; bias plus noise.
NOISE_LABELS: tuple[str, ...] = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z", "heading")
#: Units of :data:`NOISE_LABELS`.
NOISE_UNITS: tuple[str, ...] = ("rad/s",) * 3 + ("m/s^2",) * 3 + ("rad",)
N_NOISE = len(NOISE_LABELS)
#: The most gyro samples per controller period: the errors of a period, ``7 + 3 (M - 1)`` channels,
#: and their random walks fit the noise stream's draws (:data:`symquad.control.noise_stream.MAX_CHANNELS`).
MAX_GYRO_RATE_MULTIPLE = 9


def noise_labels(gyro_rate_multiple: int = 1) -> tuple[str, ...]:
    """The sensor errors ``n`` of a period with ``gyro_rate_multiple`` gyro samples: :data:`NOISE_LABELS`
    (the period's first sample), then ``gyro_<axis>_<i>`` of the gyro's samples ``i = 1 .. M-1``.

    Examples
    --------
    >>> noise_labels(2)[6:]
    ('heading', 'gyro_x_1', 'gyro_y_1', 'gyro_z_1')
    """
    m = as_int("gyro_rate_multiple", gyro_rate_multiple, minimum=1, maximum=MAX_GYRO_RATE_MULTIPLE)
    return NOISE_LABELS + tuple(f"gyro_{ax}_{i}" for i in range(1, m) for ax in "xyz")


def _gyro_walk_chains(multiple: int) -> tuple[tuple[int, ...], ...]:
    """Per gyro axis, the channels of its samples in time order (they share one bias random walk)."""
    return tuple((a, *(N_NOISE + 3 * (i - 1) + a for i in range(1, multiple))) for a in range(3))


#: The runtime sensor vector ``s`` (all dimensionless): the low-pass's ``b0, a1, a2`` (``b1 = 2 b0``,
#: ``b2 = b0``), the notch's ``b0, b1, a2`` (``b2 = b0``, ``a1 = b1``) at the gyro's sample rate, and
#: the complementary filter's gain ``T / (tau_cf + T)`` (:meth:`SensorChain.vector`).
SENSOR_VECTOR_LABELS: tuple[str, ...] = ("lp_b0", "lp_a1", "lp_a2", "notch_b0", "notch_b1", "notch_a2", "cf_gain")
N_S = len(SENSOR_VECTOR_LABELS)
#: The accelerometer's sample as the loop keeps it (m/s^2): the thrust's specific force along the
#: body's z axis and the rest of the specific force (drag and external force over the mass) in the
#: inertial frame, ``f_body = acc_thrust e3 + R^T acc_e``; the rotation is then the next period's
#: (the plant's first RK4 stage computes it), not a second one at the end of the period.
ACCEL_STATE_LABELS: tuple[str, ...] = ("acc_thrust", "acc_ex", "acc_ey", "acc_ez")
#: The complementary filter's states: the estimated angles [rad] and the sine and cosine of the
#: estimated roll and pitch [-], kept from the period that computed them (the control law takes the
#: cosines of the estimate; the next period's propagation needs both, of the same numbers).
ESTIMATE_LABELS: tuple[str, ...] = (
    "phi_est", "theta_est", "psi_est", "sin_phi_est", "cos_phi_est", "sin_theta_est", "cos_theta_est"
)  # fmt: skip


def _meta(unit: str, label: str) -> dict:
    return {"unit": unit, "label": label}


@dataclass(frozen=True)
class SensorLayout:
    """What of the sensor chain is in the generated code (the values are runtime numbers).

    Attributes
    ----------
    notch, lowpass : bool
        The gyro's notch and low-pass filters (two states per filter and axis each).
    estimator : str
        One of :data:`ESTIMATORS`; ``"complementary"`` adds the estimate (:data:`ESTIMATE_LABELS`)
        and the accelerometer's sample (:data:`ACCEL_STATE_LABELS`).
    gyro_rate_multiple : int
        Gyro samples (filter steps) per controller period, on the RK4 substeps (``n_substeps``
        must be a multiple of it), 1 to :data:`MAX_GYRO_RATE_MULTIPLE`.

    Examples
    --------
    >>> lay = SensorLayout(lowpass=True)
    >>> lay.n_states, lay.state_labels()[:2], lay.tag
    (6, ['gyro_lp_x1_wx', 'gyro_lp_x2_wx'], 'lp')
    >>> SensorLayout(lowpass=True, gyro_rate_multiple=4).tag
    'lpg4'
    >>> SensorLayout(lowpass=True, gyro_rate_multiple=4).n_noise     # 7 + 3 gyro channels per extra sample
    16
    """

    notch: bool = False
    lowpass: bool = False
    estimator: str = "ideal"
    gyro_rate_multiple: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "notch", _as_flag("notch", self.notch))
        object.__setattr__(self, "lowpass", _as_flag("lowpass", self.lowpass))
        as_choice("estimator", self.estimator, ESTIMATORS)
        multiple = as_int("gyro_rate_multiple", self.gyro_rate_multiple, minimum=1, maximum=MAX_GYRO_RATE_MULTIPLE)
        object.__setattr__(self, "gyro_rate_multiple", multiple)

    @property
    def n_noise(self) -> int:
        """Entries of the sensor errors ``n`` of a period: ``7 + 3 (gyro_rate_multiple - 1)`` (:func:`noise_labels`)."""
        return N_NOISE + 3 * (self.gyro_rate_multiple - 1)

    def noise_labels(self) -> tuple[str, ...]:
        """Names of the entries of ``n`` (:func:`noise_labels`)."""
        return noise_labels(self.gyro_rate_multiple)

    @property
    def walk_chains(self) -> tuple[tuple[int, ...], ...]:
        """Per gyro axis, the entries of ``n`` of its samples in time order: one bias random walk each,
        advancing per sample (:func:`symquad.control.noise_stream.flight_noise`'s ``walk_chains``)."""
        return _gyro_walk_chains(self.gyro_rate_multiple)

    def state_labels(self) -> list[str]:
        """Names of the sensor states: notch, low-pass (``gyro_<f>_x<k>_<axis>``), estimate, accelerometer."""
        names: list[str] = []
        for on, tag in ((self.notch, "notch"), (self.lowpass, "lp")):
            if on:
                names += [f"gyro_{tag}_x{k}_{ax}" for ax in _AXES for k in range(1, N_BIQUAD_STATES + 1)]
        if self.estimator == "complementary":
            names += [*ESTIMATE_LABELS, *ACCEL_STATE_LABELS]
        return names

    def state_units(self) -> list[str]:
        """Units of :meth:`state_labels`."""
        n_f = N_BIQUAD_STATES * 3 * (int(self.notch) + int(self.lowpass))
        extra = ["rad"] * 3 + ["-"] * 4 + ["m/s^2"] * len(ACCEL_STATE_LABELS)
        if self.estimator != "complementary":
            extra = []
        return ["rad/s"] * n_f + extra

    @property
    def n_states(self) -> int:
        """Number of sensor states appended to the augmented state."""
        return len(self.state_labels())

    @property
    def tag(self) -> str:
        """A short name for file names: ``n`` (notch), ``lp`` (low-pass), ``cf`` (complementary)."""
        parts = ("n" if self.notch else "") + ("lp" if self.lowpass else "")
        parts = parts + ("cf" if self.estimator == "complementary" else "") or "raw"
        return parts + (f"g{self.gyro_rate_multiple}" if self.gyro_rate_multiple > 1 else "")


def _as_flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterError(f"{name} must be true or false, got {value!r}")
    return bool(value)


#: The complementary filter's default time constant [s]: stable with the paper's attitude-only PID at
#: hover (which needs ``tau_cf`` above about 0.9 s, see :class:`SensorChain`), with a margin.
DEFAULT_TAU_CF = 2.0


@dataclass(frozen=True)
class SensorChain:
    """Sensor and filter parameters of the loop as it flies, validated.

    Parameters
    ----------
    gyro_rate_multiple : int
        Gyro samples per controller period, taken on the plant's RK4 substeps (the loop's
        ``n_substeps`` a multiple of it), 1 to :data:`MAX_GYRO_RATE_MULTIPLE`. Every sample has its
        own white noise (standard deviation ``gyro_noise sqrt(M / T)``), the bias and the bias
        walk, which advances per sample.
    gyro_noise : float
        Gyro white-noise density [rad/s/sqrt(Hz)].
    gyro_bias : 3 floats
        Constant gyro bias per axis [rad/s].
    gyro_bias_walk : float
        Bias random-walk density [rad/s^2/sqrt(Hz)] (``rad/s/sqrt(s)``).
    gyro_cutoff : float or None
        Cutoff of the gyro's second-order Butterworth low-pass [Hz] (None: no low-pass).
    gyro_notch : (float, float) or None
        The gyro notch's centre [Hz] and quality factor [-] (None: no notch).
    accel_noise : float
        Accelerometer noise density [m/s^2/sqrt(Hz)].
    accel_bias : 3 floats
        Accelerometer bias per body axis [m/s^2].
    heading_noise : float
        Heading-sensor noise density [rad/sqrt(Hz)].
    estimator : str
        ``"ideal"`` (the true angles, default) or ``"complementary"``.
    tau_cf : float
        Time constant of the complementary filter [s]. With the paper's attitude-only PID at hover
        it must exceed about 0.9 s (the default :data:`DEFAULT_TAU_CF` is 2 s): the accelerometer
        reads the drag of a drift, not the tilt, and
        a shorter ``tau_cf`` follows that reading into a slowly growing drift oscillation (physics:
        the "sensors" chapter of the docs, and ``tests/loop/test_sensor_loop.py``).

    Examples
    --------
    >>> SensorChain().layout() is None                 # the paper's idealised loop
    True
    >>> chain = SensorChain(gyro_cutoff=30.0, gyro_noise=0.003)
    >>> chain.layout().tag, round(float(chain.noise_std(0.001)[0]), 6)
    ('lp', 0.094868)
    """

    gyro_rate_multiple: int = field(default=1, metadata=_meta("-", "gyro samples per controller period"))
    gyro_noise: float = field(default=0.0, metadata=_meta("rad/s/sqrt(Hz)", "gyro noise density"))
    gyro_bias: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), metadata=_meta("rad/s", "gyro bias"))
    gyro_bias_walk: float = field(default=0.0, metadata=_meta("rad/s^2/sqrt(Hz)", "gyro bias random walk"))
    gyro_cutoff: float | None = field(default=None, metadata=_meta("Hz", "gyro low-pass cutoff"))
    gyro_notch: tuple[float, float] | None = field(default=None, metadata=_meta("Hz, -", "gyro notch (f0, Q)"))
    accel_noise: float = field(default=0.0, metadata=_meta("m/s^2/sqrt(Hz)", "accelerometer noise density"))
    accel_bias: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0), metadata=_meta("m/s^2", "accelerometer bias")
    )
    heading_noise: float = field(default=0.0, metadata=_meta("rad/sqrt(Hz)", "heading noise density"))
    estimator: str = field(default="ideal", metadata=_meta("", "attitude estimator"))
    tau_cf: float = field(default=DEFAULT_TAU_CF, metadata=_meta("s", "complementary-filter time constant"))

    def __post_init__(self) -> None:
        set_ = lambda n, v: object.__setattr__(self, n, v)  # noqa: E731
        units = {f.name: f.metadata["unit"] for f in dataclasses.fields(self)}
        set_(
            "gyro_rate_multiple",
            as_int("gyro_rate_multiple", self.gyro_rate_multiple, minimum=1, maximum=MAX_GYRO_RATE_MULTIPLE),
        )
        for n in ("gyro_noise", "gyro_bias_walk", "accel_noise", "heading_noise"):
            set_(n, as_nonnegative(n, getattr(self, n), units[n]))
        for n in ("gyro_bias", "accel_bias"):
            set_(n, tuple(float(v) for v in as_vector(n, getattr(self, n), 3, units[n])))
        if self.gyro_cutoff is not None:
            set_("gyro_cutoff", as_positive("gyro_cutoff", self.gyro_cutoff, "Hz"))
        if self.gyro_notch is not None:
            notch = self.gyro_notch
            if isinstance(notch, (str, bytes)) or not hasattr(notch, "__len__") or len(notch) != 2:
                raise ParameterError(f"gyro_notch must be (f0 [Hz], Q) or None, got {notch!r}")
            set_("gyro_notch", (as_positive("gyro_notch f0", notch[0], "Hz"), as_positive("gyro_notch Q", notch[1])))
        set_("estimator", as_choice("estimator", self.estimator, ESTIMATORS))
        set_("tau_cf", as_positive("tau_cf", self.tau_cf, "s"))

    def replace(self, **changes: Any) -> SensorChain:
        """A copy with some fields changed, validated again."""
        check_keys("SensorChain", changes, [f.name for f in dataclasses.fields(self)], what="field")
        return dataclasses.replace(self, **changes)

    @property
    def noisy(self) -> bool:
        """Whether any sensor has noise or bias (the loop then needs the error input ``n``)."""
        return bool(
            self.gyro_noise
            or self.gyro_bias_walk
            or any(self.gyro_bias)
            or self.accel_noise
            or any(self.accel_bias)
            or self.heading_noise
        )

    @property
    def n_noise(self) -> int:
        """Entries of the sensor errors ``n`` of a period (:attr:`SensorLayout.n_noise`, :func:`noise_labels`)."""
        return N_NOISE + 3 * (self.gyro_rate_multiple - 1)

    @property
    def walk_chains(self) -> tuple[tuple[int, ...], ...]:
        """The gyro's bias random walks over the entries of ``n`` (:attr:`SensorLayout.walk_chains`)."""
        return _gyro_walk_chains(self.gyro_rate_multiple)

    def noise_free(self) -> SensorChain:
        """The same filters and estimator without any sensor error (noise, bias, bias walk): the
        chain of the linear margins, for nonlinear validation with the noise off.

        Examples
        --------
        >>> c = SensorChain(gyro_cutoff=30.0, gyro_noise=0.003, gyro_bias=(0.1, 0, 0)).noise_free()
        >>> c.noisy, c.gyro_cutoff
        (False, 30.0)
        """
        zero3 = (0.0, 0.0, 0.0)
        return self.replace(
            gyro_noise=0.0, gyro_bias=zero3, gyro_bias_walk=0.0, accel_noise=0.0, accel_bias=zero3, heading_noise=0.0
        )

    def layout(self) -> SensorLayout | None:
        """The code structure of the chain; None for the idealised loop (no filter, no error, ideal estimate)."""
        base = SensorLayout(
            notch=self.gyro_notch is not None, lowpass=self.gyro_cutoff is not None, estimator=self.estimator
        )
        if base == SensorLayout() and not self.noisy:
            return None  # unfiltered and exact: the controller reads the true state, at any gyro rate
        return dataclasses.replace(base, gyro_rate_multiple=self.gyro_rate_multiple)

    def check_rate(self, period: float) -> float:
        """The gyro's sample rate [Hz] at a controller ``period`` [s], with the filters checked against it.

        Raises
        ------
        ParameterError
            If a filter frequency is not below the gyro's Nyquist frequency.
        """
        period = as_positive("period", period, "s")
        fs = self.gyro_rate_multiple / period
        for name, f in (("gyro_cutoff", self.gyro_cutoff), ("gyro_notch f0", (self.gyro_notch or (None,))[0])):
            if f is not None and f >= fs / 2:
                raise ParameterError(
                    f"{name} must be below the gyro's Nyquist frequency {fs / 2:g} Hz "
                    f"(controller period {period:g} s, {self.gyro_rate_multiple} samples per period), got {f!r} Hz"
                )
        return fs

    def vector(self, period: float, *, gyro_cutoff: Any = None) -> Any:
        """The runtime vector ``s`` at a controller ``period`` [s], order :data:`SENSOR_VECTOR_LABELS`.

        The filters' coefficients at the gyro's rate ``gyro_rate_multiple / period`` and the
        complementary gain ``T / (tau_cf + T)`` (``T`` the period), computed once per flight (an
        absent filter's entries are those of the identity, ``b0 = 1``, the rest 0).
        ``gyro_cutoff`` (a CasADi symbol, e.g. the tuner's) replaces the chain's cutoff: the
        result is then a CasADi column whose low-pass entries are expressions of it.

        Examples
        --------
        >>> s = SensorChain(gyro_cutoff=30.0).vector(0.001)
        >>> [round(float(v), 6) for v in s[:3]], s[3:6].tolist()
        ([0.00782, -1.734726, 0.766007], [1.0, 0.0, 0.0])
        """
        fs = self.check_rate(period)
        period = float(period)
        lp: tuple[Any, ...] = (1.0, 0.0, 0.0)
        cutoff = self.gyro_cutoff if gyro_cutoff is None else gyro_cutoff
        if gyro_cutoff is not None and not isinstance(gyro_cutoff, (ca.SX, ca.MX)):
            cutoff = as_positive("gyro_cutoff", gyro_cutoff, "Hz")
        if cutoff is not None:
            b0, _, _, a1, a2 = lowpass2_coefficients(cutoff, fs)
            lp = (b0, a1, a2)
        nt: tuple[Any, ...] = (1.0, 0.0, 0.0)
        if self.gyro_notch is not None:
            b0, b1, _, _, a2 = notch_coefficients(self.gyro_notch[0], self.gyro_notch[1], fs)
            nt = (b0, b1, a2)
        values = [*lp, *nt, period / (self.tau_cf + period)]
        if any(isinstance(v, (ca.SX, ca.MX)) for v in values):
            return ca.vertcat(*values)
        return np.array([float(v) for v in values])

    def noise_std(self, period: float) -> np.ndarray:
        """Discrete standard deviation of each white-noise error of ``n`` (:func:`noise_labels`, :attr:`n_noise`
        entries) at the controller ``period``: ``density * sqrt(fs)``, with the gyro's rate
        ``fs = gyro_rate_multiple / period`` for its samples and ``1 / period`` for the others.

        Examples
        --------
        >>> SensorChain(gyro_noise=0.01, accel_noise=0.1, gyro_rate_multiple=4).noise_std(0.01)[[0, 3, 7]].tolist()
        [0.2, 1.0, 0.2]
        """
        fs = 1.0 / as_positive("period", period, "s")
        m = self.gyro_rate_multiple
        gyro = self.gyro_noise * math.sqrt(m * fs)
        rest = np.array([self.accel_noise] * 3 + [self.heading_noise]) * math.sqrt(fs)
        return np.concatenate([[gyro] * 3, rest, [gyro] * (3 * (m - 1))])

    def noise_sequence(self, n_periods: int, period: float, seed: Any) -> np.ndarray:
        """The sensor errors ``n`` of a flight, ``(n_noise, n_periods)``: bias, bias random walk and
        white noise, from the counter-based stream of :mod:`symquad.control.noise_stream` (the one
        the compiled batch draws, so a flight equals its batch flight bit for bit); with several
        gyro samples a period the walk advances per sample (:attr:`walk_chains`).

        Examples
        --------
        >>> e = SensorChain(gyro_bias=(0.01, 0, 0)).noise_sequence(3, 0.005, seed=1)
        >>> e.shape, e[0].tolist()
        ((7, 3), [0.01, 0.01, 0.01])
        """
        from .noise_stream import chain_noise_parameters, flight_noise  # it builds on this module

        n_periods = as_int("n_periods", n_periods, minimum=0)
        period = as_positive("period", period, "s")
        par = chain_noise_parameters(self, period)
        chains = self.walk_chains if self.gyro_rate_multiple > 1 else None
        return np.ascontiguousarray(flight_noise(seed, par, n_periods, walk_chains=chains).T)

    def initial_state(self, layout: SensorLayout | None, x0: Any, f0: Any, period: float) -> np.ndarray:
        """Sensor states at the start: filters at rest at the true rates of ``x0``, the estimate at the
        true angles, the accelerometer's sample ``f0``.

        ``f0`` is the specific force [m/s^2] in the body frame (3), kept as
        :data:`ACCEL_STATE_LABELS` with ``acc_thrust = f0[2]`` and ``acc_e = R(x0) (f0[0], f0[1], 0)``
        (the first sample reads ``f0`` back; at rest it is the loop's fixed point), or the four
        values of :data:`ACCEL_STATE_LABELS` themselves (:func:`symquad.loop.step.accelerometer_state`).
        """
        if layout is None:
            return np.zeros(0)
        x0 = np.asarray(x0, dtype=float).ravel()
        s = self.vector(period)
        parts = []
        if layout.notch:
            co = (s[3], s[4], s[3], s[4], s[5])
            parts += [biquad_rest(x0[9 + i], co) for i in range(3)]
        if layout.lowpass:
            co = (s[0], 2 * s[0], s[0], s[1], s[2])
            parts += [biquad_rest(x0[9 + i], co) for i in range(3)]
        if layout.estimator == "complementary":
            f0 = np.asarray(f0, dtype=float).ravel()
            if f0.size == len(ACCEL_STATE_LABELS):
                acc = as_vector("f0", f0, len(ACCEL_STATE_LABELS), "m/s^2")
            else:
                f0 = as_vector("f0", f0, 3, "m/s^2")
                R = np.array(ca.evalf(rotation_matrix(x0[6], x0[7], x0[8])))
                acc = np.concatenate([[f0[2]], R @ np.array([f0[0], f0[1], 0.0])])
            trig = [math.sin(x0[6]), math.cos(x0[6]), math.sin(x0[7]), math.cos(x0[7])]
            parts += [x0[6:9], np.array(trig), acc]
        return np.concatenate(parts) if parts else np.zeros(0)

    def to_dict(self) -> dict:
        """The chain as plain data (the CLI's ``"sensors"`` object)."""
        d = dataclasses.asdict(self)
        for n in ("gyro_bias", "accel_bias", "gyro_notch"):
            d[n] = None if d[n] is None else list(d[n])
        return d


def sensor_fields() -> tuple[tuple[str, str, str], ...]:
    """``(name, label, unit)`` of each field of :class:`SensorChain`, in declaration order.

    Examples
    --------
    >>> sensor_fields()[1]
    ('gyro_noise', 'gyro noise density', 'rad/s/sqrt(Hz)')
    """
    return tuple((f.name, f.metadata["label"], f.metadata["unit"]) for f in dataclasses.fields(SensorChain))


def sensor_chain_from_table(table: Any, where: str = "[sensors]") -> SensorChain:
    """A :class:`SensorChain` from a ``[sensors]`` table (a dict, e.g. parsed TOML), every field validated.

    Keys are the fields of :class:`SensorChain`; ``gyro_notch`` is ``[f0, Q]``; a key absent keeps
    the default. Unknown keys are refused, naming the table.

    Raises
    ------
    ParameterError
        On an unknown key or a bad value (the field is named).

    Examples
    --------
    >>> sensor_chain_from_table({"gyro_cutoff": 30, "gyro_notch": [80, 5]}).gyro_notch
    (80.0, 5.0)
    >>> sensor_chain_from_table({"cutoff": 30})
    Traceback (most recent call last):
    ...
    symquad.errors.ParameterError: [sensors]: unknown key 'cutoff'; allowed: gyro_rate_multiple, gyro_noise, ...
    """
    if not isinstance(table, dict):
        raise ParameterError(f"{where} must be a table of sensor settings, got {table!r}")
    names = [f.name for f in dataclasses.fields(SensorChain)]
    for key in table:
        if key not in names:
            allowed = ", ".join(names[:2]) + ", ..."
            raise ParameterError(f"{where}: unknown key {key!r}; allowed: {allowed} (all: {', '.join(names)})")
    return SensorChain(**table)


def specific_force(x: Any, xdot: Any, gravity: Any) -> Any:
    """What an accelerometer reads: ``R^T (a - g)`` in the body frame [m/s^2] (zero in free fall).

    ``x`` the plant state (12), ``xdot`` its derivative (the acceleration is ``xdot[3:6]``), inertial
    gravity ``(0, 0, -gravity)``.
    """
    R = rotation_matrix(x[6], x[7], x[8])
    return ca.mtimes(R.T, xdot[3:6] - ca.vertcat(0, 0, -gravity))


def complementary_update(
    ang: Any, gyro: Any, f_body: Any, heading: Any, tau: Any, period: Any, *, gain: Any = None, trig: Any = None
) -> Any:
    """One sample of the complementary filter: the next estimated ``(phi, theta, psi)`` [rad].

    The estimate is propagated by the gyro's Euler rates, ``pred = ang + T W^-1(phi, theta) gyro``,
    and blended towards the measured angles with ``alpha = tau / (tau + T)``:
    ``ang+ = pred + (1 - alpha) (meas - pred)`` (yaw difference wrapped). Roll and pitch come from
    the specific force, ``phi = atan2(fy, fz)``, ``theta = atan2(-fx, sqrt(fy^2 + fz^2))``, yaw from
    the heading sensor. A constant gyro bias ``b`` leaves the steady-state error ``tau b``; the
    measurement passes through the first-order low-pass with pole ``alpha`` (``1 / (tau s + 1)``).
    ``gain`` (``1 - alpha``, the loop's precomputed ``cf_gain``) replaces ``tau``; ``trig``
    (``sin phi, cos phi, sin theta, cos theta`` of ``ang``, kept by the loop) saves computing them.
    The yaw difference is wrapped into ``[-pi, pi)`` by ``d - 2 pi floor(d / (2 pi) + 1/2)`` (no
    trigonometry).

    Examples
    --------
    >>> import casadi as ca
    >>> a = complementary_update(ca.DM.zeros(3), ca.DM.zeros(3), ca.DM([0, 0, 9.81]), 0.2, 1.0, 0.01)
    >>> [round(float(v), 6) for v in ca.vertsplit(a)]
    [0.0, 0.0, 0.00198]
    """
    if trig is None:
        rates = ca.mtimes(euler_rate_matrix_inv(ang[0], ang[1]), gyro)
    else:  # W^-1 of eq. (23) from the kept sines and cosines
        sf, cf, st, ct = trig[0], trig[1], trig[2], trig[3]
        turn = sf * gyro[1] + cf * gyro[2]
        rates = ca.vertcat(gyro[0] + turn * (st / ct), cf * gyro[1] - sf * gyro[2], turn / ct)
    pred = ang + period * rates
    fx, fy, fz = f_body[0], f_body[1], f_body[2]
    meas_phi = ca.atan2(fy, fz)
    meas_theta = ca.atan2(-fx, ca.sqrt(fy**2 + fz**2))
    dpsi = heading - pred[2]
    dpsi = dpsi - _TWO_PI * ca.floor(dpsi * (1 / _TWO_PI) + 0.5)
    innov = ca.vertcat(meas_phi - pred[0], meas_theta - pred[1], dpsi)
    if gain is None:
        gain = period / (tau + period)
    return pred + gain * innov


def filter_states(layout: SensorLayout) -> int:
    """How many of the sensor states are the gyro filters' (the first ones of :meth:`SensorLayout.state_labels`)."""
    return N_BIQUAD_STATES * 3 * (int(layout.notch) + int(layout.lowpass))


def gyro_filters(xf: Any, gyro: Any, s: Any, layout: SensorLayout) -> tuple[Any, Any]:
    """One gyro sample through the notch and the low-pass of ``layout``: ``(rates, xf_next)``.

    ``xf`` the filter states (:func:`filter_states` of them), ``gyro`` the sample (3), ``s`` the
    runtime vector (:data:`SENSOR_VECTOR_LABELS`). Expressions (CasADi).
    """
    k = 0
    nxt = []
    sig = [gyro[i] for i in range(3)]
    for on, co in (
        (layout.notch, (s[3], s[4], s[3], s[4], s[5])),
        (layout.lowpass, (s[0], 2 * s[0], s[0], s[1], s[2])),
    ):
        if not on:
            continue
        for i in range(3):
            sig[i], st = biquad_step(xf[k : k + N_BIQUAD_STATES], sig[i], co)
            nxt.append(st)
            k += N_BIQUAD_STATES
    return ca.vertcat(*sig), (ca.vertcat(*nxt) if nxt else ca.SX(0, 1))


def measure(x: Any, xs: Any, n: Any, s: Any, period: Any, layout: SensorLayout) -> dict[str, Any]:
    """The controller side of the sensor chain at one sample, as expressions.

    Parameters
    ----------
    x : (12,)
        The true plant state at the sample.
    xs : (layout.n_states,)
        The sensor states (:meth:`SensorLayout.state_labels`).
    n : (N_NOISE,) or longer
        The sensor errors of this sample (:data:`NOISE_LABELS`; entries after these, the gyro's
        other samples of the period, are not read here).
    s : (N_S,)
        The runtime sensor vector (:data:`SENSOR_VECTOR_LABELS`, :meth:`SensorChain.vector`).
    period : scalar
        The controller period [s] (the gyro's sample time).
    layout : SensorLayout

    Returns
    -------
    dict
        ``gyro`` (the raw gyro sample, 3), ``rates`` (the filtered body rates, 3), ``angles`` (the
        estimate, or the true angles, 3), ``x_meas`` (``x`` with the angles and rates replaced:
        what the control law reads) and ``xs_filters`` (the filters' and estimate's next states; the
        accelerometer's sample, :data:`ACCEL_STATE_LABELS`, is taken by the loop at the end of the period).
    """
    gyro = x[9:12] + n[0:3]
    k = filter_states(layout)
    rates, filters_next = gyro_filters(xs[:k], gyro, s, layout)
    nxt = [filters_next] if k else []
    if layout.estimator == "complementary":
        n_est = len(ESTIMATE_LABELS)
        acc = xs[k + n_est : k + n_est + len(ACCEL_STATE_LABELS)]
        R = rotation_matrix(x[6], x[7], x[8])  # the plant's own, at the sample: shared with its RK4
        f_body = ca.mtimes(R.T, acc[1:4]) + ca.vertcat(0, 0, acc[0])
        angles = complementary_update(
            xs[k : k + 3], gyro, f_body + n[3:6], x[8] + n[6], None, period, gain=s[6], trig=xs[k + 3 : k + 7]
        )
        # the estimate's sines and cosines, for the next period (the law takes these cosines now)
        nxt += [angles, ca.vertcat(ca.sin(angles[0]), ca.cos(angles[0]), ca.sin(angles[1]), ca.cos(angles[1]))]
    else:
        angles = x[6:9]
    x_meas = ca.vertcat(x[0:6], angles, rates)
    return {"gyro": gyro, "rates": rates, "angles": angles, "x_meas": x_meas, "xs_filters": ca.vertcat(*nxt)}
