"""The one way symquad writes a file: atomically, through a temporary file in the target's folder.

A file is written to a temporary name in the same folder and then renamed over the target
with :func:`os.replace`, so a reader (or a second process writing the same file) never sees
a half-written file; on any failure the temporary file is removed. :func:`atomic_write`
writes bytes or text; :func:`atomic_path` gives a temporary path to writers that want a file
name (matplotlib's ``savefig``, animation writers) and installs it when they are done.
Failures raise :class:`~symquad.errors.OutputError` (an ``OSError``) naming the path.
:func:`jsonable` turns results into what :func:`json.dumps` writes as strict JSON.
"""

from __future__ import annotations

import contextlib
import math
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .errors import OutputError

__all__ = ["atomic_write", "atomic_path", "make_dir", "jsonable"]


def _fail(what: str, path: Path, exc: OSError) -> OutputError:
    return OutputError(f"cannot {what} {str(path)!r}: {exc.strerror or exc}", exc.errno, str(path))


def _temp_name(path: Path) -> Path:
    # the suffix is kept so that writers that pick a format from it (savefig) pick the right one
    return path.parent / f".{path.stem}.{secrets.token_hex(8)}.tmp{path.suffix}"


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path``; renamed onto ``path`` when the block ends without error.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_path(d / "b.txt") as tmp:
    ...     _ = tmp.write_text("done")
    >>> (d / "b.txt").read_text(), len(list(d.iterdir()))
    ('done', 1)
    """
    path = Path(path)
    make_dir(path.parent)
    tmp = _temp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        _unlink(tmp)
        raise _fail("write", path, exc) from None
    except BaseException:
        _unlink(tmp)
        raise


def _unlink(tmp: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)


def atomic_write(path: str | os.PathLike, data: bytes | str, encoding: str = "utf-8") -> Path:
    """Write ``data`` to ``path`` atomically; create missing parent folders.

    Parameters
    ----------
    path : path-like
        Target file.
    data : bytes or str
        Content; a ``str`` is encoded with ``encoding``.

    Returns
    -------
    pathlib.Path
        The target path.

    Raises
    ------
    OutputError
        If the folder cannot be created or the file cannot be written (names the path).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> atomic_write(d / "a.txt", "hi").read_text()
    'hi'
    """
    path = Path(path)
    make_dir(path.parent)
    raw = data.encode(encoding) if isinstance(data, str) else bytes(data)
    with atomic_path(path) as tmp:
        # mode 0o666 lets the umask decide, as for any file the user creates (mkstemp gives 0600)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
    return path


def make_dir(path: str | os.PathLike, name: str = "output folder") -> Path:
    """Create the folder ``path`` (and its parents) if missing.

    Raises
    ------
    OutputError
        If it cannot be created, or exists and is not a folder.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError as exc:
        raise _fail(f"use {name} (it exists and is not a folder)", path, exc) from None
    except OSError as exc:
        raise _fail(f"create {name}", path, exc) from None
    if not path.is_dir():
        raise OutputError(f"cannot use {name} {str(path)!r}: it exists and is not a folder")
    return path


def jsonable(v: Any) -> Any:
    """``v`` with numpy scalars as Python numbers, tuples as lists and non-finite floats as None
    (strict JSON, which ``json.load`` and every other reader take), nested dicts and lists too.

    Examples
    --------
    >>> import numpy as np
    >>> jsonable({"a": (np.float64(1.5), float("inf")), "b": np.int64(2), "c": np.bool_(True)})
    {'a': [1.5, None], 'b': 2, 'c': True}
    """
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    import numpy as np  # here: writing a file needs no numpy

    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v
