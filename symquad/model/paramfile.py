"""Parameter sets as data: the one dict form of a :class:`~symquad.model.params.QuadParams`, TOML text and files.

Every serialisation of a parameter set goes through :func:`params_to_dict` /
:func:`params_from_dict` (TOML files, the JSON of linear models, the metadata of results), so
a parameter set reads back equal wherever it was written. TOML is read with :mod:`tomllib`
(never executed) and written with ``tomli_w``.

File format::

    name = "gibiansky"
    mass = 0.5            # kg
    Ixx = 0.005           # kg m^2 (Iyy, Izz likewise)
    k = 3e-06             # N s^2/rad^2
    b = 1e-07             # N m s^2/rad^2
    w_max = 1000.0        # rad/s
    gravity = 9.81        # m/s^2 (optional)
    kd = 0.25             # kg/s (optional)
    kv_over_kt = 1.0      # (optional)

    [layout]              # either arms and spins ...
    arms = [[0.0, 0.25, 0.0], ...]
    spins = [1, -1, 1, -1]
    # ... or type = "plus" | "x" and arm_length = 0.25
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import tomli_w

from .._checks import as_path
from .._io import atomic_write
from .._userfile import check_shape, parse_toml, read_text
from ..errors import ParameterError
from .params import QuadParams, RotorLayout, param_fields, plus_layout, x_layout

__all__ = [
    "params_to_dict",
    "params_from_dict",
    "params_to_toml",
    "params_from_toml",
    "load_params",
    "load_params_and_tables",
    "save_params",
    "EXTRA_TABLES",
]

_REQUIRED = ("mass", "Ixx", "Iyy", "Izz", "k", "b", "w_max", "layout")
_OPTIONAL = ("gravity", "kd", "kv_over_kt", "name")


def params_to_dict(params: QuadParams) -> dict[str, Any]:
    """A parameter set as plain data (floats, ints, strings, lists): TOML- and JSON-ready.

    Examples
    --------
    >>> from symquad import presets
    >>> params_from_dict(params_to_dict(presets.gibiansky())) == presets.gibiansky()
    True
    """
    if not isinstance(params, QuadParams):
        raise ParameterError(f"params must be a QuadParams, got {type(params).__name__}")
    d: dict[str, Any] = {"name": params.name}
    d.update({f.name: getattr(params, f.name) for f in param_fields()})
    lay = params.layout
    d["layout"] = {"name": lay.name, "arms": [list(a) for a in lay.arms], "spins": list(lay.spins)}
    return d


def _keys(keys: Any) -> list[Any]:
    """Keys sorted for a message, whatever their types (a dict from Python may mix them)."""
    return sorted(keys, key=lambda k: (type(k).__name__, str(k)))


def _layout_from_table(tab: Any) -> RotorLayout:
    if not isinstance(tab, dict):
        raise ParameterError(f"layout must be a table, got {tab!r}")
    if "arm_length" in tab or "type" in tab:
        unknown = set(tab) - {"type", "arm_length"}
        if unknown:
            raise ParameterError(
                f"unknown key(s) in [layout]: {_keys(unknown)}; with 'type' allowed: ['type', 'arm_length']"
            )
        for key in ("type", "arm_length"):
            if key not in tab:
                raise ParameterError(f"missing key layout.{key}")
        kind = tab["type"]
        makers = {"plus": plus_layout, "x": x_layout}
        if not isinstance(kind, str) or kind not in makers:
            raise ParameterError(f"layout.type must be one of {sorted(makers)}, got {kind!r}")
        try:
            return makers[kind](tab["arm_length"])
        except ParameterError as exc:
            msg = str(exc)
            raise ParameterError(msg if msg.startswith("layout.") else f"layout.{msg}") from None
    unknown = set(tab) - {"arms", "spins", "name"}
    if unknown:
        raise ParameterError(
            f"unknown key(s) in [layout]: {_keys(unknown)}; "
            "allowed: ['arms', 'spins', 'name'] or ['type', 'arm_length']"
        )
    for key in ("arms", "spins"):
        if key not in tab:
            raise ParameterError(f"missing key layout.{key}")
    return RotorLayout(arms=tab["arms"], spins=tab["spins"], name=tab.get("name", "custom"))


def params_from_dict(data: Any) -> QuadParams:
    """The parameter set of :func:`params_to_dict`'s form (the TOML tables, parsed).

    Raises
    ------
    ParameterError
        On an unknown key, a missing required key or an invalid value.
    """
    if not isinstance(data, dict):
        raise ParameterError(f"a parameter set must be a table of keys, got {type(data).__name__}")
    check_shape(data, what="parameter set", max_depth=8, max_items=64)
    unknown = set(data) - set(_REQUIRED) - set(_OPTIONAL)
    if unknown:
        raise ParameterError(f"unknown key(s) {_keys(unknown)}; allowed: {sorted(_REQUIRED + _OPTIONAL)}")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise ParameterError(f"missing required key(s) {missing}")
    kwargs = {k: data[k] for k in _REQUIRED + _OPTIONAL if k in data and k != "layout"}
    return QuadParams(layout=_layout_from_table(data["layout"]), **kwargs)


def params_to_toml(params: QuadParams) -> str:
    """Serialise a parameter set as TOML text (floats round-trip exactly).

    Examples
    --------
    >>> from symquad import presets
    >>> params_from_toml(params_to_toml(presets.gibiansky())) == presets.gibiansky()
    True
    """
    return "# symquad parameter set (SI units: kg, m, s, rad)\n" + tomli_w.dumps(params_to_dict(params))


def params_from_toml(text: str) -> QuadParams:
    """Parse TOML text into a :class:`~symquad.model.params.QuadParams` (see the module docstring).

    Parameters
    ----------
    text : str
        TOML document.

    Returns
    -------
    QuadParams

    Raises
    ------
    ParameterError
        On a syntax error, an unknown key, a missing required key or an invalid value.

    Examples
    --------
    >>> params_from_toml('''mass = 0.5
    ... Ixx = 5e-3
    ... Iyy = 5e-3
    ... Izz = 1e-2
    ... k = 3e-6
    ... b = 1e-7
    ... w_max = 1000.0
    ... [layout]
    ... type = "plus"
    ... arm_length = 0.25''').layout.name
    'plus'
    """
    if not isinstance(text, str):
        raise ParameterError(f"parameter text must be a str of TOML, got {type(text).__name__}")
    return params_from_dict(parse_toml(text, what="parameter file"))


def load_params(path: str | os.PathLike) -> QuadParams:
    """Read a parameter set from a TOML file (UTF-8; see :func:`params_from_toml`).

    The file is read as every user file is (:mod:`symquad._userfile`): a regular file only (a
    FIFO or device is refused before reading), at most 16 MiB, strict UTF-8.

    Raises
    ------
    ParameterError
        If the path is empty, the file cannot be read, is not a regular file, is too large, is
        not UTF-8 or does not hold a valid parameter set; the message names the file.
    """
    path = as_path("params file", path)
    text = read_text(path, what="params file")
    label = f"params file {str(path)!r}"
    try:
        return params_from_dict(parse_toml(text, what=label))
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith(label) else f"{label}: {msg}") from None


#: Tables a parameter file may hold for the layers above the model (their readers check them).
EXTRA_TABLES: tuple[str, ...] = ("sensors", "cascade")


def load_params_and_tables(
    path: str | os.PathLike, tables: tuple[str, ...] = EXTRA_TABLES
) -> tuple[QuadParams, dict[str, dict[str, Any]]]:
    """A parameter set and the extra tables of its file (e.g. ``[sensors]``), unread.

    The tables named in ``tables`` are taken out of the file before the parameter set is read
    (which refuses any other unknown key, as :func:`load_params` does) and returned as plain
    dicts for their readers above the model layer (``[sensors]``:
    :func:`symquad.control.sensors.sensor_chain_from_table`; ``[cascade]``:
    :func:`symquad.control.cascade.cascade_from_table`). A table absent from the file is
    absent from the dict.

    Raises
    ------
    ParameterError
        As :func:`load_params`, and if a named table is not a table.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from symquad import presets
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> f = d / "quad.toml"
    >>> _ = f.write_text(params_to_toml(presets.gibiansky()) + "[sensors]" + chr(10) + "gyro_cutoff = 30.0")
    >>> params, extra = load_params_and_tables(f)
    >>> params == presets.gibiansky(), extra
    (True, {'sensors': {'gyro_cutoff': 30.0}})
    """
    for name in tables:
        if not isinstance(name, str) or name in _REQUIRED + _OPTIONAL:
            raise ParameterError(f"tables must name tables other than the parameters' keys, got {name!r}")
    path = as_path("params file", path)
    text = read_text(path, what="params file")
    label = f"params file {str(path)!r}"
    try:
        data = parse_toml(text, what=label)
        extra: dict[str, dict[str, Any]] = {}
        for name in tables:
            if name in data:
                tab = data.pop(name)
                if not isinstance(tab, dict):
                    raise ParameterError(f"[{name}] must be a table, got {tab!r}")
                extra[name] = tab
        return params_from_dict(data), extra
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith(label) else f"{label}: {msg}") from None


def save_params(params: QuadParams, path: str | os.PathLike) -> Path:
    """Write a parameter set to a TOML file, atomically; returns the path."""
    return atomic_write(as_path("params file", path), params_to_toml(params))
