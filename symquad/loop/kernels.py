"""The one per-process cache of prepared closed-loop code: compiled and loaded, or in process.

What the simulation runs is prepared once per process and kept here, for three users:

``"rollout"``
    :func:`symquad.sim.runner.closed_loop`: ``cl_step`` and ``cl_rollout`` of
    :func:`symquad.loop.step.closed_loop_functions` (the plain loop, or with an actuator layout);
``"batch"``
    :func:`symquad.sim.batch.batch_kernel`: the batch driver of ``cl_step`` with a monitor;
``"tuning"``
    :class:`symquad.design.cost.TuningCost`: the cost and sensitivity rollouts over ``cl_step``,
    for a sensitivity seed matrix (the gains' selectors in the controller vector).

A :class:`KernelKey` (from :func:`kernel_key`) holds everything the code depends on: what is
built, controller kind, anti-windup, substeps, chunk, actuator layout, the seed matrix, the
backend and, for compiled code, the resolved cache folder, the **resolved compiler** (``$CC``
and ``$PATH`` are read when the key is made) and the flags. The library's name is derived from
the key in one place (:func:`library_name`); ``backend="auto"`` falls back to CasADi's virtual
machine with one :class:`~symquad.codegen.generate.CompileFallbackWarning` per key.

This module sits in the ``loop`` layer: it builds the closed loop itself, while the builders of
what the batch and the tuning cost add on top (the monitor, the cost) are passed in by their
modules, one builder per kind of kernel. The cache is bounded (least recently used,
:data:`MAXSIZE` entries); :func:`cache_info` and :func:`clear` are for tests.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .._checks import as_choice, as_int
from ..codegen.batch_loop import batch_in_process, compile_batch
from ..codegen.generate import (
    CODE_BACKENDS,
    DEFAULT_FLAGS,
    compile_functions,
    resolve_cache_dir,
    resolve_compiler,
    warn_fallback,
)
from ..control.pid import ANTIWINDUP
from ..control.sensors import SensorLayout
from ..errors import CodegenError, ParameterError
from .actuator import ActuatorLayout
from .step import check_structure, closed_loop_functions

__all__ = [
    "KernelKey",
    "kernel_key",
    "library_name",
    "prepare",
    "cache_info",
    "cached_keys",
    "clear",
    "KernelCacheInfo",
    "KERNEL_KINDS",
    "MAXSIZE",
]

#: What a kernel is built for: the runner's rollout, the batch driver, the tuning cost.
KERNEL_KINDS: tuple[str, ...] = ("rollout", "batch", "tuning")
#: Most prepared kernels kept per process (least recently used dropped first).
MAXSIZE = 64
_NO_COMPILER = "<none>"
#: The short name of each controller kind in a tuning library's name.
_KIND_TAGS = {"pid": "pid", "state-feedback": "sf", "cascade": "cascade"}


@dataclass(frozen=True)
class KernelKey:
    """Everything prepared closed-loop code depends on; build it with :func:`kernel_key`.

    Attributes
    ----------
    what : str
        One of :data:`KERNEL_KINDS`.
    antiwindup, kind : str
        The controller's anti-windup and law (:data:`~symquad.loop.step.CONTROLLER_KINDS`).
    n_substeps, chunk : int
        RK4 steps per controller period; periods per rollout call (1 for the batch).
    layout : ActuatorLayout or None
        The actuator path (None: the plain closed loop).
    seeds_shape : tuple of int
        Shape of the tuning cost's sensitivity seed matrix (``()`` otherwise).
    seeds_bytes : bytes
        Its entries (float64, C order).
    backend : str
        ``"auto"``, ``"compiled"`` or ``"casadi"``.
    cache_dir : str or None
        The resolved cache folder (None for ``"casadi"``).
    compiler, flags : tuple of str
        The resolved compiler command and flags (empty for ``"casadi"``); ``("<none>", why)``
        when no compiler is found.
    sensors : SensorLayout or None
        The sensor chain's structure (None: the controller reads the true state; the key, the
        library name and the code are then exactly those of the loop without a chain).
    noise : bool
        A batch kernel whose sensor errors ``n`` are drawn per flight and period by the driver
        (:mod:`symquad.control.noise_stream`); False: ``n`` is a held input (a chain without
        random errors, or no chain), and the driver has no noise code.
    """

    what: str
    antiwindup: str
    n_substeps: int
    chunk: int
    kind: str = "pid"
    layout: ActuatorLayout | None = None
    seeds_shape: tuple[int, ...] = ()
    seeds_bytes: bytes = b""
    backend: str = "casadi"
    cache_dir: str | None = None
    compiler: tuple[str, ...] = ()
    flags: tuple[str, ...] = ()
    sensors: SensorLayout | None = None
    noise: bool = False

    @property
    def seeds(self) -> np.ndarray | None:
        """The seed matrix of a tuning kernel (None for the others)."""
        if not self.seeds_shape:
            return None
        return np.frombuffer(self.seeds_bytes, dtype=float).reshape(self.seeds_shape).copy()

    @property
    def library(self) -> str:
        """The generated library's name, :func:`library_name`."""
        return library_name(self)


def _compiler_now(compiler: Any) -> tuple[str, ...]:
    """What the compiler resolves to now (``$CC`` and ``$PATH`` may change between calls)."""
    spec = compiler if compiler is None or isinstance(compiler, str) else tuple(str(a) for a in compiler)
    return _resolved_compiler(spec, os.environ.get("CC"), os.environ.get("PATH"))


@functools.lru_cache(maxsize=16)
def _resolved_compiler(spec: str | tuple[str, ...] | None, cc: str | None, path: str | None) -> tuple[str, ...]:
    # keyed by the environment it depends on: the PATH search costs a stat per folder
    try:
        return tuple(resolve_compiler(spec))
    except CodegenError as exc:  # no compiler: "auto" falls back, "compiled" raises when building
        return (_NO_COMPILER, str(exc))


def kernel_key(
    what: str,
    antiwindup: str,
    n_substeps: int = 1,
    chunk: int = 1,
    *,
    kind: str = "pid",
    layout: ActuatorLayout | None = None,
    seeds: Any = None,
    backend: str = "auto",
    cache_dir: Any = None,
    compiler: Any = None,
    flags: Any = None,
    sensors: SensorLayout | None = None,
    noise: bool = False,
) -> KernelKey:
    """The key of a prepared kernel, with the cache folder, compiler and flags resolved now.

    Parameters
    ----------
    what : str
        One of :data:`KERNEL_KINDS`.
    antiwindup : str
        One of :data:`symquad.control.pid.ANTIWINDUP`.
    n_substeps, chunk : int
        RK4 steps per period; periods per rollout call.
    kind : str
        The control law, :data:`~symquad.loop.step.CONTROLLER_KINDS`.
    layout : ActuatorLayout, optional
        The actuator path (PID only).
    seeds : array_like (n_c, n_g), optional
        The tuning cost's sensitivity seed matrix (``"tuning"`` needs one, the others take none).
    backend : {"auto", "compiled", "casadi"}
    cache_dir : path-like, optional
        See :func:`symquad.codegen.generate.resolve_cache_dir`.
    compiler : str or list of str, optional
        See :func:`symquad.codegen.generate.resolve_compiler` (default ``$CC``, else ``cc``, ``gcc``).
    flags : list of str, optional
        Compiler flags (default :data:`~symquad.codegen.generate.DEFAULT_FLAGS`).
    sensors : SensorLayout, optional
        The sensor chain's structure (:meth:`symquad.control.sensors.SensorChain.layout`); a
        rollout or a batch for now (its ``cl_step`` takes the sensor errors ``n``).
    noise : bool
        A batch that draws the sensor errors (needs ``sensors``).

    Returns
    -------
    KernelKey

    Raises
    ------
    ParameterError
        On a bad argument.

    Examples
    --------
    >>> key = kernel_key("rollout", "reset", 1, 1000, backend="casadi")
    >>> key.library, key.compiler
    ('closed_loop_reset_s1_n1000', ())
    """
    what = as_choice("what", what, KERNEL_KINDS)
    antiwindup = as_choice("antiwindup", antiwindup, ANTIWINDUP)
    n_substeps = as_int("n_substeps", n_substeps, minimum=1)
    chunk = as_int("chunk", chunk, minimum=1)
    kind = check_structure(kind, layout, sensors)
    backend = as_choice("backend", backend, CODE_BACKENDS)
    if sensors is not None and what == "tuning":
        raise ParameterError("a sensor chain is supported in rollout and batch kernels only (for now), not 'tuning'")
    if not isinstance(noise, (bool, np.bool_)):
        raise ParameterError(f"noise must be true or false, got {noise!r}")
    if noise and (what != "batch" or sensors is None):
        raise ParameterError(f"noise=True is for a batch kernel with a sensor chain, got {what!r}, sensors={sensors!r}")
    if (seeds is None) != (what != "tuning"):
        raise ParameterError(
            f"seeds must be given for a tuning kernel and only for it, got {what!r} with seeds={seeds!r}"
        )
    shape: tuple[int, ...] = ()
    raw = b""
    if seeds is not None:
        arr = np.ascontiguousarray(seeds, dtype=float)
        if arr.ndim != 2 or 0 in arr.shape or not np.all(np.isfinite(arr)):
            raise ParameterError(f"seeds must be a finite (n_c, n_g) matrix, got shape {arr.shape}")
        shape, raw = tuple(int(n) for n in arr.shape), arr.tobytes()
    key = KernelKey(
        what=what,
        antiwindup=antiwindup,
        n_substeps=n_substeps,
        chunk=chunk,
        kind=kind,
        layout=layout,
        seeds_shape=shape,
        seeds_bytes=raw,
        backend=backend,
        sensors=sensors,
        noise=bool(noise),
    )
    if backend == "casadi":  # the code does not depend on the compiler, the flags or the folder
        return key
    if flags is None:
        flag_list = tuple(DEFAULT_FLAGS)
    elif isinstance(flags, str):
        flag_list = tuple(flags.split())
    else:
        flag_list = tuple(str(f) for f in flags)
    return dataclasses.replace(
        key, cache_dir=str(resolve_cache_dir(cache_dir)), compiler=_compiler_now(compiler), flags=flag_list
    )


def library_name(key: KernelKey) -> str:
    """The generated library's name for ``key`` (a C identifier), the one tag scheme.

    ``closed_loop_[sf_]<antiwindup>[_<layout tag>][_sen<sensor tag>]_s<substeps>_n<chunk>`` for a rollout,
    ``batch_[sf_]<antiwindup>[_<layout tag>][_sen<sensor tag>[_noise]]_s<substeps>`` for a batch driver and
    ``tune_<pid|sf|cascade>_<antiwindup>_g<gains>_n<chunk>`` for a tuning cost (the cascade's rollout and
    batch: ``cascade`` in place of ``[sf_]<antiwindup>``); the library file adds the hash of the source,
    the compiler and the flags.

    Examples
    --------
    >>> library_name(kernel_key("batch", "back-calculation", 2, backend="casadi"))
    'batch_back_calculation_s2'
    >>> library_name(kernel_key("rollout", "none", 1, 1000, kind="cascade", backend="casadi"))
    'closed_loop_cascade_s1_n1000'
    """
    aw = key.antiwindup.replace("-", "_")
    if key.what == "tuning":
        return f"tune_{_KIND_TAGS[key.kind]}_{aw}_g{key.seeds_shape[1]}_n{key.chunk}"
    # the cascade's anti-windup is its own (limited integrators): its tag is the kind alone
    law = "cascade" if key.kind == "cascade" else ("" if key.kind == "pid" else "sf_") + aw
    tag = law + ("" if key.layout is None else f"_{key.layout.tag}")
    if key.sensors is not None:
        tag += f"_sen{key.sensors.tag}" + ("_noise" if key.noise else "")
    if key.what == "batch":
        return f"batch_{tag}_s{key.n_substeps}"
    return f"closed_loop_{tag}_s{key.n_substeps}_n{key.chunk}"


# ----- building ------------------------------------------------------------------------------
def _loop(key: KernelKey, in_process: bool) -> dict:
    """The closed loop's Functions: the rollout's for a rollout, else only its step counts."""
    rollout = key.what == "rollout"
    return closed_loop_functions(
        key.antiwindup,
        key.n_substeps,
        key.chunk if rollout else 1,
        key.kind,
        in_process=in_process and rollout,
        layout=key.layout,
        sensors=key.sensors,
    )


def _build(key: KernelKey, build: Callable | None, in_process: bool) -> Any:
    """The kernel of ``key``: in process, or compiled (raises CodegenError when that fails)."""
    compile_kw = {}
    if not in_process:
        if key.compiler and key.compiler[0] == _NO_COMPILER:
            raise CodegenError(key.compiler[1])
        compile_kw = dict(cache_dir=key.cache_dir, compiler=list(key.compiler), flags=list(key.flags))
    fns = _loop(key, in_process)
    if key.what == "rollout":
        return fns if in_process else compile_functions(list(fns.values()), name=key.library, **compile_kw)
    if build is None:
        raise ParameterError(f"a {key.what} kernel needs its builder (build=...), got None")
    step = fns["cl_step"]
    if key.what == "batch":
        monitor = build(step)
        noise_input = step.index_in("n") if key.noise else None
        table_input = step.index_in("r") if key.kind == "cascade" else None  # a mission's setpoints by period
        # the gyro's samples inside a period share their axis's bias walk (none: a walk per channel)
        chains = key.sensors.walk_chains if key.noise and key.sensors and key.sensors.gyro_rate_multiple > 1 else None
        return (
            batch_in_process(step, monitor, noise_input, table_input, chains)
            if in_process
            else compile_batch(
                step,
                monitor,
                name=key.library,
                noise_input=noise_input,
                table_input=table_input,
                walk_chains=chains,
                **compile_kw,
            )
        )
    source = list(build(step, key, in_process))
    return {fn.name(): fn for fn in source} if in_process else compile_functions(source, name=key.library, **compile_kw)


class KernelCacheInfo(NamedTuple):
    """Hits, misses, bound and size of the kernel cache (as :func:`functools.lru_cache` reports them)."""

    hits: int
    misses: int
    maxsize: int
    currsize: int


_LOCK = threading.Lock()
_CACHE: OrderedDict[KernelKey, tuple[Any, str]] = OrderedDict()  # the declared per-process cache
_BUILDING: dict[KernelKey, threading.Lock] = {}  # a lock per key being built
_STATS = {"hits": 0, "misses": 0}


def prepare(key: KernelKey, build: Callable | None = None) -> tuple[Any, str]:
    """The kernel of ``key``, built (and compiled or loaded) once per process, and the backend running it.

    Parameters
    ----------
    key : KernelKey
        From :func:`kernel_key`.
    build : callable, optional
        What the kernel adds on top of the closed-loop step (``key.what`` names it, one builder
        for each): for ``"batch"`` the monitor, ``build(cl_step) -> monitor Function``; for
        ``"tuning"`` the Functions to run, ``build(cl_step, key, in_process) -> [Function, ...]``
        (``in_process`` False: built for code generation only). A rollout needs none.

    Returns
    -------
    (kernel, backend)
        For a rollout or a tuning cost the dict of Functions by name, for a batch the
        :class:`~symquad.codegen.batch_loop.CompiledBatch` or
        :class:`~symquad.codegen.batch_loop.InProcessBatch`; and ``"compiled"`` or ``"casadi"``
        (``"auto"`` resolved). The in-process ``mapaccum`` of a rollout is built only for the
        backend that runs it.

    Raises
    ------
    CodegenError
        With ``backend="compiled"``, when compiling fails.

    Examples
    --------
    >>> fns, used = prepare(kernel_key("rollout", "none", 1, 10, backend="casadi"))
    >>> used, sorted(fns)
    ('casadi', ['cl_rollout', 'cl_step'])
    """
    if not isinstance(key, KernelKey):
        raise ParameterError(f"key must be a KernelKey (from kernel_key), got {type(key).__name__}")
    with _LOCK:
        found = _lookup(key)
        if found is not None:
            return found
        building = _BUILDING.setdefault(key, threading.Lock())
    with building:  # one build per key, even from several threads; other keys are not held up
        with _LOCK:
            found = _lookup(key)
            if found is not None:
                return found
        try:
            value = _prepare(key, build)
        finally:
            with _LOCK:
                _BUILDING.pop(key, None)
        with _LOCK:
            _STATS["misses"] += 1
            _CACHE[key] = value
            while len(_CACHE) > MAXSIZE:
                _CACHE.popitem(last=False)
        return value


def _lookup(key: KernelKey) -> tuple[Any, str] | None:
    """The cached kernel of ``key`` (a hit), or None; call with the lock held."""
    value = _CACHE.get(key)
    if value is not None:
        _STATS["hits"] += 1
        _CACHE.move_to_end(key)
    return value


def _prepare(key: KernelKey, build: Callable | None) -> tuple[Any, str]:
    if key.backend != "casadi":
        try:
            return _build(key, build, in_process=False), "compiled"
        except CodegenError as exc:
            if key.backend == "compiled":
                raise
            warn_fallback(exc, stacklevel=3)  # the line that asked for the kernel
    return _build(key, build, in_process=True), "casadi"


def cache_info() -> KernelCacheInfo:
    """Hits, misses, bound and current size of the kernel cache.

    Examples
    --------
    >>> cache_info().maxsize == MAXSIZE
    True
    """
    with _LOCK:
        return KernelCacheInfo(_STATS["hits"], _STATS["misses"], MAXSIZE, len(_CACHE))


def cached_keys() -> tuple[KernelKey, ...]:
    """The keys held, least recently used first."""
    with _LOCK:
        return tuple(_CACHE)


def clear() -> None:
    """Empty the kernel cache and reset its counters (the compiled libraries stay on disk)."""
    with _LOCK:
        _CACHE.clear()
        _STATS["hits"] = _STATS["misses"] = 0
