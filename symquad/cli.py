"""The ``symquad`` command line: argparse subcommands over the library.

Every subcommand takes the quadcopter as ``--preset NAME`` or ``--params FILE.toml``.
A :class:`~symquad.errors.SymquadError` (bad input, infeasible trim, failed compile) is
printed as one line ``symquad: error: ...`` on stderr with exit status 2, as argparse does
for bad usage.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Sequence

from . import __version__, presets
from .errors import SymquadError
from .params import QuadParams, load_params

__all__ = ["main", "build_parser"]


def add_params_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the mutually exclusive ``--preset`` / ``--params`` options."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--preset", choices=presets.names(), default=None,
                       help=f"built-in parameter set (default: {presets.DEFAULT})")
    group.add_argument("--params", metavar="FILE", default=None, help="parameter set from a TOML file")


def params_from_args(args: argparse.Namespace) -> QuadParams:
    """The parameter set chosen by ``--preset`` / ``--params`` (the default preset if neither)."""
    if getattr(args, "params", None):
        return load_params(args.params)
    return presets.get(getattr(args, "preset", None) or presets.DEFAULT)


# ----- info ----------------------------------------------------------------------------
def format_info(params: QuadParams) -> str:
    """The text ``symquad info`` prints for a parameter set."""
    rows = [
        ("mass", params.mass, "kg"),
        ("gravity", params.gravity, "m/s^2"),
        ("Ixx", params.Ixx, "kg m^2"),
        ("Iyy", params.Iyy, "kg m^2"),
        ("Izz", params.Izz, "kg m^2"),
        ("k (thrust constant)", params.k, "N s^2/rad^2"),
        ("b (drag-torque constant)", params.b, "N m s^2/rad^2"),
        ("kd (linear drag)", params.kd, "kg/s"),
        ("kv_over_kt", params.kv_over_kt, "-"),
        ("w_max", params.w_max, "rad/s"),
    ]
    lines = [f"symquad {__version__}: parameter set {params.name!r}", ""]
    lines += [f"  {name:<26}{value:>14.6g}  {unit}" for name, value, unit in rows]
    lines += ["", f"  layout {params.layout.name!r} (arm vector [m], spin: +1 = clockwise from above)"]
    for i, (arm, spin) in enumerate(zip(params.layout.arms, params.layout.spins), start=1):
        lines.append(f"    rotor {i}: ({arm[0]:+.4f}, {arm[1]:+.4f}, {arm[2]:+.4f})  spin {spin:+d}")
    lines += [
        "",
        f"  {'hover rotor speed':<26}{params.hover_speed:>14.1f}  rad/s  ({params.hover_speed * 60 / (2 * 3.141592653589793):.0f} rpm)",
        f"  {'hover thrust (weight)':<26}{params.weight:>14.4g}  N",
        f"  {'maximum thrust':<26}{params.max_thrust:>14.4g}  N",
        f"  {'thrust margin':<26}{params.thrust_to_weight:>14.3f}  x weight",
    ]
    return "\n".join(lines)


def _run_info(args: argparse.Namespace) -> int:
    print(format_info(params_from_args(args)))
    return 0


def _add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="print a parameter set with units and its hover point",
                       description="Print the parameters with units, the hover rotor speed and the thrust margin.")
    add_params_arguments(p)
    p.set_defaults(func=_run_info)


# ----- linearize -----------------------------------------------------------------------
def _run_linearize(args: argparse.Namespace) -> int:
    from .errors import ParameterError
    from .linear import linearize
    from .linexport import linear_to_json, linear_to_text, save_linear
    from .model import build_model
    from .trim import trim

    if args.format in ("npz", "mat") and not args.out:
        raise ParameterError(f"--format {args.format} writes a binary file: give --out FILE")
    model = build_model(params_from_args(args))
    op = trim(model, velocity=args.velocity, yaw=args.yaw)
    sys_ = linearize(model, op, outputs=args.outputs, inputs=args.inputs)
    if args.out:
        print(f"wrote {save_linear(sys_, args.out, format=args.format)}")
    else:
        print(linear_to_json(sys_) if args.format == "json" else linear_to_text(sys_))
    return 0


def _add_linearize(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("linearize", help="exact linear model about hover or steady flight",
                       description="Trim the model (hover, or steady flight at --velocity) and write its exact "
                                   "linearisation: JSON on stdout by default.")
    add_params_arguments(p)
    p.add_argument("--velocity", nargs=3, type=float, metavar=("VX", "VY", "VZ"), default=(0.0, 0.0, 0.0),
                   help="inertial velocity of the trim [m/s] (default: hover)")
    p.add_argument("--yaw", type=float, default=0.0, metavar="RAD", help="yaw angle of the trim [rad]")
    p.add_argument("--inputs", choices=("rotors", "virtual"), default="rotors",
                   help="rotor speeds w1..w4 or virtual inputs T, tau_phi, tau_theta, tau_psi")
    p.add_argument("--outputs", choices=("full", "attitude", "position"), default="full",
                   help="full state, attitude (phi theta psi) or position and yaw (x y z psi)")
    p.add_argument("--format", choices=("json", "npz", "mat", "text"), default="json", help="output format")
    p.add_argument("--out", metavar="FILE", default=None, help="write to FILE (required for npz and mat)")
    p.set_defaults(func=_run_linearize)


#: Functions that add one subcommand each; a subcommand sets ``func`` to its runner.
_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [_add_info, _add_linearize]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``symquad`` command."""
    parser = argparse.ArgumentParser(
        prog="symquad",
        description="Quadcopter equations of motion built symbolically in CasADi: "
                    "parameters, linear models, generated C code and simulations.",
    )
    parser.add_argument("--version", action="version", version=f"symquad {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in _COMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    Examples
    --------
    >>> main(["info", "--preset", "gibiansky"])  # doctest: +ELLIPSIS
    symquad ...
    0
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SymquadError as exc:
        print(f"symquad: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
