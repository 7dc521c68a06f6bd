"""The ``symquad`` command line: argparse subcommands over the library.

Every subcommand takes the quadcopter as ``--preset NAME`` or ``--params FILE.toml``.
A :class:`~symquad.errors.SymquadError` (bad input, infeasible trim, failed compile) is
printed as one line ``symquad: error: ...`` on stderr with exit status 2, as is bad usage.
What every subcommand gets besides (outputs staged and moved into place at the end, Ctrl-C
as exit 130, a quiet closed pipe, progress on a terminal, ``--quiet``) and how a subcommand
declares its output is in :mod:`symquad.cli.support`.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .._io import atomic_path, make_dir
from .._version import __version__
from ..errors import ParameterError
from ..model import presets
from ..model.paramfile import load_params_and_tables
from ..model.params import QuadParams, param_fields
from .support import (
    Parser,
    add_cache_argument,
    add_gains_arguments,
    finish_parser,
    finite_float,
    gains_from_args,
    nonempty_path,
    nonnegative_int,
    output_format,
    positive_float,
    run,
)

__all__ = ["main", "build_parser"]


def add_params_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the mutually exclusive ``--preset`` / ``--params`` options."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--preset", choices=presets.names(), default=None, help=f"built-in parameter set (default: {presets.DEFAULT})"
    )
    group.add_argument(
        "--params", metavar="FILE", type=nonempty_path, default=None, help="parameter set from a TOML file"
    )


def params_from_args(args: argparse.Namespace) -> QuadParams:
    """The parameter set chosen by ``--preset`` / ``--params`` (the default preset if neither).

    A ``[sensors]`` table in the file is read by the commands with the sensor options
    (:func:`sensors_from_args`) and refused by the others; so is a ``[cascade]`` table, read by the
    commands with ``--controller`` (:func:`symquad.cli.cascade_options.cascade_from_args`)."""
    if getattr(args, "params", None):
        params, extra = load_params_and_tables(args.params)
        if "sensors" in extra and not hasattr(args, "gyro_cutoff"):
            raise ParameterError(
                f"--params {args.params}: this command has no sensor chain; [sensors] is read by "
                "symquad simulate and symquad margins"
            )
        if "cascade" in extra and not hasattr(args, "controller"):
            raise ParameterError(
                f"--params {args.params}: this command has no cascade; [cascade] is read by "
                "the commands with --controller cascade"
            )
        return params
    preset = getattr(args, "preset", None)
    return presets.get(preset) if preset else presets.default()


# ----- info ----------------------------------------------------------------------------
def format_info(params: QuadParams) -> str:
    """The text ``symquad info`` prints for a parameter set."""
    rows = [(f.label, getattr(params, f.name), f.unit) for f in param_fields()]
    lines = [f"symquad {__version__}: parameter set {params.name!r}", ""]
    lines += [f"  {name:<26}{value:>14.6g}  {unit}" for name, value, unit in rows]
    lines += ["", f"  layout {params.layout.name!r} (arm vector [m], spin: +1 = clockwise from above)"]
    for i, (arm, spin) in enumerate(zip(params.layout.arms, params.layout.spins), start=1):
        lines.append(f"    rotor {i}: ({arm[0]:+.4f}, {arm[1]:+.4f}, {arm[2]:+.4f})  spin {spin:+d}")
    rpm = params.hover_speed * 60 / (2 * 3.141592653589793)
    lines += [
        "",
        f"  {'hover rotor speed':<26}{params.hover_speed:>14.1f}  rad/s  ({rpm:.0f} rpm)",
        f"  {'hover thrust (weight)':<26}{params.weight:>14.4g}  N",
        f"  {'maximum thrust':<26}{params.max_thrust:>14.4g}  N",
        f"  {'thrust margin':<26}{params.thrust_to_weight:>14.3f}  x weight",
    ]
    return "\n".join(lines)


def _run_info(args: argparse.Namespace) -> int:
    print(format_info(params_from_args(args)))
    return 0


def _add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "info",
        help="print a parameter set with units and its hover point",
        description="Print the parameters with units, the hover rotor speed and the thrust margin.",
    )
    add_params_arguments(p)
    p.set_defaults(func=_run_info)


# ----- linearize -----------------------------------------------------------------------
def _run_linearize(args: argparse.Namespace) -> int:
    from ..linear.formats import format_for, linear_to_json, linear_to_text, save_linear
    from ..linear.linearization import linearize
    from ..model.equations import build_model
    from ..model.operating_point import trim

    if args.out:  # the format from the suffix, --format overriding; a mismatch is an error
        format_for(args.out, args.format)
    elif args.format in ("npz", "mat"):
        raise ParameterError(f"--format {args.format} writes a binary file: give --out FILE")
    model = build_model(params_from_args(args))
    op = trim(model, velocity=args.velocity, yaw=args.yaw)
    sys_ = linearize(model, op, outputs=args.outputs, inputs=args.inputs)
    if args.out:
        print(f"wrote {save_linear(sys_, args.out, format=args.format)}")
    else:
        print(linear_to_json(sys_) if args.format in (None, "json") else linear_to_text(sys_))
    return 0


def _add_linearize(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "linearize",
        help="exact linear model about hover or steady flight",
        description="Trim the model (hover, or steady flight at --velocity) and write its exact "
        "linearisation: JSON on stdout by default.",
    )
    add_params_arguments(p)
    p.add_argument(
        "--velocity",
        nargs=3,
        type=finite_float,
        metavar=("VX", "VY", "VZ"),
        default=(0.0, 0.0, 0.0),
        help="inertial velocity of the trim [m/s] (default: hover)",
    )
    p.add_argument("--yaw", type=finite_float, default=0.0, metavar="RAD", help="yaw angle of the trim [rad]")
    p.add_argument(
        "--inputs",
        choices=("rotors", "virtual"),
        default="rotors",
        help="rotor speeds w1..w4 or virtual inputs T, tau_phi, tau_theta, tau_psi",
    )
    p.add_argument(
        "--outputs",
        choices=("full", "attitude", "position"),
        default="full",
        help="full state, attitude (phi theta psi) or position and yaw (x y z psi)",
    )
    p.add_argument(
        "--format",
        choices=("json", "npz", "mat", "text"),
        default=None,
        help="output format (default: from the suffix of --out, .json .npz .mat .txt; JSON on stdout)",
    )
    p.add_argument("--out", metavar="FILE", default=None, help="write to FILE (required for npz and mat)")
    p.set_defaults(func=_run_linearize)


# ----- codegen -------------------------------------------------------------------------
def _run_codegen(args: argparse.Namespace) -> int:
    from ..codegen import generate as codegen
    from ..codegen import standalone
    from ..model.equations import build_model
    from .cascade_options import check_controller_options

    if check_controller_options(args) == "cascade":
        return _run_codegen_cascade(args)
    for option, given in (("--name", args.name), ("--period", args.period)):
        if given is not None:
            raise ParameterError(f"{option} is an option of the controller export: give --controller cascade with it")
    params = params_from_args(args)
    steps = args.rollout_steps or None
    if args.out:
        files = standalone.export_standalone(args.out, params, bake_params=args.bake_params, rollout_steps=steps)
        print(f"wrote {len(files)} files to {args.out} (build and run: make -C {args.out} run)")
        for path in files:
            print(f"  {path.name}")
        return 0
    fns = codegen.model_functions(build_model(params), n_steps=steps, bake_params=args.bake_params)
    name = "quad_" + params.name if args.bake_params else "quad"
    lib = codegen.compile_library(
        fns, name="".join(c if c.isascii() and c.isalnum() else "_" for c in name), cache_dir=args.cache_dir
    )
    print(lib)
    return 0


def _run_codegen_cascade(args: argparse.Namespace) -> int:
    """``codegen --controller cascade --out DIR``: the cascade as standalone C
    (:mod:`symquad.codegen.controller_export`)."""
    from ..codegen.controller_export import controller_name, export_controller
    from ..control.pid import DEFAULT_PERIOD
    from .cascade_options import cascade_from_args

    name = controller_name("symquad_controller" if args.name is None else args.name, "--name")
    if not args.out:
        raise ParameterError("--controller cascade writes a folder of C: give --out DIR")
    if args.bake_params:
        raise ParameterError("--bake-params is for the model; the controller export always bakes in its gains (k)")
    if args.rollout_steps != 1000 or args.cache_dir is not None:
        option = "--cache-dir" if args.cache_dir is not None else "--rollout-steps"
        raise ParameterError(f"{option} is for the model; not used with --controller cascade")
    params = params_from_args(args)
    ctl = cascade_from_args(args, params, DEFAULT_PERIOD if args.period is None else args.period)
    files = export_controller(ctl, args.out, name=name)
    print(
        f"wrote {len(files)} files to {args.out}: the cascade of {params.name!r} as C, {name}_step "
        f"(build and run: make -C {args.out} run)"
    )
    for path in files:
        print(f"  {path.name}")
    return 0


def _add_codegen(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "codegen",
        help="export the generated C model, or compile it into the cache",
        description="With --out DIR: write the generated C model (.c/.h), a Makefile, "
        "README.md and an example main.c into DIR (make -C DIR run). "
        "Without --out: compile the model's Functions into the cache "
        "($CC, else cc/gcc) and print the library path. With --controller cascade --out DIR: "
        "write the cascaded flight controller instead (NAME_step: estimate and setpoint in, rotor "
        "commands out, its memory explicit; header, Makefile, example, README).",
    )
    add_params_arguments(p)
    p.add_argument("--out", metavar="DIR", default=None, help="folder for the standalone C export")
    p.add_argument(
        "--bake-params", action="store_true", help="bake the parameters in as constants instead of a runtime input p"
    )
    from ..control.pid import DEFAULT_PERIOD
    from .cascade_options import add_cascade_arguments

    # --controller cascade: export the cascaded flight controller instead of the model
    add_cascade_arguments(p, default_help="default: the model's dynamics, no controller")
    p.add_argument(
        "--name",
        default=None,
        metavar="NAME",
        help="with --controller cascade: C name of the controller (files NAME.c/.h, NAME_step; "
        "default symquad_controller)",
    )
    p.add_argument(
        "--period",
        type=positive_float,
        default=None,
        metavar="S",
        help=f"with --controller cascade: controller period [s] (default {DEFAULT_PERIOD:g}, the paper's)",
    )
    p.add_argument(
        "--rollout-steps",
        type=nonnegative_int,
        default=1000,
        metavar="N",
        help="steps of the generated rollout function (0 leaves it out; default 1000)",
    )
    add_cache_argument(p, "cache folder when compiling")
    p.set_defaults(func=_run_codegen)


# ----- the controller period option -----------------------------------------------------------
class _DeprecatedPeriod(argparse.Action):
    """``--controller-dt S``: the former name of ``--period S``; warns once on stderr."""

    def __call__(self, parser, namespace, values, option_string=None):
        if not getattr(namespace, "_warned_controller_dt", False):
            print("symquad: warning: --controller-dt is deprecated, use --period", file=sys.stderr)
            namespace._warned_controller_dt = True
        setattr(namespace, self.dest, values)


def add_period_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--period S`` (seconds between controller updates) and its deprecated alias ``--controller-dt``."""
    from ..control.pid import DEFAULT_PERIOD

    parser.add_argument(
        "--period",
        type=positive_float,
        default=DEFAULT_PERIOD,
        metavar="S",
        help=f"controller period: seconds between controller updates (default {DEFAULT_PERIOD:g}, the paper's)",
    )
    parser.add_argument(
        "--controller-dt",
        dest="period",
        type=positive_float,
        action=_DeprecatedPeriod,
        metavar="S",
        help="deprecated alias of --period",
    )


class _TunedNotGains(argparse.Action):
    """``report --gains FILE``: the tuned-result file is ``--tuned FILE`` now."""

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(f"--gains takes a tuned-result file no more: use --tuned {values} (a tuned.json of symquad tune)")


# ----- checks of the closed-loop options (before anything runs) ----------------------------
#: Fewest controller periods a run may have.
MIN_PERIODS = 10


def check_gains(gains, name: str = "--gains") -> tuple[float, float, float]:
    """``(kd, kp, ki)`` (packed order) if each is a finite number in ``[0, MAX_GAIN]`` (:mod:`symquad._limits`).

    ``gains`` is a :class:`~symquad.control.gains.PIDGains` or ``(kd, kp, ki)``; messages name each gain.

    Raises
    ------
    ParameterError
        Naming the option and the gain.
    """
    from .._checks import as_float
    from .._limits import MAX_GAIN

    vals = tuple(gains)
    if len(vals) != 3:
        raise ParameterError(f"{name} must be three gains kp, ki, kd, got {len(vals)}")
    out = []
    for label, g in zip(("kd", "kp", "ki"), vals):
        v = as_float(f"{name} {label}", g)
        if v < 0:
            raise ParameterError(f"{name} {label}={v:g} is negative: a gain must be >= 0")
        if v > MAX_GAIN:
            raise ParameterError(
                f"{name} {label}={v:g} is larger than the {MAX_GAIN:g} allowed (MAX_GAIN); the paper's "
                "gains are kp=3,ki=5.5,kd=4"
            )
        out.append(v)
    return out[0], out[1], out[2]


def check_design(params: QuadParams, gains, period: float, antiwindup: str, names=("--gains", "--period")) -> None:
    """Refuse gains and controller periods whose sampled attitude loop does not settle near hover.

    The gains must be finite and within ``[0, MAX_GAIN]`` (:func:`check_gains`). The closed loop the
    simulation runs (controller, zero-order hold, RK4 plant) is then linearised exactly about hover
    (:func:`symquad.loop.step.linearize_closed_loop`); its attitude block (angles, body rates,
    integrators) must have every eigenvalue strictly inside the unit circle.

    Parameters
    ----------
    names : (str, str)
        How the gains and the period are named in messages (options or study keys).

    Raises
    ------
    ParameterError
        Naming the gains or the period, the spectral radius reached and what is needed.
    """
    from ..control.gains import PIDGains
    from ..control.pid import pid_controller
    from ..loop.step import closed_loop_jacobians  # exact Jacobians without python-control
    from ..model.equations import build_model

    gname, pname = names
    kd, kp, ki = check_gains(gains, gname)
    gains = PIDGains(kd=kd, kp=kp, ki=ki)
    model = build_model(params)

    def radius(per: float) -> float:
        A = closed_loop_jacobians(model, pid_controller(params, gains=gains, period=per, antiwindup=antiwindup))[0]
        # phi theta psi, wx wy wz and, when they act (KI != 0), xi_phi xi_theta xi_psi
        idx = [6, 7, 8, 9, 10, 11] + ([12, 13, 14] if float(gains[2]) != 0.0 else [])
        block = A[np.ix_(idx, idx)]
        if not np.all(np.isfinite(block)):
            return math.inf
        return float(np.max(np.abs(np.linalg.eigvals(block))))

    rho = radius(period)
    if rho < 1.0 - 1e-9:
        return
    kd, kp, ki = gains
    if not (kd > 0 and kp > 0 and ki >= 0 and kd * kp > ki):
        raise ParameterError(
            f"{gname} kp={kp:g},ki={ki:g},kd={kd:g} do not stabilise the attitude loop "
            f"s^3 + kd s^2 + kp s + ki (largest |z| = {rho:.4g} of the sampled loop at hover): "
            f"each axis needs kd > 0, kp > 0, ki >= 0 and kd kp > ki; the paper's are kp=3,ki=5.5,kd=4"
        )
    lo, hi = 1e-4, period  # the continuous design is stable, so short enough periods are too
    for _ in range(30):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if radius(mid) < 1.0 - 1e-9 else (lo, mid)
        if hi / lo < 1.05:
            break
    raise ParameterError(
        f"{pname} {period:g} s is too long for these gains: the sampled attitude loop "
        f"is unstable at hover (largest |z| = {rho:.4g} of its exact linearisation); it needs "
        f"a period below about {lo:.3g} s"
    )


def check_run(t_final: float, period: float, dt: float | None) -> None:
    """Refuse a run shorter than :data:`MIN_PERIODS` controller periods, a step that does not divide
    the period, or a run too long or too fine to finish (:mod:`symquad._limits`)."""
    from .._limits import check_steps
    from ..sim.runner import periods

    if t_final < MIN_PERIODS * period * (1 - 1e-9):
        raise ParameterError(
            f"--period {period:g} s leaves fewer than {MIN_PERIODS} controller periods in "
            f"--t-final {t_final:g} s: use a period of at most {t_final / MIN_PERIODS:g} s or a longer run"
        )
    step = period if dt is None else dt
    n_sub = round(period / step)
    if n_sub < 1 or abs(n_sub * step - period) > 1e-9 * period:
        raise ParameterError(f"--dt {step:g} s must divide the controller period {period:g} s into whole steps")
    check_steps(
        "--t-final",
        t_final,
        periods(t_final, period) * n_sub,
        f"at --dt {step:g} s; shorten --t-final or take a larger --dt",
    )


# ----- simulate ------------------------------------------------------------------------
def _run_simulate(args: argparse.Namespace) -> int:
    from ..control.pid import DEFAULT_ANTIWINDUP
    from ..report.sim_figures import plot_comparison, save_plots
    from ..sim.scenarios import compare_pd_pid, make_scenario, scenario_duration
    from .cascade_options import check_controller_options

    if check_controller_options(args) == "cascade":
        return _run_simulate_cascade(args)
    args.scenario = args.scenario or "kick"
    args.antiwindup = args.antiwindup or DEFAULT_ANTIWINDUP
    kwargs = dict(
        seed=args.seed,
        gains=args.gains,
        antiwindup=args.antiwindup,
        period=args.period,
        t_final=args.t_final,
    )
    params = params_from_args(args)
    check_run(args.t_final or scenario_duration(args.scenario), args.period, args.dt)
    check_design(params, args.gains, args.period, args.antiwindup)
    chain = sensors_from_args(args)
    if chain is not None:
        chain.check_rate(args.period)  # before anything is written
        if args.compare:
            raise ParameterError("--compare flies the idealised loop; it does not take the sensor-chain options")
    out = make_dir(args.out)
    res = make_scenario(args.scenario, params, **kwargs).run(
        backend=args.backend, dt=args.dt, cache_dir=args.cache_dir, sensors=chain
    )
    files = [res.save_csv(out / "trajectory.csv"), res.save_npz(out / "trajectory.npz")]
    files += save_plots(res, out)
    if args.compare:
        both = compare_pd_pid(
            args.scenario, params, backend=args.backend, dt=args.dt, cache_dir=args.cache_dir, **kwargs
        )
        fig = plot_comparison(both)
        with atomic_path(out / "pd_vs_pid.png") as tmp:
            fig.savefig(tmp, dpi=100)
        files.append(out / "pd_vs_pid.png")
    if args.animate:
        from ..report.animation import animate

        files.append(animate(res, out / "animation.gif", fps=args.fps))
    state = res.describe_status()  # the outcome and its criterion (symquad.sim.outcomes)
    print(f"{args.scenario} (seed {args.seed}, {res.meta['description']}): {len(res)} samples, {state}")
    print(
        "final |phi|, |theta|, |psi| = " + ", ".join(f"{abs(res[n][-1]):.3g}" for n in ("phi", "theta", "psi")) + " rad"
    )
    for f in files:
        print(f"wrote {f}")
    return 0 if res.ok else 1


def _run_simulate_cascade(args: argparse.Namespace) -> int:
    """``symquad simulate --controller cascade``: fly the reference, write the result, plots and tracking."""
    from ..control.gains import paper_gains
    from ..model.equations import build_model
    from ..report.sim_figures import save_plots
    from ..sim.runner import simulate
    from .cascade_options import (
        cascade_from_args,
        plant_from_args,
        reference_duration,
        reference_from_args,
        reference_text,
        start_from_args,
        wind_from_args,
    )

    pid_only = (
        ("--scenario", args.scenario is not None),
        ("--gains/--kp/--ki/--kd", args.gains != paper_gains()),
        ("--antiwindup", args.antiwindup is not None),
        ("--compare", args.compare),
    )
    for option, given in pid_only:
        if given:
            raise ParameterError(
                f"{option} is an option of --controller pid (the paper's attitude PID); the cascade flies "
                "--mission, --trajectory or --hold, its gains from --cascade"
            )
    params = params_from_args(args)
    plant = plant_from_args(args, params)
    ctl = cascade_from_args(args, params, args.period)
    _, mission = reference_from_args(args)
    t_final = args.t_final or reference_duration(ctl.reference)
    check_run(t_final, args.period, args.dt)
    chain = sensors_from_args(args)
    if chain is not None:
        chain.check_rate(args.period)  # before anything is written
    x0 = start_from_args(args, ctl.reference)
    force = wind_from_args(args)
    what = reference_text(ctl.reference, mission)
    meta = {
        "scenario": "cascade",
        "description": what,
        "seed": args.seed,
        "wind": None if args.wind is None else list(args.wind),
        "gusts": [{"force": list(g.force), "start": g.start, "end": g.end} for g in args.gust or ()],
        "payload": args.payload or 0.0,
    }
    out = make_dir(args.out)
    res = simulate(
        build_model(plant),
        ctl,
        x0,
        t_final,
        dt=args.dt,
        backend=args.backend,
        force=force,
        cache_dir=args.cache_dir,
        sensors=chain,
        seed=args.seed,
        mission=mission,
        meta=meta,
    )
    files = [res.save_csv(out / "trajectory.csv"), res.save_npz(out / "trajectory.npz")]
    files += save_plots(res, out)
    if args.animate:
        from ..report.animation import animate

        files.append(animate(res, out / "animation.gif", fps=args.fps))
    print(f"cascade ({what}, {t_final:g} s): {len(res)} samples, {res.describe_status()}")
    tr = res.meta.get("tracking") or {}
    if "rms_position_error" in tr:
        line = f"tracking: rms position error {tr['rms_position_error']:.3g} m, max {tr['max_position_error']:.3g} m"
        wps = tr.get("waypoints") or []
        if wps:
            reached = sum(w.get("reached_at") is not None for w in wps)
            line += f"; waypoints reached {reached} of {len(wps)}"
        print(line)
    for f in files:
        print(f"wrote {f}")
    return 0 if res.ok else 1


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    from ..control.pid import ANTIWINDUP, DEFAULT_ANTIWINDUP
    from ..sim.runner import BACKENDS
    from ..sim.scenarios import SCENARIOS
    from .cascade_options import add_cascade_arguments

    p = sub.add_parser(
        "simulate",
        help="nonlinear closed-loop simulation of a scenario with the paper's PID, or a flight of the cascade",
        description="Simulate a named scenario with the paper's PID, or (--controller cascade) fly the "
        "whole flight controller along a mission, a trajectory or to a point, under wind, gusts or a "
        "payload, and write trajectory.csv "
        "and trajectory.npz (units and status in trajectory.json; a cascade flight's tracking errors "
        "there too), PNG plots and (with "
        "--animate) animation.gif into --out, and print the outcome (ok, not_settled, saturated, "
        "left_envelope, diverged, numerical_failure) with the criterion that decided it. Exit status 1 "
        "if the run was stopped (diverged or numerical_failure).",
    )
    add_params_arguments(p)
    p.add_argument("--scenario", choices=SCENARIOS, default=None, help="scenario of the paper's PID (default kick)")
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        default=1,
        help="seed of the scenario's random draws and of the sensor noise (default 1)",
    )
    p.add_argument(
        "--t-final",
        type=positive_float,
        default=None,
        metavar="S",
        help="duration [s] (default: the scenario's; with --controller cascade a mission's duration + 5 s, "
        "one lap of a circle or figure-eight, else 10 s)",
    )
    p.add_argument(
        "--dt",
        type=positive_float,
        default=None,
        metavar="S",
        help="RK4 step [s], a whole fraction of the controller period (default: the period)",
    )
    add_period_argument(p)
    add_gains_arguments(p)
    p.add_argument(
        "--antiwindup",
        choices=ANTIWINDUP,
        default=None,
        help=f"anti-windup of the PID (default {DEFAULT_ANTIWINDUP}, the paper's)",
    )
    add_cascade_arguments(p, reference=True)
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="auto",
        help="integration backend (default auto: compiled C, else in-process CasADi with a warning)",
    )
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument("--animate", action="store_true", help="also write animation.gif")
    p.add_argument("--fps", type=positive_float, default=15.0, help="frames per second of the animation")
    p.add_argument("--compare", action="store_true", help="also run the PD (Ki = 0) and write pd_vs_pid.png")
    add_sensor_arguments(p)
    add_cache_argument(p)
    p.set_defaults(func=_run_simulate)


# ----- fmu -----------------------------------------------------------------------------
def _run_fmu(args: argparse.Namespace) -> int:
    from ..codegen.fmu import export_fmu

    params = params_from_args(args)
    path = export_fmu(
        params, args.out, kind=args.kind, step=args.step, bake_params=args.bake_params, cache_dir=args.cache_dir
    )
    kinds = {"both": "Model Exchange and Co-Simulation", "me": "Model Exchange", "cs": "Co-Simulation"}
    print(
        f"wrote {path}: FMI 2.0 {kinds[args.kind]} FMU of {params.name!r} "
        f"({'parameters baked in' if args.bake_params else 'tunable parameters'}, RK4 step {args.step:g} s)"
    )
    return 0


def _add_fmu(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fmu",
        help="export the dynamics as an FMI 2.0 FMU (Model Exchange, Co-Simulation)",
        description="Write an FMI 2.0 FMU: the generated C for f, its exact Jacobians (directional "
        "derivatives) and the RK4 step behind FMI's C interface, compiled for this "
        "platform, with sources/ to build it elsewhere. Needs FMPy for the FMI "
        'headers (pip install ".[fmu]" in symquad\'s source folder).',
    )
    add_params_arguments(p)
    p.add_argument(
        "--kind",
        choices=("me", "cs", "both"),
        default="both",
        help="Model Exchange, Co-Simulation or both (default both)",
    )
    p.add_argument(
        "--step",
        type=positive_float,
        default=1e-3,
        metavar="S",
        help="Co-Simulation: longest RK4 substep of fmi2DoStep [s] (default 0.001)",
    )
    p.add_argument(
        "--bake-params",
        action="store_true",
        help="bake the parameters in as constants instead of tunable FMU parameters",
    )
    p.add_argument("--out", required=True, metavar="FILE", help="the .fmu file to write")
    add_cache_argument(p)
    p.set_defaults(func=_run_fmu)


#: Functions that add one subcommand each; a subcommand sets ``func`` to its runner.
# ----- montecarlo ----------------------------------------------------------------------
def _run_montecarlo(args: argparse.Namespace) -> int:
    import signal
    from dataclasses import replace

    from .._progress import progress
    from ..report.montecarlo_figures import save_study_figures
    from ..studies.distributed import check_scheduler
    from ..studies.montecarlo import (
        check_study_size,
        resimulate,
        run_study,
        save_samples_csv,
        save_summary_json,
        summarize_study,
    )
    from ..studies.study import check_spreads, default_study, load_study, parse_spread
    from .support import EXIT_INTERRUPTED, Terminated

    params = params_from_args(args)
    study = load_study(args.study) if args.study else default_study()
    study = _montecarlo_controller(args, params, study)
    study = study.with_spreads([parse_spread(v) for v in args.vary])
    changes = {"samples": args.samples, "seed": args.seed, "t_final": args.t_final}
    if args.samples is not None and args.samples < 1:
        raise ParameterError(f"--samples must be at least 1, got {args.samples}")
    study = replace(study, **{k: v for k, v in changes.items() if v is not None})
    check_run(study.t_final, study.period, study.dt)
    check_study_size(study)
    check_spreads(study, params)
    if study.controller == "pid":
        check_design(
            params, study.gains, study.period, study.antiwindup, names=("the study's gains", "the study's period")
        )
    if args.workers is not None and args.workers < 1:
        raise ParameterError(f"--workers must be >= 1, got {args.workers}")
    if args.scheduler is not None:
        check_scheduler(args.scheduler, option="--scheduler")
    out = make_dir(args.out)
    bar = progress(total=study.samples, desc="flights", unit="flight")
    try:
        res = run_study(study, params, workers=args.workers, scheduler=args.scheduler, progress=bar.update)
    finally:
        bar.close()
    summary = summarize_study(res)
    # the finished study is on disk before anything that may fail: the re-flight and the figures
    # are extras, each skipped with one warning if it fails (the run still succeeds)
    files = [save_samples_csv(res, out / "samples.csv"), save_summary_json(summary, out / "summary.json")]
    index = summary["worst"][0]["index"]
    try:
        try:
            worst = resimulate(res, index)
            files.append(worst.save_csv(out / "worst_flight.csv"))
        except Exception as exc:  # the study is saved; the re-flight is an extra
            worst = None
            warnings.warn(
                f"the re-flight of the worst sample {index} (worst_flight.csv, .png) skipped: {_reason(exc)}",
                stacklevel=1,
            )
        files += save_study_figures(res, out, worst, skip_failed=True)
    except (KeyboardInterrupt, Terminated) as exc:
        # interrupted during the extras: the finished study is kept (the outputs are moved into
        # place as on success) and the status is the interrupt's
        term = not isinstance(exc, KeyboardInterrupt)
        print(
            f"symquad: {'terminated' if term else 'interrupted'}: the study is kept (samples.csv, summary.json); "
            "the re-flight and figures were skipped",
            file=sys.stderr,
        )
        return 128 + signal.SIGTERM if term else EXIT_INTERRUPTED
    ok = summary["success"]
    tracking = summary.get("tracking")
    print(
        f"{len(res)} flights of {params.name!r} ({res.meta['executor']}, {res.meta['workers']} workers, "
        f"{res.meta['wall_s']:.1f} s): success {ok['count']}/{len(res)} = {100 * ok['rate']:.1f} % "
        f"(95 % CI {100 * ok['ci'][0]:.1f} to {100 * ok['ci'][1]:.1f} %); "
        + ", ".join(f"{c} {o}" for o, c in summary["outcomes"].items() if c and o != "ok")
        + ("; " if any(c for o, c in summary["outcomes"].items() if o != "ok") else "")
        + (
            f"tracked {tracking['tracked']}/{len(res)} within {tracking['max_tracking_error']:g} m; "
            if tracking
            else ""
        )
        + f"worst: sample {summary['worst'][0]['index']} ({summary['worst'][0]['status']})"
    )
    for f in files:
        print(f"wrote {f}")
    return 0


def _montecarlo_controller(args: argparse.Namespace, params: QuadParams, study):
    """The study with the controller of ``--controller`` (None: the study's) and the cascade's options.

    A cascade study's ``[cascade]`` table is the ``[cascade]`` table of ``--params``, then the study
    file's, then the one of ``--cascade FILE`` (each over the one before, a pair by its keys);
    ``--outer-ratio`` replaces the study's ``outer_ratio``.
    """
    from dataclasses import replace

    from .._userfile import read_toml
    from ..control.cascade import cascade_from_table, default_cascade
    from .cascade_options import cascade_gains_from_args

    given = args.controller
    if given == "pid" and study.controller == "cascade":
        raise ParameterError('--controller pid: the study file flies the cascade (controller = "cascade")')
    if (given or study.controller) == "pid":
        for option, dest in (("--cascade", "cascade"), ("--outer-ratio", "outer_ratio")):
            if getattr(args, dest, None) is not None:
                raise ParameterError(
                    f'{option} is an option of the cascade: give --controller cascade (or controller = "cascade" '
                    "in the study file) with it"
                )
        return study
    table: dict[str, Any] = {}

    def merge(more: Any) -> None:
        for key, value in (more or {}).items():
            old = table.get(key)
            table[key] = {**old, **value} if isinstance(old, dict) and isinstance(value, dict) else value

    if args.params:
        extra = load_params_and_tables(args.params)[1].get("cascade")
        if extra is not None:
            where = f"--params {args.params}: [cascade]"
            cascade_from_table(extra, default_cascade(params, study.period), where=where)
            merge(extra)
    merge(study.cascade_table)
    if args.cascade:
        cascade_gains_from_args(argparse.Namespace(cascade=args.cascade), params, study.period)  # the file's checks
        merge(read_toml(args.cascade, what="cascade file")["cascade"])
    ratio = study.outer_ratio if args.outer_ratio is None else args.outer_ratio
    return replace(study, controller="cascade", cascade=table or None, outer_ratio=ratio)


def _reason(exc: BaseException) -> str:
    """An exception in one line, for a warning."""
    return " ".join(str(exc).split()) or type(exc).__name__


def _add_montecarlo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "montecarlo",
        help="a Monte Carlo robustness study: many flights with drawn parameters",
        description="Fly many closed-loop flights whose parameters, initial kick, disturbances and "
        "gains are drawn as the study says (--study FILE.toml and/or --vary; by default "
        "the paper's kick with mass, inertias, k and b +-10 %) and write samples.csv "
        "(one row per flight), summary.json (success rate with its 95 % confidence "
        "interval, percentiles, the worst flights), metrics.png, outcomes.png and the "
        "worst flight re-simulated (worst_flight.png, worst_flight.csv) into --out. "
        "samples.csv and summary.json are written as soon as the flights are done; the "
        "re-flight and the figures come after them, and one that fails is skipped with a "
        "warning (the run still succeeds); an interrupt while they run keeps samples.csv "
        "and summary.json (exit 130, or 143 for SIGTERM). "
        'With --controller cascade (or controller = "cascade" in the study file; without either, '
        "the study file's controller, the attitude PID by default) the flights fly the whole flight "
        "controller: its gains are spreads (--vary vel_p.xy=uniform:20%), the table adds the "
        "tracking errors [m] and a flight succeeds within the study's max_tracking_error. "
        "Runs on every local core, on a local Dask cluster (--workers) or on a running "
        "one (--scheduler).",
    )
    add_params_arguments(p)
    from .cascade_options import add_cascade_arguments

    # --controller cascade: a study of the whole flight controller
    add_cascade_arguments(p, default_help="default: the study file's controller, the PID without one")
    p.set_defaults(controller=None)  # without --controller: the study file's (the PID without one)
    p.add_argument("--study", metavar="FILE", type=nonempty_path, default=None, help="the study as TOML")
    p.add_argument(
        "--vary",
        metavar="NAME=SPEC",
        action="append",
        default=[],
        help="spread a quantity, e.g. mass=uniform:10%% or tau_dx=normal:1e-3 or Ki=choice:5.5,40 "
        "(repeatable; replaces the study's spread of that quantity)",
    )
    p.add_argument("--samples", type=nonnegative_int, default=None, metavar="N", help="number of flights")
    p.add_argument("--seed", type=nonnegative_int, default=None, metavar="S", help="seed of the study")
    p.add_argument("--t-final", type=positive_float, default=None, metavar="S", help="flight duration [s]")
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--workers",
        type=nonnegative_int,
        default=None,
        metavar="N",
        help='run on a local Dask cluster of N worker processes (needs pip install ".[dask]")',
    )
    group.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help='run on a running Dask cluster, e.g. tcp://HOST:8786 (needs pip install ".[dask]")',
    )
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.set_defaults(func=_run_montecarlo)


# ----- report --------------------------------------------------------------------------
def _run_report(args: argparse.Namespace) -> int:
    from ..control.pid import DEFAULT_ANTIWINDUP, PAPER_GAINS
    from ..report.collect import collect_report
    from ..report.markdown import write_report

    params = params_from_args(args)
    check_design(params, PAPER_GAINS, args.period, DEFAULT_ANTIWINDUP)
    tuned = None
    if args.tuned:
        from ..design.tuning import load_tuned

        tuned = load_tuned(args.tuned)[0]
        for axis, g in tuned.items() if isinstance(tuned, dict) else [("", tuned)]:
            label = f"the tuned gains{f' ({axis})' if axis else ''} of {args.tuned}"
            check_design(params, g, args.period, DEFAULT_ANTIWINDUP, names=(label, "--period"))
    data = collect_report(
        params,
        seed=args.seed,
        backend=args.backend,
        cache_dir=args.cache_dir,
        period=args.period,
        gains=tuned,
        gains_source=args.tuned or "",
    )
    path = write_report(data, args.out)
    print(f"report for {params.name!r} written to {path}")
    return 0


def _add_report(sub: argparse._SubParsersAction) -> None:
    from ..codegen.generate import CODE_BACKENDS

    p = sub.add_parser(
        "report",
        help="the full report: trim, linear model, PID margins, nonlinear checks",
        description="Analyse a quadcopter end to end and write report.md with figures: hover trim, "
        "exact linear model, controllability, channels, PID loop margins and root locus, "
        "and nonlinear simulations that check the linear design.",
    )
    add_params_arguments(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--seed", type=nonnegative_int, default=1, help="seed of the random kick (default 1)")
    add_period_argument(p)
    p.add_argument(
        "--backend",
        choices=CODE_BACKENDS,
        default="auto",
        help="simulation backend (default auto: compiled C, else in-process CasADi with a warning)",
    )
    add_cache_argument(p, "cache of compiled libraries")
    p.add_argument(
        "--tuned",
        type=nonempty_path,
        default=None,
        metavar="FILE",
        help="tuned result (tuned.json of symquad tune): adds the comparison of the paper's PID, the tuned PID and LQR",
    )
    p.add_argument("--gains", action=_TunedNotGains, metavar="FILE", help=argparse.SUPPRESS)
    p.set_defaults(func=_run_report)


# ----- margins -------------------------------------------------------------------------
#: The formats ``symquad margins --out FILE`` writes, by suffix.
MARGINS_FORMATS = {".json": "json", ".txt": "text"}


def _run_margins(args: argparse.Namespace) -> int:
    import json

    from .._io import atomic_write
    from ..analysis.flown import flight_margins
    from ..control.pid import pid_controller
    from ..model.equations import build_model
    from ..report.margins_markdown import margins_text
    from .cascade_options import check_controller_options

    # the format follows the suffix of --out (a contradicting --format is an error before anything runs)
    fmt = output_format(args.out, args.format, MARGINS_FORMATS) if args.out else (args.format or "text")
    if check_controller_options(args) == "cascade":
        return _run_margins_cascade(args, fmt)
    if args.velocity is not None:
        raise ParameterError("--velocity is an option of the cascade: give --controller cascade with it")
    params = params_from_args(args)
    check_margin_inputs(params, args.gains, args.period, args.delay, args.motor_tau, bool(args.validate))
    chain = sensors_from_args(args)
    model = build_model(params)
    ctl = pid_controller(params, gains=gains_from_args(args), period=args.period)
    fm = flight_margins(model, ctl, delay=args.delay, motor_tau=args.motor_tau, validate=args.validate, sensors=chain)
    data = fm.to_dict()  # with a chain: its "sensors" object
    if fm.sensors is not None:
        data["noise"] = sensor_noise(model, ctl, fm.sensors)
    if fmt == "json":
        text = json.dumps(data, indent=2, allow_nan=False)
    else:
        text = margins_text(fm) + ("" if "noise" not in data else sensor_noise_text(data["noise"]))
    if args.out:
        print(f"wrote {atomic_write(args.out, text + chr(10))}")
    else:
        print(text)
    return 0


def _run_margins_cascade(args: argparse.Namespace, fmt: str) -> int:
    """``margins --controller cascade``: the loops at every level of the cascade (``analyze_cascade``)."""
    import json

    from .._io import atomic_write
    from ..analysis.cascade_margins import analyze_cascade
    from ..control.gains import paper_gains
    from ..model.equations import build_model
    from ..model.operating_point import reference_hover, trim
    from ..report.margins_markdown import cascade_margins_text
    from .cascade_options import cascade_from_args

    for option, given in (("--delay", args.delay), ("--motor-tau", args.motor_tau)):
        if given:
            raise ParameterError(f"{option} is not available with --controller cascade (its loop has no actuator path)")
    if gains_from_args(args) != paper_gains():
        raise ParameterError("--gains, --kp, --ki, --kd are the PID's: give the cascade's gains with --cascade FILE")
    params = params_from_args(args)
    chain = sensors_from_args(args)
    ctl = cascade_from_args(args, params, args.period)
    model = build_model(params)
    op = None
    if args.velocity is not None:
        here = reference_hover(model).x[0:3]
        op = trim(model, velocity=args.velocity, position=here)
    cm = analyze_cascade(model, ctl, op=op, validate=bool(args.validate), sensors=chain)
    text = json.dumps(cm.to_dict(), indent=2, allow_nan=False) if fmt == "json" else cascade_margins_text(cm)
    if args.out:
        print(f"wrote {atomic_write(args.out, text + chr(10))}")
    else:
        print(text)
    return 0


def check_margin_inputs(
    params: QuadParams, gains, period: float, delay: float, motor_tau: float, validate: bool
) -> None:
    """Refuse margin inputs that cannot be analysed, or not in bounded time, before anything runs.

    The gains and period must give a stable sampled attitude loop (:func:`check_design`: margins
    of an unstable loop mean nothing); ``--motor-tau`` must be 0 or resolvable by at most 200 RK4
    steps per period (at least ``period / 100``); ``--delay`` must be >= 0 and at most
    ``MAX_DELAY_STEPS`` plant steps (``MAX_VALIDATION_DELAY_STEPS`` with ``--validate``, whose
    nonlinear bisection flies the delay line), :mod:`symquad._limits`.

    Raises
    ------
    ParameterError
        Naming the option responsible.
    """
    from .._limits import MAX_DELAY_STEPS, MAX_VALIDATION_DELAY_STEPS
    from ..analysis.loop_breaking import plant_substeps
    from ..control.pid import DEFAULT_ANTIWINDUP

    max_substeps = 200
    if motor_tau < 0:
        raise ParameterError(f"--motor-tau must be >= 0 s, got {motor_tau:g}")
    if 0 < motor_tau < 2 * period / max_substeps * (1 - 1e-9):
        raise ParameterError(
            f"--motor-tau {motor_tau:g} s is too short for the controller period {period:g} s: resolving it "
            f"takes more than {max_substeps} RK4 steps per period; give 0 (instant motors) or at least "
            f"{2 * period / max_substeps:g} s"
        )
    if delay < 0:
        raise ParameterError(f"--delay must be >= 0 s, got {delay:g}")
    check_design(params, gains, period, DEFAULT_ANTIWINDUP)
    if delay > 0:
        n_sub = plant_substeps(period, delay, motor_tau)  # a delay of no whole number of plant steps fails here
        steps = round(delay * n_sub / period)
        if validate:
            limit, name = MAX_VALIDATION_DELAY_STEPS, "MAX_VALIDATION_DELAY_STEPS"
        else:
            limit, name = MAX_DELAY_STEPS, "MAX_DELAY_STEPS"
        if steps > limit:
            raise ParameterError(
                f"--delay {delay:g} s is {steps:.3g} plant steps of {period / n_sub:g} s; at most {limit} are "
                f"allowed{' with --validate' if validate else ''} ({name}): a delay of at most "
                f"{limit * period / n_sub:g} s at this period"
            )


def notch_argument(text: str) -> tuple[float, float]:
    """``--notch F0,Q``: the gyro notch's centre [Hz] and quality factor."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        f0, q = (float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be F0,Q (Hz and quality factor), got {text!r}") from None
    return f0, q


def add_sensor_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the sensor-chain options (:class:`~symquad.control.sensors.SensorChain`)."""
    g = parser.add_argument_group("sensor chain (default: the paper's idealised loop)")
    g.add_argument("--gyro-cutoff", type=finite_float, default=None, metavar="HZ", help="gyro low-pass cutoff in Hz")
    g.add_argument(
        "--gyro-noise", type=finite_float, default=None, metavar="DENSITY", help="gyro noise in rad/s/sqrt(Hz)"
    )
    g.add_argument("--notch", type=notch_argument, default=None, metavar="F0,Q", help="gyro notch: Hz, quality")
    g.add_argument("--estimator", choices=("ideal", "complementary"), default=None, help="attitude estimate")
    g.add_argument("--tau-cf", type=finite_float, default=None, metavar="S", help="complementary filter tau in s")


def sensors_from_args(args: argparse.Namespace):
    """The :class:`~symquad.control.sensors.SensorChain` of the ``[sensors]`` table of ``--params``
    and the options, which override the table's values (None when neither gives any)."""
    from ..control.sensors import SensorChain, sensor_chain_from_table

    base = None
    if getattr(args, "params", None):
        table = load_params_and_tables(args.params)[1].get("sensors")
        if table is not None:
            base = sensor_chain_from_table(table, where=f"--params {args.params}: [sensors]")

    chosen: dict[str, Any] = {
        "gyro_cutoff": getattr(args, "gyro_cutoff", None),
        "gyro_noise": getattr(args, "gyro_noise", None),
        "gyro_notch": getattr(args, "notch", None),
        "estimator": getattr(args, "estimator", None),
        "tau_cf": getattr(args, "tau_cf", None),
    }
    chosen = {k: v for k, v in chosen.items() if v is not None}
    if not chosen:
        return base
    try:
        return SensorChain(**chosen) if base is None else base.replace(**chosen)
    except ParameterError as exc:  # named as the option that was given
        msg = str(exc)
        for key in chosen:
            if msg.startswith(key):
                option = "--notch" if key == "gyro_notch" else "--" + key.replace("_", "-")
                raise ParameterError(option + msg[len(key) :]) from None
        raise


def sensor_noise(model, ctl, chain) -> dict | None:
    """The ``"noise"`` object of the margins JSON (None when the loop has no stationary noise response)."""
    from ..analysis.noise import noise_analysis

    try:
        return noise_analysis(model, ctl, chain).to_dict()
    except ParameterError:
        return None


def sensor_noise_text(noise: dict | None) -> str:
    """The noise lines of the margins text."""
    if noise is None:
        return "\nsensor noise: no stationary response (the loop the noise reaches is not stable)\n"
    fmt = ", ".join
    return (
        "\nsensor noise at hover (RMS):\n"
        f"  rotor speeds [rad/s]: {fmt(f'{v:.4g}' for v in noise['rotor_speed_rms'])}\n"
        f"  torques [N m]:        {fmt(f'{v:.4g}' for v in noise['torque_rms'])}\n"
        f"  attitude [rad]:       {fmt(f'{v:.4g}' for v in noise['attitude_rms'])}\n"
    )


def _add_margins(sub: argparse._SubParsersAction) -> None:
    from .cascade_options import add_cascade_arguments, parse_vector

    p = sub.add_parser(
        "margins",
        help="loop margins of the controller as it flies, at the torques and rotors",
        description="Break the sampled closed loop (and its continuous version) at each torque "
        "command and each rotor speed and print every verified margin: lower and upper "
        "gain margins, phase margin, crossover frequencies, delay margin, Ms, Mt, disk "
        "margin; and the multiloop disk margins at all rotors and all torques. "
        "--validate finds the gain-reduction factor and delay margin of each torque "
        "loop again on the nonlinear flight. With --controller cascade: the whole flight controller "
        "broken at every level's signal (rate, attitude, acceleration and velocity setpoints, thrust, "
        "torques, rotors), each loop's bandwidth and the separation between levels, at hover or "
        "(--velocity) on a constant-velocity trim; --validate flies its gain margins.",
    )
    add_params_arguments(p)
    add_gains_arguments(p)
    add_period_argument(p)
    p.add_argument(
        "--delay",
        type=finite_float,
        default=0.0,
        metavar="S",
        help="pure input delay on the rotor commands in s, in every loop (default 0)",
    )
    p.add_argument(
        "--motor-tau",
        type=finite_float,
        default=0.0,
        metavar="S",
        help="motor time constant tau_m in s, w' = (w_cmd - w) / tau_m (default 0: instant motors)",
    )
    p.add_argument(
        "--validate",
        action="store_true",
        help="also find the margins of each torque loop on the nonlinear flight (bisection)",
    )
    add_sensor_arguments(p)
    add_cascade_arguments(p)
    p.add_argument(
        "--velocity",
        type=lambda text: parse_vector(text, ("VX", "VY", "VZ")),
        default=None,
        metavar="VX,VY,VZ",
        help="with --controller cascade: analyse on the constant-velocity trim at this inertial velocity "
        "in m/s, the reference moving with it (default: hover)",
    )
    p.add_argument(
        "--format",
        choices=("json", "text"),
        default=None,
        help="output format (default: from the suffix of --out, .json or .txt; text on stdout)",
    )
    p.add_argument("--out", metavar="FILE", default=None, help="write to FILE (.json or .txt) instead of stdout")
    p.set_defaults(func=_run_margins)


# ----- tune ----------------------------------------------------------------------------
def _run_tune(args: argparse.Namespace) -> int:
    from .cascade_options import check_controller_options
    from .support import final_paths, staged_outputs

    cascade = check_controller_options(args) == "cascade"
    for dest, opt in _TUNE_PID_ONLY if cascade else _TUNE_CASCADE_ONLY:
        if getattr(args, dest, None) is not None:
            raise ParameterError(
                f"{opt} is an option of the PID tuner, not of --controller cascade"
                if cascade
                else f"{opt} is an option of the cascade tuner: give --controller cascade with it"
            )
    if cascade and args.out is not None:
        output_format(args.out, None, {".toml": "toml"})
    if not cascade and args.out is None:
        raise ParameterError("--out DIR is required: the folder for tuned.json and its figures")
    with staged_outputs(args, {"out": "file" if cascade else "dir"}) as stages:
        text = (_tune_cascade if cascade else _tune_pid)(args)
    sys.stdout.write(final_paths(text, stages))
    return 0


#: ``(dest, option)`` of the options of ``tune`` for the PID only, and for the cascade only.
_TUNE_PID_ONLY: tuple[tuple[str, str], ...] = (
    ("scenarios", "--scenarios"),
    ("shared_gains", "--shared-gains"),
    ("method", "--method"),
)
_TUNE_CASCADE_ONLY: tuple[tuple[str, str], ...] = (
    ("min_phase_margin", "--min-phase-margin"),
    ("min_delay_margin", "--min-delay-margin"),
    ("loops", "--loops"),
    ("max_iter", "--max-iter"),
)


def _tune_pid(args: argparse.Namespace) -> str:
    import json

    from .._io import atomic_path
    from .._limits import MAX_SCENARIOS, check_count
    from ..design.constraints import MarginBounds
    from ..design.tuning import compare_flights, format_result, tune
    from ..report.tuning_figures import convergence_figure, flights_figure

    params = params_from_args(args)
    scenarios = 18 if args.scenarios is None else args.scenarios
    if scenarios < 3:
        raise ParameterError(f"--scenarios must be at least 3 (kicks, the step and the torque case), got {scenarios}")
    check_count("--scenarios", scenarios, scenarios, MAX_SCENARIOS, "MAX_SCENARIOS", "tune on fewer flights")
    bounds = MarginBounds(
        max_ms=args.max_ms, min_disk_margin=args.min_disk_margin, min_gain_margin=args.min_gain_margin
    )
    res = tune(
        params,
        n_kicks=scenarios - 2,
        seed=args.seed,
        bounds=bounds,
        shared=bool(args.shared_gains),
        method=args.method or "exact",
    )
    out = make_dir(args.out)
    files = [res.save_json(out / "tuned.json")]
    figures = {
        "convergence.png": convergence_figure({res.method: res}),
        "flights.png": flights_figure(compare_flights(res, params)),
    }
    for name, fig in figures.items():
        with atomic_path(out / name) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
        files.append(out / name)
    if args.format == "json":
        return json.dumps(json.loads((out / "tuned.json").read_text()), indent=2) + "\n"
    return format_result(res) + "\n" + "".join(f"wrote {f}\n" for f in files)


def _tune_cascade(args: argparse.Namespace) -> str:
    """``tune --controller cascade``: the outer loops tuned on the exact linearisation
    (:func:`symquad.design.cascade_tuning.tune_cascade`), the [cascade] table written to ``--out``."""
    import json

    from ..control.pid import DEFAULT_PERIOD
    from ..design.cascade_tuning import CascadeBounds, tune_cascade
    from ..model.equations import build_model
    from .cascade_options import cascade_from_args

    params = params_from_args(args)
    ctl = cascade_from_args(args, params, DEFAULT_PERIOD)
    bounds = CascadeBounds(
        min_gain_margin=args.min_gain_margin,
        min_phase_margin=45.0 if args.min_phase_margin is None else args.min_phase_margin,
        min_delay_margin=0.02 if args.min_delay_margin is None else args.min_delay_margin,
        max_ms=args.max_ms,
        min_disk_margin=args.min_disk_margin,
    )
    res = tune_cascade(
        build_model(params),
        ctl,
        loops=args.loops or ("position", "velocity"),
        constraints=bounds,
        max_iter=300 if args.max_iter is None else args.max_iter,
        seed=args.seed,
    )
    wrote = ""
    if args.out is not None:
        wrote = f"wrote {res.save_toml(args.out)}\n"
    if args.format == "json":
        return json.dumps(res.to_dict(), indent=2) + "\n"
    return res.summary() + "\n" + wrote


def _tune_loops(text: str) -> tuple[str, ...]:
    """``--loops position,velocity``: the outer loops to tune, each once."""
    from ..design.cascade_tuning import OUTER_LOOPS

    names = tuple(t.strip() for t in text.split(","))
    for n in names:
        if n not in OUTER_LOOPS:
            raise argparse.ArgumentTypeError(f"unknown loop {n!r}; allowed: {', '.join(OUTER_LOOPS)}")
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"a loop is named twice: {text!r}")
    return names


def _add_tune(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune",
        help="tune the attitude PID on the nonlinear flight, or the cascade's outer loops, under margin constraints",
        description="Tune the PID gains by minimising the squared attitude error plus weighted "
        "torque effort over seeded nonlinear flights (kicks up to 300 deg/s, a step, a "
        "constant torque; 10 s each, rotor clamp active), with the exact gradient through "
        "the flights and the margins as constraints (IPOPT), or by the paper's "
        "finite-difference gradient descent. Writes tuned.json, convergence.png and "
        "flights.png (the paper's gains against the tuned) into --out. With --controller cascade: "
        "tune the cascade's position and velocity gains (inner loops fixed) on its exact "
        "linearisation at hover (squared position error of reference and wind-force steps plus "
        "acceleration effort) under gain, phase and delay margins at the acceleration and velocity "
        "setpoints (COBYLA); --out FILE.toml receives the tuned [cascade] table, which --cascade reads.",
    )
    add_params_arguments(p)
    from .cascade_options import add_cascade_arguments, positive_int

    add_cascade_arguments(p)
    p.add_argument(
        "--scenarios",
        type=nonnegative_int,
        default=None,
        metavar="N",
        help="tuning flights: N - 2 kicks, the step and the torque case (default 18; PID only)",
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the tuning flights (default 0)")
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--min-disk-margin",
        type=positive_float,
        default=None,
        metavar="A",
        help="smallest balanced disk margin alpha of each sampled attitude loop (cascade: outer loop), in (0, 2)",
    )
    group.add_argument(
        "--max-ms",
        type=positive_float,
        default=None,
        metavar="M",
        help="largest sensitivity peak Ms of each sampled attitude loop (cascade: outer loop) (> 1)",
    )
    p.add_argument(
        "--min-gain-margin",
        type=positive_float,
        default=2.0,
        metavar="G",
        help="each loop stays stable for loop-gain factors in [1/G, G] (default 2)",
    )
    p.add_argument(
        "--shared-gains",
        action="store_true",
        default=None,
        help="one (kd, kp, ki) for all axes (default: per axis; PID only)",
    )
    p.add_argument(
        "--method",
        choices=("exact", "finite-difference"),
        default=None,
        help="exact gradient with IPOPT (default) or the finite-difference gradient descent baseline (PID only)",
    )
    c = p.add_argument_group("the cascade's outer loops (with --controller cascade)")
    c.add_argument(
        "--min-phase-margin",
        type=positive_float,
        default=None,
        metavar="DEG",
        help="smallest phase margin at each acceleration and velocity setpoint, in (0, 180) deg (default 45)",
    )
    c.add_argument(
        "--min-delay-margin",
        type=positive_float,
        default=None,
        metavar="S",
        help="smallest delay margin at each acceleration and velocity setpoint [s] (default 0.02)",
    )
    c.add_argument(
        "--loops",
        type=_tune_loops,
        default=None,
        metavar="LOOPS",
        help="the loops to tune, comma-separated: position (pos_p), velocity (vel_p, vel_i, vel_d) "
        "(default position,velocity)",
    )
    c.add_argument(
        "--max-iter",
        type=positive_int,
        default=None,
        metavar="N",
        help="COBYLA's evaluation limit (default 300)",
    )
    p.add_argument("--format", choices=("json", "text"), default="text", help="what to print (default text)")
    p.add_argument(
        "--out",
        metavar="PATH",
        default=None,
        help="output folder (required for the PID); with --controller cascade a .toml file for the tuned "
        "[cascade] table",
    )
    p.set_defaults(func=_run_tune)


_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    _add_info,
    _add_linearize,
    _add_codegen,
    _add_simulate,
    _add_report,
    _add_fmu,
    _add_montecarlo,
    _add_margins,
    _add_tune,
]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``symquad`` command."""
    parser = Parser(
        prog="symquad",
        description="Quadcopter equations of motion built symbolically in CasADi: "
        "parameters, linear models, generated C code and simulations.",
    )
    parser.add_argument("--version", action="version", version=f"symquad {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in _COMMANDS:
        add(sub)
    return finish_parser(parser)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    Examples
    --------
    >>> main(["info", "--preset", "gibiansky"])  # doctest: +ELLIPSIS
    symquad ...
    0
    """
    return run(build_parser(), argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
