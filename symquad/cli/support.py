"""What every ``symquad`` subcommand gets for free: one-line errors, staged outputs, clean interrupts.

:func:`run` parses the command line with :class:`Parser` and runs the chosen subcommand so that

* **bad usage is one line**: argparse's errors, every :class:`~symquad.errors.SymquadError`
  and every ``OSError`` print ``symquad: error: ...`` on stderr and exit with status 2;
  warnings (e.g. the fallback from compiled code to CasADi's VM) print one line
  ``symquad: warning: ...``;
* **nothing is half-written**: each output a subcommand declares (its ``--out``) is checked
  before anything runs (not empty; if it exists, a regular file or a folder as declared, never a
  symbolic link, device, pipe or socket) and then *staged*: the subcommand writes into a
  temporary folder ``.NAME.symquad-partial-XXXX`` beside the target, moved into place only when
  it succeeds and removed when it fails. A run killed outright leaves that folder, whose name
  says it is incomplete, and never a partial target;
* **a folder holds what the last run wrote**: a run into an existing ``--out`` folder removes
  the files the previous run of symquad wrote there and this run did not (a step simulation
  after a kick leaves no ``animation.gif`` of the kick), as listed in the folder's manifest
  :data:`MANIFEST` (written atomically by every run, with each file's size and modification
  time); a file symquad did not write, or one changed since it was written, is never removed.
  What is replaced or removed is said in one line ``symquad: note: ...`` on stderr;
* **the format follows the suffix**: a command that writes a file in a format of its choosing
  takes the format from the file's suffix (:func:`output_format`); a ``--format`` that
  contradicts the suffix, or a suffix that names no format, is a one-line error before
  anything is written;
* **an interrupt is one line**: Ctrl-C (SIGINT) or SIGTERM removes the staging folder, prints
  ``symquad: interrupted`` and exits with 130 (143 for SIGTERM);
* **a closed pipe is quiet**: ``symquad linearize --format text | head -1`` stops without a
  message, with the status 141 (128 + SIGPIPE) a shell reports for any tool stopped that way;
* **long work shows progress** on stderr when it is a terminal (:mod:`symquad._progress`), and
  ``-q/--quiet`` silences it.

How a subcommand declares an output: give it an option whose ``dest`` is ``out`` and whose
``metavar`` is ``"DIR"`` (a folder) or ``"FILE"`` (a file); or say it explicitly with
``parser.set_defaults(_stage={"dest": "dir" | "file", ...})``. The subcommand then writes to
``args.<dest>`` as usual (it holds the staging path while it runs); paths it prints under the
staging path are shown as their final paths.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import math
import os
import secrets
import shutil
import signal
import stat
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from .._progress import LOGGER_NAME
from ..errors import ParameterError, SymquadError

__all__ = [
    "Parser",
    "run",
    "finite_float",
    "positive_float",
    "nonnegative_int",
    "nonempty_path",
    "argument_type",
    "check_output",
    "final_paths",
    "staged_outputs",
    "output_format",
    "add_gains_arguments",
    "add_cache_argument",
    "gains_from_args",
    "parse_gains",
    "MANIFEST",
    "OUTPUT_KINDS",
    "EXIT_USAGE",
    "EXIT_INTERRUPTED",
    "EXIT_PIPE",
    "Terminated",
]

#: Kinds of declared outputs.
OUTPUT_KINDS = ("dir", "file")
#: Exit status of bad input (as argparse's).
EXIT_USAGE = 2
#: Exit status after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130
#: Exit status when stdout was closed by the reader (128 + SIGPIPE).
EXIT_PIPE = 141
_PARTIAL = ".symquad-partial-"
#: The file in an output folder that lists what the last run of symquad wrote there.
MANIFEST = ".symquad-manifest.json"
_MANIFEST_FORMAT = "symquad-manifest-1"


class _Interrupted(BaseException):
    """SIGTERM turned into an exception, so that staging folders are removed on the way out."""


#: What SIGTERM raises while a subcommand runs (a subcommand that keeps finished work on an
#: interrupt catches it with KeyboardInterrupt).
Terminated = _Interrupted


# ----- argparse ---------------------------------------------------------------------------
class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line ``symquad: error: ...`` (status 2).

    Subparsers made from it are of the same class.
    """

    def error(self, message: str):
        """Print one line and exit with status 2 (argparse prints usage and several lines)."""
        message = " ".join(str(message).split())
        self.exit(EXIT_USAGE, f"symquad: error: {message} (see {self.prog} --help)\n")


def argument_type(name: str, convert: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse ``type=`` from a converter: its error names the value and what is allowed (``name``)."""

    def parse(text: str) -> Any:
        try:
            return convert(text)
        except (TypeError, ValueError, OverflowError) as exc:
            raise argparse.ArgumentTypeError(f"{text!r} is not {name}{f' ({exc})' if str(exc) else ''}") from None

    parse.__name__ = name
    return parse


def _finite(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise ValueError("")
    return v


def _positive(text: str) -> float:
    v = _finite(text)
    if v <= 0:
        raise ValueError("")
    return v


def _nonneg_int(text: str) -> int:
    v = int(text)
    if v < 0:
        raise ValueError("")
    return v


def _path(text: str) -> str:
    if not text.strip():
        raise ValueError("it is empty")
    if "\0" in text:
        raise ValueError("")
    return text


#: argparse ``type`` for a finite real number (refuses nan and inf).
finite_float = argument_type("a finite number", _finite)
#: argparse ``type`` for a finite number > 0.
positive_float = argument_type("a finite number > 0", _positive)
#: argparse ``type`` for an integer >= 0.
nonnegative_int = argument_type("an integer >= 0", _nonneg_int)
#: argparse ``type`` for a non-empty path.
nonempty_path = argument_type("a usable path", _path)


# ----- the PID gains, by name -------------------------------------------------------------
_GAINS_FORM = "--gains kp=3,ki=5.5,kd=4 (the paper's), or --kp/--ki/--kd"


def parse_gains(text: str):
    """``"kp=3,ki=5.5,kd=4"`` as :class:`~symquad.control.gains.PIDGains` (all three, by name).

    Raises
    ------
    argparse.ArgumentTypeError
        Showing the named form, for anything else (three bare numbers among it).

    Examples
    --------
    >>> parse_gains("kp=3, ki=5.5, kd=4")
    PIDGains(kd=4.0, kp=3.0, ki=5.5)
    """
    from ..control.gains import PIDGains

    values: dict[str, float] = {}
    for part in (p.strip() for p in text.split(",")):
        name, eq, value = part.partition("=")
        name = name.strip().lower()
        if not eq or name not in ("kp", "ki", "kd") or name in values:
            raise argparse.ArgumentTypeError(f"gains are named: {_GAINS_FORM}; got {text!r}")
        try:
            values[name] = _finite(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}={value.strip()!r} is not a finite number") from None
    if set(values) != {"kp", "ki", "kd"}:
        missing = ", ".join(n for n in ("kp", "ki", "kd") if n not in values)
        raise argparse.ArgumentTypeError(f"--gains needs kp, ki and kd (missing {missing}): {_GAINS_FORM}")
    return PIDGains.of(values, "--gains")


class _GainsOption(argparse.Action):
    """``--gains kp=..,ki=..,kd=..`` (one word, or words that join into it); bare numbers are refused."""

    def __call__(self, parser, namespace, values, option_string=None):
        words = values if isinstance(values, list) else [values]
        if not all("=" in w for w in words):
            parser.error(f"argument --gains: gains are named: {_GAINS_FORM}; got {' '.join(words)!r}")
        text = ",".join(words)
        try:
            setattr(namespace, self.dest, parse_gains(text))
        except (argparse.ArgumentTypeError, ParameterError) as exc:
            parser.error(f"argument --gains: {exc}")


class _OneGain(argparse.Action):
    """``--kp V`` (``--ki``, ``--kd``): one gain by name, the others as they are."""

    def __call__(self, parser, namespace, values, option_string=None):
        name = self.dest.removeprefix("gain_")
        try:
            namespace.gains = namespace.gains.replace(**{name: values})
        except ParameterError as exc:
            parser.error(f"argument --{name}: {exc}")


def add_gains_arguments(parser: argparse.ArgumentParser, default: Any = None) -> None:
    """Add ``--gains kp=..,ki=..,kd=..`` and ``--kp``, ``--ki``, ``--kd`` (later options win); the
    command reads :func:`gains_from_args`. The default is the paper's gains."""
    from ..control.gains import paper_gains

    parser.add_argument(
        "--gains",
        nargs="+",
        action=_GainsOption,
        default=paper_gains() if default is None else default,
        metavar="kp=..,ki=..,kd=..",
        help="PID gains by name (default the paper's kp=3,ki=5.5,kd=4)",
    )
    for name, unit in (("kp", "1/s^2"), ("ki", "1/s^3"), ("kd", "1/s")):
        parser.add_argument(
            f"--{name}",
            dest=f"gain_{name}",
            type=finite_float,
            action=_OneGain,
            metavar="V",
            help=f"the {name} gain [{unit}], the others as given or the paper's",
        )


def add_cache_argument(parser: argparse.ArgumentParser, what: str = "cache of compiled code") -> None:
    """``--cache-dir DIR``, the folder of compiled code (default: ``$SYMQUAD_CACHE_DIR`` or the
    user's cache folder, :func:`symquad.codegen.generate.resolve_cache_dir`)."""
    parser.add_argument(
        "--cache-dir",
        type=nonempty_path,
        default=None,
        metavar="DIR",
        help=f"{what} (default $SYMQUAD_CACHE_DIR or ~/.cache/symquad)",
    )


def gains_from_args(args: argparse.Namespace):
    """The gains :func:`add_gains_arguments` parsed (a :class:`~symquad.control.gains.PIDGains`)."""
    return args.gains


def declared_outputs(parser: argparse.ArgumentParser) -> dict[str, str]:
    """The outputs a (sub)parser declares: ``set_defaults(_stage=...)``, else its ``out`` option
    with metavar ``DIR`` or ``FILE``."""
    explicit = parser.get_default("_stage")
    if explicit:
        return dict(explicit)
    for action in parser._actions:  # argparse has no public accessor
        if action.dest == "out" and action.metavar in ("DIR", "FILE"):
            return {"out": "dir" if action.metavar == "DIR" else "file"}
    return {}


def finish_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Give every subcommand ``-q/--quiet`` and record the outputs it declares (``_outputs``)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    for action in subs:
        for sub in action.choices.values():
            if "--quiet" not in sub._option_string_actions:
                sub.add_argument(
                    "-q", "--quiet", action="store_true", default=argparse.SUPPRESS, help="no progress on stderr"
                )
            sub.set_defaults(_outputs=declared_outputs(sub))
    return parser


# ----- outputs ----------------------------------------------------------------------------
def output_format(
    path: Any,
    requested: str | None,
    formats: Mapping[str, str],
    *,
    option: str = "--out",
    format_option: str = "--format",
) -> str:
    """The format of an output file: the one its suffix names; ``requested`` (``--format``) must agree.

    The one rule of every symquad command that writes a file in a format of its choosing.

    Parameters
    ----------
    path : path-like
        The output file.
    requested : str or None
        The format asked for (None: take it from the suffix).
    formats : mapping of str to str
        Suffix (``".json"``, lower case) to format name.

    Raises
    ------
    ParameterError
        If the suffix names none of ``formats``, or ``requested`` contradicts it.

    Examples
    --------
    >>> output_format("m.json", None, {".json": "json", ".txt": "text"})
    'json'
    >>> try:
    ...     output_format("m.txt", "json", {".json": "json", ".txt": "text"})
    ... except ParameterError as exc:
    ...     print(str(exc).split(":")[0])
    --format json contradicts --out 'm.txt', whose suffix .txt means text
    """
    suffix = Path(os.fspath(path)).suffix.lower()
    implied = formats.get(suffix)
    if implied is None:
        known = ", ".join(f"{k} ({v})" for k, v in formats.items())
        raise ParameterError(f"{option} {os.fspath(path)!r} must end in one of {known}: the suffix says the format")
    if requested is not None and requested != implied:
        want = [k for k, v in formats.items() if v == requested]
        fix = f", or name the file *{want[0]}" if want else ""
        raise ParameterError(
            f"{format_option} {requested} contradicts {option} {os.fspath(path)!r}, whose suffix {suffix} "
            f"means {implied}: drop {format_option}{fix}"
        )
    return implied


def check_output(value: Any, kind: str, option: str = "--out") -> Path:
    """Check an output path before anything is written; returns it as a Path.

    Raises
    ------
    ParameterError
        If it is empty, or exists as something else than ``kind`` (a regular file or a
        folder): a symbolic link, a device, a pipe or a socket is never written to.
    """
    if not isinstance(value, (str, os.PathLike)) or not os.fspath(value).strip():
        raise ParameterError(f"{option} must be a non-empty path, got {value!r}")
    path = Path(value).expanduser()
    what = "folder" if kind == "dir" else "file"
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):  # to be created (the stage checks the folders above)
        return path
    except OSError as exc:
        raise ParameterError(f"cannot use output {what} {str(path)!r}: {exc.strerror or exc}") from None
    mode = st.st_mode
    if stat.S_ISLNK(mode):
        raise ParameterError(
            f"output {what} {str(path)!r} is a symbolic link; symquad writes only to regular "
            f"files and folders: give the link's target or another path"
        )
    if kind == "dir" and not stat.S_ISDIR(mode):
        kind_of = "a file" if stat.S_ISREG(mode) else _special(mode)
        raise ParameterError(f"output folder {str(path)!r} exists and is not a folder ({kind_of})")
    if kind == "file" and not stat.S_ISREG(mode):
        raise ParameterError(
            f"output file {str(path)!r} exists and is not a regular file "
            f"({'a folder' if stat.S_ISDIR(mode) else _special(mode)})"
        )
    return path


def _special(mode: int) -> str:
    for test, name in (
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a named pipe"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def _existing_ancestor(path: Path, what: str) -> Path:
    """The nearest existing folder at or above ``path.parent``; the ones in between must be creatable."""
    parent = path.parent
    while True:
        try:
            st = os.stat(parent)
        except FileNotFoundError:
            parent = parent.parent
            continue
        except OSError as exc:
            raise ParameterError(f"cannot create output {what} {str(path)!r}: {exc.strerror or exc}") from None
        if not stat.S_ISDIR(st.st_mode):
            raise ParameterError(f"cannot create output {what} {str(path)!r}: {str(parent)!r} is not a folder")
        return parent


class _Stage:
    """One declared output: its target and the staging folder the subcommand writes into."""

    def __init__(self, dest: str, kind: str, target: Path):
        self.dest, self.kind, self.target = dest, kind, target
        what = "folder" if kind == "dir" else "file"
        base = _existing_ancestor(target, what)
        name = f".{target.name or 'out'}{_PARTIAL}{secrets.token_hex(4)}"
        self.folder = base / name
        try:
            os.mkdir(self.folder)
        except OSError as exc:
            raise ParameterError(
                f"cannot create output {what} {str(target)!r}: {exc.strerror or exc} (in {str(base)!r})"
            ) from None
        # what the subcommand writes to: the folder itself, or a file of the target's name in it
        self.work = self.folder if kind == "dir" else self.folder / target.name

    def commit(self) -> None:
        """Move what was written into place (a new folder is renamed at once; an existing folder
        receives each entry, replacing files of the same names, and loses the files the previous
        run listed in its manifest that this run did not write)."""
        what = "folder" if self.kind == "dir" else "file"
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
            if self.kind == "dir":
                written = _write_manifest(self.folder)
                if not self.target.exists():
                    os.rename(self.folder, self.target)
                    return
                previous = _read_manifest(self.target)
                replaced = [f for f in written if (self.target / f).is_file()]
                _merge(self.folder, self.target)
                removed, kept = _remove_stale(self.target, previous, written)
                _note_folder(self.target, replaced, removed, kept)
            else:
                for entry in self.folder.iterdir():  # the file and any sidecar written beside it
                    final = self.target.parent / entry.name
                    if final.is_file():
                        _note(f"replaced {str(final)!r}")
                    os.replace(entry, final)
            os.rmdir(self.folder)
        except OSError as exc:
            raise ParameterError(
                f"cannot move the output {what} into {str(self.target)!r}: {exc.strerror or exc}"
            ) from None

    def discard(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def _note(text: str) -> None:
    print(f"symquad: note: {text}", file=sys.stderr)


def _files(folder: Path) -> list[str]:
    """Regular files under ``folder``, as POSIX paths relative to it (the manifest left out)."""
    out = []
    for root, dirs, names in os.walk(folder):
        dirs.sort()
        for name in sorted(names):
            rel = (Path(root) / name).relative_to(folder).as_posix()
            if rel != MANIFEST and (Path(root) / name).is_file():
                out.append(rel)
    return out


def _write_manifest(folder: Path) -> dict[str, list[int]]:
    """List what a run wrote into its staging ``folder``, with sizes and times (kept by the moves)."""
    from .._io import atomic_write

    files = {}
    for rel in _files(folder):
        st = os.stat(folder / rel)
        files[rel] = [st.st_size, st.st_mtime_ns]
    atomic_write(folder / MANIFEST, json.dumps({"format": _MANIFEST_FORMAT, "files": files}, indent=1) + "\n")
    return files


def _read_manifest(folder: Path) -> dict[str, list[int]]:
    """The previous run's list (empty if there is none or it is not symquad's)."""
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        files = data["files"] if data.get("format") == _MANIFEST_FORMAT else {}
        return {str(k): [int(v[0]), int(v[1])] for k, v in files.items()}
    except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError):
        return {}


def _remove_stale(folder: Path, previous: dict[str, list[int]], written: Mapping[str, Any]) -> tuple[list, list]:
    """Remove the files of ``previous`` this run did not write, if they are still as symquad wrote them."""
    removed, kept = [], []
    for rel, (size, mtime) in previous.items():
        parts = Path(rel).parts
        if rel in written or not parts or Path(rel).is_absolute() or ".." in parts:
            continue
        path = folder / rel
        try:
            st = os.lstat(path)
        except OSError:
            continue  # gone already
        if not stat.S_ISREG(st.st_mode) or st.st_size != size or st.st_mtime_ns != mtime:
            kept.append(rel)  # not the file symquad wrote: never removed
            continue
        os.unlink(path)
        removed.append(rel)
        for parent in path.parents:  # folders the old files were in, if now empty
            if parent == folder:
                break
            try:
                parent.rmdir()
            except OSError:
                break
    return removed, kept


def _note_folder(folder: Path, replaced: list[str], removed: list[str], kept: list[str]) -> None:
    parts = []
    if replaced:
        parts.append(f"replaced {len(replaced)} file{'s' * (len(replaced) != 1)} of an earlier run")
    if removed:
        parts.append(f"removed {', '.join(removed)} (written by the previous run, not by this one)")
    if kept:
        parts.append(f"kept {', '.join(kept)} (changed since the previous run wrote it)")
    if parts:
        _note(f"{str(folder)!r}: " + "; ".join(parts))


def _merge(src: Path, dst: Path) -> None:
    check_output(dst, "dir")
    for entry in src.iterdir():
        target = dst / entry.name
        if entry.is_dir() and not entry.is_symlink() and target.is_dir() and not target.is_symlink():
            _merge(entry, target)
            entry.rmdir()
        else:
            os.replace(entry, target)


@contextlib.contextmanager
def staged_outputs(args: argparse.Namespace, outputs: dict[str, str]) -> Iterator[list[_Stage]]:
    """Check and stage the declared ``outputs`` of ``args`` (``{dest: kind}``); see the module docstring.

    Inside the block ``args.<dest>`` is the staging path; on success the outputs are moved into
    place, on any exception (including KeyboardInterrupt) the staging folders are removed.
    """
    stages: list[_Stage] = []
    try:
        for dest, kind in outputs.items():
            value = getattr(args, dest, None)
            if value is None:
                continue
            if kind not in OUTPUT_KINDS:
                raise ValueError(f"output kind must be one of {OUTPUT_KINDS}, got {kind!r}")
            option = "--" + dest.replace("_", "-")
            stages.append(_Stage(dest, kind, check_output(value, kind, option)))
            setattr(args, dest, str(stages[-1].work))
        yield stages
        for st in stages:
            st.commit()
            setattr(args, st.dest, str(st.target))
    finally:
        for st in stages:
            if st.folder.exists():
                st.discard()


def final_paths(text: str, stages: list[_Stage]) -> str:
    """Paths under a staging folder shown as their final paths."""
    for st in stages:
        for work, final in ((st.work, st.target), (st.folder, st.target if st.kind == "dir" else st.target.parent)):
            for form in (os.path.abspath(work), str(work)):
                text = text.replace(form, str(final))
    return text


# ----- running ----------------------------------------------------------------------------
def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    text = _one_line(message) if not isinstance(message, str) else " ".join(message.split())
    if text.startswith("symquad: "):
        text = text[len("symquad: ") :]
    print(f"symquad: warning: {text}", file=sys.stderr)


@contextlib.contextmanager
def _progress_logging(quiet: bool) -> Iterator[None]:
    log = logging.getLogger(LOGGER_NAME)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("symquad: %(message)s"))
    old_level, old_propagate = log.level, log.propagate
    log.addHandler(handler)
    log.setLevel(logging.WARNING if quiet else logging.INFO)
    log.propagate = False
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(old_level)
        log.propagate = old_propagate


@contextlib.contextmanager
def _signals() -> Iterator[None]:
    """Ctrl-C raises KeyboardInterrupt (even if the shell started us with SIGINT ignored), SIGTERM
    raises :class:`_Interrupted`; the previous handlers come back afterwards."""

    def on_term(signum, frame):
        raise _Interrupted()

    try:
        old = {
            signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler),
            signal.SIGTERM: signal.signal(signal.SIGTERM, on_term),
        }
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so that the final flush does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def run(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the subcommand (``args.func``); returns the exit status.

    See the module docstring for what every subcommand gets.
    """
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error already printed in one line
        return int(exc.code or 0) if isinstance(exc.code, (int, type(None))) else EXIT_USAGE
    outputs = getattr(args, "_outputs", {}) or {}
    stages: list[_Stage] = []
    out = io.StringIO() if outputs else None
    try:
        with contextlib.ExitStack() as stack:
            stack.enter_context(_signals())
            stack.enter_context(warnings.catch_warnings())
            warnings.showwarning = _show_warning
            stack.enter_context(_progress_logging(bool(getattr(args, "quiet", False))))
            stages = stack.enter_context(staged_outputs(args, outputs))
            if out is not None:  # printed paths name the staging folder until the outputs are in place
                stack.enter_context(contextlib.redirect_stdout(out))
            status = int(args.func(args) or 0)
        if out is not None:
            sys.stdout.write(final_paths(out.getvalue(), stages))
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_PIPE
    except KeyboardInterrupt:
        print("symquad: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _Interrupted:
        print("symquad: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except SymquadError as exc:
        print(f"symquad: error: {final_paths(_one_line(exc), stages)}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a file or folder the user named cannot be read or written
        where = f" {exc.filename!r}:" if getattr(exc, "filename", None) else ""
        print(f"symquad: error:{final_paths(where, stages)} {exc.strerror or _one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
