"""Benchmark: the cascade's cost per step and a 10,000-flight Monte Carlo of a mission (issue 22).

Two figures of the issue's "Benchmarks":

* **instructions per step** (callgrind; repeatable on a busy machine, where wall times are not):

  - the closed loop's compiled ``cl_rollout`` (plant RK4 + law) of the cascade against the PID
    attitude loop's, both at the cascade's default period (5 ms): a C program
    (``bench_sensors.ROLLOUT_C``) calls each rollout of ``chunk`` periods once and twice; the
    difference over ``chunk`` is one period (target: at most 1.5x);
  - the batch driver's step with its monitor (what a Monte Carlo study runs per flight and
    period), the cascade's against the PID's, through ``analyses/_instructions.py``'s counter,
    each also with a monitor that keeps its state (the driver and step alone) and, for the
    cascade, with the monitor that evaluates the law again for the attitude setpoint (the one
    the lean :func:`symquad.sim.batch.cascade_monitor` replaced): what each monitor costs;

* a **Monte Carlo** of ``--samples`` flights (10,000) of the report's mission
  (:data:`symquad.report.plan.REPORT_MISSION`, its minimum-snap trajectory, about 17 s) for
  ``--t-final`` (20 s) on the batch path (:func:`symquad.sim.batch.simulate_batch`, one table of
  setpoints shared by the flights), the mass spread +-10 % (uniform) and a horizontal wind force
  per flight (normal, 0.3 N per axis); against today's PID study
  (:func:`symquad.studies.study.default_study` through
  :func:`~symquad.studies.montecarlo.run_study`, 1 ms, 10 s) measured in the same run, the two
  alternated (PID, cascade, PID, ...: this shared machine's speed drifts by up to 1.7x), each
  cascade run compared with the mean of the PID runs around it, per flight-step.

Writes ``bench_cascade.md`` into ``--out``:

    python analyses/bench_cascade.py --out reports/
    python analyses/bench_cascade.py --quick --out /tmp/x     # seconds, for the test suite
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the shared callgrind machinery next to this script
import _instructions
from bench_sensors import ROLLOUT_C

__all__ = ["rollout_counts", "driver_counts", "law_monitor", "monte_carlo", "format_report", "main"]

#: The issue's target: the cascade's step at most this many times the attitude loop's instructions.
TARGET_RATIO = 1.5
#: The controller period of the counts [s] (the cascade's default).
PERIOD = 0.005
#: The body-rate kick of the counted flights [rad/s] (no angle stays exactly zero: see bench_sensors).
KICK = (0.3, -0.2, 0.1)
#: The cascade's position setpoint offset of the counted flights [m] (its outer loops work).
OFFSET = (0.5, -0.3, 0.2)
#: Spreads of the Monte Carlo: mass (uniform, relative) and the horizontal wind force (normal, N).
MASS_SPREAD, WIND_SIGMA = 0.1, 0.3


def _compiler() -> list[str]:
    from symquad.codegen.generate import resolve_compiler

    return list(resolve_compiler())


def _flight(model, kick=KICK):
    """The counted flight's start: hover at 10 m with ``kick``; the cascade's setpoint (hold + offset)."""
    from symquad.control.cascade import CASCADE_SETPOINT_LAYOUT
    from symquad.model.operating_point import reference_hover

    x0 = np.array(reference_hover(model).x, dtype=float)
    x0[9:12] = kick
    r = np.zeros(len(CASCADE_SETPOINT_LAYOUT))
    r[CASCADE_SETPOINT_LAYOUT.slice("position")] = x0[0:3] + OFFSET
    r[CASCADE_SETPOINT_LAYOUT.index("yaw_ref")] = x0[8]
    return x0, r


#: The lead's quick count's flight: a roll-rate kick only (pitch and yaw stay exactly 0 in the PID's loop,
#: where the C library's sine and cosine of 0 take a shortcut).
ROLL_KICK = (0.3, 0.0, 0.0)


def _native(exe: Path, lib: Path, calls: int, data: Path, sizes: list[str]) -> float:
    """Wall time [s] of the rollout program calling ``cl_rollout`` ``calls`` times (natively, no valgrind)."""
    t0 = time.perf_counter()
    subprocess.run([str(exe), str(lib), str(calls), str(data), *sizes], check=True, capture_output=True)
    return time.perf_counter() - t0


def rollout_counts(chunk: int = 2000, kick=KICK, wall_rounds: int = 0, wall_calls: int = 50) -> dict:
    """Instructions per period of the compiled ``cl_rollout`` of the PID attitude loop and of the cascade;
    with ``wall_rounds`` also their wall time per period [s] on one core (``wall_calls`` calls against one,
    the two loops alternated over the rounds; ``wall_ratio`` the median of the rounds' ratios)."""
    from symquad import build_model
    from symquad.codegen.generate import compile_functions
    from symquad.control.cascade import cascade_controller
    from symquad.control.pid import pid_controller
    from symquad.loop.step import closed_loop_functions

    if _instructions.valgrind() is None:
        raise RuntimeError("valgrind is not on PATH: the instruction count needs callgrind")
    model = build_model()
    x0, r_casc = _flight(model, kick)
    out: dict = {"chunk": chunk, "kick": tuple(kick)}
    runs: dict[str, tuple] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        src, exe = folder / "rollout.c", folder / "rollout"
        src.write_text(ROLLOUT_C)
        subprocess.run([*_compiler(), "-O2", "-o", str(exe), str(src), "-ldl"], check=True, capture_output=True)
        for kind in ("pid", "cascade"):
            if kind == "pid":
                pid = pid_controller(model.params, period=PERIOD)
                fns = closed_loop_functions(pid.antiwindup, 1, chunk)
                xa = np.concatenate([x0, np.zeros(4)])
                r, c = np.tile(pid.setpoints([0.0], z0=float(x0[2]))[0], chunk), pid.vector()
            else:
                casc = cascade_controller(model.params, period=PERIOD)
                fns = closed_loop_functions("none", 1, chunk, kind="cascade")
                xa = np.concatenate([x0, casc.initial_memory(x0)])
                r, c = np.tile(r_casc, chunk), casc.vector()
            name = f"bench_cascade_{kind}"
            compile_functions(list(fns.values()), name=name, cache_dir=folder / name)
            (lib,) = sorted((folder / name).glob(f"{name}_*.so"))
            arrays = [xa, r, np.zeros(6 * chunk), np.asarray(model.p0, dtype=float).ravel(), c]
            data = folder / f"{kind}.bin"
            np.concatenate([np.ravel(a).astype(float) for a in arrays]).tofile(data)
            sizes = [str(np.size(a)) for a in arrays]
            counts = [_instructions._collected([str(exe), str(lib), str(k), str(data), *sizes]) for k in (1, 2)]
            out[kind] = (counts[1] - counts[0]) / chunk
            runs[kind] = (lib, data, sizes)
        walls: dict[str, list[float]] = {"pid": [], "cascade": []}
        for _ in range(wall_rounds):
            for kind, (lib, data, sizes) in runs.items():
                t_all = _native(exe, lib, 1 + wall_calls, data, sizes)
                t = t_all - _native(exe, lib, 1, data, sizes)
                # the start-up cancels in the difference; where timing noise swamps it (a loaded
                # machine, the quick mode's few calls) the whole run's time stands in, never 0
                walls[kind].append((t if t > 0 else t_all) / (wall_calls * chunk))
    out["ratio"] = out["cascade"] / out["pid"]
    out["wall_rounds"] = wall_rounds
    if wall_rounds:
        out["wall_pid"], out["wall_cascade"] = (statistics.median(walls[k]) for k in ("pid", "cascade"))
        out["wall_ratio"] = statistics.median(c / p for p, c in zip(walls["pid"], walls["cascade"], strict=True))
    return out


def law_monitor(step: ca.Function) -> ca.Function:
    """The cascade monitor that evaluates the law again (the batch's before the lean one): the attitude
    error against ``R_sp`` as Z-Y-X angles, the metrics and the position errors (idealised loop only).
    Kept here to count what the lean :func:`~symquad.sim.batch.cascade_monitor` saves."""
    from symquad.control.cascade import (
        CASCADE_SETPOINT_LAYOUT,
        CASCADE_STATE_LAYOUT,
        CASCADE_VECTOR_LAYOUT,
        cascade_law,
    )
    from symquad.model.equations import N_STATES
    from symquad.sim import batch

    sym = [ca.SX.sym(step.name_in(i), step.size_in(i)) for i in range(step.n_in())]
    xa, r, c = sym[0], sym[1], sym[4]
    w, v = ca.SX.sym("w", step.size_out(1)), ca.SX.sym("v_cmd", step.size_out(2))
    n_mon = len(batch.MONITOR_LABELS)
    m, q = ca.SX.sym("m", n_mon + 2), ca.SX.sym("q", 2)
    n_z, n_k = len(CASCADE_STATE_LAYOUT), len(CASCADE_VECTOR_LAYOUT)
    x, z, k = xa[:N_STATES], xa[N_STATES : N_STATES + n_z], c[:n_k]
    R = cascade_law(x, z, r, k)["R_sp"]
    refs = [ca.atan2(R[5], R[8]), -ca.asin(ca.fmin(ca.fmax(R[2], -1), 1)), ca.atan2(R[1], R[0])]
    err = batch._attitude_error(xa, refs)
    qk = CASCADE_VECTOR_LAYOUT.unpack(k)
    nxt = batch._fold(m[:n_mon], err, ca.reshape(qk["mix"], 4, 4), qk["w_max"], w, v, q)
    e2 = ca.sumsqr(x[0:3] - r[CASCADE_SETPOINT_LAYOUT.slice("position")])
    out = [nxt[n] for n in batch.MONITOR_LABELS] + [m[n_mon] + e2, batch._max(m[n_mon + 1], ca.sqrt(e2))]
    return ca.Function(
        "law_metrics", [m, *sym, w, v, q], [ca.vertcat(*out)], ["m", *step.name_in(), "w", "v_cmd", "q"], ["m_next"]
    )


def _keep(monitor: ca.Function) -> ca.Function:
    """A monitor with ``monitor``'s signature that keeps its state (the driver and the step alone)."""
    sym = [ca.SX.sym(monitor.name_in(i), monitor.sparsity_in(i)) for i in range(monitor.n_in())]
    return ca.Function("keep", sym, [sym[0]], monitor.name_in(), ["m_next"])


def driver_counts(cache: Path | None, n: int = 2000) -> dict:
    """Instructions per step of one flight of the batch driver (step + monitor + checks): the PID's and
    the cascade's kernels, each with a monitor that keeps its state, and the cascade with :func:`law_monitor`."""
    from symquad import build_model
    from symquad.codegen.batch_loop import compile_batch
    from symquad.control.cascade import cascade_controller
    from symquad.control.pid import pid_controller
    from symquad.loop.step import closed_loop_functions
    from symquad.model.equations import STATE_LABELS
    from symquad.sim.batch import DEFAULT_SETTLE_TOL, batch_kernel
    from symquad.sim.runner import DEFAULT_THETA_LIMIT

    if _instructions.valgrind() is None:
        raise RuntimeError("valgrind is not on PATH: the instruction count needs callgrind")
    model = build_model()
    x0, r_casc = _flight(model)
    theta = STATE_LABELS.index("theta")
    p = np.asarray(model.p0, dtype=float).ravel()
    out: dict = {"n": n}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        where = cache if cache is not None else folder / "cache"
        counter = _instructions.build_counter(folder)
        pid = pid_controller(model.params, period=PERIOD)
        casc = cascade_controller(model.params, period=PERIOD)
        for kind in ("pid", "cascade"):
            if kind == "pid":
                kernel, _ = batch_kernel(pid.antiwindup, 1, cache_dir=cache)
                xa0 = np.concatenate([x0, np.zeros(4)])
                inputs = [pid.setpoints([0.0], z0=float(x0[2]))[0], np.zeros(6), p, pid.vector()]
                q = np.array([DEFAULT_SETTLE_TOL, n])
                step = closed_loop_functions(pid.antiwindup, 1, 1, in_process=False)["cl_step"]
                table = None
                extra_monitors = {}
            else:
                kernel, _ = batch_kernel("none", 1, cache_dir=cache, kind="cascade")
                xa0 = np.concatenate([x0, casc.initial_memory(x0)])
                inputs = [r_casc, np.zeros(6), p, casc.vector()]
                q = np.array([DEFAULT_SETTLE_TOL, n, (2 * math.sin(DEFAULT_SETTLE_TOL / 2)) ** 2])
                step = closed_loop_functions("none", 1, 1, kind="cascade", in_process=False)["cl_step"]
                table = step.index_in("r")  # the same driver as the kernel's (a table input, held here)
                extra_monitors = {"law": law_monitor(step)}
            cases = {"kernel": (kernel, q)}
            keep = compile_batch(
                step, _keep(kernel.monitor), name=f"bench_keep_{kind}", cache_dir=where, table_input=table
            )
            cases["keep"] = (keep, q)
            for label, mon in extra_monitors.items():
                lib = compile_batch(step, mon, name=f"bench_{label}_{kind}", cache_dir=where, table_input=table)
                cases[label] = (lib, q[:2])
            for label, (lib, qq) in cases.items():
                m0 = np.zeros(lib.nm)
                sizes = [
                    str(lib.nx),
                    str(lib.nm),
                    str(theta),
                    repr(DEFAULT_THETA_LIMIT),
                    *[str(len(a)) for a in inputs],
                ]
                data = [xa0, *inputs, m0, qq]
                out[f"{kind}_{label}"] = _instructions.per_step(
                    counter, "batch", lib.library, data, n, [lib.name + "_batch", *sizes]
                )
    out["ratio"] = out["cascade_kernel"] / out["pid_kernel"]
    out["monitor_pid"] = out["pid_kernel"] - out["pid_keep"]
    out["monitor_cascade"] = out["cascade_kernel"] - out["cascade_keep"]
    out["monitor_law"] = out["cascade_law"] - out["cascade_keep"]
    return out


def _mission_inputs(samples: int, seed: int):
    """The mission's controller, the start, the plant rows (mass spread) and the wind of each flight."""
    from symquad.control.cascade import cascade_controller
    from symquad.model import presets
    from symquad.model.params import PARAM_LAYOUT
    from symquad.report.plan import REPORT_MISSION

    params = presets.gibiansky()
    traj = REPORT_MISSION.trajectory()
    ctl = cascade_controller(params, reference=traj)
    rng = np.random.default_rng(seed)
    x0 = np.zeros((samples, 12))
    x0[:, 0:3] = traj.setpoint(np.array([0.0]))[0, 0:3]  # hover at the first waypoint
    p = np.tile(params.to_vector(), (samples, 1))
    p[:, PARAM_LAYOUT.index("mass")] *= rng.uniform(1 - MASS_SPREAD, 1 + MASS_SPREAD, samples)
    wind = np.zeros((samples, 6))
    wind[:, 0:2] = rng.normal(0.0, WIND_SIGMA, (samples, 2))
    return params, ctl, x0, p, wind, traj


def monte_carlo(
    samples: int = 10_000,
    t_final: float = 20.0,
    pid_samples: int = 4000,
    pid_t_final: float = 10.0,
    cycles: int = 2,
    threads: int = 2,
    cache: Path | None = None,
    rounds: int = 8,
) -> dict:
    """The cascade mission batch and today's PID study, alternated (PID first and last); wall times and
    the cost per flight-step [s] of each run (a flight of ``n`` periods is ``n + 1`` steps). Then
    ``rounds`` rounds each of a ``1/rounds`` share of both (the cascade's flights, the PID's), so
    that a drift of the machine's speed falls on both alike: ``round_ratio`` is the cascade's total
    per flight-step over the PID's."""
    from symquad import build_model
    from symquad.sim.batch import simulate_batch
    from symquad.sim.runner import periods
    from symquad.studies.montecarlo import run_study
    from symquad.studies.study import default_study

    params, ctl, x0, p, wind, traj = _mission_inputs(samples, seed=1)
    model = build_model(params)
    study = default_study(samples=pid_samples, t_final=pid_t_final, period=1e-3, seed=1)
    n_casc, n_pid = periods(t_final, ctl.period), periods(pid_t_final, study.period)
    # compile (or load) both kernels first: the timed runs are warm
    simulate_batch(model, ctl, x0[:2], 0.05, params=p[:2], disturbances=wind[:2], cache_dir=cache)
    run_study(default_study(samples=2, t_final=0.01, period=1e-3), params, cache_dir=cache)

    def pid() -> float:
        t0 = time.perf_counter()
        run_study(study, params, threads=threads, cache_dir=cache)
        return (time.perf_counter() - t0) / (pid_samples * (n_pid + 1))

    out: dict = {
        "samples": samples,
        "t_final": t_final,
        "period": ctl.period,
        "n_periods": n_casc,
        "pid_samples": pid_samples,
        "pid_t_final": pid_t_final,
        "pid_n_periods": n_pid,
        "threads": threads,
        "duration": traj.duration,
        "load_before": os.getloadavg()[0],
        "runs": [],
    }
    marks = [pid()]
    for _ in range(cycles):
        t0 = time.perf_counter()
        res = simulate_batch(model, ctl, x0, t_final, params=p, disturbances=wind, threads=threads, cache_dir=cache)
        wall = time.perf_counter() - t0
        marks.append(pid())
        step = wall / (samples * (n_casc + 1))
        out["runs"].append({"wall": wall, "step": step, "pid_step": (marks[-2] + marks[-1]) / 2})
    out["pid_steps"] = marks
    share, pid_share = max(1, samples // rounds), max(1, pid_samples // rounds)
    small = default_study(samples=pid_share, t_final=pid_t_final, period=1e-3, seed=2)
    tot = {"cascade": 0.0, "pid": 0.0}
    for j in range(rounds):
        rows = slice(j * share, (j + 1) * share)
        t0 = time.perf_counter()
        simulate_batch(
            model, ctl, x0[rows], t_final, params=p[rows], disturbances=wind[rows], threads=threads, cache_dir=cache
        )
        tot["cascade"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        run_study(small, params, threads=threads, cache_dir=cache)
        tot["pid"] += time.perf_counter() - t0
    out["rounds"], out["round_samples"], out["round_pid_samples"] = rounds, share, pid_share
    out["round_step"] = tot["cascade"] / (rounds * share * (n_casc + 1))
    out["round_pid_step"] = tot["pid"] / (rounds * pid_share * (n_pid + 1))
    out["round_ratio"] = out["round_step"] / out["round_pid_step"]
    out["load_after"] = os.getloadavg()[0]
    out["wall"] = statistics.median(r["wall"] for r in out["runs"])
    out["step"] = statistics.median(r["step"] for r in out["runs"])
    out["pid_step"] = statistics.median(marks)
    out["ratio"] = statistics.median(r["step"] / r["pid_step"] for r in out["runs"])
    status, counts = np.unique(res.status, return_counts=True)
    out["status"] = dict(zip(status.tolist(), counts.tolist(), strict=True))
    out["rms_position_error"] = [float(np.percentile(res.metrics["rms_position_error"], q)) for q in (50, 95, 100)]
    out["max_position_error"] = [float(np.percentile(res.metrics["max_position_error"], q)) for q in (50, 95, 100)]
    out["peak_attitude_error"] = [float(np.percentile(res.metrics["peak_attitude_error"], q)) for q in (50, 95, 100)]
    return out


def format_report(roll: dict, drv: dict, mc: dict, roll_only: dict | None = None) -> str:
    """The Markdown of the benchmark (``roll_only``: the rollouts counted on :data:`ROLL_KICK`'s flight)."""
    ok = roll["ratio"] <= TARGET_RATIO
    beyond_casc = drv["cascade_kernel"] / roll["cascade"]
    beyond_pid = drv["pid_kernel"] / roll["pid"]
    beyond = mc["round_ratio"] / roll["wall_ratio"]
    lines = [
        "# The cascade: cost per step and a Monte Carlo of a mission (issue 22)",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, casadi "
        f"{ca.__version__}. Regenerate with `python analyses/bench_cascade.py --out reports/`.",
        "",
        "## Instructions per controller period (callgrind)",
        "",
        f"The flight: hover at 10 m with a body-rate kick {KICK} rad/s; the cascade holds a position "
        f"{OFFSET} m away (its outer loops work). Both at {PERIOD * 1e3:g} ms with one RK4 step per period.",
        "",
        "| what | PID attitude loop | cascade | cascade / PID |",
        "| --- | ---: | ---: | ---: |",
        f"| closed-loop step, compiled `cl_rollout` of {roll['chunk']} periods (plant RK4 + law) | "
        f"{roll['pid']:.0f} | {roll['cascade']:.0f} | {roll['ratio']:.3f} |",
        *(
            []
            if roll_only is None
            else [
                f"| the same, flight with a roll-rate kick {ROLL_KICK} only (the lead's quick count) | "
                f"{roll_only['pid']:.0f} | {roll_only['cascade']:.0f} | {roll_only['ratio']:.3f} |"
            ]
        ),
        f"| batch driver's step with its monitor (one flight, {drv['n']} and {2 * drv['n']} steps) | "
        f"{drv['pid_kernel']:.0f} | {drv['cascade_kernel']:.0f} | {drv['ratio']:.3f} |",
        f"| the same driver, monitor keeping its state (driver + step alone) | {drv['pid_keep']:.0f} | "
        f"{drv['cascade_keep']:.0f} | {drv['cascade_keep'] / drv['pid_keep']:.3f} |",
        f"| the monitor's cost per step (difference) | {drv['monitor_pid']:.0f} | {drv['monitor_cascade']:.0f} "
        f"(lean) | |",
        f"| the cascade's monitor that evaluates the law again (before) | | {drv['monitor_law']:.0f} "
        f"(+{100 * drv['monitor_law'] / drv['cascade_keep']:.0f} % per step; the lean one "
        f"+{100 * drv['monitor_cascade'] / drv['cascade_keep']:.1f} %) | |",
        "",
        f"Target: the cascade's step at most {TARGET_RATIO:g}x the attitude loop's: {roll['ratio']:.3f}x, "
        f"{'met' if ok else 'NOT met'}"
        + (
            ""
            if roll_only is None
            else f" ({roll_only['ratio']:.3f}x on the roll-kick flight, "
            f"{'met' if roll_only['ratio'] <= TARGET_RATIO else 'NOT met'}: the count depends on the data, the "
            "PID's loop with pitch and yaw at exactly 0 takes the C library's shortcuts)"
        )
        + f". The batch driver adds to the rollout's step {100 * (beyond_casc - 1):+.1f} % for the cascade and "
        f"{100 * (beyond_pid - 1):+.1f} % for the PID (its monitor, the divergence checks of a larger state, the "
        "calls per period instead of a loop inside one call).",
        "",
        "The lean monitor (`symquad.sim.batch.cascade_monitor`) folds, per sample, the tilt error (the angle "
        "between the body z axis and the thrust direction the cascade commands, its held thrust vector, read "
        "from the next state's memory), the wrapped yaw error to the reference's heading, the rotor speeds, the "
        "saturation and the position error; its trigonometry is the sine and cosine of the three angles. The "
        "monitor it replaced evaluated the whole law again for the attitude setpoint `R_sp` and took its Z-Y-X "
        "angles (two `atan2`, one `asin`).",
        "",
        "## A Monte Carlo of the report's mission on the batch path",
        "",
        f"{mc['samples']} flights of the report's mission (its minimum-snap trajectory, "
        f"{mc['duration']:.1f} s, then held) for {mc['t_final']:g} s at {mc['period'] * 1e3:g} ms "
        f"({mc['n_periods']} periods), mass +-{100 * MASS_SPREAD:g} % (uniform), a horizontal wind force "
        f"N(0, {WIND_SIGMA:g} N) per axis, `simulate_batch` on {mc['threads']} threads (one setpoint table "
        f"shared by the flights). Against today's PID study (`default_study`, {mc['pid_samples']} flights of "
        f"{mc['pid_t_final']:g} s at 1 ms, `run_study` on {mc['threads']} threads), measured before, between "
        "and after the cascade's runs; each cascade run is compared with the mean of the PID runs around it. "
        f"Load average {mc['load_before']:.1f} before, {mc['load_after']:.1f} after.",
        "",
        "| run | wall time [s] | per flight-step [ns] | PID study around it [ns per flight-step] | ratio |",
        "| --- | ---: | ---: | ---: | ---: |",
        *(
            f"| cascade {i + 1} | {r['wall']:.1f} | {1e9 * r['step']:.1f} | {1e9 * r['pid_step']:.1f} | "
            f"{r['step'] / r['pid_step']:.2f} |"
            for i, r in enumerate(mc["runs"])
        ),
        "",
        f"PID study runs: {', '.join(f'{1e9 * s:.1f}' for s in mc['pid_steps'])} ns per flight-step.",
        "",
        f"Interleaved: {mc['rounds']} rounds, each {mc['round_samples']} of the cascade's flights then a PID "
        f"study of {mc['round_pid_samples']} flights: the cascade {1e9 * mc['round_step']:.1f} ns, the PID "
        f"{1e9 * mc['round_pid_step']:.1f} ns per flight-step, **{mc['round_ratio']:.2f}x** (the whole runs above: "
        f"median {mc['ratio']:.2f}x).",
        "",
        "| per flight-step, cascade / PID | ratio |",
        "| --- | ---: |",
        f"| the Monte Carlo on the batch path (interleaved rounds) | {mc['round_ratio']:.2f} |",
        f"| the closed-loop step alone, wall time (compiled rollout, one core, {roll['wall_rounds']} "
        f"alternated rounds; {1e9 * roll['wall_pid']:.0f} / {1e9 * roll['wall_cascade']:.0f} ns) | "
        f"{roll['wall_ratio']:.2f} |",
        f"| the closed-loop step alone, instructions | {roll['ratio']:.2f} |",
        f"| the batch path beyond the step: Monte Carlo ratio / the step's wall-time ratio | {beyond:.2f} |",
        "",
        'Against the target "the same cost per step as today\'s studies": '
        + (
            f"met ({mc['round_ratio']:.2f}x)."
            if mc["round_ratio"] <= 1.1
            else f"not met per flight-step ({mc['round_ratio']:.2f}x): the cascade's own step is the larger "
            f"one ({roll['wall_ratio']:.2f}x the PID's in wall time on this machine, {roll['ratio']:.2f}x in "
            f"instructions: its instructions run slower, likely its divisions and square roots, whose latency a "
            f"count does not see; not measured here); beyond the step the batch path "
            f"costs {beyond:.2f}x the PID's ("
            + ("about the same" if beyond <= 1.1 else "more: the monitor and the checks of a larger state")
            + f"). Wall times on this shared machine drift: the PID runs above span "
            f"{max(mc['pid_steps']) / min(mc['pid_steps']):.2f}x."
        ),
        "",
        f"Outcome: {', '.join(f'{k} {v}' for k, v in sorted(mc['status'].items()))}. Over the flights "
        "(median / 95th percentile / max): RMS position error "
        + " / ".join(f"{v:.3f}" for v in mc["rms_position_error"])
        + " m, largest position error "
        + " / ".join(f"{v:.3f}" for v in mc["max_position_error"])
        + " m, peak attitude error (tilt or yaw) "
        + " / ".join(f"{v:.3f}" for v in mc["peak_attitude_error"])
        + " rad.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for bench_cascade.md")
    ap.add_argument("--samples", type=int, default=10_000, help="flights of the cascade's Monte Carlo")
    ap.add_argument("--t-final", type=float, default=20.0, help="duration of its flights [s]")
    ap.add_argument("--pid-samples", type=int, default=4000, help="flights of each PID study run (10 s at 1 ms)")
    ap.add_argument("--cycles", type=int, default=2, help="whole cascade runs, each between PID runs")
    ap.add_argument("--rounds", type=int, default=8, help="interleaved rounds of a share of both studies")
    ap.add_argument("--chunk", type=int, default=2000, help="periods of the counted rollouts and driver flights")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cache-dir", default=None, help="compile cache (default: symquad's)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes (seconds), for the test suite")
    args = ap.parse_args(argv)
    pid_t = 10.0
    if args.quick:
        args.samples, args.t_final, args.pid_samples, args.cycles, args.chunk, pid_t = 16, 0.5, 8, 1, 20, 0.2
        args.rounds = 2
    for name in ("samples", "pid_samples", "cycles", "rounds", "chunk", "threads"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    cache = Path(args.cache_dir) if args.cache_dir else None
    roll = rollout_counts(args.chunk, wall_rounds=2 if args.quick else 5, wall_calls=5 if args.quick else 50)
    roll_only = rollout_counts(args.chunk, ROLL_KICK)
    drv = driver_counts(cache, args.chunk)
    mc = monte_carlo(args.samples, args.t_final, args.pid_samples, pid_t, args.cycles, args.threads, cache, args.rounds)
    text = format_report(roll, drv, mc, roll_only)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_cascade.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
