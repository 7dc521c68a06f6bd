"""Batched rollouts in generated C: many independent runs of one step Function, observed as they go.

A Monte Carlo study runs one step Function (the closed loop's ``cl_step``) from ``N`` initial
states with ``N`` sets of held inputs (parameters, gains, disturbances) over ``n`` steps. One
C call of the batch driver (template ``templates/batch_loop.c.in``, package data, model
independent) runs a range of samples one after the other, each with its own state, and folds
what each sample is judged by into a small *monitor* state as it goes::

    for k = 0 .. n:   x_(k+1), out_k = step(x_k, in_1, ...)
                      m = mon(m, x_k, in_1, ..., out_k..., q)      # observes sample k

so a batch needs memory for ``N`` final states and monitor states, not ``N`` trajectories
(which it keeps on request, every ``stride`` steps). A sample stops when its next state or
an output is not finite or ``|x[guard_index]|`` reaches ``guard_limit``: it keeps the last
good state and a monitor state that includes the sample it stopped at. The step's outputs at
the final sample are observed too (one more step call whose state is dropped).

Two kernels with one interface (:meth:`job`, :meth:`run`):

* :func:`compile_batch` -> :class:`CompiledBatch`: generated C called through ``ctypes``,
  which releases the GIL, so :meth:`~CompiledBatch.run` spreads rows of samples over a thread
  pool (each thread its own work arrays): no Python runs per step, and threads scale with
  cores. (Measured against CasADi's ``map(N, "thread")`` in ``analyses/bench_montecarlo.py``.)
* :func:`batch_in_process` -> :class:`InProcessBatch`: the same semantics in CasADi's virtual
  machine over columns of samples (``step.map``), for a machine without a compiler; one thread.

With ``noise_input=i`` one step input (the loop's sensor errors ``n``) is not held: it is drawn
for every sample and period from the counter-based stream of :mod:`symquad.control.noise_stream`
(a sample's seed and its ``(bias, white, walk)`` per channel), in C in the compiled driver and by
the numpy twin in process, so the noise of a sample does not depend on the threads or the blocks.
Without it the driver has no noise code at all.

With ``table_input=i`` one step input (the cascade's setpoint ``r``) may move with the period: the
job's ``table`` (``(n + 1, numel)``, shared by every sample) is read by step index, row ``k`` at
period ``k`` (a mission sampled at the controller instants), in place of the held value; a job
without a table holds the input as usual. And a monitor may observe the step's next state as well
(``mon(m, x, x_next, in_1, ..., out_1, ..., q)``, one input more): what the step stored in its
memory at sample ``k`` (the cascade's held thrust vector) is then seen without evaluating the law
again.
"""

from __future__ import annotations

import ctypes
import math
import os
import re
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from string import Template
from typing import Any

import casadi as ca
import numpy as np

from .._checks import as_int
from ..control.noise_stream import C_SOURCE as NOISE_C_SOURCE
from ..control.noise_stream import MAX_CHANNELS, as_seeds, flight_noise, walk_links
from ..errors import CodegenError, ParameterError
from ._build import casadi_source, check_name, load_or_rebuild
from ._templates import read_template
from .driver_loop import check_step, load_library, renamed_step

__all__ = [
    "compile_batch",
    "batch_in_process",
    "CompiledBatch",
    "InProcessBatch",
    "BatchJob",
    "STATUS",
    "BATCH_TEMPLATES",
    "default_threads",
    "assume_pointers",
]

#: The driver's template files (C, header) in ``templates/``.
BATCH_TEMPLATES: tuple[str, str] = ("batch_loop.c.in", "batch_loop.h.in")
#: Per-sample status codes the driver writes.
STATUS: dict[int, str] = {0: "ok", 1: "stopped", 2: "step failed", 3: "monitor failed"}
_LL, _VP = ctypes.c_longlong, ctypes.c_void_p


def default_threads() -> int:
    """The cores this process may run on (at least 1).

    Examples
    --------
    >>> default_threads() >= 1
    True
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _check_noise_input(noise_input: Any, step: ca.Function) -> int | None:
    """The step input drawn as noise (None: none), at most :data:`MAX_CHANNELS` // 2 entries."""
    if noise_input is None:
        return None
    i = as_int("noise_input", noise_input, minimum=1, maximum=step.n_in() - 1)
    if not 1 <= step.numel_in(i) <= MAX_CHANNELS // 2:
        raise ParameterError(
            f"noise_input {i} ({step.name_in(i)}) must have 1 to {MAX_CHANNELS // 2} entries, got {step.numel_in(i)}"
        )
    return i


def _noise_values(name: str, noise_input: int | None, n_noise: int, links: np.ndarray | None = None) -> dict[str, str]:
    """The batch template's noise placeholders: empty without noise (the driver is then unchanged).
    ``links`` (:func:`~symquad.control.noise_stream.walk_links`): shared random walks, a channel's walk
    slot continuing from its predecessor's (None: each its own, the code of a single walk per channel)."""
    keys = ("noise_doc", "noise_source", "noise_args", "noise_decl", "noise_init", "noise_draw")
    if noise_input is None:
        return dict.fromkeys(keys, "")
    nn = n_noise
    table, walk_from = "", "walk[c]"
    if links is not None:
        table = (
            f"\n/* the channel whose walk each channel continues (shared walks, advancing in channel order) */"
            f"\nstatic const int {name}_link[{nn}] = {{{', '.join(str(int(v)) for v in links)}}};\n"
        )
        walk_from = f"walk[{name}_link[c]]"
    draw = f"""
/* the sensor errors of period k of one sample: bias + white z + walk (symquad.control.noise_stream);
   the products are rounded before they are added (no fused multiply-add: the numpy twin's bits) */
static void {name}_noise(unsigned long long key, long long k, const casadi_real* par, casadi_real* walk,
                         casadi_real* nz) {{
  volatile casadi_real t;
  casadi_real v;
  unsigned long long hk = symquad_period_key(key, k);
  int c;
  /* draw j (white j < {nn}, walk {nn} + c) has coefficient par[{nn} + j]; a draw is made only if it is used */
  for (c = 0; c < {nn}; ++c) {{
    v = par[c];
    if (par[{nn} + c] != 0) {{
      t = par[{nn} + c] * symquad_normal_at(hk, c);
      v = v + t;
    }}
    if (par[{2 * nn} + c] != 0) {{
      t = par[{2 * nn} + c] * symquad_normal_at(hk, {nn} + c);
      walk[c] = {walk_from} + t;
      v = v + walk[c];
    }}
    nz[c] = v;
  }}
}}
"""
    return dict(
        noise_doc=(
            f"\n   With noise: step input {noise_input} is not read from in: it is the sensor errors of period k,"
            f"\n   drawn for sample s from seeds[s] and its (bias, white, walk) of {nn} channels at"
            "\n   noise_par + s * noise_stride (noise_stride 0: shared) by {name}_noise."
        ).replace("{name}", name),
        noise_source=NOISE_C_SOURCE + table + draw,
        noise_args=",\n                                    const unsigned long long* seeds, "
        "const casadi_real* noise_par, long long noise_stride",
        noise_decl=f"\n  casadi_real nz[{nn}], walk[{nn}];\n  const casadi_real* par = 0;\n"
        "  unsigned long long key = 0;\n  int c;",
        noise_init=(
            "\n    par = noise_par + s * noise_stride;\n    key = symquad_mix64(seeds[s]);"
            f"\n    for (c = 0; c < {nn}; ++c) walk[c] = 0.0;\n    inp[{noise_input}] = nz;"
        ),
        noise_draw=f"\n      {name}_noise(key, k, par, walk, nz);",
    )


def _check_walk_chains(walk_chains: Any, noise_input: int | None, n_noise: int) -> np.ndarray | None:
    """The shared walks' links (None: a walk per channel); only with a noise input."""
    if walk_chains is None:
        return None
    if noise_input is None:
        raise ParameterError("walk_chains is for a kernel with a noise input; this one has none")
    return walk_links(walk_chains, n_noise)


def _check_table_input(table_input: Any, step: ca.Function, noise_input: int | None) -> int | None:
    """The step input that may be read per period from a shared table (None: none)."""
    if table_input is None:
        return None
    i = as_int("table_input", table_input, minimum=1, maximum=step.n_in() - 1)
    if i == noise_input:
        raise ParameterError(f"table_input {i} ({step.name_in(i)}) is the noise input; it must be another input")
    return i


def _observes_next(monitor: ca.Function, step: ca.Function) -> bool:
    """Whether ``monitor`` takes the step's next state after the state (one input more).

    Examples
    --------
    >>> import casadi as ca
    >>> x, a, m, q, out = (ca.SX.sym(s) for s in ("x", "a", "m", "q", "out"))
    >>> step = ca.Function("grow", [x, a], [x * a, 2 * x])
    >>> _observes_next(ca.Function("peak", [m, x, a, out, q], [m]), step)
    False
    """
    return monitor.n_in() == step.n_in() + step.n_out() + 2


def _table_values(table_input: int | None) -> dict[str, str]:
    """The batch template's table placeholders: empty without a table input (the driver is then unchanged)."""
    if table_input is None:
        return dict(table_doc="", table_step="")
    i = table_input
    return dict(
        table_doc=(
            f"\n   Table: step input {i} is read at in[{i}] + s * in_stride[{i}] + k * in_stride[0] in period k"
            "\n   (in_stride[0], the state's slot, is the entries per period of that input's table; 0: held)."
        ),
        table_step=f"\n      inp[{i}] = in[{i}] + s * in_stride[{i}] + k * in_stride[0];",
    )


def _monitor_values(step: ca.Function, next_state: bool) -> dict[str, Any]:
    """Where the monitor's arguments go: after ``m, x`` (and ``x_next``, if it observes it)."""
    nin, nout = step.n_in(), step.n_out()
    if not next_state:
        return dict(next_doc="", mon_next="", mon_in=1, mon_out=nin, mon_q=f"{nin} + {nout}")
    return dict(
        next_doc="\n   The monitor observes the step's next state too: mon(m, x_k, x_(k+1), inputs, outputs, q).",
        mon_next="\n      arg[2] = xn;",
        mon_in=2,
        mon_out=nin + 1,
        mon_q=f"{nin + 1} + {nout}",
    )


def _check_monitor(monitor: Any, step: ca.Function) -> ca.Function:
    """``mon(m, x, [x_next,] step inputs 1.., step outputs 1.., q) -> m_next``, SX, dense."""
    if not isinstance(monitor, ca.Function) or not monitor.is_a("SXFunction"):
        raise ParameterError(f"monitor must be an SX casadi.Function, got {type(monitor).__name__}")
    want = step.n_in() + step.n_out() + 1
    if monitor.n_in() not in (want, want + 1) or monitor.n_out() != 1:
        raise ParameterError(
            f"monitor must take (m, x, the {step.n_in() - 1} other step inputs, the "
            f"{step.n_out() - 1} other step outputs, q) = {want} inputs (or {want + 1}, with x_next after x) "
            f"and return m_next; got {monitor.n_in()} inputs and {monitor.n_out()} outputs"
        )
    if monitor.sparsity_in(0) != monitor.sparsity_out(0):
        raise ParameterError(
            f"monitor's first input and output must be the monitor state of one shape, got "
            f"{monitor.size_in(0)} and {monitor.size_out(0)}"
        )
    sizes = (
        [step.numel_in(0)] * (2 if _observes_next(monitor, step) else 1)
        + [step.numel_in(i) for i in range(1, step.n_in())]
        + [step.numel_out(j) for j in range(1, step.n_out())]
    )
    for pos, size in enumerate(sizes, start=1):
        if monitor.numel_in(pos) != size:
            raise ParameterError(
                f"monitor input {pos} ({monitor.name_in(pos)}) must have {size} entries like the "
                f"step's, got {monitor.numel_in(pos)}"
            )
    return monitor


@dataclass(eq=False)
class BatchJob:
    """The inputs and outputs of one batch: build it with a kernel's :meth:`~CompiledBatch.job`.

    Attributes
    ----------
    x0 : numpy.ndarray (N, nx)
        Initial states (row s: sample s).
    inputs : list of numpy.ndarray
        The step's inputs 1.. : ``(N, numel)`` (one value per sample, C order; a matrix input
        column-major per row) or ``(numel,)`` (shared).
    m0, q : numpy.ndarray
        Initial monitor state and the monitor's parameters (shared).
    n : int
        Steps.
    guard_index : int
        Entry of the state whose magnitude must stay below ``guard_limit`` (-1: none).
    guard_limit : float
    stride : int or None
        Keep the state every ``stride`` steps (None: no trajectories).
    x_final, m_final : numpy.ndarray (N, nx), (N, nm)
        Last state kept and final monitor state of each sample.
    steps : numpy.ndarray (N,) of int64
        Steps done (``n``, or ``k`` when the sample stopped at step ``k``).
    status : numpy.ndarray (N,) of int32
        See :data:`STATUS`.
    trajectories : numpy.ndarray (N, n // stride + 1, nx) or None
        States at steps ``0, stride, 2 stride, ...`` (NaN after a stop).
    seeds : numpy.ndarray (N,) of uint64 or None
        The noise seed of each sample (a kernel with a noise input).
    noise : numpy.ndarray (N, 3 n_ch) or (3 n_ch,) or None
        ``(bias, white, walk)`` of each noise channel, per sample or shared.
    table : numpy.ndarray (n + 1, numel) or None
        The table input's value at each period, shared by the samples (a kernel with a table
        input; None: that input is held as the others).
    """

    x0: np.ndarray
    inputs: list[np.ndarray]
    m0: np.ndarray
    q: np.ndarray
    n: int
    guard_index: int
    guard_limit: float
    stride: int | None
    x_final: np.ndarray
    m_final: np.ndarray
    steps: np.ndarray
    status: np.ndarray
    trajectories: np.ndarray | None
    seeds: np.ndarray | None = None
    noise: np.ndarray | None = None
    table: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.x0)


def _float_array(name: str, value: Any, shape_ok: Callable[[tuple], bool], what: str) -> np.ndarray:
    try:
        arr = np.ascontiguousarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be real numbers, got {type(value).__name__}") from None
    if not shape_ok(arr.shape):
        raise ParameterError(f"{name} must have shape {what}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite")
    return arr


class _Kernel:
    """What both kernels share: the signature and :meth:`job`, :meth:`run`."""

    def __init__(
        self,
        step: ca.Function,
        monitor: ca.Function,
        noise_input: int | None = None,
        table_input: int | None = None,
        walk_chains: Any = None,
    ):
        self.step, self.monitor = step, monitor
        self.nx, self.nm = step.numel_in(0), monitor.numel_in(0)
        self.numel_in = [step.numel_in(i) for i in range(step.n_in())]
        self.nq = monitor.numel_in(monitor.n_in() - 1)
        self.noise_input = _check_noise_input(noise_input, step)
        self.n_noise = 0 if self.noise_input is None else step.numel_in(self.noise_input)
        self.walk_links = _check_walk_chains(walk_chains, self.noise_input, self.n_noise)
        self.walk_chains = None if self.walk_links is None else tuple(tuple(int(c) for c in ch) for ch in walk_chains)
        self.table_input = _check_table_input(table_input, step, self.noise_input)
        self.observes_next = _observes_next(monitor, step)

    def job(
        self,
        x0: Any,
        inputs: Sequence[Any],
        m0: Any,
        q: Any,
        n: int,
        *,
        guard_index: int = -1,
        guard_limit: float = math.inf,
        stride: int | None = None,
        seeds: Any = None,
        noise: Any = None,
        table: Any = None,
    ) -> BatchJob:
        """Check the inputs of a batch and allocate its outputs.

        Parameters
        ----------
        x0 : array_like (N, nx)
            Initial states.
        inputs : sequence of array_like
            One per non-state step input: ``(N, numel)`` per sample or ``(numel,)`` shared
            (the noise input of a kernel with one left out: it is drawn).
        m0 : array_like (nm,)
            Initial monitor state.
        q : array_like (nq,)
            Monitor parameters.
        n : int
            Steps (>= 1).
        guard_index : int
            State entry bounded by ``guard_limit`` (-1: only finiteness is checked).
        guard_limit : float
            Bound of ``|x[guard_index]|`` (> 0).
        stride : int, optional
            Keep every ``stride``-th state (>= 1); None keeps none.
        seeds : array_like (N,) of int, optional
            With a noise input (and only then): each sample's seed, in ``[0, 2^64)``.
        noise : array_like (N, 3 n_ch) or (3 n_ch,), optional
            With a noise input: ``(bias, white, walk)`` of each channel
            (:func:`symquad.control.noise_stream.flight_noise`).
        table : array_like (n + 1, numel), optional
            With a table input (and only then): its value at periods ``0 .. n``, shared by all
            samples; its entry in ``inputs`` must then be None. Without it the input is held.

        Returns
        -------
        BatchJob

        Raises
        ------
        ParameterError
            On a wrong shape, a non-finite value or a bad count.
        """
        x0 = _float_array("x0", x0, lambda s: len(s) == 2 and s[1] == self.nx and s[0] >= 1, f"(N >= 1, {self.nx})")
        N = len(x0)
        held = [i for i in range(1, len(self.numel_in)) if i != self.noise_input]
        if len(inputs) != len(held):
            extra = "" if self.noise_input is None else f", without the drawn noise input {self.noise_input}"
            raise ParameterError(
                f"inputs must hold {len(held)} arrays (the step's inputs after the state{extra}), got {len(inputs)}"
            )
        given = dict(zip(held, inputs))
        table_ = None
        if table is not None:
            if self.table_input is None:
                raise ParameterError("table is for a kernel with a table input; this one has none")
            ti, k = self.table_input, self.numel_in[self.table_input]
            if given[ti] is not None:
                raise ParameterError(f"with a table, input {ti} ({self.step.name_in(ti)}) in inputs must be None")
            n_rows = as_int("n", n, minimum=1) + 1
            table_ = _float_array("table", table, lambda s: s == (n_rows, k), f"({n_rows}, {k}) (n + 1 periods)")
            given[ti] = table_[0]  # a placeholder of the held input's shape: the driver reads the table
        if self.noise_input is not None:
            given[self.noise_input] = np.zeros(self.n_noise)  # a placeholder: the driver draws it
        ins = []
        for i in range(1, len(self.numel_in)):
            value = given[i]
            k = self.numel_in[i]
            label = f"input {i} ({self.step.name_in(i)})"
            shapes = ((k,), (N, k))
            ins.append(_float_array(label, value, shapes.__contains__, f"({k},) or ({N}, {k})"))
        m0 = _float_array("m0", m0, lambda s: s == (self.nm,), f"({self.nm},)")
        q = _float_array("q", q, lambda s: s == (self.nq,), f"({self.nq},)")
        n = as_int("n", n, minimum=1)
        guard_index = as_int("guard_index", guard_index, minimum=-1, maximum=self.nx - 1)
        if not guard_limit > 0:
            raise ParameterError(f"guard_limit must be > 0, got {guard_limit!r}")
        traj = None
        if stride is not None:
            stride = as_int("stride", stride, minimum=1)
            traj = np.full((N, n // stride + 1, self.nx), np.nan)
        seeds_, noise_ = self._noise_arrays(N, seeds, noise)
        return BatchJob(
            x0,
            ins,
            m0,
            q,
            n,
            guard_index,
            float(guard_limit),
            stride,
            np.empty((N, self.nx)),
            np.empty((N, self.nm)),
            np.zeros(N, dtype=np.int64),
            np.zeros(N, dtype=np.int32),
            traj,
            seeds_,
            noise_,
            table_,
        )

    def _noise_arrays(self, N: int, seeds: Any, noise: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
        if self.noise_input is None:
            if seeds is not None or noise is not None:
                raise ParameterError("seeds and noise are for a kernel with a noise input; this one has none")
            return None, None
        if seeds is None or noise is None:
            raise ParameterError(f"a kernel with a noise input (input {self.noise_input}) needs seeds and noise")
        k = 3 * self.n_noise
        noise_ = _float_array("noise", noise, ((k,), (N, k)).__contains__, f"({k},) or ({N}, {k})")
        if self.walk_links is not None:  # a shared walk's channels all draw or none does (as flight_noise)
            walk = np.atleast_2d(noise_)[:, 2 * self.n_noise :] != 0
            if np.any(walk != walk[:, self.walk_links]):
                raise ParameterError("channels sharing a random walk (walk_chains) must all have a walk or none")
        return np.ascontiguousarray(as_seeds("seeds", seeds, N)), noise_

    def noise_of(self, job: BatchJob, s: int) -> np.ndarray:
        """The noise input of sample ``s`` at periods ``0 .. job.n``, ``(n + 1, n_ch)`` (numpy twin of the C)."""
        if job.seeds is None or job.noise is None:
            raise ParameterError("this job has no noise")
        par = job.noise[s] if job.noise.ndim == 2 else job.noise
        return flight_noise(int(job.seeds[s]), par, job.n + 1, walk_chains=self.walk_chains)

    def run_rows(self, job: BatchJob, s0: int, s1: int) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def run(
        self,
        job: BatchJob,
        *,
        threads: int = 1,
        block: int | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> BatchJob:
        """Run every sample of ``job``, filling its outputs.

        Parameters
        ----------
        job : BatchJob
        threads : int
            Threads running blocks of samples at once (the compiled kernel only; the
            in-process one runs in one).
        block : int, optional
            Samples per call (default: about 8 blocks per thread, at most 256 samples).
        progress : callable, optional
            Called with the number of samples of each finished block.

        Returns
        -------
        BatchJob
            ``job``, filled in.
        """
        threads = as_int("threads", threads, minimum=1)
        N = len(job)
        if block is None:
            block = max(1, min(256, -(-N // (8 * threads))))
        block = as_int("block", block, minimum=1)
        starts = list(range(0, N, block))

        def one(s0: int) -> int:
            s1 = min(s0 + block, N)
            self.run_rows(job, s0, s1)
            return s1 - s0

        if threads == 1 or len(starts) == 1 or not self.releases_gil:
            for s0 in starts:
                done = one(s0)
                if progress:
                    progress(done)
            return job
        with ThreadPoolExecutor(max_workers=threads) as pool:
            for done in pool.map(one, starts):
                if progress:
                    progress(done)
        return job

    releases_gil = False


class CompiledBatch(_Kernel):
    """The compiled batch driver of a step and a monitor. Build it with :func:`compile_batch`.

    Attributes
    ----------
    step, monitor : casadi.Function
        The in-process Functions it was generated from.
    name : str
        C name prefix (the driver is ``<name>_batch``).
    library : pathlib.Path
        The cached shared library.
    """

    releases_gil = True  # a ctypes call of a CDLL releases the GIL

    def __init__(
        self,
        step: ca.Function,
        monitor: ca.Function,
        name: str,
        library: Path,
        dll: ctypes.CDLL,
        noise_input: int | None = None,
        table_input: int | None = None,
        walk_chains: Any = None,
    ):
        super().__init__(step, monitor, noise_input, table_input, walk_chains)
        self.name, self.library, self._dll = name, library, dll
        try:
            fn = getattr(dll, name + "_batch")
        except AttributeError:
            raise CodegenError(f"{str(library)!r} has no {name}_batch") from None
        fn.argtypes = [
            _LL,
            _LL,
            _LL,
            _VP,
            ctypes.POINTER(_VP),
            ctypes.POINTER(_LL),
            _VP,
            _VP,
            _LL,
            ctypes.c_double,
            _VP,
            _VP,
            _VP,
            _VP,
            _VP,
            _LL,
            _LL,
        ] + ([_VP, _VP, _LL] if self.noise_input is not None else [])
        fn.restype = ctypes.c_int
        self._fn = fn

    def __repr__(self) -> str:
        return f"CompiledBatch({self.step.name()!r}, name={self.name!r}, library={str(self.library)!r})"

    def _noise_args(self, job: BatchJob) -> tuple:
        if self.noise_input is None:
            return ()
        if job.seeds is None or job.noise is None:
            raise ParameterError("a job for a kernel with a noise input needs seeds and noise (see job())")
        return (job.seeds.ctypes.data, job.noise.ctypes.data, job.noise.shape[-1] if job.noise.ndim == 2 else 0)

    def run_rows(self, job: BatchJob, s0: int, s1: int) -> None:
        """Run samples ``s0 .. s1-1`` of ``job`` (one C call; the GIL is released meanwhile)."""
        k = len(job.inputs) + 1
        ptrs = (_VP * k)(None, *[a.ctypes.data for a in job.inputs])
        strides = (_LL * k)(0, *[a.shape[-1] if a.ndim == 2 else 0 for a in job.inputs])
        if job.table is not None and self.table_input is not None:  # the table by period: in_stride[0]
            ptrs[self.table_input], strides[self.table_input] = job.table.ctypes.data, 0
            strides[0] = job.table.shape[1]
        traj = job.trajectories
        flag = self._fn(
            s0,
            s1,
            job.n,
            job.x0.ctypes.data,
            ptrs,
            strides,
            job.m0.ctypes.data,
            job.q.ctypes.data,
            job.guard_index,
            job.guard_limit,
            job.x_final.ctypes.data,
            job.m_final.ctypes.data,
            job.steps.ctypes.data,
            job.status.ctypes.data,
            None if traj is None else traj.ctypes.data,
            job.stride or 1,
            0 if traj is None else traj.shape[1],
            *self._noise_args(job),
        )
        if flag:
            why = {2: "out of memory", 3: "no memory object", 4: "a _work call failed", 5: "a null input"}.get(flag)
            raise CodegenError(f"generated batch driver {self.name}_batch failed (code {flag}: {why})")


class InProcessBatch(_Kernel):
    """The batch driver's semantics in CasADi's virtual machine. Build it with :func:`batch_in_process`.

    Each step evaluates ``step.map(m)`` and ``monitor.map(m)`` over the ``m`` samples of a
    block at once; stopped samples are evaluated on but no longer updated.
    """

    def __repr__(self) -> str:
        return f"InProcessBatch({self.step.name()!r})"

    def run_rows(self, job: BatchJob, s0: int, s1: int) -> None:
        """Run samples ``s0 .. s1-1`` of ``job``."""
        m = s1 - s0
        step, mon = self.step.map(m), self.monitor.map(m)
        ins = [ca.DM(a[s0:s1].T) if a.ndim == 2 else ca.DM(a) for a in job.inputs]
        q = ca.DM(job.q)
        x = job.x0[s0:s1].T.copy()
        mstate = np.repeat(job.m0[:, None], m, axis=1)
        active = np.ones(m, dtype=bool)
        steps = np.full(m, job.n, dtype=np.int64)
        status = np.zeros(m, dtype=np.int32)
        traj = job.trajectories
        if traj is not None:
            traj[s0:s1, 0] = x.T
        drawn, at = None, -1
        tab = None if job.table is None or self.table_input is None else self.table_input - 1
        if self.noise_input is not None:  # (m, n + 1, n_ch): each sample's stream, as the C draws it
            drawn = np.stack([self.noise_of(job, s) for s in range(s0, s1)])
            at = self.noise_input - 1
        for k in range(job.n + 1):
            if drawn is not None:
                ins[at] = ca.DM(drawn[:, k, :].T)
            if tab is not None and job.table is not None:
                ins[tab] = ca.DM(job.table[k])
            res = step.call([ca.DM(x)] + ins)
            xn = np.array(res[0])
            outs = [np.array(r) for r in res[1:]]
            seen = [ca.DM(x), res[0]] if self.observes_next else [ca.DM(x)]
            mn = np.array(mon.call([ca.DM(mstate)] + seen + ins + list(res[1:]) + [q])[0])
            mstate[:, active] = mn[:, active]
            if k == job.n:
                break
            good = np.all(np.isfinite(xn), axis=0)
            for o in outs:
                good &= np.all(np.isfinite(o), axis=0)
            if job.guard_index >= 0:
                with np.errstate(invalid="ignore"):
                    good &= np.abs(xn[job.guard_index]) < job.guard_limit
            stop = active & ~good
            steps[stop], status[stop] = k, 1
            active &= good
            x[:, active] = xn[:, active]
            if traj is not None and job.stride is not None and (k + 1) % job.stride == 0:
                rows = np.flatnonzero(active)
                traj[s0 + rows, (k + 1) // job.stride] = x[:, rows].T
            if not active.any():
                break
        job.x_final[s0:s1] = x.T
        job.m_final[s0:s1] = mstate.T
        job.steps[s0:s1], job.status[s0:s1] = steps, status


def _step_source(step: ca.Function, symbol: str) -> tuple[list[ca.Function], str, str]:
    """The Functions CasADi generates for ``step`` under the C symbol ``symbol``, and any C of its own."""
    if hasattr(step, "c_sources"):  # e.g. a sampled step: its substeps as a C loop
        return step.c_sources(symbol)
    return [renamed_step(step, symbol)], "", ""


_ARG_TEST = re.compile(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0")
_RES_TEST = re.compile(r"if \(res\[(\d+)\]!=0\) (res\[\1\]\[\d+\]=)")


def assume_pointers(c_text: str) -> str:
    """CasADi's generated C for SX Functions without its tests for null argument and result pointers.

    CasADi lets a caller pass a null pointer for an all-zero input or an unwanted output, so
    every read is ``arg[i]? arg[i][j] : 0`` and every write ``if (res[i]!=0) res[i][j]=...``:
    about 3 % of a closed-loop step's instructions. The batch driver passes every pointer (it
    refuses a null input), so in its library the tests are dropped. Only for SX Functions, whose
    code calls no other Function with a null pointer of its own.

    Examples
    --------
    >>> assume_pointers("a0=arg[2]? arg[2][5] : 0; if (res[0]!=0) res[0][1]=a0;")
    'a0=arg[2][5]; res[0][1]=a0;'
    """
    return _RES_TEST.sub(r"\2", _ARG_TEST.sub(r"arg[\1][\2]", c_text))


def compile_batch(
    step: ca.Function,
    monitor: ca.Function,
    *,
    name: str,
    cache_dir=None,
    compiler=None,
    flags=None,
    noise_input: int | None = None,
    table_input: int | None = None,
    walk_chains: Any = None,
) -> CompiledBatch:
    """Generate, compile (or load from the cache) and load the batch driver of ``step`` and ``monitor``.

    Parameters
    ----------
    step : casadi.Function
        ``step(x, in_1, ...) -> (x_next, out_1, ...)``; first input and output the state; dense.
    monitor : casadi.Function (SX)
        ``mon(m, x, in_1, ..., out_1, ..., q) -> m_next``.
    name : str
        A C identifier naming the library and the driver ``<name>_batch``.
    cache_dir, compiler, flags
        See :func:`symquad.codegen.generate.compile_library` (flags without ``-ffast-math``: the
        noise stream relies on the C library's ``log`` and ``cos``).
    noise_input : int, optional
        The step input drawn per sample and period from the noise stream (the job then takes
        ``seeds`` and ``noise``); None: every input is held.
    table_input : int, optional
        The step input a job may give per period in a shared ``table`` (read by step index, row
        ``k`` at period ``k``; without a table the job holds it); None: no such input (the
        driver is then exactly the one without).
    walk_chains : sequence of tuples of int, optional
        With a noise input: channels sharing one random walk, advancing along each tuple every
        period (:func:`symquad.control.noise_stream.flight_noise`); None: a walk per channel.

    Returns
    -------
    CompiledBatch

    Raises
    ------
    ParameterError
        On a bad step, monitor or name.
    CodegenError
        No compiler, a compile error, or a library that cannot be loaded even after a rebuild.

    Examples
    --------
    >>> import casadi as ca, tempfile
    >>> x, a, m, q = ca.SX.sym("x"), ca.SX.sym("a"), ca.SX.sym("m"), ca.SX.sym("q")
    >>> step = ca.Function("grow", [x, a], [x * a, 2 * x])          # x_next = a x, out = 2 x
    >>> out = ca.SX.sym("out")
    >>> mon = ca.Function("peak", [m, x, a, out, q], [ca.fmax(m, out)])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     k = compile_batch(step, mon, name="demo_batch", cache_dir=d)
    ...     job = k.run(k.job([[1.0], [1.0]], [[[2.0], [0.5]]], [0.0], [0.0], 3))
    >>> job.x_final.ravel().tolist(), job.m_final.ravel().tolist()    # peak of 2 x over x_0..x_3
    ([8.0, 0.125], [16.0, 2.0])
    """
    step = check_step(step)
    monitor = _check_monitor(monitor, step)
    noise_input = _check_noise_input(noise_input, step)
    table_input = _check_table_input(table_input, step, noise_input)
    n_noise = 0 if noise_input is None else step.numel_in(noise_input)
    links = _check_walk_chains(walk_chains, noise_input, n_noise)
    name = check_name(name)
    step_symbol, mon_symbol = name + "_step", name + "_mon"
    extra, c_step, h_step = _step_source(step, step_symbol)
    generated = extra + [renamed_step(monitor, mon_symbol)]
    c_text, h_text = casadi_source(generated, name)
    if all(fn.is_a("SXFunction") for fn in generated):
        c_text = assume_pointers(c_text)
    values = dict(
        p=name,
        step=step_symbol,
        mon=mon_symbol,
        nin=step.n_in(),
        nout=step.n_out(),
        nx=step.numel_in(0),
        nm=monitor.numel_in(0),
        numel_out=", ".join(str(step.numel_out(j)) for j in range(step.n_out())),
        **_noise_values(name, noise_input, n_noise, links),
        **_table_values(table_input),
        **_monitor_values(step, _observes_next(monitor, step)),
    )
    c_batch, h_batch = (Template(read_template(t)).substitute(values) for t in BATCH_TEMPLATES)
    return load_or_rebuild(
        name,
        c_text + c_step + "\n" + c_batch,
        h_text + h_step + h_batch,
        lambda lib: CompiledBatch(step, monitor, name, lib, load_library(lib), noise_input, table_input, walk_chains),
        cache_dir=cache_dir,
        compiler=compiler,
        flags=flags,
    )


def batch_in_process(
    step: ca.Function,
    monitor: ca.Function,
    noise_input: int | None = None,
    table_input: int | None = None,
    walk_chains: Any = None,
) -> InProcessBatch:
    """The batch driver's semantics evaluated by CasADi's virtual machine (no compiler needed).

    Parameters
    ----------
    step, monitor : casadi.Function
        As for :func:`compile_batch`.
    noise_input : int, optional
        As for :func:`compile_batch` (drawn by the numpy twin of the C stream).
    table_input, walk_chains : optional
        As for :func:`compile_batch`.

    Returns
    -------
    InProcessBatch

    Examples
    --------
    >>> import casadi as ca
    >>> x, a, m, q, out = (ca.SX.sym(s) for s in ("x", "a", "m", "q", "out"))
    >>> k = batch_in_process(ca.Function("grow", [x, a], [x * a, 2 * x]),
    ...                      ca.Function("peak", [m, x, a, out, q], [ca.fmax(m, out)]))
    >>> k.run(k.job([[1.0]], [[2.0]], [0.0], [0.0], 3)).m_final.tolist()
    [[16.0]]
    """
    step = check_step(step)
    return InProcessBatch(step, _check_monitor(monitor, step), noise_input, table_input, walk_chains)
