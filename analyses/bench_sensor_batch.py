"""Instructions per step of a batch flight with the full sensor chain against today's loop (callgrind).

Issue 21's target: a flight with the full chain (notch, low-pass, complementary estimator and
noise drawn in the driver on every channel) costs at most 1.3x the instructions per step of the
idealised loop's batch kernel. Counted by ``valgrind --tool=callgrind`` (repeatable on a busy
machine) as ``(count(2 n) - count(n)) / n`` of one flight through the generated batch driver
(``analyses/_instructions.py``'s method, with a counter that passes the noise arguments), at a
1 ms controller period:

* ``plain``: today's loop (no chain), the Monte Carlo kernel;
* ``chain, no noise``: notch + low-pass + complementary filter, the errors a held input;
* ``full chain``: the same with gyro, accelerometer and heading noise and a gyro bias random
  walk drawn per period by the counter-based stream (:mod:`symquad.control.noise_stream`: one
  SplitMix64 hash and a 256-layer ziggurat per draw).

The generator is also counted alone: a C loop drawing the full chain's normals per period with the
stream's own static functions (:data:`symquad.control.noise_stream.C_SOURCE`), compiled with
symquad's flags.

Run ``python analyses/bench_sensor_batch.py`` (``--quick`` for the test suite); writes
``reports/bench_sensor_batch.md``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _instructions

from symquad import build_model
from symquad.codegen.generate import DEFAULT_FLAGS, resolve_compiler
from symquad.control.noise_stream import C_SOURCE, chain_noise_parameters
from symquad.control.pid import pid_controller
from symquad.control.sensors import N_NOISE, SensorChain
from symquad.model import presets
from symquad.sim.batch import MONITOR_LABELS, batch_kernel

PERIOD = 1e-3
TARGET = 1.3
#: The full chain of the benchmark (a stable complementary filter: tau_cf 5 s, see the sensor report).
FULL = SensorChain(
    gyro_cutoff=30.0,
    gyro_notch=(120.0, 4.0),
    gyro_noise=3e-3,
    gyro_bias_walk=1e-4,
    accel_noise=0.02,
    heading_noise=0.01,
    estimator="complementary",
    tau_cf=5.0,
)
QUIET = FULL.replace(gyro_noise=0.0, gyro_bias_walk=0.0, accel_noise=0.0, heading_noise=0.0)

# the counter of _instructions.py, calling a driver with the noise arguments (seed 1, parameters at the data's end)
_NOISE_TYPEDEF = "double*, long long, long long, const unsigned long long*, const double*, long long);"
_SEED = "static const unsigned long long seeds[1] = {1ULL};\nstatic double data[4096];"


def noise_counter_source() -> str:
    """:data:`_instructions.COUNTER_C` with the driver's noise arguments (``seeds``, parameters after q)."""
    src = _instructions.COUNTER_C
    src = src.replace("double*, long long, long long);", _NOISE_TYPEDEF, 1)
    src = src.replace("static double data[4096];", _SEED, 1)
    return src.replace("&status, 0, 1, 0);", "&status, 0, 1, 0, seeds, at + nm + 2, 0);", 1)


def build_noise_counter(folder: Path) -> Path:
    src, exe = Path(folder) / "noise_counter.c", Path(folder) / "noise_counter"
    src.write_text(noise_counter_source())
    subprocess.run([*resolve_compiler(), "-O2", "-o", str(exe), str(src), "-ldl"], check=True, capture_output=True)
    return exe


#: Draws ``nc`` standard normals per period for ``n`` periods (``draws N NC``), the stream's C functions.
_DRAWS_C = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
@SOURCE@
int main(int argc, char** argv) {
  long long n, k;
  int c, nc;
  double s = 0.0;
  unsigned long long key = symquad_mix64(1ULL), hk;
  if (argc < 3) return 64;
  n = atoll(argv[1]);
  nc = atoi(argv[2]);
  for (k = 0; k < n; ++k) {
    hk = symquad_period_key(key, k);
    for (c = 0; c < nc; ++c) s += symquad_normal_at(hk, c);
  }
  printf("%.17g\n", s);
  return 0;
}
"""


def build_draw_counter(folder: Path) -> Path:
    """The generator alone (:data:`_DRAWS_C`), compiled with symquad's flags as an executable."""
    src, exe = Path(folder) / "draws.c", Path(folder) / "draws"
    src.write_text(_DRAWS_C.replace("@SOURCE@", C_SOURCE))
    flags = [f for f in DEFAULT_FLAGS if f not in ("-shared", "-fPIC")]
    subprocess.run([*resolve_compiler(), *flags, "-o", str(exe), str(src), "-lm"], check=True, capture_output=True)
    return exe


def generator_per_period(exe: Path, n: int, draws: int) -> float:
    """Instructions of one period's ``draws`` normals: ``(count(2 n) - count(n)) / n``."""
    one, two = (_instructions._collected([str(exe), str(m), str(draws)]) for m in (n, 2 * n))
    return (two - one) / n


def _case(chain: SensorChain | None, cache: Path, n: int):
    """(library, arrays, extra, noisy) of one flight: a kick from hover at 10 m."""
    params = presets.gibiansky()
    model = build_model(params)
    ctl = pid_controller(params, period=PERIOD)
    x0 = np.zeros(12)
    x0[2], x0[9:12] = 10.0, np.radians([100.0, -80.0, 40.0])
    lay = None if chain is None else chain.layout()
    noisy = chain is not None and bool(np.any(chain_noise_parameters(chain, PERIOD)[N_NOISE:]))
    kernel, _ = batch_kernel(ctl.antiwindup, 1, backend="compiled", cache_dir=cache, sensors=lay, noise=noisy)
    r = ctl.setpoints([0.0], z0=10.0)[0]
    c = ctl.vector()
    xs = np.zeros(0)
    if chain is not None:
        c = np.concatenate([c, chain.vector(PERIOD)])
        xs = chain.initial_state(lay, x0, [0.0, 0.0, params.gravity], PERIOD)
    xa0 = np.concatenate([x0, np.zeros(4), xs])
    inputs = [r, np.zeros(6), model.p0, c] + ([] if chain is None else [np.zeros(N_NOISE)])
    m0, q = np.zeros(len(MONITOR_LABELS)), np.array([0.0175, n])
    arrays = [xa0, *inputs, m0, q] + ([chain_noise_parameters(chain, PERIOD)] if noisy else [])
    extra = [kernel.name + "_batch", str(len(xa0)), str(len(m0)), "-1", "1e300"] + [str(len(a)) for a in inputs]
    return kernel.library, arrays, extra, noisy


def run(n: int = 2000, cache: Path | None = None) -> dict:
    """Instructions per step of each case (None where valgrind is missing)."""
    tmp = tempfile.TemporaryDirectory()
    folder = Path(tmp.name)
    cache = cache or folder / "cache"
    plain_counter = _instructions.build_counter(folder)
    noise_counter = build_noise_counter(folder)
    out: dict = {"n": n, "period": PERIOD, "cases": {}, "valgrind": bool(_instructions.valgrind())}
    for name, chain in (("plain", None), ("chain, no noise", QUIET), ("full chain", FULL)):
        library, arrays, extra, noisy = _case(chain, cache, n)
        counter = noise_counter if noisy else plain_counter
        flown = _instructions.fly(counter, "batch", library, arrays, n, extra)
        if flown[0] != 0 or flown[1] != 0 or flown[2] != n:
            raise RuntimeError(f"{name}: the flight did not complete: {flown}")
        ins = _instructions.per_step(counter, "batch", library, arrays, n, extra) if out["valgrind"] else None
        out["cases"][name] = ins
    draws = noise_draws(FULL)
    out["draws"] = draws
    out["generator"] = generator_per_period(build_draw_counter(folder), n, draws) if out["valgrind"] else None
    tmp.cleanup()
    return out


def noise_draws(chain: SensorChain) -> int:
    """The standard normal draws per period of ``chain``'s noise (its nonzero white and walk coefficients)."""
    return int(np.count_nonzero(chain_noise_parameters(chain, PERIOD)[N_NOISE:]))


def report(res: dict) -> str:
    base = res["cases"]["plain"]
    lines = [
        "# Instructions per step: the batch flight with the sensor chain against today's loop",
        "",
        f"One flight through the generated batch driver at a {res['period'] * 1e3:g} ms period, counted by callgrind "
        f"as (count({2 * res['n']}) - count({res['n']})) / {res['n']} steps (`python analyses/bench_sensor_batch.py`). "
        f"Target: the full chain at most {TARGET}x today's loop.",
        "",
        "| case | instructions per step | ratio to today's loop |",
        "|---|---:|---:|",
    ]
    for name, ins in res["cases"].items():
        if ins is None or base is None:
            lines.append(f"| {name} | not counted (valgrind not found) | |")
        else:
            lines.append(f"| {name} | {ins:,.0f} | {ins / base:.3f}x |")
    full, quiet = res["cases"]["full chain"], res["cases"]["chain, no noise"]
    if full is not None and base is not None and quiet is not None:
        verdict = "meets" if full / base <= TARGET else "misses"
        draws, gen = res["draws"], res["generator"]
        lines += [
            "",
            f"The full chain {verdict} the {TARGET}x target ({full / base:.3f}x).",
            "",
            f"The chain without noise costs {quiet / base:.3f}x here; drawing the noise adds {full - quiet:,.0f} "
            f"instructions per step ({(full - quiet) / base:.1%} of today's loop): {draws} standard normal draws "
            "(the white noise of 7 channels and the gyro bias walk of 3), each one SplitMix64 hash of "
            "(seed, period, draw) and, for about 98.5 % of them, one multiplication and one comparison of the "
            "256-layer ziggurat (the other draws take an exact wedge or tail fallback with an `exp` or two "
            "`log1p`), and the bias, white and walk sums of the 7 channels. The generator alone, "
            f"{draws} draws in a C loop: {gen:,.0f} instructions per period ({gen / draws:.1f} per draw).",
        ]
        if full / base > TARGET and quiet / base > TARGET:
            lines += [
                "",
                f"The noise is not what misses the target: the chain without noise is already above {TARGET}x "
                "in this count, so no generator could bring the batch under it (the compiled rollout with the "
                "noise as an input, `reports/bench_sensors.md`, is counted there on its own flight and chain).",
            ]
    lines += [
        "",
        f"Full chain: `{FULL!r}`.",
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    """Command line: count and write ``bench_sensor_batch.md`` into ``--out``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--quick", action="store_true", help="tiny sizes, for the test suite")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "reports"))
    args = ap.parse_args(argv)
    res = run(50 if args.quick else args.steps, Path(args.cache_dir) if args.cache_dir else None)
    text = report(res)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_sensor_batch.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
