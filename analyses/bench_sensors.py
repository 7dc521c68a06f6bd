"""Benchmark: the loop with sensors, its cost per step and the wall time of its validated margins.

Two figures of issue 21:

* **instructions per step** of a flight with the full chain (gyro notch and low-pass, the
  complementary estimate with the accelerometer, the sensor errors as an input) against today's
  loop (the controller reads the true state), both at a 1 ms controller period with the paper's
  anti-windup: callgrind counts the instructions of a small C program (:data:`ROLLOUT_C`, no
  Python under valgrind) that calls each compiled ``cl_rollout`` of ``chunk`` periods once and
  twice; the difference over ``chunk`` is one period's cost (target: at most 1.3 times);
* **wall time** of ``symquad margins --period 0.001 --gyro-cutoff 30 --gyro-noise 0.0035
  --validate --format json`` in a fresh interpreter, with an empty compile cache (cold) and with
  the cache of that run (warm) (target: under 30 s).

Writes ``bench_sensors.md`` into ``--out``:

    python analyses/bench_sensors.py --out reports/
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the shared callgrind machinery next to this script
import _instructions

valgrind = _instructions.valgrind

__all__ = ["ROLLOUT_C", "FULL_CHAIN", "MARGINS_ARGS", "instructions", "wall_times", "format_report", "main"]

#: The targets of the issue: instructions per step (ratio to today's loop) and wall time [s].
TARGET_RATIO = 1.3
TARGET_S = 30.0
#: The chain of the instruction count (every part of the chain in the code).
FULL_CHAIN = dict(
    gyro_noise=0.0035, gyro_cutoff=30.0, gyro_notch=(120.0, 3.0), estimator="complementary", accel_noise=0.004
)
#: The body-rate kick of the counted flights [rad/s].
KICK = (0.3, -0.2, 0.1)
#: The chains counted, by label (None: today's loop); the last is the issue's full chain.
CHAINS: dict[str, dict | None] = {
    "today's loop (true state)": None,
    "low-pass 30 Hz": dict(gyro_cutoff=30.0, gyro_noise=0.0035),
    "notch 120 Hz + low-pass 30 Hz (PX4's rate loop)": dict(
        gyro_cutoff=30.0, gyro_notch=(120.0, 3.0), gyro_noise=0.0035
    ),
    "complementary estimate only": dict(estimator="complementary", gyro_noise=0.0035, accel_noise=0.004),
    "full chain": FULL_CHAIN,
}
#: The margins command of the wall-time figure.
MARGINS_ARGS = ["--period", "0.001", "--gyro-cutoff", "30", "--gyro-noise", "0.0035", "--validate"]

#: ``rollout LIB CALLS DATA SIZE_1 ... SIZE_K``: calls ``cl_rollout`` of LIB ``CALLS`` times on the
#: inputs read from DATA (float64, one after the other, of the given sizes); prints the first state.
ROLLOUT_C = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
typedef long long cint;
typedef int (*fn_t)(const double**, double**, cint*, double*, int);
typedef int (*work_t)(cint*, cint*, cint*, cint*);
int main(int argc, char** argv) {
  void* lib;
  fn_t fn;
  work_t work;
  cint n_arg, n_res, n_iw, n_w, i, total = 0;
  const double** arg;
  double **res, *w, *data, *at;
  cint* iw;
  long calls, k;
  FILE* f;
  if (argc < 5) return 64;
  lib = dlopen(argv[1], RTLD_NOW);
  if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 65; }
  fn = (fn_t) dlsym(lib, "cl_rollout");
  work = (work_t) dlsym(lib, "cl_rollout_work");
  if (!fn || !work || work(&n_arg, &n_res, &n_iw, &n_w)) return 66;
  calls = atol(argv[2]);
  for (i = 4; i < argc; ++i) total += atoll(argv[i]);
  data = malloc(sizeof(double) * (total + 1));
  f = fopen(argv[3], "rb");
  if (!f || (cint) fread(data, sizeof(double), total, f) != total) return 67;
  fclose(f);
  arg = calloc(n_arg + 16, sizeof(double*));
  res = calloc(n_res + 16, sizeof(double*));
  iw = calloc(n_iw + 1, sizeof(cint));
  w = calloc(n_w + 1, sizeof(double));
  at = data;
  for (i = 4; i < argc; ++i) { arg[i - 4] = at; at += atoll(argv[i]); }
  for (i = 0; i < 3; ++i) res[i] = malloc(sizeof(double) * 1000000);
  for (k = 0; k < calls; ++k) if (fn(arg, res, iw, w, 0)) return 68;
  printf("%.17g\n", res[0][0]);
  return 0;
}
"""


def _compiler() -> list[str]:
    from symquad.codegen.generate import resolve_compiler

    return list(resolve_compiler())


def _rollout_library(folder: Path, name: str, chunk: int, sensors) -> tuple[Path, list[np.ndarray]]:
    """Compile today's loop (``sensors`` None) or the loop with the chain; its library and inputs."""
    from symquad import build_model
    from symquad.codegen.generate import compile_functions
    from symquad.control.pid import pid_controller
    from symquad.loop.step import closed_loop_functions, sensor_rest_state
    from symquad.model.operating_point import reference_hover

    model = build_model()
    ctl = pid_controller(model.params, period=0.001)
    lay = None if sensors is None else sensors.layout()
    fns = closed_loop_functions(ctl.antiwindup, 1, chunk, sensors=lay)
    cache = folder / name
    compile_functions(list(fns.values()), name=name, cache_dir=cache)
    (lib,) = sorted(cache.glob(f"{name}_*.so"))
    op = reference_hover(model)
    x0 = op.x.copy()
    # a kick about every axis: the flight is not a fixed point, and no angle stays exactly zero (the C
    # library's sin and cos of 0 take a shortcut of a few instructions: a roll-only kick left pitch and
    # yaw at 0 in today's loop, but not in a loop with noise, and flattered today's count by ~20 %)
    x0[9:12] = KICK
    xa = np.concatenate([x0, np.zeros(4)])
    c = ctl.vector()
    r = np.tile(ctl.setpoints([0.0], z0=10.0)[0], chunk)
    d = np.zeros(6 * chunk)
    arrays = [xa, r, d, np.asarray(model.p0, dtype=float).ravel(), c]
    if sensors is not None:
        xa = np.concatenate([xa, sensor_rest_state(model, op, sensors, ctl.period)])
        arrays[0] = xa
        arrays[4] = np.concatenate([c, sensors.vector(ctl.period)])
        arrays.append(np.ravel(sensors.noise_sequence(chunk, ctl.period, seed=1), order="F"))
    return lib, arrays


def instructions(chunk: int = 2000) -> dict:
    """Instructions per period of each loop of :data:`CHAINS` (callgrind): ``{"chunk", "counts": {label:
    count}, "today", "chain" (the full chain), "ratio"}``."""
    from symquad.control.sensors import SensorChain

    if _instructions.valgrind() is None:
        raise RuntimeError("valgrind is not on PATH: the instruction count needs callgrind")
    out: dict = {"chunk": chunk, "counts": {}}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        src, exe = folder / "rollout.c", folder / "rollout"
        src.write_text(ROLLOUT_C)
        subprocess.run([*_compiler(), "-O2", "-o", str(exe), str(src), "-ldl"], check=True, capture_output=True)
        for i, (label, kw) in enumerate(CHAINS.items()):
            chain = None if kw is None else SensorChain(**kw)
            lib, arrays = _rollout_library(folder, f"bench_{i}", chunk, chain)
            data = folder / f"loop{i}.bin"
            np.concatenate([np.ravel(a).astype(float) for a in arrays]).tofile(data)
            sizes = [str(np.size(a)) for a in arrays]
            counts = [_instructions._collected([str(exe), str(lib), str(calls), str(data), *sizes]) for calls in (1, 2)]
            out["counts"][label] = (counts[1] - counts[0]) / chunk
    counts_ = list(out["counts"].values())
    out["today"], out["chain"] = counts_[0], counts_[-1]
    out["ratio"] = out["chain"] / out["today"]
    return out


def _margins(cache: Path, args: list[str]) -> tuple[float, dict]:
    env = dict(os.environ, SYMQUAD_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    run = subprocess.run(
        [sys.executable, "-m", "symquad", "margins", *args, "--format", "json"], env=env, capture_output=True, text=True
    )
    elapsed = time.perf_counter() - t0
    if run.returncode:
        raise RuntimeError(f"symquad margins {' '.join(args)} failed: {run.stderr[-800:]}")
    return elapsed, json.loads(run.stdout)


def wall_times(args: list[str] = MARGINS_ARGS) -> dict:
    """Wall time of ``symquad margins ARGS`` cold (empty cache) and warm, and the validation it found."""
    with tempfile.TemporaryDirectory() as tmp:
        load = os.getloadavg()[0]
        cold, data = _margins(Path(tmp), args)
        warm, again = _margins(Path(tmp), args)
        load = max(load, os.getloadavg()[0])
    if again != data:
        raise RuntimeError("the cold and warm runs disagree")
    return {"args": args, "cold": cold, "warm": warm, "validation": data.get("validation") or [], "load": load}


def format_report(ins: dict, wall: dict) -> str:
    """The Markdown of the benchmark."""
    lines = [
        "# The loop with sensors: cost per step and validated margins (issue 21)",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}. "
        "Regenerate with `python analyses/bench_sensors.py --out reports/`.",
        "",
        "## Instructions per controller period (callgrind)",
        "",
        f"One compiled `cl_rollout` of {ins['chunk']} periods at 1 ms, called once and twice by a C program; "
        "the difference over the periods is one period's cost (start-up and loading cancel). The flight: "
        f"hover at 10 m with a body-rate kick {KICK} rad/s, so that no angle stays exactly zero (the C "
        "library's sine and cosine of zero take a shortcut that would flatter a loop without noise).",
        "",
        "| loop | instructions per period | ratio to today's |",
        "| --- | ---: | ---: |",
        *(f"| {k} | {v:.0f} | {v / ins['today']:.3f} |" for k, v in ins["counts"].items()),
        "",
        f"Full chain: {', '.join(f'{k}={v}' for k, v in FULL_CHAIN.items())}. Its ratio {ins['ratio']:.3f} "
        f"(target at most {TARGET_RATIO:g}): {'met' if ins['ratio'] <= TARGET_RATIO else 'NOT met'}. "
        "The counts depend a little on the data (the transcendental functions' paths), not only on the code.",
        "",
        "## `symquad margins` with the chain and `--validate` at 1 ms",
        "",
        f"`symquad margins {' '.join(wall['args'])} --format json` in a fresh interpreter.",
        "",
        f"Load average while timed: {wall.get('load', float('nan')):.1f} on {os.cpu_count()} CPUs "
        "(wall times on a shared machine scale with it; the instruction counts do not).",
        "",
        "| cache | wall time [s] |",
        "| --- | ---: |",
        f"| cold (compiles the closed loop with its delay line and the chain) | {wall['cold']:.1f} |",
        f"| warm | {wall['warm']:.1f} |",
        "",
        f"Target under {TARGET_S:g} s: {'met' if max(wall['cold'], wall['warm']) < TARGET_S else 'NOT met'}.",
        "",
        "| loop | gain reduction linear / nonlinear | delay margin [s] linear / nonlinear |",
        "| --- | ---: | ---: |",
    ]
    for v in wall["validation"]:
        g, dm = v["gain_reduction"], v["delay_margin"]
        lines.append(
            f"| {v['at']} | {g['linear']:.5f} / {g['nonlinear']:.5f} | {dm['linear']:.5f} / {dm['nonlinear']:.5f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for bench_sensors.md")
    ap.add_argument("--chunk", type=int, default=2000, help="periods per rollout call of the count (default 2000)")
    ap.add_argument(
        "--counts-only",
        action="store_true",
        help="count the instructions only, print them and write nothing (no wall times)",
    )
    ap.add_argument(
        "--margins-args",
        default=None,
        help="the margins command's arguments, one string (default: the issue's, at 1 ms with --validate)",
    )
    args = ap.parse_args(argv)
    if args.chunk < 1:
        ap.error(f"--chunk must be >= 1, got {args.chunk}")
    ins = instructions(args.chunk)
    if args.counts_only:
        for label, count in ins["counts"].items():
            print(f"{label}: {count:.0f} ({count / ins['today']:.3f}x)")
        return 0
    wall = wall_times(args.margins_args.split() if args.margins_args else MARGINS_ARGS)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "bench_sensors.md"
    path.write_text(format_report(ins, wall))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
