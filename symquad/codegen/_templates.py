"""The C templates of the code generators, read from the package data in ``templates/``.

The templates (``templates/*.c.in``, ``*.h.in``, ``*.xml.in``, and the Makefile ``*.mk.in`` and
README ``*.md.in`` of the controller export) are model-independent text
with ``string.Template`` placeholders (``$p``, ``${step}``, ...), shipped as package data
of :mod:`symquad.codegen`. A generator reads one with :func:`read_template`, fills it in and
appends it to CasADi's generated source, so the template text is part of the source that
:func:`symquad.codegen._build.build_library` hashes into the cache key: editing a template
file gives another library.

Private to :mod:`symquad.codegen` (the driver loop, the batch, FMU and controller-export generators).
"""

from __future__ import annotations

from importlib import resources

from ..errors import CodegenError
from .ctext import c_identifier

__all__ = ["read_template", "template_names", "abi_tables"]

_PACKAGE = "symquad.codegen"
_FOLDER = "templates"
_SUFFIXES = (".c.in", ".h.in", ".xml.in", ".mk.in", ".md.in")


def template_names() -> tuple[str, ...]:
    """The names of the shipped templates, sorted (e.g. ``"driver_loop.c.in"``).

    Examples
    --------
    >>> "driver_loop.c.in" in template_names()
    True
    """
    folder = resources.files(_PACKAGE).joinpath(_FOLDER)
    return tuple(sorted(entry.name for entry in folder.iterdir() if entry.name.endswith(_SUFFIXES)))


def read_template(name: str) -> str:
    """The text of the template ``templates/<name>`` (read on each call, never cached).

    Parameters
    ----------
    name : str
        A file name in ``symquad/codegen/templates`` ending in ``.c.in``, ``.h.in``,
        ``.xml.in``, ``.mk.in`` or ``.md.in`` (no folder part).

    Returns
    -------
    str

    Raises
    ------
    CodegenError
        If ``name`` is not a template name or the file cannot be read (a broken install).

    Examples
    --------
    >>> read_template("driver_loop.c.in").startswith("/* ---- symquad driver loop $p")
    True
    """
    if not isinstance(name, str) or "/" in name or "\\" in name or not name.endswith(_SUFFIXES):
        raise CodegenError(f"template name must be a file name ending in {', '.join(_SUFFIXES)}, got {name!r}")
    try:
        return resources.files(_PACKAGE).joinpath(_FOLDER).joinpath(name).read_text(encoding="utf-8")
    except OSError as exc:
        raise CodegenError(
            f"cannot read the C template {name!r} of {_PACKAGE} (package data missing?): {exc}"
        ) from None


def abi_tables(fn, p: str) -> dict[str, str]:
    """The name and sparsity tables of CasADi's calling convention for ``fn`` (a casadi.Function
    with dense inputs and outputs) under the C symbol ``p``, as fragments for the templates:
    ``sparsity``, ``names_in``, ``names_out``, ``sp_in``, ``sp_out``.

    Input and output names are checked to be C identifiers, so nothing else reaches a C string.

    Raises
    ------
    ParameterError
        If a name is not a C identifier.
    """

    def sp(i: int, kind: str) -> str:
        r, c = (fn.size_in if kind == "in" else fn.size_out)(i)
        return f"static const casadi_int {p}_sp_{kind}{i}[3] = {{{r}, {c}, 1}};\n"

    def cases(values) -> str:
        return "".join(f"    case {i}: return {v};\n" for i, v in enumerate(values))

    names_in = [c_identifier(s, f"input name of {p!r}") for s in fn.name_in()]
    names_out = [c_identifier(s, f"output name of {p!r}") for s in fn.name_out()]
    return dict(
        sparsity="".join(sp(i, "in") for i in range(fn.n_in())) + "".join(sp(j, "out") for j in range(fn.n_out())),
        names_in=cases(f'"{s}"' for s in names_in),
        names_out=cases(f'"{s}"' for s in names_out),
        sp_in=cases(f"{p}_sp_in{i}" for i in range(fn.n_in())),
        sp_out=cases(f"{p}_sp_out{j}" for j in range(fn.n_out())),
    )
