"""A counter-based standard-normal stream: the sensor noise of a flight, the same in C and in numpy.

A draw is a pure function of ``(flight seed, period k, draw c)``, so a flight's noise does not
depend on which thread runs it, on the order the flights run in or on how many there are: a batch
of flights equals its single flights bit for bit. The generator is defined once here, as numpy
(:func:`normal`, :func:`flight_noise`) and as C text (:data:`C_SOURCE`, pasted into the generated
batch driver by :mod:`symquad.codegen.batch_loop`):

* the hash is SplitMix64 (Steele, Lea and Flood 2014; ``mix(z)`` is its step and finaliser,
  ``z + 0x9E3779B97F4A7C15`` mixed), keyed by the seed: the period's key
  ``h_k = mix(mix(seed) ^ mix(k))``, and the 64-bit words of draw ``c < 64`` are
  ``r_j = mix(h_k + (c + 64 j) * 0x9E3779B97F4A7C15)`` for ``j = 0, 1, ...`` (the SplitMix64
  stream of state ``h_k``, its outputs ``c``, ``c + 64``, ... for draw ``c``; nearly every draw
  uses ``r_0`` only);
* the draw is Marsaglia and Tsang's ziggurat (2000) with 256 layers of equal area ``v``
  (widths ``0 = x_0 < x_1 < ... < x_255 = R``; layer ``i >= 1`` spans ``[0, x_i]`` between the
  heights ``f_i`` and ``f_(i-1)``, layer 0 is the base strip of width ``v / f(R)`` with the tail
  beyond ``R``): of ``r = r_0``, the layer ``i = r & 255``, the sign ``(r >> 8) & 1`` and the
  52-bit integer ``a = (r >> 9) & (2^52 - 1)`` give ``x = a w_i`` (``w_i`` the layer's width
  times ``2^-52``); ``x`` is returned (with its sign) when ``a < k_i``, i.e. exactly when
  ``a w_i < x_(i-1)`` (in the base strip ``< R``) in real arithmetic: about 98.5 % of draws, at
  the cost of one hash, a multiplication and a comparison;
* otherwise (the rare fallbacks, exact): in layer 0 (the base strip with the tail beyond
  ``R = x_255``) Marsaglia's tail method, ``xx = -log1p(-u) / R``, ``yy = -log1p(-u')`` from the
  next words until ``yy + yy > xx^2``, then ``R + xx`` with the sign; in a layer ``i >= 1`` the wedge test
  ``(f_(i-1) - f_i) u + f_i < exp(-x^2 / 2)`` with the next word's ``u``, and a rejected draw
  starts again from the next word. ``u = (r_j >> 11) 2^-53``, ``f_i = exp(-x_i^2 / 2)``.

The tables (:data:`ZIGGURAT_LAYERS` layers: ``w``, ``k`` and ``f``) are computed once, here, in
double precision, and written into :data:`C_SOURCE` as exact hexadecimal constants, so both
sides read the same numbers; the layers' areas agree with ``v`` to 1.4e-13 relative (``R`` is
solved so that the top layer closes at ``x = 0``; the test suite checks the areas in 40-digit
arithmetic), which is the generator's only departure from the normal distribution besides the
52-bit resolution of its uniforms. The integer steps and the one multiplication of the
fast path are exact or correctly rounded in both languages; the fallbacks' ``log1p`` and ``exp``
are the C library's in both (the numpy side calls :func:`math.log1p` and :func:`math.exp` on the
few draws that need them). The generated C must be compiled without ``-ffast-math`` (symquad's
default flags; the fallback keeps its products apart from its sums, so no fused multiply-add).

The sensor errors of a period are ``n_k = bias + white * z(k, c) + w_k`` with the random walk
``w_k = w_(k-1) + walk * z(k, n_ch + c)``, ``w_(-1) = 0``; for the sensor chain
:func:`chain_noise_parameters` gives ``white = density sqrt(fs)`` and
``walk = density sqrt(1 / fs)`` per channel of :func:`~symquad.control.sensors.noise_labels`.
Channels may share one walk (``walk_chains``: the gyro's samples inside a period, in time order):
along a chain ``c_0 < c_1 < ...`` the walk advances channel by channel, ``w(k, c_0) = w(k - 1, c_last)
+ walk z(k, n_ch + c_0)`` and ``w(k, c_j) = w(k, c_(j-1)) + walk z(k, n_ch + c_j)`` (in the C a
channel's walk slot continues from its predecessor's, the channels in index order).
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction
from typing import Any

import numpy as np

from .._checks import as_int, as_positive
from ..errors import ParameterError
from .sensors import N_NOISE, SensorChain

__all__ = [
    "C_SOURCE",
    "MAX_CHANNELS",
    "ZIGGURAT_LAYERS",
    "mix64",
    "flight_seeds",
    "sample_seeds",
    "normal",
    "flight_noise",
    "chain_noise_parameters",
    "walk_links",
    "as_seeds",
]

#: Draws a period may have (white and walk draws each use one: ``2 n_ch <= MAX_CHANNELS``).
MAX_CHANNELS = 64
#: Layers of the ziggurat (the low 8 bits of a draw's word choose one).
ZIGGURAT_LAYERS = 256
_M64 = (1 << 64) - 1
_M52 = (1 << 52) - 1
_GOLDEN_INT = 0x9E3779B97F4A7C15
_GOLDEN = np.uint64(_GOLDEN_INT)
_C1, _C2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_2M53 = 2.0**-53


def _ziggurat_tables(n: int = ZIGGURAT_LAYERS) -> tuple[float, float, list[float], list[float], list[int], list[float]]:
    """``(R, v, x, w, k, f)`` of Marsaglia and Tsang's ziggurat of the density ``exp(-x^2 / 2)``
    with ``n`` layers: ``R`` (solved by bisection) closes the top layer at ``x = 0``."""

    def f(x: float) -> float:
        return math.exp(-0.5 * x * x)

    def area(r: float) -> float:  # the base strip: r f(r) and the tail beyond r
        return r * f(r) + math.sqrt(math.pi / 2) * math.erfc(r / math.sqrt(2.0))

    def widths(r: float) -> tuple[list[float], float]:
        """x_1 .. x_(n-1) = r from the top (x_0 = 0), and the top layer's excess f(x_1) + v / x_1 - 1."""
        v, x, out = area(r), r, [r]
        for _ in range(n - 2):
            y = f(x) + v / x
            if y >= 1.0:
                return out, 1.0  # r too small: the layers reach the top before layer 1
            x = math.sqrt(-2.0 * math.log(y))
            out.append(x)
        return out[::-1], f(x) + v / x - 1.0

    lo, hi = 3.0, 4.5
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if widths(mid)[1] > 0 else (lo, mid)
    r = lo
    v = area(r)
    xs = [0.0, *widths(r)[0]]  # x_0 = 0 (the top), ..., x_(n-1) = r
    base = v / f(r)  # the base strip's width (its area v: the rectangle r f(r) and the tail)
    scale = 2.0**-52
    w = [base * scale] + [x * scale for x in xs[1:]]
    # k_i = ceil(2^52 x_(i-1) / x_i): a < k_i exactly when a w_i < x_(i-1) (the layer below's width)
    k = [math.ceil(Fraction(2**52) * Fraction(r) / Fraction(base))]
    k += [math.ceil(Fraction(2**52) * Fraction(xs[i - 1]) / Fraction(xs[i])) for i in range(1, n)]
    fs = [1.0] + [f(x) for x in xs[1:]]
    return r, v, xs, w, k, fs


_R, _V, _X, _W, _K, _F = _ziggurat_tables()
_W_ARR, _K_ARR = np.array(_W), np.array(_K, dtype=np.uint64)


def _c_table(ctype: str, name: str, values: list, fmt) -> str:
    rows = [", ".join(fmt(v) for v in values[i : i + 4]) for i in range(0, len(values), 4)]
    return f"static const {ctype} {name}[{len(values)}] = {{\n  " + ",\n  ".join(rows) + "};\n"


_C_TEMPLATE = r"""
static unsigned long long symquad_mix64(unsigned long long z) {
  z += 0x9E3779B97F4A7C15ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

/* Marsaglia and Tsang's ziggurat, 256 layers (symquad.control.noise_stream) */
#define SYMQUAD_ZIG_R @R@
@TABLES@
/* the key of period k of a flight (key = symquad_mix64(seed)) */
static inline unsigned long long symquad_period_key(unsigned long long key, long long k) {
  return symquad_mix64(key ^ symquad_mix64((unsigned long long) k));
}

/* word j of draw c < 64 of the period whose key is hk: output c + 64 j of the SplitMix64 stream of hk */
static inline unsigned long long symquad_word(unsigned long long hk, int c, unsigned long long j) {
  return symquad_mix64(hk + ((unsigned long long) c + 64ULL * j) * 0x9E3779B97F4A7C15ULL);
}

static inline double symquad_uniform(unsigned long long r) { return (double) (long long) (r >> 11) * 0x1.0p-53; }

#if defined(__GNUC__)
#define SYMQUAD_COLD __attribute__((noinline, cold))
#else
#define SYMQUAD_COLD
#endif

/* the rare fallbacks of draw c, whose first word r was not accepted at once: the tail and the wedges
   (kept out of line, so that the fast path stays a few instructions) */
SYMQUAD_COLD static double symquad_normal_slow(unsigned long long hk, int c, unsigned long long r) {
  volatile double t;
  double x, xx, yy;
  unsigned long long a, j = 1;
  int i;
  for (;;) {
    i = (int) (r & 255ULL);
    a = (r >> 9) & 0xFFFFFFFFFFFFFULL;
    x = (double) (long long) a * symquad_zig_w[i];
    if (r & 256ULL) x = -x;
    if (a < symquad_zig_k[i]) return x;
    if (i == 0) {
      for (;;) {
        xx = -log1p(-symquad_uniform(symquad_word(hk, c, j++))) / SYMQUAD_ZIG_R;
        yy = -log1p(-symquad_uniform(symquad_word(hk, c, j++)));
        t = xx * xx;
        if (yy + yy > t) return (r & 256ULL) ? -(SYMQUAD_ZIG_R + xx) : SYMQUAD_ZIG_R + xx;
      }
    }
    t = (symquad_zig_f[i - 1] - symquad_zig_f[i]) * symquad_uniform(symquad_word(hk, c, j++));
    if (t + symquad_zig_f[i] < exp(-0.5 * x * x)) return x;
    r = symquad_word(hk, c, j++);
  }
}

/* the standard normal draw c < 64 of the period whose key is hk */
static inline double symquad_normal_at(unsigned long long hk, int c) {
  unsigned long long r = symquad_word(hk, c, 0ULL);
  int i = (int) (r & 255ULL);
  unsigned long long a = (r >> 9) & 0xFFFFFFFFFFFFFULL;
  double x = (double) (long long) a * symquad_zig_w[i];
  if (a < symquad_zig_k[i]) return (r & 256ULL) ? -x : x;
  return symquad_normal_slow(hk, c, r);
}

/* the standard normal draw c < 64 of (key = symquad_mix64(seed), period k) */
static inline double symquad_normal(unsigned long long key, long long k, int c) {
  return symquad_normal_at(symquad_period_key(key, k), c);
}
"""

#: The generator in C99 (static functions ``symquad_mix64``, ``symquad_period_key``,
#: ``symquad_normal_at(period key, c)`` and ``symquad_normal(key, k, c)``, and the ziggurat's
#: tables), for a driver.
C_SOURCE = _C_TEMPLATE.replace("@R@", _R.hex()).replace(
    "@TABLES@",
    _c_table("double", "symquad_zig_w", _W, float.hex)
    + _c_table("unsigned long long", "symquad_zig_k", _K, lambda v: f"{v}ULL")
    + _c_table("double", "symquad_zig_f", _F, float.hex),
)


def mix64(z: Any) -> np.ndarray:
    """SplitMix64's step and finaliser of unsigned 64-bit integers (arrays of ``uint64``; wraps modulo 2^64).

    Examples
    --------
    >>> hex(int(mix64(np.uint64(0))))                # SplitMix64's first output from state 0
    '0xe220a8397b1dcdaf'
    """
    z = np.asarray(z, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = z + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _C1
        z = (z ^ (z >> np.uint64(27))) * _C2
    return z ^ (z >> np.uint64(31))


def as_seeds(name: str, seed: Any, n: int | None = None) -> np.ndarray:
    """Seeds as ``uint64``: a non-negative integer below 2^64, or (with ``n``) ``n`` of them.

    Raises
    ------
    ParameterError
        On a negative, too large, non-integer seed or a wrong count.
    """
    values = np.atleast_1d(np.asarray(seed, dtype=object))
    if values.ndim != 1 or (n is not None and len(values) != n):
        raise ParameterError(f"{name} must be one integer seed per flight ({n}), got shape {values.shape}")
    out = []
    for v in values:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or not 0 <= int(v) <= _M64:
            raise ParameterError(f"{name} must be integers in [0, 2^64), got {v!r}")
        out.append(int(v))
    return np.array(out, dtype=np.uint64)


def flight_seeds(seed: Any, n: int) -> np.ndarray:
    """The seeds of ``n`` flights of a batch seeded with ``seed``: ``mix(mix(seed) + i)``.

    Examples
    --------
    >>> s = flight_seeds(7, 3)
    >>> s.dtype.name, len(set(s.tolist()))
    ('uint64', 3)
    """
    n = as_int("n", n, minimum=0)
    key = mix64(as_seeds("seed", seed)[0])
    with np.errstate(over="ignore"):
        return mix64(key + np.arange(n, dtype=np.uint64))


def sample_seeds(seed: Any, index: Any) -> np.ndarray:
    """The seeds of flights ``index`` (integers >= 0) of a batch or study seeded with ``seed``:
    ``flight_seeds(seed, n)[index]`` without the others.

    Examples
    --------
    >>> bool(np.array_equal(sample_seeds(7, [2, 0]), flight_seeds(7, 3)[[2, 0]]))
    True
    """
    idx = np.asarray(index)
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer) or np.any(idx < 0):
        raise ParameterError(f"index must be flight indices (integers >= 0), got {index!r}")
    key = mix64(as_seeds("seed", seed)[0])
    with np.errstate(over="ignore"):
        return mix64(key + idx.astype(np.uint64))


def _mix_int(z: int) -> int:
    """:func:`mix64` of one Python integer (the fallbacks' scalar hash)."""
    z = (z + _GOLDEN_INT) & _M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return z ^ (z >> 31)


def _slow(hk: int, c: int, r: int) -> float:
    """The fallbacks of draw ``c`` of the period keyed ``hk`` whose first word ``r`` was not accepted at
    once: :data:`C_SOURCE`'s ``symquad_normal_slow``, step for step."""

    def uniform(j: int) -> float:
        return (_mix_int((hk + (c + MAX_CHANNELS * j) * _GOLDEN_INT) & _M64) >> 11) * _2M53

    j = 1
    while True:
        i, a, neg = r & 255, (r >> 9) & _M52, bool(r & 256)
        x = float(a) * _W[i]
        if neg:
            x = -x
        if a < _K[i]:
            return x
        if i == 0:
            while True:
                xx = -math.log1p(-uniform(j)) / _R
                yy = -math.log1p(-uniform(j + 1))
                j += 2
                if yy + yy > xx * xx:
                    return -(_R + xx) if neg else _R + xx
        u = uniform(j)
        j += 1
        if (_F[i - 1] - _F[i]) * u + _F[i] < math.exp(-0.5 * x * x):
            return x
        r = _mix_int((hk + (c + MAX_CHANNELS * j) * _GOLDEN_INT) & _M64)
        j += 1


def normal(seed: Any, k: Any, c: Any) -> np.ndarray:
    """The standard normal draws of ``(seed, period k, draw c)``, broadcast; exactly :data:`C_SOURCE`'s.

    The ziggurat's fast path is vectorised; the draws that need a fallback (about 1 %) are
    finished one by one.

    Examples
    --------
    >>> z = normal(1, np.arange(4), 0)
    >>> z.shape, bool(np.all(z == normal(1, np.arange(4), 0)))   # a function of its arguments
    ((4,), True)
    """
    seeds, ks, cs = np.broadcast_arrays(
        np.asarray(seed, dtype=np.uint64), np.asarray(k, dtype=np.int64), np.asarray(c, dtype=np.int64)
    )
    if np.any(ks < 0) or np.any(cs < 0) or np.any(cs >= MAX_CHANNELS):
        raise ParameterError(f"periods must be >= 0 and channels in [0, {MAX_CHANNELS}), got k, c = {k!r}, {c!r}")
    with np.errstate(over="ignore"):
        hk = mix64(mix64(seeds) ^ mix64(ks.astype(np.uint64)))
        r = mix64(hk + cs.astype(np.uint64) * _GOLDEN)
    i = (r & np.uint64(255)).astype(np.intp)
    a = (r >> np.uint64(9)) & np.uint64(_M52)
    x = a.astype(np.float64) * _W_ARR[i]
    z = np.where((r & np.uint64(256)) != 0, -x, x)
    slow = ~(a < _K_ARR[i])
    if slow.any():
        z[slow] = [_slow(int(h), int(cc), int(rr)) for h, cc, rr in zip(hk[slow], cs[slow], r[slow])]
    return z


def _check_parameters(params: Any) -> np.ndarray:
    par = np.asarray(params, dtype=float)
    if par.ndim != 1 or par.size % 3 or not 0 < par.size // 3 <= MAX_CHANNELS // 2:
        raise ParameterError(
            f"noise parameters must be (bias, white, walk) of n channels, 3 n entries with "
            f"1 <= n <= {MAX_CHANNELS // 2}, got shape {par.shape}"
        )
    if not np.all(np.isfinite(par)):
        raise ParameterError("noise parameters must be finite")
    return par


def walk_links(walk_chains: Any, n_ch: int) -> np.ndarray | None:
    """Channel ``c``'s walk continues from channel ``links[c]``'s (``c`` itself: its own walk), for
    ``walk_chains`` (disjoint, strictly increasing tuples of channels below ``n_ch``); None when every
    channel has its own walk.

    Raises
    ------
    ParameterError
        On a chain that is not increasing, out of range or overlapping another.

    Examples
    --------
    >>> walk_links([(0, 3, 5)], 6).tolist()
    [5, 1, 2, 0, 4, 3]
    """
    if walk_chains is None:
        return None
    links = np.arange(n_ch)
    seen: set[int] = set()
    for chain in walk_chains:
        ch = [as_int("walk_chains channel", c, minimum=0, maximum=n_ch - 1) for c in chain]
        if not ch or any(b <= a for a, b in itertools.pairwise(ch)) or seen & set(ch):
            raise ParameterError(
                f"walk_chains must be disjoint, strictly increasing channel tuples below {n_ch}, got {walk_chains!r}"
            )
        seen |= set(ch)
        for j, c in enumerate(ch):
            links[c] = ch[j - 1]
    return None if np.array_equal(links, np.arange(n_ch)) else links


def _check_chained(par: np.ndarray, links: np.ndarray) -> None:
    """A shared walk's channels all draw (walk coefficient nonzero) or none does."""
    walk = par[2 * len(links) :]
    if np.any((walk != 0) != (walk[links] != 0)):
        raise ParameterError("channels sharing a random walk (walk_chains) must all have a walk or none")


def flight_noise(seed: Any, params: Any, n_periods: int, *, walk_chains: Any = None) -> np.ndarray:
    """The errors ``n_k`` of one flight, ``(n_periods, n_ch)``, for periods ``k = 0 .. n_periods - 1``.

    Parameters
    ----------
    seed : int
        The flight's seed (e.g. one of :func:`flight_seeds`).
    params : array_like (3 n_ch,)
        ``bias``, ``white`` (standard deviation per period) and ``walk`` (standard deviation of
        the random walk's increment per period) of each channel.
    n_periods : int
    walk_chains : sequence of tuples of int, optional
        Channels sharing one random walk that advances along each tuple, in its order, every
        period (:func:`walk_links`); None: each channel its own walk.

    Examples
    --------
    >>> e = flight_noise(3, [0.5, 0.0, 0.0], 2)                     # a bias only
    >>> e.tolist()
    [[0.5], [0.5]]
    >>> w = flight_noise(3, [0, 0, 0, 0, 1, 1], 2, walk_chains=[(0, 1)])   # one walk, two samples a period
    >>> bool(np.isclose(w[1, 0] - w[0, 1], normal(3, 1, 2)))   # period 1's first step continues period 0's last
    True
    """
    par = _check_parameters(params)
    n_periods = as_int("n_periods", n_periods, minimum=0)
    n_ch = par.size // 3
    links = walk_links(walk_chains, n_ch)
    if links is not None:
        _check_chained(par, links)
    bias, white, walk = par[:n_ch] + 0.0, par[n_ch : 2 * n_ch], par[2 * n_ch :]
    k = np.arange(n_periods)[:, None]
    ch = np.arange(n_ch)[None, :]
    seed_ = as_seeds("seed", seed)[0]
    out = np.repeat(bias[None, :], n_periods, axis=0)
    on_w, on_r = white != 0, walk != 0  # a channel whose coefficient is zero draws nothing (as the C)
    if on_w.any():
        out[:, on_w] = out[:, on_w] + white[on_w] * normal(seed_, k, ch[:, on_w])
    if links is None:
        if on_r.any():
            out[:, on_r] = out[:, on_r] + np.cumsum(walk[on_r] * normal(seed_, k, n_ch + ch[:, on_r]), axis=0)
        return out
    steps = walk * normal(seed_, k, n_ch + ch)  # (n_periods, n_ch): the increments (zero where no walk)
    own = np.flatnonzero(on_r & (links == np.arange(n_ch)))
    if own.size:
        out[:, own] = out[:, own] + np.cumsum(steps[:, own], axis=0)
    done = set(own.tolist())
    for c0 in range(n_ch):  # each shared walk: its channels in time order, summed in that order
        if not on_r[c0] or c0 in done:
            continue
        chain = _chain_of(links, c0)
        done |= set(chain)
        order = np.array(chain)
        seq = np.cumsum(steps[:, order].ravel()).reshape(n_periods, len(order))
        out[:, order] = out[:, order] + seq
    return out


def _chain_of(links: np.ndarray, c: int) -> list[int]:
    """The channels of the walk through ``c``, in time order (increasing)."""
    chain, j = [c], int(links[c])
    while j != c:
        chain.append(j)
        j = int(links[j])
    return sorted(chain)


def chain_noise_parameters(chain: SensorChain, period: float) -> np.ndarray:
    """``(bias, white, walk)`` of the channels of ``n`` (:func:`~symquad.control.sensors.noise_labels`,
    ``chain.n_noise`` of them) at the controller ``period``: white ``density sqrt(fs)``, walk
    ``density sqrt(1 / fs)`` (gyro), ``fs`` the gyro's rate for its samples (each with the bias).
    With several gyro samples a period their walks are shared (``chain.walk_chains``).

    Examples
    --------
    >>> p = chain_noise_parameters(SensorChain(gyro_noise=0.01, gyro_bias_walk=0.001), 0.01)
    >>> p.shape, round(float(p[7]), 6), round(float(p[14]), 6)
    ((21,), 0.1, 0.0001)
    """
    if not isinstance(chain, SensorChain):
        raise ParameterError(f"sensors must be a SensorChain, got {type(chain).__name__}")
    period = as_positive("period", period, "s")
    m = chain.gyro_rate_multiple
    extra = 3 * (m - 1)  # the gyro's samples 1 .. M-1 inside the period
    bias = np.array([*chain.gyro_bias, *chain.accel_bias, 0.0, *(chain.gyro_bias * (m - 1))])
    step = chain.gyro_bias_walk * math.sqrt(period if m == 1 else period / m)
    walk = np.array([step] * 3 + [0.0] * (N_NOISE - 3) + [step] * extra)
    return np.concatenate([bias, chain.noise_std(period), walk])
