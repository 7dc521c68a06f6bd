"""The counter-based noise stream: C and numpy agree bit for bit, standard normal, seeded."""

from __future__ import annotations

import ctypes
import math
import subprocess
from fractions import Fraction

import numpy as np
import pytest
from scipy import stats

from symquad.codegen.generate import DEFAULT_FLAGS, resolve_compiler
from symquad.control import noise_stream as ns
from symquad.control.sensors import SensorChain
from symquad.errors import CodegenError, ParameterError

STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]
_M = (1 << 64) - 1


def _mix_int(z: int) -> int:
    """SplitMix64's finaliser on Python integers (an independent implementation)."""
    z = (z + 0x9E3779B97F4A7C15) & _M
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M
    return z ^ (z >> 31)


def _words(seed: int, k: int, c: int):
    """The 64-bit words of draw c of period k: outputs c, c + 64, ... of SplitMix64 from the period's key."""
    hk = _mix_int(_mix_int(seed) ^ _mix_int(k))
    state = (hk + c * 0x9E3779B97F4A7C15) & _M
    while True:
        yield _mix_int(state)
        state = (state + 64 * 0x9E3779B97F4A7C15) & _M


def _normal_int(seed: int, k: int, c: int) -> float:
    """Marsaglia and Tsang's ziggurat (2000), written out from the paper over the module's tables."""
    w, kt, f, r_tail = ns._W, ns._K, ns._F, ns._R
    words = _words(seed, k, c)
    while True:
        r = next(words)
        layer, sign, a = r % 256, -1.0 if (r >> 8) % 2 else 1.0, (r >> 9) % 2**52
        x = a * w[layer]
        if a < kt[layer]:
            return sign * x
        if layer == 0:  # the tail beyond r_tail
            while True:
                xx = -math.log1p(-(next(words) >> 11) / 2.0**53) / r_tail
                yy = -math.log1p(-(next(words) >> 11) / 2.0**53)
                if 2.0 * yy > xx * xx:
                    return sign * (r_tail + xx)
        y = f[layer] + (f[layer - 1] - f[layer]) * ((next(words) >> 11) / 2.0**53)
        if y < math.exp(-0.5 * x * x):
            return sign * x


_DRIVER = r"""
#include <math.h>
%s
void draws(unsigned long long seed, long long n, int nc, double* out) {
  long long k;
  int c;
  unsigned long long key = symquad_mix64(seed);
  for (k = 0; k < n; ++k)
    for (c = 0; c < nc; ++c) out[k * nc + c] = symquad_normal(key, k, c);
}
"""


@pytest.fixture(scope="module")
def c_draws(tmp_path_factory):
    """``draws(seed, n, nc, out)`` compiled from :data:`C_SOURCE` with symquad's flags and all warnings as errors."""
    try:
        cc = resolve_compiler()[0]
    except CodegenError as exc:  # pragma: no cover - every test machine has cc
        pytest.fail(f"no C compiler: {exc}")
    folder = tmp_path_factory.mktemp("noise")
    (folder / "draws.c").write_text(_DRIVER % ns.C_SOURCE)
    cmd = [cc, *STRICT, *DEFAULT_FLAGS, "draws.c", "-o", "libdraws.so", "-lm"]
    proc = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lib = ctypes.CDLL(str(folder / "libdraws.so"))
    lib.draws.argtypes = [ctypes.c_ulonglong, ctypes.c_longlong, ctypes.c_int, ctypes.c_void_p]

    def run(seed: int, n: int, nc: int) -> np.ndarray:
        out = np.empty((n, nc))
        lib.draws(seed, n, nc, out.ctypes.data)
        return out

    return run


def test_mix64_is_splitmix64():
    # SplitMix64 from state 0 (Vigna's reference splitmix64.c): its first two outputs
    assert int(ns.mix64(np.uint64(0))) == 0xE220A8397B1DCDAF
    assert int(ns.mix64(np.uint64(0x9E3779B97F4A7C15))) == 0x6E789E6AA1B965F4
    z = np.array([1, 2**63, _M, 12345678901234567], dtype=np.uint64)
    assert ns.mix64(z).tolist() == [_mix_int(int(v)) for v in z]


def test_numpy_stream_equals_an_independent_python_implementation():
    n, nc = 4000, 10  # 40000 draws: some 400 through the wedges, about 10 through the tail
    k, c = np.meshgrid(np.arange(n), np.arange(nc), indexing="ij")
    z = ns.normal(2026, k, c)
    want = np.array([[_normal_int(2026, kk, cc) for cc in range(nc)] for kk in range(n)])
    assert z.view(np.uint64).tolist() == want.view(np.uint64).tolist()
    assert np.count_nonzero(np.abs(z) > ns._R) >= 3  # the tail was drawn and agrees too


def test_the_ziggurat_tables_are_layers_of_equal_area():
    mpmath = pytest.importorskip("mpmath")
    mpmath.mp.dps = 40
    x, f, v, r = ns._X, ns._F, ns._V, ns._R
    assert len(x) == ns.ZIGGURAT_LAYERS and x[0] == 0.0 and x[-1] == r
    # the base strip: the rectangle r f(r) and the tail beyond r, in exact arithmetic
    g = lambda t: mpmath.exp(-(mpmath.mpf(t) ** 2) / 2)  # noqa: E731
    base = mpmath.mpf(r) * g(r) + mpmath.quad(g, [r, mpmath.inf])
    areas = [base] + [mpmath.mpf(x[i]) * (mpmath.mpf(f[i - 1]) - mpmath.mpf(f[i])) for i in range(1, len(x))]
    assert max(abs(a / v - 1) for a in areas) < 1e-12  # the top layer closes at x = 0 too
    assert all(f[i] == math.exp(-0.5 * x[i] * x[i]) for i in range(1, len(x))) and f[0] == 1.0
    # k_i is the exact threshold: a < k_i if and only if a w_i < x_(i-1) (the layer above's width; the base: r)
    widths = [r] + x[:-1]
    for i in (0, 1, 2, 100, 255):
        ki, wi = ns._K[i], Fraction(ns._W[i])
        assert ki == 0 or (ki - 1) * wi < Fraction(widths[i])
        assert ki * wi >= Fraction(widths[i])


@pytest.mark.parametrize("seed", [0, 1, 2**64 - 1, 9_876_543_210])
def test_c_and_numpy_streams_agree_bit_for_bit(c_draws, seed):
    n, nc = 600, 14  # 8400 draws per seed
    k, c = np.meshgrid(np.arange(n), np.arange(nc), indexing="ij")
    z_np = ns.normal(seed, k, c)
    z_c = c_draws(seed, n, nc)
    assert z_c.view(np.uint64).tolist() == z_np.view(np.uint64).tolist()


def test_a_million_draws_agree_bit_for_bit_through_every_fallback(c_draws):
    n, nc = 100_000, 10
    z_c = c_draws(77, n, nc)
    z_np = ns.normal(77, np.arange(n)[:, None], np.arange(nc)[None, :])
    assert np.array_equal(z_c.view(np.uint64), z_np.view(np.uint64))
    assert np.count_nonzero(np.abs(z_np) > ns._R) > 100  # some 260 tail draws among them


def _million(seed: int) -> np.ndarray:
    return ns.normal(seed, np.arange(100_000)[:, None], np.arange(10)[None, :])


def test_the_stream_is_standard_normal():
    z = _million(11).ravel()
    n = z.size
    # Kolmogorov-Smirnov against N(0, 1): D below the 1 % critical value 1.628 / sqrt(n)
    assert stats.kstest(z, "norm").statistic < 1.628 / math.sqrt(n)
    # the moments within 4 standard errors: E z^p and Var z^p = E z^2p - (E z^p)^2 of N(0, 1)
    for p, mean, var in ((1, 0.0, 1.0), (2, 1.0, 2.0), (3, 0.0, 15.0), (4, 3.0, 96.0)):
        assert abs(np.mean(z**p) - mean) < 4 * math.sqrt(var / n), p
    # the tail beyond the ziggurat's base, P(|z| > R) = erfc(R / sqrt 2), within 4 binomial sigmas
    p_tail = math.erfc(ns._R / math.sqrt(2))
    assert abs(np.count_nonzero(np.abs(z) > ns._R) - n * p_tail) < 4 * math.sqrt(n * p_tail)
    # 200 bins of equal probability: chi-square below its 0.1 % critical value
    edges = stats.norm.ppf(np.linspace(0, 1, 201))
    counts = np.histogram(z, edges)[0]
    assert stats.chisquare(counts).statistic < stats.chi2.ppf(0.999, 199)


def test_the_flights_of_a_batch_are_each_standard_normal():
    # 40 flights' 25000 draws each: their Kolmogorov-Smirnov p-values are uniform (a second-level test)
    seeds = ns.flight_seeds(2026, 40)
    z = ns.normal(seeds[:, None, None], np.arange(2500)[None, :, None], np.arange(10)[None, None, :])
    p = [stats.kstest(row, "norm").pvalue for row in z.reshape(40, -1)]
    assert stats.kstest(p, "uniform").statistic < 1.628 / math.sqrt(len(p))


def test_the_fast_path_takes_the_share_the_tables_predict():
    z = _million(5)
    hk = ns.mix64(ns.mix64(np.uint64(5)) ^ ns.mix64(np.arange(100_000, dtype=np.uint64)))[:, None]
    with np.errstate(over="ignore"):
        r = ns.mix64(hk + np.arange(10, dtype=np.uint64)[None, :] * np.uint64(0x9E3779B97F4A7C15))
    i = (r & np.uint64(255)).astype(int)
    fast = ((r >> np.uint64(9)) & np.uint64(2**52 - 1)) < ns._K_ARR[i]
    p_fast = sum(k / 2**52 for k in ns._K) / ns.ZIGGURAT_LAYERS
    assert 0.98 < p_fast < 0.995
    assert abs(fast.mean() - p_fast) < 4 * math.sqrt(p_fast * (1 - p_fast) / fast.size)
    # and there the draw is the sign times a w_i (a the 52 bits above the sign bit 8)
    a = ((r[fast] >> np.uint64(9)) & np.uint64(2**52 - 1)).astype(float)
    sign = np.where((r[fast] >> np.uint64(8)) & np.uint64(1), -1.0, 1.0)
    assert np.array_equal(z[fast], sign * (a * ns._W_ARR[i[fast]]))


def test_draws_are_uncorrelated_across_periods_channels_and_seeds():
    grid = _million(11)
    n = grid.shape[0]
    for a, b in ((grid[:-1, 0], grid[1:, 0]), (grid[:, 0], grid[:, 1]), (grid[:, 1], grid[:, 9])):
        assert abs(np.corrcoef(a, b)[0, 1]) < 4 / math.sqrt(n)
        assert abs(np.corrcoef(a**2, b**2)[0, 1]) < 4 / math.sqrt(n)  # independent, not only uncorrelated
    other = _million(12)
    assert abs(np.corrcoef(grid.ravel(), other.ravel())[0, 1]) < 4 / math.sqrt(grid.size)


def test_a_draw_is_a_function_of_seed_period_and_index_alone():
    grid = ns.normal(3, np.arange(300)[:, None], np.arange(64)[None, :])
    rng = np.random.default_rng(0)
    k, c = rng.integers(0, 300, 500), rng.integers(0, 64, 500)
    assert np.array_equal(ns.normal(3, k, c), grid[k, c])  # any order, any subset
    assert all(ns.normal(3, int(kk), int(cc)) == grid[kk, cc] for kk, cc in zip(k[:20], c[:20]))
    seeds = ns.flight_seeds(9, 4)
    both = ns.normal(seeds[:, None], np.arange(50)[None, :], 2)
    assert all(np.array_equal(both[i], ns.normal(seeds[i], np.arange(50), 2)) for i in range(4))


def test_different_seeds_give_different_streams():
    k = np.arange(5000)
    a, b = ns.normal(1, k, 0), ns.normal(2, k, 0)
    assert not np.any(a == b)
    assert abs(np.corrcoef(a, b)[0, 1]) < 4 / math.sqrt(k.size)
    seeds = ns.flight_seeds(1, 1000)
    assert len(set(seeds.tolist())) == 1000
    assert not np.array_equal(ns.flight_seeds(1, 3), ns.flight_seeds(2, 3))
    assert np.array_equal(ns.flight_seeds(1, 5)[:3], ns.flight_seeds(1, 3))  # a flight's seed is its index's


def test_flight_noise_is_bias_white_noise_and_random_walk():
    n = 20000
    e = ns.flight_noise(5, [0.3, -0.2, 2.0, 0.0, 0.0, 0.01], n)  # ch 0: bias + white, ch 1: bias + walk
    assert abs(e[:, 0].mean() - 0.3) < 4 * 2.0 / math.sqrt(n)
    assert abs(e[:, 0].std() - 2.0) < 4 * 2.0 / math.sqrt(2 * n)
    steps = np.diff(e[:, 1] - (-0.2))
    assert abs(steps.std() - 0.01) < 4 * 0.01 / math.sqrt(2 * n)  # walk increments of std 0.01
    assert abs(np.corrcoef(steps[:-1], steps[1:])[0, 1]) < 4 / math.sqrt(n)
    assert np.array_equal(ns.flight_noise(5, [0.5, 0.0, 0.0], 3), np.full((3, 1), 0.5))


def test_chain_noise_parameters_scale_with_the_sample_rate():
    chain = SensorChain(gyro_noise=0.004, gyro_bias=(0.01, 0.02, 0.03), gyro_bias_walk=1e-4, accel_noise=0.05)
    for period in (0.001, 0.004):
        bias, white, walk = np.split(ns.chain_noise_parameters(chain, period), 3)
        fs = 1 / period
        assert np.allclose(bias, [0.01, 0.02, 0.03, 0, 0, 0, 0])
        assert np.allclose(white, [0.004 * math.sqrt(fs)] * 3 + [0.05 * math.sqrt(fs)] * 3 + [0])
        assert np.allclose(walk, [1e-4 * math.sqrt(1 / fs)] * 3 + [0] * 4)


def test_bad_arguments_are_refused():
    with pytest.raises(ParameterError, match="seed must be integers"):
        ns.flight_seeds(-1, 3)
    with pytest.raises(ParameterError, match="seed must be integers"):
        ns.flight_noise(1.5, [0, 1, 0], 2)
    with pytest.raises(ParameterError, match="noise parameters must be"):
        ns.flight_noise(1, [0, 1], 2)
    with pytest.raises(ParameterError, match="channels in"):
        ns.normal(1, 0, 64)
    with pytest.raises(ParameterError, match="sensors must be a SensorChain"):
        ns.chain_noise_parameters(None, 0.01)
