"""The cascaded flight controller as standalone C: ``<name>_step`` for a firmware or a simulator.

:func:`export_controller` writes into a folder, from the package templates
``templates/controller_*``:

* ``<name>.c``: CasADi's generated code of the law :func:`controller_law` (``<name>_law(x,
  rates, z, r, k) -> (w, z_next)``, the controller's own :attr:`~symquad.control.cascade.CascadeController.function`)
  and symquad's wrapper: the vector ``k`` baked in as ``const double <name>_k[]`` with a comment
  per entry, ``<name>_init(memory, estimate)`` (:meth:`~symquad.control.cascade.CascadeController.initial_memory`)
  and ``int <name>_step(estimate, rates, setpoint, memory, rotor_cmd)``, the memory explicit, read
  and replaced (work arrays on the stack: no heap, no static state);
* ``<name>.h``: the prototypes, and every index of the estimate, the setpoint, the memory and ``k``
  as a ``#define`` with its unit in a comment (the sizes read from
  :data:`~symquad.control.cascade.CASCADE_STATE_LAYOUT`, :data:`~symquad.control.cascade.CASCADE_SETPOINT_LAYOUT`
  and :data:`~symquad.control.cascade.CASCADE_VECTOR_LAYOUT`, never written down here);
* a ``Makefile`` (static library ``lib<name>.a`` and an ``example``; ``-std=c99 -Wall -Wextra
  -pedantic -Werror`` kept whatever ``CFLAGS`` the user gives), an example ``main.c`` that takes a
  few samples at a fixed estimate, and a ``README.md`` with every index, unit and value.

Every string that reaches the C is checked (``name`` a C identifier) or escaped (the parameter
set's name, in comments). Each file is written atomically; files of other names in the folder are
left alone (``symquad codegen --controller cascade --out DIR`` stages the folder, so that it holds
only what the run wrote).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from string import Template
from typing import Any

import casadi as ca
import numpy as np

from .._checks import as_int, as_path, as_vector
from .._io import atomic_write, make_dir
from .._version import __version__
from ..control.cascade import (
    CASCADE_SETPOINT_LAYOUT,
    CASCADE_SETPOINT_UNITS,
    CASCADE_STATE_LAYOUT,
    CASCADE_STATE_UNITS,
    CASCADE_VECTOR_LAYOUT,
    CascadeController,
    cascade_fields,
)
from ..errors import CodegenError, ParameterError
from ..model.equations import N_STATES, STATE_LABELS, STATE_UNITS
from ..model.params import PARAM_LABELS, PARAM_UNITS
from ._build import casadi_source
from ._templates import read_template
from .ctext import IDENT, c_comment, markdown_code
from .standalone import example_initial_state

__all__ = ["export_controller", "controller_law", "controller_name", "vector_units", "CONTROLLER_TEMPLATES"]

#: The templates (``symquad/codegen/templates``) of the exported files, by file (``{name}`` the C name).
CONTROLLER_TEMPLATES: dict[str, str] = {
    "{name}.c": "controller_step.c.in",
    "{name}.h": "controller_step.h.in",
    "main.c": "controller_main.c.in",
    "Makefile": "controller_makefile.mk.in",
    "README.md": "controller_readme.md.in",
}
#: Rotor commands of the law (``w1..w4``).
N_ROTORS = 4
_RATES = STATE_LABELS.index("wx")
#: Most example samples (the setpoints are written into ``main.c``).
MAX_EXAMPLE_STEPS = 10_000
_MAX_NAME = 48


def controller_name(name: Any, what: str = "name") -> str:
    """``name`` if it can name the exported controller: a C identifier of at most 48 characters,
    not reserved by C (no leading ``_``, no ``__``), not ``main`` (the example's file) and not
    starting with ``casadi`` (CasADi's own symbols).

    Raises
    ------
    ParameterError
        Naming the value and what is allowed.

    Examples
    --------
    >>> controller_name("quad_ctl")
    'quad_ctl'
    >>> try:
    ...     controller_name("my ctl")
    ... except ParameterError as exc:
    ...     print(str(exc).split(" (")[0])
    name must be a C identifier
    """
    ok = (
        isinstance(name, str)
        and IDENT.match(name) is not None
        and len(name) <= _MAX_NAME
        and not name.startswith("_")
        and "__" not in name
        and name != "main"
        and not name.lower().startswith("casadi")
    )
    if not ok:
        raise ParameterError(
            f"{what} must be a C identifier (letters, digits and _, not starting with a digit or _, no __, at most "
            f"{_MAX_NAME} characters; not main, not casadi...), got {name!r}"
        )
    return str(name)


def _check_controller(controller: Any) -> CascadeController:
    if not isinstance(controller, CascadeController):
        raise ParameterError(
            f"controller must be a CascadeController (symquad.control.cascade.cascade_controller), "
            f"got {type(controller).__name__}"
        )
    return controller


def controller_law(controller: CascadeController, name: str = "symquad_controller") -> ca.Function:
    """The law the export generates: ``<name>_law(x, rates, z, r, k) -> (w, z_next)``.

    The controller's :attr:`~symquad.control.cascade.CascadeController.function` with the body
    rates as an input of their own: the rate loop reads ``rates`` where the function reads
    ``x[9:12]`` (the function's own ``rates`` input if it has one), so ``rates = x[9:12]`` gives the
    function's values exactly. Outputs: the rotor speed commands ``w`` (4) [rad/s] and the next memory.

    Raises
    ------
    ParameterError
        On a bad controller or name.
    CodegenError
        If the function's inputs are not those of the cascade (``x``, ``z``, ``r``, ``k``, optionally
        ``rates``) with the layouts' sizes, or it has no ``w`` or ``z_next`` output.

    Examples
    --------
    >>> from symquad import presets
    >>> from symquad.control.cascade import cascade_controller
    >>> law = controller_law(cascade_controller(presets.gibiansky()))
    >>> law.name(), law.name_in(), law.name_out()
    ('symquad_controller_law', ['x', 'rates', 'z', 'r', 'k'], ['w', 'z_next'])
    """
    ctl = _check_controller(controller)
    name = controller_name(name)
    fn = ctl.function
    sizes = {
        "x": N_STATES,
        "rates": 3,
        "z": len(CASCADE_STATE_LAYOUT),
        "r": len(CASCADE_SETPOINT_LAYOUT),
        "k": len(CASCADE_VECTOR_LAYOUT),
    }
    names_in = fn.name_in()
    if not {"x", "z", "r", "k"} <= set(names_in) <= set(sizes):
        raise CodegenError(f"the controller's function has inputs {names_in}; the export needs x, z, r, k (and rates)")
    for nm in names_in:
        if fn.size_in(nm) != (sizes[nm], 1):
            raise CodegenError(f"the controller's input {nm!r} is {fn.size_in(nm)}, its layout has {sizes[nm]} entries")
    for nm in ("w", "z_next"):
        if nm not in fn.name_out():
            raise CodegenError(f"the controller's function has no output {nm!r}; outputs: {fn.name_out()}")
    sym = {nm: ca.SX.sym(nm, n) for nm, n in sizes.items()}
    args = {nm: sym[nm] for nm in names_in}
    if "rates" not in names_in:
        x = sym["x"]
        args["x"] = ca.vertcat(x[:_RATES], sym["rates"], x[_RATES + 3 :])
    out = fn.call(args)
    if out["w"].shape != (N_ROTORS, 1) or out["z_next"].shape != (sizes["z"], 1):
        raise CodegenError(f"the controller's outputs w, z_next are {out['w'].shape}, {out['z_next'].shape}")
    order = ["x", "rates", "z", "r", "k"]
    return ca.Function(f"{name}_law", [sym[n] for n in order], [out["w"], out["z_next"]], order, ["w", "z_next"])


# ----- what each entry is -------------------------------------------------------------------
def vector_units() -> tuple[tuple[str, str, str], ...]:
    """``(label, unit, meaning)`` of every entry of :data:`~symquad.control.cascade.CASCADE_VECTOR_LAYOUT`.

    Examples
    --------
    >>> vector_units()[0]
    ('pos_p_xy', '1/s', 'position P, xy')
    >>> dict((lab, unit) for lab, unit, _ in vector_units())["mix01"]
    'rad^2/s^2/(N m)'
    """
    gains: dict[str, tuple[str, str]] = {}
    for fname, label, unit in cascade_fields():
        gains[fname] = (unit, label)
    plant = dict(zip(PARAM_LABELS, PARAM_UNITS))
    fixed = {
        "period": ("s", "controller period (rate and attitude loops)"),
        "mass": (plant["mass"], "mass"),
        "gravity": (plant["gravity"], "gravity"),
        "drag": (plant["kd"], "linear drag coefficient kd"),
        "Ixx": (plant["Ixx"], "inertia about body x"),
        "Iyy": (plant["Iyy"], "inertia about body y"),
        "Izz": (plant["Izz"], "inertia about body z"),
        "w_max": ("rad/s", "largest rotor speed"),
        "max_thrust": ("N", "largest collective thrust 4 k w_max^2"),
        "outer_ratio": ("-", "outer loops run every outer_ratio periods"),
    }
    out = []
    for lab in CASCADE_VECTOR_LAYOUT.labels:
        if lab in fixed:
            unit, meaning = fixed[lab]
        elif lab.startswith("tan_") and lab[4:] in gains:
            unit, meaning = "-", f"tangent of the {gains[lab[4:]][1]}"
        elif lab.startswith("loop_gain_"):
            unit, meaning = "-", f"loop-gain factor at {lab[len('loop_gain_') :]} (1: as designed)"
        elif lab.startswith("mix") and lab[3:].isdigit():
            i, j = int(lab[3]), int(lab[4])
            unit = "rad^2/s^2/N" if j == 0 else "rad^2/s^2/(N m)"
            meaning = f"mixer: squared speed of rotor {i + 1} per unit of {('T', 'tau_phi', 'tau_theta', 'tau_psi')[j]}"
        elif lab.startswith("alloc") and lab[5:].isdigit():
            i, j = int(lab[5]), int(lab[6])
            unit = "N s^2/rad^2" if i == 0 else "N m s^2/rad^2"
            meaning = f"allocation: {('T', 'tau_phi', 'tau_theta', 'tau_psi')[i]} per squared speed of rotor {j + 1}"
        else:
            field, _, key = lab.rpartition("_")
            for cand, suffix in ((lab, ""), (field, key), (lab.rsplit("_", 2)[0], "_".join(lab.rsplit("_", 2)[1:]))):
                if cand in gains:
                    unit, meaning = gains[cand][0], gains[cand][1] + (f", {suffix}" if suffix else "")
                    break
            else:
                unit, meaning = "?", "see symquad.control.cascade.CASCADE_VECTOR_LAYOUT"
        out.append((lab, unit, meaning))
    return tuple(out)


_OWN_TEXT = re.compile(r"[A-Za-z0-9 _^/()+\-.,:;=<>'\[\]]*\Z")


def _text(text: str, limit: int = 100) -> str:
    """symquad's own words (units, meanings) for a C comment or a table cell: kept as written when they
    hold no ``*``, backslash, backtick or line break (a lone ``/`` cannot open or close a comment), else
    through :func:`~symquad.codegen.ctext.c_comment`."""
    return text if len(text) <= limit and _OWN_TEXT.match(text) else c_comment(text, limit)


def _rows(labels, units) -> list[tuple[str, str]]:
    labels, units = tuple(labels), tuple(units)
    if len(labels) != len(units):
        raise CodegenError(f"{len(labels)} labels but {len(units)} units: symquad.control.cascade is inconsistent")
    return list(zip(labels, units))


def _defines(prefix: str, rows, notes=None) -> str:
    lines = []
    for i, (lab, unit) in enumerate(rows):
        note = f": {notes[i]}" if notes else ""
        macro = f"{prefix}_{lab.upper()}"
        if not IDENT.match(macro):  # layouts are symquad's own labels; still, nothing unchecked reaches the C
            raise CodegenError(f"layout label {lab!r} does not make a C macro name")
        lines.append(f"#define {macro} {i} /* [{_text(unit)}]{_text(note)} */")
    return "\n".join(lines)


def _table(rows, extra=None) -> str:
    lines = []
    for i, (lab, unit) in enumerate(rows):
        cells = [str(i), f"`{c_comment(lab)}`", _text(unit)] + ([*extra[i]] if extra else [])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _c_double(v: float) -> str:
    """A C double literal that reads back as exactly ``v`` (Python's shortest round-trip form)."""
    text = repr(float(v))
    return text if any(c in text for c in ".e") else text + ".0"


def _c_array(values) -> str:
    return "{" + ", ".join(_c_double(v) for v in values) + "}"


def _init_body(ctl: CascadeController, rows) -> str:
    """C statements for ``memory = initial_memory(estimate)``: the map is affine (checked), each entry
    a constant or a sum of estimate entries times coefficients."""
    n = len(rows)
    z0 = np.asarray(ctl.initial_memory(np.zeros(N_STATES)), dtype=float)
    if z0.shape != (n,):
        raise CodegenError(f"initial_memory gives {z0.shape} entries, the memory layout has {n}")
    M = np.column_stack([ctl.initial_memory(np.eye(N_STATES)[j]) - z0 for j in range(N_STATES)])
    rng = np.random.default_rng(20261224)
    for _ in range(2):
        xr = rng.uniform(-2.0, 2.0, N_STATES)
        if not np.allclose(ctl.initial_memory(xr), z0 + M @ xr, rtol=1e-12, atol=1e-12):
            raise CodegenError("initial_memory is not affine in the estimate; the C export cannot write it")
    lines = []
    for i, (lab, unit) in enumerate(rows):
        terms = [
            f"estimate[{j}]" if M[i, j] == 1.0 else f"{_c_double(M[i, j])} * estimate[{j}]"
            for j in range(N_STATES)
            if M[i, j] != 0.0
        ]
        if z0[i] != 0.0 or not terms:
            terms.insert(0, _c_double(z0[i]))
        lines.append(f"  memory[{i}] = {' + '.join(terms)}; /* {c_comment(lab)} [{_text(unit)}] */")
    return "\n".join(lines)


def export_controller(
    controller: CascadeController,
    out_dir: str | os.PathLike,
    *,
    name: str = "symquad_controller",
    example_state: Any = None,
    example_steps: int = 10,
) -> list[Path]:
    """Write the cascade as standalone C (``<name>.c``, ``<name>.h``, ``Makefile``, ``main.c``, ``README.md``).

    Parameters
    ----------
    controller : CascadeController
        From :func:`symquad.control.cascade.cascade_controller`: its gains, period, loop-gain factors
        and outer-loop ratio are baked into ``<name>_k``; its reference gives the example's setpoints.
    out_dir : path
        Folder to write (created if missing; files of the same names are replaced, each atomically).
    name : str
        The C name (:func:`controller_name`): files ``<name>.c``/``.h``, functions ``<name>_step``,
        ``<name>_init``, macros ``<NAME>_...``.
    example_state : array_like (12,), optional
        The example's fixed estimate; :func:`~symquad.codegen.standalone.example_initial_state` by default.
    example_steps : int
        Samples the example takes (1 to 10,000).

    Returns
    -------
    list of pathlib.Path
        The files written.

    Raises
    ------
    ParameterError
        On a bad controller, name, folder or example argument.
    OutputError
        If the folder cannot be written (an ``OSError`` too).
    CodegenError
        If CasADi cannot generate the code.

    Examples
    --------
    >>> import tempfile
    >>> from symquad import presets
    >>> from symquad.control.cascade import cascade_controller
    >>> with tempfile.TemporaryDirectory() as d:
    ...     sorted(p.name for p in export_controller(cascade_controller(presets.gibiansky()), d))
    ['Makefile', 'README.md', 'main.c', 'symquad_controller.c', 'symquad_controller.h']
    """
    ctl = _check_controller(controller)
    name = controller_name(name)
    out = as_path("out_dir", out_dir)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise ParameterError(f"out_dir {str(out)!r} exists and is not a folder (or is a symbolic link): give a folder")
    steps = as_int("example_steps", example_steps, minimum=1)
    if steps > MAX_EXAMPLE_STEPS:
        raise ParameterError(f"example_steps must be at most {MAX_EXAMPLE_STEPS}, got {steps}")
    x0 = (
        example_initial_state(ctl.params)
        if example_state is None
        else as_vector("example_state", example_state, N_STATES)
    )
    k = ctl.vector()
    if k.shape != (len(CASCADE_VECTOR_LAYOUT),) or not np.all(np.isfinite(k)):
        raise ParameterError("the controller's vector k must be finite numbers, one per CASCADE_VECTOR_LAYOUT entry")
    setpoints = ctl.setpoints(np.arange(steps) * ctl.period, x0)

    law = controller_law(ctl, name)
    casadi_c, _ = casadi_source([law], name)
    NAME = name.upper()
    x_rows = _rows(STATE_LABELS, STATE_UNITS)
    r_rows = _rows(CASCADE_SETPOINT_LAYOUT.labels, CASCADE_SETPOINT_UNITS)
    z_rows = _rows(CASCADE_STATE_LAYOUT.labels, CASCADE_STATE_UNITS)
    k_info = vector_units()
    k_rows = [(lab, unit) for lab, unit, _ in k_info]
    c_name = c_comment(ctl.params.name)
    values: dict[str, Any] = {
        "name": name,
        "NAME": NAME,
        "law": law.name(),
        "version": c_comment(__version__),
        "casadi": c_comment(getattr(ca, "__version__", "?")),
        "nx": N_STATES,
        "nr": len(r_rows),
        "nz": len(z_rows),
        "nk": len(k_rows),
        "nu": N_ROTORS,
        "period": _c_double(ctl.period),
        "outer_ratio": ctl.outer_ratio,
        "n_steps": steps,
        "params_name": c_name,
        "x_defines": _defines(f"{NAME}_X", x_rows),
        "r_defines": _defines(f"{NAME}_R", r_rows),
        "z_defines": _defines(f"{NAME}_Z", z_rows),
        "k_defines": _defines(f"{NAME}_K", k_rows, [m for _, _, m in k_info]),
        "casadi_code": casadi_c,
        "sz_arg": max(1, law.sz_arg()),
        "sz_res": max(1, law.sz_res()),
        "sz_iw": max(1, law.sz_iw()),
        "sz_w": max(1, law.sz_w()),
        "k_values": ",\n".join(
            f"  {_c_double(v)} /* [{i}] {c_comment(lab)} [{_text(unit)}]: {_text(meaning)} */"
            for i, (v, (lab, unit, meaning)) in enumerate(zip(k, k_info, strict=True))
        ),
        "init_body": _init_body(ctl, z_rows),
        "set_args": "\n".join(
            f"  arg[{i}] = {src};"
            for i, src in enumerate(["estimate", f"rates ? rates : estimate + {_RATES}", "memory", "setpoint", "k"])
        ),
        "estimate": _c_array(x0),
        "setpoints": ",\n".join(f"  {_c_array(row)}" for row in setpoints),
    }
    md = {
        **values,
        "params_name": markdown_code(ctl.params.name),
        "example_state": ", ".join(f"{lab} = {v:.6g} {unit}" for (lab, unit), v in zip(x_rows, x0)),
        "x_table": _table(x_rows),
        "r_table": _table(r_rows),
        "z_table": _table(z_rows),
        "k_table": _table(k_rows, [(f"{v:.17g}", _text(m)) for v, (_, _, m) in zip(k, k_info, strict=True)]),
    }
    texts = {}
    for fname, template in CONTROLLER_TEMPLATES.items():
        fill = md if template.endswith(".md.in") else values
        try:
            texts[fname.format(name=name)] = Template(read_template(template)).substitute(fill)
        except (KeyError, ValueError) as exc:  # a template and this module disagree: a broken install
            raise CodegenError(f"template {template!r} cannot be filled in: {exc}") from None
    folder = make_dir(out, "export folder")
    return [atomic_write(folder / fname, text) for fname, text in texts.items()]
