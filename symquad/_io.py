"""Atomic file writes shared by every module that writes files.

A file is written to a temporary name in the same folder and then renamed over the target
with :func:`os.replace`, so a reader (or a second process writing the same file) never sees
a half-written file.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

__all__ = ["atomic_write", "make_dir"]

from .errors import ParameterError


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
    ParameterError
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
    tmp = path.parent / f".{path.name}.{secrets.token_hex(8)}.tmp"
    try:
        # mode 0o666 lets the umask decide, as for any file the user creates (mkstemp gives 0600)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as exc:
        raise ParameterError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise ParameterError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
        raise
    return path


def make_dir(path: str | os.PathLike, name: str = "output folder") -> Path:
    """Create the folder ``path`` (and its parents) if missing.

    Raises
    ------
    ParameterError
        If it cannot be created, or exists and is not a folder.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ParameterError(f"{name} {str(path)!r} exists and is not a folder") from None
    except OSError as exc:
        raise ParameterError(f"cannot create {name} {str(path)!r}: {exc.strerror or exc}") from None
    return path
